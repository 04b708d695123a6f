"""Image output: PNG encoding (8-bit through Pillow, 16-bit and streamed rows through pypng)
and the raw-buffer .npz.

Encoders are pure (array -> bytes, deterministic: the same array gives the same
bytes, run after run); writing goes through :func:`qjulia.io.files.write_atomic`.
"""
from __future__ import annotations

import io
from pathlib import Path
from typing import Iterable

import numpy as np

from ..io.files import write_atomic

__all__ = ["encode_png", "encode_png_rows", "quantize", "write_png", "encode_buffers"]

_MODES = {1: "L", 3: "RGB", 4: "RGBA"}


def quantize(img: np.ndarray, bit_depth: int = 8) -> np.ndarray:
    """Display values (H, W), (H, W, 3) or (H, W, 4) float in [0, 1] as (H, W, C) uint8 or
    uint16 pixels: clamped to [0, 1] (NaN to 0), rounded to 8 or 16 bits."""
    a = np.asarray(img, dtype=np.float64)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] not in _MODES:
        raise ValueError(f"image must be (H, W), (H, W, 3) or (H, W, 4), got {a.shape}")
    if bit_depth not in (8, 16):
        raise ValueError("bit_depth must be 8 or 16")
    top = 255 if bit_depth == 8 else 65535
    q = np.rint(np.clip(np.nan_to_num(a), 0.0, 1.0) * top)
    return q.astype(np.uint8 if bit_depth == 8 else np.uint16)


def encode_png(img: np.ndarray, bit_depth: int = 8) -> bytes:
    """Encode display values (H, W), (H, W, 3) or (H, W, 4) float in [0, 1] as PNG bytes.

    Values are clamped to [0, 1] (NaN to 0) and rounded to 8 or 16 bits (:func:`quantize`);
    no gamma is applied here (see :func:`qjulia.rendering.shade.to_display`). A 4th
    channel is alpha (straight, not premultiplied).
    """
    px = quantize(img, bit_depth)
    h, w, c = px.shape
    bio = io.BytesIO()
    if bit_depth == 8:
        from PIL import Image
        Image.fromarray(px[..., 0] if c == 1 else px, mode=_MODES[c]).save(bio, format="PNG", compress_level=6)
    else:  # Pillow cannot write 16-bit RGB(A)
        import png
        writer = png.Writer(w, h, greyscale=c == 1, alpha=c == 4, bitdepth=16, compression=6)
        writer.write_array(bio, px.reshape(-1))
    return bio.getvalue()


def encode_png_rows(bands: Iterable[np.ndarray], width: int, height: int, channels: int,
                    bit_depth: int = 8) -> bytes:
    """PNG bytes streamed from bands of pixel rows, top to bottom: each band (h, width,
    channels) uint8 or uint16 (:func:`quantize`), their heights summing to height; only
    the current band and the compressed output are held (pypng's row writer), never the
    whole image. The pixels decode to the bands stacked."""
    import png
    if channels not in _MODES:
        raise ValueError(f"channels must be 1, 3 or 4, got {channels}")

    def rows():
        for band in bands:
            yield from band.reshape(band.shape[0], width * channels)

    writer = png.Writer(width, height, greyscale=channels == 1, alpha=channels == 4, bitdepth=bit_depth,
                        compression=6)
    bio = io.BytesIO()
    writer.write(bio, rows())
    return bio.getvalue()


def write_png(path: str | Path, img: np.ndarray, bit_depth: int = 8) -> None:
    """Atomically write display values (H, W[, 3 or 4]) in [0, 1] as a PNG file."""
    write_atomic(path, encode_png(img, bit_depth))


def encode_buffers(**arrays: np.ndarray) -> bytes:
    """Raw buffers (mask, depth, normals, ...) as the bytes of a compressed .npz."""
    bio = io.BytesIO()
    np.savez_compressed(bio, **arrays)
    return bio.getvalue()

