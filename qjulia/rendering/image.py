"""Image output: PNG encoding (8-bit by :func:`encode_png`'s own writer, 16-bit and streamed
rows through pypng) and the raw-buffer .npz.

Encoders are pure (array -> bytes, deterministic: the same array gives the same
bytes, run after run, whatever the thread count); writing goes through
:func:`qjulia.io.files.write_atomic`.

The 8-bit writer: every row filtered with PNG's "Up" filter (the difference to the row
above; on rendered images as small as Pillow's adaptive choice per row, for a fraction of
its time), compressed at zlib level PNG_LEVEL (4) in blocks of rows, each a raw deflate stream
primed with the previous block's last 32 KiB (pigz's scheme: the same size as one stream) and
flushed to a byte boundary, so the blocks compress on threads (zlib releases the GIL) and
concatenate into one zlib stream. Measured on a 1024^2 render (loaded 2-core host, CPU-s):
Pillow 0.20 s, 820 kB; this writer at level 6 0.16 s, 819 kB, on two threads about half that
in wall time; and no Pillow import (about 0.05 s) on the command's path. The deflate alone of
the benchmark render's filtered rows (1024^2, tools/bench_render.py's scene): level 6 0.147
CPU-s, 819 254 bytes; level 4 0.055 CPU-s, 850 744 bytes (+3.8 %); level 1 0.033 CPU-s,
888 967 bytes (+8.5 %): level 4 keeps most of level 6's size at a third of its time.
"""
from __future__ import annotations

import io
import struct
import threading
import zlib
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
    q = np.nan_to_num(a)                  # a copy, worked on in place (no more full-size temporaries)
    np.clip(q, 0.0, 1.0, out=q)
    q *= top
    np.rint(q, out=q)
    return q.astype(np.uint8 if bit_depth == 8 else np.uint16)


def encode_png(img: np.ndarray, bit_depth: int = 8) -> bytes:
    """Encode display values (H, W), (H, W, 3) or (H, W, 4) float in [0, 1] as PNG bytes.

    Values are clamped to [0, 1] (NaN to 0) and rounded to 8 or 16 bits (:func:`quantize`);
    no gamma is applied here (see :func:`qjulia.rendering.shade.to_display`). A 4th
    channel is alpha (straight, not premultiplied).
    """
    px = quantize(img, bit_depth)
    h, w, c = px.shape
    if bit_depth == 8:
        return _png8(px)
    bio = io.BytesIO()   # 16 bits: pypng
    import png
    writer = png.Writer(w, h, greyscale=c == 1, alpha=c == 4, bitdepth=16, compression=6)
    writer.write_array(bio, px.reshape(-1))
    return bio.getvalue()


#: rows of the 8-bit writer's compression blocks: about this many bytes each
_BLOCK_BYTES = 1 << 20
#: zlib level of the 8-bit writer (see the module docs)
PNG_LEVEL = 4
_COLOR_TYPE = {1: 0, 3: 2, 4: 6}   # grey, RGB, RGBA


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def _png8(px: np.ndarray) -> bytes:
    """PNG bytes of (H, W, C) uint8 pixels (C 1, 3 or 4), see the module docs."""
    h, w, c = px.shape
    rows = px.reshape(h, w * c)
    raw = np.empty((h, w * c + 1), np.uint8)
    raw[:, 0] = 2                               # filter type 2, "Up"
    raw[0, 1:] = rows[0]
    np.subtract(rows[1:], rows[:-1], out=raw[1:, 1:])   # modulo 256, as the filter is defined
    data = raw.reshape(-1)
    step = max(1, _BLOCK_BYTES // raw.shape[1]) * raw.shape[1]
    starts = list(range(0, data.size, step))
    parts: list = [None] * len(starts)

    def deflate(k: int) -> None:
        a = starts[k]
        z = zlib.compressobj(PNG_LEVEL, zlib.DEFLATED, -15, 9, zlib.Z_DEFAULT_STRATEGY,
                             *((bytes(data[max(0, a - 32768):a]),) if a else ()))
        block = z.compress(data[a:a + step])
        parts[k] = block + z.flush(zlib.Z_FINISH if k == len(starts) - 1 else zlib.Z_SYNC_FLUSH)

    threads = [threading.Thread(target=deflate, args=(k,)) for k in range(1, len(starts))]
    for t in threads:
        t.start()
    deflate(0)
    for t in threads:
        t.join()
    if any(p is None for p in parts):
        raise RuntimeError("PNG compression failed")
    stream = b"\x78\x9c" + b"".join(parts) + struct.pack(">I", zlib.adler32(data))
    ihdr = struct.pack(">IIBBBBB", w, h, 8, _COLOR_TYPE[c], 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", stream) + _chunk(b"IEND", b"")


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

