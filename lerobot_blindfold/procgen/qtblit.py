"""Qt-5-exact 2D primitives that Procgen's renderer relies on, in NumPy.

Procgen paints with the Qt 5.9 raster engine on an RGB32 canvas, antialiasing and smooth transforms off.
Three primitives cover every axis-aligned draw of maze and heist:

- :func:`scale_blit`: ``QPainter::drawImage(QRectF, QImage)`` with a scaling matrix, i.e. Qt's
  nearest-neighbour ``qt_scale_image_32bit`` (16.16 fixed-point source stepping, ``qRound`` edges, the
  one-pixel bounds trim) followed by premultiplied source-over (``dst = s + BYTE_MUL(dst, 255 - a)``).
- :func:`fill_rect`: ``QPainter::fillRect(QRectF, QColor)`` with an opaque colour (monochrome assets).
- :class:`Geometry`: ``BasicAbstractGame::prepare_for_drawing`` / ``get_screen_rect`` in float32, whose
  rounding is load-bearing (``x_off`` is ~2e-6, not 0, at W = 13 and 15).

Rectangles are ``(left, top, width, height)`` tuples of Python floats holding float32 values (Qt promotes
them to double). Canvases are ``uint8 (H, W, 3)`` RGB arrays of any size (64 for observations, 512 for the
human view); sprites are premultiplied ``uint8 (h, w, 4)`` RGBA (see :func:`premultiplied_sprite`).

For hot loops, :func:`blit_indices` returns the exact source/target index vectors of one blit and
:func:`footprint` flattens a blit into (pixel index, premultiplied RGB, 255 - alpha) arrays that can be
composited for a whole batch in one gather/blend/scatter (:func:`composite_flat`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .assets import load_rgba, premultiply

F32 = np.float32
RENDER_EPS = F32(0.02)  # basic-abstract-game.cpp: closes gaps between neighbouring grid tiles

Rect = tuple[float, float, float, float]


def q_round(v: float) -> int:
    """Qt 5's ``qRound(double)``: half away from zero for positives, Qt's own formula for negatives."""
    if v >= 0.0:
        return int(v + 0.5)
    k = int(v - 1)  # C++ truncation toward zero
    return int(v - float(k) + 0.5) + k


@dataclass(frozen=True)
class Geometry:
    """Procgen's float32 view geometry for a ``world_dim``-cell square world on a ``size``-px canvas.

    Follows ``prepare_for_drawing`` with ``center_agent`` off (the whole world is visible), operation by
    operation in float32 (and double where the C++ uses a double literal).
    """

    world_dim: int
    size: int
    unit: np.float32
    view_dim: np.float32
    x_off: np.float32
    y_off: np.float32

    @classmethod
    def make(cls, world_dim: int, size: int = 64) -> Geometry:
        if world_dim <= 0 or size <= 0:
            raise ValueError(f"world_dim and size must be positive, got world_dim={world_dim}, size={size}")
        visibility = F32(world_dim)
        raw_unit = F32(64) / visibility
        unit = F32(float(raw_unit) * (float(size) / 64.0))  # rect_height / 64.0 is a double in C++
        view_dim = F32(64.0 / float(raw_unit))
        center = F32(world_dim * 0.5)
        off = unit * (center - view_dim / F32(2))
        return cls(world_dim, size, unit, view_dim, F32(off), F32(off))

    def screen_rect(self, x: float, y: float, dx: float, dy: float, eps: np.float32 = F32(0)) -> Rect:
        """``get_screen_rect``: world box with top-left corner ``(x, y)`` (y up) and extent ``(dx, dy)``."""
        x, y, dx, dy, eps = F32(x), F32(y), F32(dx), F32(dy), F32(eps)
        u = self.unit
        left = (x - eps) * u - self.x_off
        top = ((self.view_dim - y) - eps) * u + self.y_off
        w = (dx + F32(2) * eps) * u
        h = (dy + F32(2) * eps) * u
        return float(left), float(top), float(w), float(h)

    def tile_rect(self, x: int, y: int) -> Rect:
        """The rectangle a grid cell ``(x, y)`` is painted into (``RENDER_EPS`` overlap included)."""
        return self.screen_rect(F32(x), F32(y + 1), F32(1), F32(1), RENDER_EPS)

    def entity_rect(self, x: float, y: float, rx: float, ry: float) -> Rect:
        """``get_object_rect`` of a world-coordinate entity centred at ``(x, y)`` with half-extents ``rx, ry``."""
        x, y, rx, ry = F32(x), F32(y), F32(rx), F32(ry)
        return self.screen_rect(x - rx, y + ry, F32(2) * rx, F32(2) * ry)

    def abs_rect(self, x: float, y: float, rx: float, ry: float) -> Rect:
        """``get_object_rect`` of a ``use_abs_coords`` entity (heist's key display), no offsets."""
        x, y, rx, ry = F32(x), F32(y), F32(rx), F32(ry)
        vd, u = self.view_dim, self.unit
        ax, ay = vd * (x - rx), vd * (y + ry)
        aw, ah = F32(2) * vd * rx, F32(2) * vd * ry
        return float(ax * u), float(ay * u), float(aw * u), float(ah * u)

    def background_rect(self) -> Rect:
        """The rectangle the background image is stretched over (square worlds and images: no pan)."""
        w = self.world_dim
        return self.screen_rect(F32(0), F32(w), F32(w), F32(w))


class BlitIndices(NamedTuple):
    """Where one scaled blit lands: canvas rows ``ty1 + arange(len(src_rows))``, same for columns."""

    ty1: int
    tx1: int
    src_rows: np.ndarray  # int64, source row sampled by each target row
    src_cols: np.ndarray  # int64, source column sampled by each target column


def _axis(lo: float, ext: float, n_src: int, n_dst: int) -> tuple[int, np.ndarray]:
    """One axis of ``qt_scale_image_32bit``: first target pixel and source index per target pixel."""
    step = int(65536.0 / (ext / float(n_src)))  # int(0x10000 / sx), truncated
    t1, t2 = q_round(lo), q_round(lo + ext)
    if t2 < t1:
        t1, t2 = t2, t1
    t1, t2 = max(t1, 0), min(t2, n_dst)
    if t1 >= t2:
        return t1, np.empty(0, dtype=np.int64)
    base = (math.ceil((t1 + 0.5 - lo) * step) - 1) & 0xFFFFFFFF  # stored in a quint32
    count = t2 - t1
    # Qt trims one pixel when float rounding would sample past the image's last row/column.
    end = ((base + step * (count - 1)) & 0xFFFFFFFF) >> 16
    if end >= n_src:
        count -= 1
    idx = ((base + step * np.arange(count, dtype=np.int64)) & 0xFFFFFFFF) >> 16
    return t1, np.minimum(idx, n_src - 1)  # the clamp never fires after the trim; it guards indexing


def blit_indices(rect: Rect, src_shape: tuple[int, ...], canvas_shape: tuple[int, ...]) -> BlitIndices:
    """Exact target placement and source sampling of ``drawImage(rect, src)`` on a canvas.

    ``src_shape``/``canvas_shape`` are ``(height, width, ...)``. Empty index arrays mean nothing is drawn.
    Only valid for scaling blits (target size != source size), which is every blit maze and heist make.
    """
    left, top, w, h = (float(v) for v in rect)
    if w <= 0.0 or h <= 0.0:
        return BlitIndices(0, 0, np.empty(0, np.int64), np.empty(0, np.int64))
    tx1, cols = _axis(left, w, int(src_shape[1]), int(canvas_shape[1]))
    ty1, rows = _axis(top, h, int(src_shape[0]), int(canvas_shape[0]))
    if cols.size == 0 or rows.size == 0:
        return BlitIndices(0, 0, np.empty(0, np.int64), np.empty(0, np.int64))
    return BlitIndices(ty1, tx1, rows, cols)


def blend_over(dst: np.ndarray, src_pm: np.ndarray) -> np.ndarray:
    """Premultiplied source-over in Qt's integer arithmetic; ``dst`` RGB (..., 3), ``src_pm`` RGBA (..., 4)."""
    inv = 255 - src_pm[..., 3:4].astype(np.int32)
    t = dst.astype(np.int32) * inv
    return (src_pm[..., :3].astype(np.int32) + ((t + (t >> 8) + 0x80) >> 8)).astype(np.uint8)


def scale_blit(canvas: np.ndarray, src_pm: np.ndarray, rect: Rect, opaque: bool = False) -> None:
    """Draw premultiplied sprite ``src_pm`` (h, w, 4) into ``rect`` of ``canvas`` (H, W, 3), in place.

    ``opaque=True`` copies instead of blending (walls, backgrounds); it equals blending when alpha is 255.
    """
    ty1, tx1, rows, cols = blit_indices(rect, src_pm.shape, canvas.shape)
    if rows.size == 0:
        return
    patch = src_pm[rows[:, None], cols[None, :]]
    region = canvas[ty1 : ty1 + rows.size, tx1 : tx1 + cols.size]
    region[...] = patch[..., :3] if opaque else blend_over(region, patch)


def fill_span(lo: float, ext: float, n_dst: int) -> tuple[int, int]:
    """Pixel span ``[a, b)`` that ``fillRect`` covers along one axis (``qRound`` of both edges, clipped)."""
    a, b = q_round(lo), q_round(lo + ext)
    return max(a, 0), min(b, n_dst)


def fill_rect(canvas: np.ndarray, rect: Rect, color: tuple[int, int, int]) -> None:
    """``QPainter::fillRect(QRectF, QColor)`` with an opaque colour, aliased, in place."""
    left, top, w, h = (float(v) for v in rect)
    x0, x1 = fill_span(left, w, canvas.shape[1])
    y0, y1 = fill_span(top, h, canvas.shape[0])
    if x0 < x1 and y0 < y1:
        canvas[y0:y1, x0:x1] = np.asarray(color, dtype=np.uint8)


def color_for_type(obj_type: int, theme: int = 0) -> tuple[int, int, int]:
    """``BasicAbstractGame::color_for_type``: the flat colour of an object in monochrome-asset mode."""
    nt = (29 * (obj_type + 1)) % 64
    nt = (nt + 19 * theme) % 64
    return 64 * (nt // 16 + 1) - 1, 64 * ((nt // 4) % 4 + 1) - 1, 64 * (nt % 4 + 1) - 1


def premultiplied_sprite(name: str, mirrored: bool = False) -> np.ndarray:
    """Asset ``name`` (see ``assets.FILES``) as premultiplied uint8 RGBA; ``mirrored`` flips left-right.

    Procgen keeps a pre-flipped copy (``QImage::mirrored(true, false)``) for reflected entities and samples
    it like any other image, so flipping the source first is exact.
    """
    pm = premultiply(load_rgba(name)).astype(np.uint8)
    return np.ascontiguousarray(pm[:, ::-1]) if mirrored else pm


class Footprint(NamedTuple):
    """A blit flattened for batched compositing on a canvas viewed as ``(H*W, 3)``."""

    index: np.ndarray  # int64 (n,): flat pixel index ``row * W + col``
    rgb: np.ndarray  # int32 (n, 3): premultiplied source colour
    inv_alpha: np.ndarray  # int32 (n, 1): 255 - source alpha


def footprint(rect: Rect, src_pm: np.ndarray, canvas_shape: tuple[int, ...]) -> Footprint:
    """The pixels ``scale_blit(canvas, src_pm, rect)`` would touch, with their source values."""
    ty1, tx1, rows, cols = blit_indices(rect, src_pm.shape, canvas_shape)
    width = int(canvas_shape[1])
    index = ((ty1 + np.arange(rows.size))[:, None] * width + (tx1 + np.arange(cols.size))[None, :]).ravel()
    patch = src_pm[rows[:, None], cols[None, :]].reshape(-1, 4).astype(np.int32)
    return Footprint(index.astype(np.int64), patch[:, :3].copy(), 255 - patch[:, 3:4])


def composite_flat(flat: np.ndarray, index: np.ndarray, rgb: np.ndarray, inv_alpha: np.ndarray) -> None:
    """Source-over of many pixels at once: ``flat`` is uint8 (P, 3), ``index`` (n,), in place.

    Indices must be unique within one call (one sprite per canvas per call), as with any scatter.
    """
    t = flat[index].astype(np.int32) * inv_alpha
    flat[index] = (rgb + ((t + (t >> 8) + 0x80) >> 8)).astype(np.uint8)
