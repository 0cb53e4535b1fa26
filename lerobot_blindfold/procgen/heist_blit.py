"""Compiled Qt 5 raster blits for heist's per-step layer: the agent and the key-ring display.

- :func:`scale_blend`: ``drawImage(QRectF, QImage)`` under a scaling matrix (``qt_scale_image_32bit``), the
  same arithmetic as :func:`qtblit.scale_blit` (tests check they agree).
- :func:`transform_blend`: ``drawImage`` under a rotation (``qt_transform_image``: the four mapped corners,
  the 16.16 inverse map, three trapezoid bands rasterized row by row, clamped nearest sampling).
- :func:`draw_rotated`: picks between those two the way ``QRasterPaintEngine`` does (-180 degrees is a scale).
- :func:`fill`: ``fillRect`` with a flat colour (monochrome assets ignore rotations, as in Procgen).
- :func:`draw_layer` / :func:`compose_kernel`: the agent, then the ring keys of held keys, for one env / a batch.

Sprites are premultiplied int64 RGBA; canvases uint8 RGB. Compiled with numba when present, plain Python
otherwise (same results, slower).
"""

from __future__ import annotations

import math

import numpy as np

from .heist_physics import njit

F32 = np.float32
MASK32 = 0xFFFFFFFF


@njit(cache=True)
def qround(v: float) -> int:
    """Qt 5 ``qRound(double)``."""
    if v >= 0.0:
        return int(v + 0.5)
    k = int(v - 1)
    return int(v - float(k) + 0.5) + k


@njit(cache=True)
def _over(canvas, y, x, src, sy, sx) -> None:
    """Premultiplied source-over of one pixel, Qt's integer BYTE_MUL."""
    inv = 255 - src[sy, sx, 3]
    for c in range(3):
        t = np.int64(canvas[y, x, c]) * inv
        canvas[y, x, c] = src[sy, sx, c] + ((t + (t >> 8) + 0x80) >> 8)


@njit(cache=True)
def _axis(lo: float, ext: float, n_src: int, n_dst: int):
    """One axis of ``qt_scale_image_32bit`` (SSE2 flavour): (first target pixel, count, 16.16 start, step).

    ``ext < 0`` is a mirrored axis (a rotation by -180 degrees is a scale by -1 to Qt, see
    :func:`draw_rotated`): sampling then starts from the source's far edge and steps backwards.
    """
    step = int(65536.0 / (ext / float(n_src)))  # truncated toward zero, like the C++ int conversion
    t1 = qround(lo)
    t2 = qround(lo + ext)
    if t2 < t1:
        t1, t2 = t2, t1
    t1 = max(t1, 0)
    t2 = min(t2, n_dst)
    if t1 >= t2:
        return t1, 0, 0, step
    if ext < 0:
        base = (n_src * 65536 + int(math.floor((t1 + 0.5 - (lo + ext)) * step)) + 1) & MASK32
    else:
        base = (int(math.ceil((t1 + 0.5 - lo) * step)) - 1) & MASK32
    count = t2 - t1
    if (((base + step * (count - 1)) & MASK32) >> 16) >= n_src:  # Qt's one-pixel trim at the far edge
        count -= 1
    return t1, count, base, step


@njit(cache=True)
def scale_blend(canvas, src, left: float, top: float, w: float, h: float) -> None:
    """Nearest-neighbour scaled blit of ``src`` into ``(left, top, w, h)``, blended; negative w/h mirror."""
    if w == 0.0 or h == 0.0:
        return
    sh, sw = src.shape[0], src.shape[1]
    tx1, nx, bx, stx = _axis(left, w, sw, canvas.shape[1])
    ty1, ny, by, sty = _axis(top, h, sh, canvas.shape[0])
    for r in range(ny):
        sy = min(((by + sty * r) & MASK32) >> 16, sh - 1)
        for c in range(nx):
            sx = min(((bx + stx * c) & MASK32) >> 16, sw - 1)
            _over(canvas, ty1 + r, tx1 + c, src, sy, sx)


@njit(cache=True)
def _band(canvas, src, tlx, tly, blx, bly, trx, try_, brx, bry, top_y, bottom_y,
          dudx, dvdx, dudy, dvdy, u0, v0) -> None:
    """``qt_transform_image_rasterize``: one trapezoid between a left and a right edge."""
    height, width = canvas.shape[0], canvas.shape[1]
    sh, sw = src.shape[0], src.shape[1]
    from_y = max(qround(top_y), 0)
    to_y = min(qround(bottom_y), height)
    if from_y >= to_y:
        return
    left_slope = (blx - tlx) / (bly - tly)
    right_slope = (brx - trx) / (bry - try_)
    dx_l = int(left_slope * 65536.0)
    dx_r = int(right_slope * 65536.0)
    x_l = int((tlx + (0.5 + from_y - tly) * left_slope + 0.5) * 65536.0)
    x_r = int((trx + (0.5 + from_y - try_) * right_slope + 0.5) * 65536.0)
    for y in range(from_y, to_y):
        from_x = max(x_l >> 16, 0)
        to_x = min(x_r >> 16, width)
        u = from_x * dudx + y * dudy + u0
        v = from_x * dvdx + y * dvdy + v0
        for x in range(from_x, to_x):
            # Qt clamps only near the row ends; inside, the samples are in range anyway (the in-range
            # part of a row is one interval), so clamping everywhere is the same.
            uu = min(max(u >> 16, 0), sw - 1)
            vv = min(max(v >> 16, 0), sh - 1)
            _over(canvas, y, x, src, vv, uu)
            u += dudx
            v += dvdx
        x_l += dx_l
        x_r += dx_r


@njit(cache=True)
def transform_blend(canvas, src, left: float, top: float, w: float, h: float, sina: float, cosa: float) -> None:
    """``translate(rect centre); rotate; drawImage(QRectF(-w/2, -h/2, w, h), src)``, nearest, blended."""
    sh, sw = src.shape[0], src.shape[1]
    cx = left + w / 2
    cy = top + h / 2
    l = -w / 2
    t = -h / 2
    r = l + w
    b = t + h
    # Corners TL, TR, BR, BL: device (x, y) = (m11 x + m21 y + dx, m12 x + m22 y + dy), texture (u, v).
    vx = (cosa * l + (-sina) * t + cx, cosa * r + (-sina) * t + cx, cosa * r + (-sina) * b + cx,
          cosa * l + (-sina) * b + cx)
    vy = (sina * l + cosa * t + cy, sina * r + cosa * t + cy, sina * r + cosa * b + cy, sina * l + cosa * b + cy)
    vu = (0.0, float(sw), float(sw), 0.0)
    vv = (0.0, 0.0, float(sh), float(sh))
    top_k = 0  # the first vertex with the strictly smallest y
    for k in range(1, 4):
        if vy[k] < vy[top_k]:
            top_k = k
    # The list rotated to start at the topmost vertex, then v1/v3 swapped so that v1 is left of v3.
    i0, i1, i2, i3 = top_k, (top_k + 1) % 4, (top_k + 2) % 4, (top_k + 3) % 4
    x0, y0, s0, t0 = vx[i0], vy[i0], vu[i0], vv[i0]
    x1, y1, s1, t1 = vx[i1], vy[i1], vu[i1], vv[i1]
    x2, y2, s2, t2 = vx[i2], vy[i2], vu[i2], vv[i2]
    x3, y3, s3, t3 = vx[i3], vy[i3], vu[i3], vv[i3]
    if (x1 - x0) * (y3 - y0) - (x3 - x0) * (y1 - y0) > 0:
        x1, y1, s1, t1, x3, y3, s3, t3 = x3, y3, s3, t3, x1, y1, s1, t1
    ux, uy, uu, uv = x1 - x0, y1 - y0, s1 - s0, t1 - t0
    wx, wy, wu, wv = x2 - x0, y2 - y0, s2 - s0, t2 - t0
    det = ux * wy - uy * wx
    if det == 0:
        return
    inv_det = 1.0 / det
    m11 = (uu * wy - uy * wu) * inv_det
    m12 = (ux * wu - uu * wx) * inv_det
    m21 = (uv * wy - uy * wv) * inv_det
    m22 = (ux * wv - uv * wx) * inv_det
    mdx = s0 - m11 * x0 - m12 * y0
    mdy = t0 - m21 * x0 - m22 * y0
    dudx = int(m11 * 65536.0)
    dvdx = int(m21 * 65536.0)
    dudy = int(m12 * 65536.0)
    dvdy = int(m22 * 65536.0)
    u0 = int(math.ceil((0.5 * m11 + 0.5 * m12 + mdx) * 65536.0)) - 1
    v0 = int(math.ceil((0.5 * m21 + 0.5 * m22 + mdy) * 65536.0)) - 1
    # Three trapezoids, each (left edge | right edge, rows).
    if y1 < y3:
        _band(canvas, src, x0, y0, x1, y1, x0, y0, x3, y3, y0, y1, dudx, dvdx, dudy, dvdy, u0, v0)
        _band(canvas, src, x1, y1, x2, y2, x0, y0, x3, y3, y1, y3, dudx, dvdx, dudy, dvdy, u0, v0)
        _band(canvas, src, x1, y1, x2, y2, x3, y3, x2, y2, y3, y2, dudx, dvdx, dudy, dvdy, u0, v0)
    else:
        _band(canvas, src, x0, y0, x1, y1, x0, y0, x3, y3, y0, y3, dudx, dvdx, dudy, dvdy, u0, v0)
        _band(canvas, src, x0, y0, x1, y1, x3, y3, x2, y2, y3, y1, dudx, dvdx, dudy, dvdy, u0, v0)
        _band(canvas, src, x1, y1, x2, y2, x3, y3, x2, y2, y1, y2, dudx, dvdx, dudy, dvdy, u0, v0)


@njit(cache=True)
def draw_rotated(canvas, src, left: float, top: float, w: float, h: float, sina: float, cosa: float) -> None:
    """``translate(centre); rotate; drawImage(QRectF(-w/2, -h/2, w, h))`` as QRasterPaintEngine dispatches it.

    QTransform classifies a matrix whose shear terms are fuzzy-null (|sin| <= 1e-12, as for -180 degrees)
    as a mere scale, so the engine takes the scaling blit on the non-normalized mapped rectangle
    (mirrored axes) instead of the rotation rasterizer.
    """
    if abs(sina) <= 1e-12:
        cx = left + w / 2
        cy = top + h / 2
        l = -w / 2
        t = -h / 2
        x1 = cosa * l + cx  # TxScale map: m11 * x + dx
        y1 = cosa * t + cy
        x2 = cosa * (l + w) + cx
        y2 = cosa * (t + h) + cy
        scale_blend(canvas, src, x1, y1, x2 - x1, y2 - y1)
    else:
        transform_blend(canvas, src, left, top, w, h, sina, cosa)


@njit(cache=True)
def fill(canvas, left: float, top: float, w: float, h: float, color) -> None:
    """``fillRect(QRectF, QColor)``, opaque and aliased: rows/columns ``qRound(lo)..qRound(lo+ext)``."""
    x0 = max(qround(left), 0)
    x1 = min(qround(left + w), canvas.shape[1])
    y0 = max(qround(top), 0)
    y1 = min(qround(top + h), canvas.shape[0])
    for y in range(y0, y1):
        for x in range(x0, x1):
            for c in range(3):
                canvas[y, x, c] = color[c]


# Layout of the ``params`` float64 vector of draw_layer/compose_kernel (one argument instead of a dozen keeps
# numba's per-call dispatch cheap; heist_render builds it).
P_GEOM = 0  # unit, view_dim, x_off, y_off (float32 values)
P_MONO = 4  # 1.0 for monochrome assets
P_AGENT_RGB = 5  # flat colour of the agent (monochrome)
P_RING_RGB = 8  # 3 x flat colour of the ring keys (monochrome)
P_RING_RECT = 17  # 3 x (left, top, w, h) of the ring keys
P_RING_SC = 29  # (sin, cos) of the ring keys' rotation
P_ROT = 31  # N_ROT x (rotation, sin, cos) of the agent's facings
N_ROT = 7  # +-45, +-90, +-135 and -180 degrees
P_LEN = P_ROT + 3 * N_ROT
# ``sprites``: int64 (4, h_max, w_max, 4) premultiplied RGBA, 0 = agent, 1 + k = key k; ``dims``: (4, 2) = (h, w).
SPRITE_AGENT = 0


@njit(cache=True)
def _rgb(params, at):
    return (int(params[at]), int(params[at + 1]), int(params[at + 2]))


@njit(cache=True)
def draw_layer(canvas, ax, ay, rot, has_keys, num_keys, sprites, dims, params) -> None:
    """The render_z=1 entities of one env: the agent, then the ring keys of held keys, in list order."""
    unit, view_dim = F32(params[P_GEOM]), F32(params[P_GEOM + 1])
    x_off, y_off = F32(params[P_GEOM + 2]), F32(params[P_GEOM + 3])
    mono = params[P_MONO] != 0
    r = F32(0.375)
    # get_object_rect -> get_screen_rect(x - rx, y + ry, 2 rx, 2 ry), float32 throughout
    left = float(F32(F32(F32(ax - r) * unit) - x_off))
    top = float(F32(F32(F32(view_dim - F32(ay + r)) * unit) + y_off))
    size = float(F32(F32(F32(2) * r) * unit))
    agent = sprites[SPRITE_AGENT, : dims[SPRITE_AGENT, 0], : dims[SPRITE_AGENT, 1]]
    if mono:
        fill(canvas, left, top, size, size, _rgb(params, P_AGENT_RGB))
    elif rot == 0:
        scale_blend(canvas, agent, left, top, size, size)
    else:
        sina, cosa = 0.0, 1.0
        for k in range(N_ROT):
            if F32(params[P_ROT + 3 * k]) == rot:
                sina, cosa = params[P_ROT + 3 * k + 1], params[P_ROT + 3 * k + 2]
        draw_rotated(canvas, agent, left, top, size, size, sina, cosa)
    for k in range(num_keys):
        if not has_keys[k]:
            continue
        at = P_RING_RECT + 4 * k
        rl, rt, rw, rh = params[at], params[at + 1], params[at + 2], params[at + 3]
        if mono:
            fill(canvas, rl, rt, rw, rh, _rgb(params, P_RING_RGB + 3 * k))
        else:
            ring = sprites[1 + k, : dims[1 + k, 0], : dims[1 + k, 1]]
            draw_rotated(canvas, ring, rl, rt, rw, rh, params[P_RING_SC], params[P_RING_SC + 1])


@njit(cache=True)
def compose_kernel(out, agents, has_keys, num_keys, sprites, dims, params) -> None:
    """:func:`draw_layer` over ``out[i]`` for every env (the caller copied the static bases in).

    ``agents`` is the packed agent state (N, 5): x, y, vx, vy, rotation.
    """
    for i in range(out.shape[0]):
        draw_layer(out[i], agents[i, 0], agents[i, 1], agents[i, 4], has_keys[i], num_keys[i], sprites, dims,
                   params)
