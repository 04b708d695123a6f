"""The connectedness map: the (Re c, |Im c|) plane coloured by the kind of Julia set, with
named c marked, so a user can choose c by looking.

The shape of a quaternion Julia set depends only on (Re c, |Im c|) (a rotation of the
imaginary part rotates the set); it is connected exactly when Re c + i |Im c| lies in
the Mandelbrot set (:func:`qjulia.fractal.classify.critical_escape`). Axes, ticks and
labels are drawn with Pillow.
"""
from __future__ import annotations

import math

import numpy as np

from ..fractal.classify import critical_escape

__all__ = ["CMAP_RE", "CMAP_IM", "plane_colors", "cmap_image", "mark_of", "on_map"]

#: default extent of the map: the upper half of the Mandelbrot set, with room around it
CMAP_RE = (-2.1, 0.6)
CMAP_IM = (0.0, 1.3)
_CONNECTED = np.array([0.96, 0.78, 0.42])
_DUST_FAR = np.array([0.05, 0.06, 0.12])
_DUST_NEAR = np.array([0.35, 0.55, 0.95])
_MARGIN = (46, 52, 16, 40)   # left, top, right, bottom pixels around the plane


def plane_colors(counts: np.ndarray, max_iter: int) -> np.ndarray:
    """Display colours (…, 3) in [0, 1] from critical-orbit escape counts (…,) int:
    connected (count == max_iter) gold; dust dark blue, lighter the slower it escapes
    (near the boundary), by log(count) / log(max_iter)."""
    counts = np.asarray(counts)
    x = np.log(np.maximum(counts, 1)) / math.log(max(int(max_iter), 2))
    x = np.clip(x, 0.0, 1.0)[..., None] ** 1.5
    col = (1 - x) * _DUST_FAR + x * _DUST_NEAR
    return np.where((counts >= max_iter)[..., None], _CONNECTED, col)


def mark_of(c) -> tuple[float, float]:
    """The map position (Re c, |Im c|) of a quaternion c = (r, i, j, k)."""
    return float(c[0]), math.sqrt(sum(float(x) ** 2 for x in c[1:]))


def on_map(c, re_range=CMAP_RE, im_range=CMAP_IM) -> bool:
    """Whether the map position (Re c, |Im c|) of the quaternion c lies inside the ranges."""
    x, y = mark_of(c)
    return re_range[0] <= x <= re_range[1] and im_range[0] <= y <= im_range[1]


def _font(size: int):
    from PIL import ImageFont
    return ImageFont.load_default(size=size)


def cmap_image(width: int = 900, height: int = 520, *, re_range=CMAP_RE, im_range=CMAP_IM,
               max_iter: int = 256, marks=()) -> np.ndarray:
    """The map as display values (height, width, 3) float64 in [0, 1].

    marks: sequence of (label, c) with c a quaternion (4 numbers); each is drawn as
    a ring at (Re c, |Im c|) with its label. Points outside the ranges are drawn at
    the edge with their label in brackets.
    """
    from PIL import Image, ImageDraw
    left, top, right, bottom = _MARGIN
    pw, ph = width - left - right, height - top - bottom
    if pw < 16 or ph < 16:
        raise ValueError(f"map size {width}x{height} leaves no room for the plane")
    (r0, r1), (i0, i1) = re_range, im_range
    re = r0 + (np.arange(pw) + 0.5) / pw * (r1 - r0)
    im = i1 - (np.arange(ph) + 0.5) / ph * (i1 - i0)
    counts = critical_escape(re[None, :], im[:, None], max_iter)
    canvas = np.full((height, width, 3), 0.97)
    canvas[top:top + ph, left:left + pw] = plane_colors(counts, max_iter)
    img = Image.fromarray(np.rint(canvas * 255).astype(np.uint8), "RGB")
    dr = ImageDraw.Draw(img)
    small, label = _font(12), _font(13)
    ink = (30, 30, 36)

    def px(x, y):
        return left + (x - r0) / (r1 - r0) * pw, top + (i1 - y) / (i1 - i0) * ph

    dr.rectangle([left - 1, top - 1, left + pw, top + ph], outline=ink)
    for x in np.arange(math.ceil(r0 * 2) / 2, r1 + 1e-9, 0.5):
        u, _ = px(x, i0)
        dr.line([u, top + ph, u, top + ph + 4], fill=ink)
        dr.text((u, top + ph + 6), f"{x:g}", fill=ink, font=small, anchor="mt")
    for y in np.arange(math.ceil(i0 * 4) / 4, i1 + 1e-9, 0.25):
        _, v = px(r0, y)
        dr.line([left - 4, v, left, v], fill=ink)
        dr.text((left - 6, v), f"{y:g}", fill=ink, font=small, anchor="rm")
    dr.text((left + pw / 2, height - 4), "Re c", fill=ink, font=label, anchor="md")
    dr.text((left, top - 10), "|Im c|", fill=ink, font=label, anchor="mb")
    dr.text((4, 12), "gold: connected (one body)   blue: dust (separate pieces)   point (x, y): c = (x, y, 0, 0)",
            fill=ink, font=small, anchor="lm")
    groups: dict = {}
    for name, c in marks:   # c with the same (Re c, |Im c|) share a ring
        x, y = mark_of(c)
        groups.setdefault((round(x, 4), round(y, 4)), []).append(name)
    taken = []
    for (x, y), names in groups.items():
        inside = r0 <= x <= r1 and i0 <= y <= i1
        u, v = px(min(max(x, r0), r1), min(max(y, i0), i1))
        dr.ellipse([u - 5, v - 5, u + 5, v + 5], outline=(200, 20, 40), width=2)
        dr.ellipse([u - 1.5, v - 1.5, u + 1.5, v + 1.5], fill=(200, 20, 40))
        text = ", ".join(names) if inside else f"[{', '.join(names)}]"
        box = _place(dr, text, label, u, v, taken, (left, top, left + pw, top + ph))
        taken.append(box)
        dr.text(box[:2], text, fill=(255, 255, 255), font=label, anchor="lt", stroke_width=2,
                stroke_fill=(20, 20, 24))
    return np.asarray(img, np.float64) / 255.0


def _place(dr, text, font, u, v, taken, frame):
    """Top-left corner and box (x0, y0, x1, y1) for a mark's label: the first of a few spots
    around the ring that overlaps no earlier label and stays inside the frame."""
    x0, y0, x1, y1 = dr.textbbox((0, 0), text, font=font, anchor="lt", stroke_width=2)
    w, h = x1 - x0, y1 - y0
    spots = [(u + 8, v - h - 2), (u + 8, v + 2), (u - 8 - w, v - h - 2), (u - 8 - w, v + 2),
             (u + 8, v - 2 * h - 4), (u + 8, v + h + 4), (u - 8 - w, v - 2 * h - 4), (u - 8 - w, v + h + 4)]
    fx0, fy0, fx1, fy1 = frame
    best = None
    for a, b in spots:
        box = (a, b, a + w, b + h)
        clear = not any(box[0] < t[2] and t[0] < box[2] and box[1] < t[3] and t[1] < box[3] for t in taken)
        fits = fx0 <= box[0] and box[2] <= fx1 and fy0 <= box[1] and box[3] <= fy1
        if clear and fits:
            return box
        if best is None and clear:
            best = box
    return best or (spots[0][0], spots[0][1], spots[0][0] + w, spots[0][1] + h)
