"""Image output: PNG encoding (8-bit through Pillow, 16-bit through pypng) and the
raw-buffer .npz.

Encoders are pure (array -> bytes, deterministic: the same array gives the same
bytes, run after run); writing goes through :func:`qjulia.io.files.write_atomic`.
"""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from ..io.files import write_atomic

__all__ = ["encode_png", "write_png", "encode_buffers"]

_MODES = {1: "L", 3: "RGB", 4: "RGBA"}


def encode_png(img: np.ndarray, bit_depth: int = 8) -> bytes:
    """Encode display values (H, W), (H, W, 3) or (H, W, 4) float in [0, 1] as PNG bytes.

    Values are clamped to [0, 1] (NaN to 0) and rounded to 8 or 16 bits; no
    gamma is applied here (see :func:`qjulia.rendering.shade.to_display`). A 4th
    channel is alpha (straight, not premultiplied).
    """
    a = np.asarray(img, dtype=np.float64)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] not in _MODES:
        raise ValueError(f"image must be (H, W), (H, W, 3) or (H, W, 4), got {a.shape}")
    if bit_depth not in (8, 16):
        raise ValueError("bit_depth must be 8 or 16")
    h, w, c = a.shape
    top = 255 if bit_depth == 8 else 65535
    q = np.rint(np.clip(np.nan_to_num(a), 0.0, 1.0) * top)
    bio = io.BytesIO()
    if bit_depth == 8:
        from PIL import Image
        px = q.astype(np.uint8)
        Image.fromarray(px[..., 0] if c == 1 else px, mode=_MODES[c]).save(bio, format="PNG", compress_level=6)
    else:  # Pillow cannot write 16-bit RGB(A)
        import png
        writer = png.Writer(w, h, greyscale=c == 1, alpha=c == 4, bitdepth=16, compression=6)
        writer.write_array(bio, q.astype(np.uint16).reshape(-1))
    return bio.getvalue()


def write_png(path: str | Path, img: np.ndarray, bit_depth: int = 8) -> None:
    """Atomically write display values (H, W[, 3 or 4]) in [0, 1] as a PNG file."""
    write_atomic(path, encode_png(img, bit_depth))


def encode_buffers(**arrays: np.ndarray) -> bytes:
    """Raw buffers (mask, depth, normals, ...) as the bytes of a compressed .npz."""
    bio = io.BytesIO()
    np.savez_compressed(bio, **arrays)
    return bio.getvalue()

