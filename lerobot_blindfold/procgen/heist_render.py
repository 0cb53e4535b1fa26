"""Heist pixels, bit-exact with Procgen 0.10.7's 64x64 observation (spec section 4).

The scene is split in two: a per-level *static base* (black, background, dirt walls, then the keys, locks
and gem still present, in list order) drawn with :mod:`qtblit` and redrawn only when a key or door goes
away; and the per-step layer (the agent, then the key-ring display of held keys) drawn by the compiled
:mod:`heist_blit` kernels over a copy of the base for the whole batch at once. The same pipeline at 512 px
gives the human view (nearest-neighbour, not Procgen's antialiased render).
"""

from __future__ import annotations

import math

import numpy as np

from . import qtblit
from .assets import load_rgba
from .heist_blit import (
    N_ROT, P_AGENT_RGB, P_GEOM, P_LEN, P_MONO, P_RING_RECT, P_RING_RGB, P_RING_SC, P_ROT, compose_kernel,
    draw_layer,
)
from .heist_gen import EXIT, KEY, KEY_ASPECT, LOCKED_DOOR, PLAYER, RING_KEY_R, HeistLevel
from .heist_physics import FACING

F32 = np.float32
PI_F32 = F32(math.pi)
WALL_OBJ = 51
DEG2RAD = 0.017453292519943295769  # QTransform's deg2rad
CACHE_BASES = 4096  # cached 64 px static images (12 KiB each)


def qt_rotation(rotation: float) -> tuple[float, float]:
    """``(sin, cos)`` that ``QPainter::rotate(rotation * 180 / PI)`` puts in the matrix (Qt 5 special cases)."""
    deg = float(F32(F32(F32(rotation) * F32(180)) / PI_F32))
    if deg in (90.0, -270.0):
        return 1.0, 0.0
    if deg in (270.0, -90.0):
        return -1.0, 0.0
    if deg == 180.0:
        return 0.0, -1.0
    b = DEG2RAD * deg
    return math.sin(b), math.cos(b)


class _Scene:
    """Geometry, sprites and cached layers of one canvas size."""

    def __init__(self, world_dim: int, size: int, monochrome: bool) -> None:
        self.size = size
        self.geo = qtblit.Geometry.make(world_dim, size)
        g = self.geo
        self.geom = np.array([g.unit, g.view_dim, g.x_off, g.y_off], dtype=np.float32)
        shape = (size, size, 3)
        # Wall tiles land at fixed places: keep each cell's target slice and sampled patch.
        wall = qtblit.premultiplied_sprite("heist_wall")
        wall_color = np.array(qtblit.color_for_type(WALL_OBJ), dtype=np.uint8)
        self.tiles: dict[tuple[int, int], tuple[slice, slice, np.ndarray]] = {}
        for x in range(world_dim):
            for y in range(world_dim):
                rect = g.tile_rect(x, y)
                if monochrome:
                    x0, x1 = qtblit.fill_span(rect[0], rect[2], size)
                    y0, y1 = qtblit.fill_span(rect[1], rect[3], size)
                    patch = np.broadcast_to(wall_color, (max(y1 - y0, 0), max(x1 - x0, 0), 3))
                else:
                    ty1, tx1, rows, cols = qtblit.blit_indices(rect, wall.shape, shape)
                    y0, x0, y1, x1 = ty1, tx1, ty1 + rows.size, tx1 + cols.size
                    patch = wall[rows[:, None], cols[None, :], :3]
                self.tiles[x, y] = (slice(y0, y1), slice(x0, x1), patch)
        self.backgrounds: dict[int, np.ndarray] = {}
        self.params = np.zeros(0)  # the per-step layer's parameters, set by HeistRenderer.scene()
        # Key-ring display: one fixed rectangle per key slot, in absolute coordinates (heist.cpp).
        r = float(RING_KEY_R)
        ring_y, ring_ry = F32(r * 0.75), F32(RING_KEY_R / KEY_ASPECT)
        self.ring_rects = np.array(
            [g.abs_rect(F32(1 - r * (2 * k + 1.25)), ring_y, RING_KEY_R, ring_ry) for k in range(3)],
            dtype=np.float64,
        )

    def background(self, index: int, use_backgrounds: bool) -> np.ndarray:
        if index not in self.backgrounds:
            canvas = np.zeros((self.size, self.size, 3), dtype=np.uint8)
            if use_backgrounds:
                bg = load_rgba(f"background_{index}")  # opaque (alpha 255): premultiplying is the identity
                qtblit.scale_blit(canvas, bg, self.geo.background_rect(), opaque=True)
            self.backgrounds[index] = canvas
        return self.backgrounds[index]


class HeistRenderer:
    """Draws heist scenes for one world size and one asset style."""

    def __init__(self, world_dim: int, use_backgrounds: bool = True, use_monochrome_assets: bool = False) -> None:
        self.world_dim = world_dim
        self.use_backgrounds = bool(use_backgrounds)
        self.monochrome = bool(use_monochrome_assets)
        self._scenes: dict[int, _Scene] = {}
        self._bases: dict[tuple[int, bytes], np.ndarray] = {}
        # render_z=0 sprites by (type, theme); keys and locks come in themes 0 blue, 1 green, 2 red.
        self.sprites = {(EXIT, 0): qtblit.premultiplied_sprite("gem")}
        for k in range(3):
            self.sprites[KEY, k] = qtblit.premultiplied_sprite(f"key_{k}")
            self.sprites[LOCKED_DOOR, k] = qtblit.premultiplied_sprite(f"lock_{k}")
        # The per-step layer's sprites, packed for the kernels: the agent, then the three ring keys.
        layer = [qtblit.premultiplied_sprite("heist_agent")] + [self.sprites[KEY, k] for k in range(3)]
        self.layer_dims = np.array([im.shape[:2] for im in layer], dtype=np.int64)
        h, w = self.layer_dims.max(axis=0)
        self.layer_sprites = np.zeros((len(layer), h, w, 4), dtype=np.int64)
        for k, im in enumerate(layer):
            self.layer_sprites[k, : im.shape[0], : im.shape[1]] = im

    def layer_params(self, sc: _Scene) -> np.ndarray:
        """The ``params`` vector of :mod:`heist_blit` for one canvas size."""
        p = np.zeros(P_LEN, dtype=np.float64)
        p[P_GEOM : P_GEOM + 4] = sc.geom
        p[P_MONO] = float(self.monochrome)
        p[P_AGENT_RGB : P_AGENT_RGB + 3] = qtblit.color_for_type(PLAYER)
        for k in range(3):
            p[P_RING_RGB + 3 * k : P_RING_RGB + 3 * k + 3] = qtblit.color_for_type(KEY, k)
        p[P_RING_RECT : P_RING_RECT + 12] = sc.ring_rects.ravel()
        p[P_RING_SC : P_RING_SC + 2] = qt_rotation(float(F32(PI_F32 / F32(2))))
        rots = sorted({float(r) for r in FACING if r != 0})  # the facings the physics can produce
        assert len(rots) == N_ROT
        for k, r in enumerate(rots):
            p[P_ROT + 3 * k : P_ROT + 3 * k + 3] = (r, *qt_rotation(r))
        return p

    def scene(self, size: int) -> _Scene:
        if size not in self._scenes:
            if size <= 0:
                raise ValueError(f"render size must be positive, got {size}")
            sc = _Scene(self.world_dim, size, self.monochrome)
            sc.params = self.layer_params(sc)
            self._scenes[size] = sc
        return self._scenes[size]

    # -- static layer -------------------------------------------------------------------------------
    def base_image(self, level: HeistLevel, alive: np.ndarray, size: int = 64) -> np.ndarray:
        """Background, walls and the render_z=0 entities still present, as uint8 (size, size, 3).

        64 px images are cached by (level, entities present): a level only ever shows a few such states.
        Treat the result as read-only.
        """
        if size != 64:
            return self._draw_base(level, alive, size)
        key = (level.seed, np.packbits(alive).tobytes())
        img = self._bases.get(key)
        if img is None:
            img = self._draw_base(level, alive, size)
            if len(self._bases) >= CACHE_BASES:
                self._bases.pop(next(iter(self._bases)))  # oldest first
            self._bases[key] = img
        return img

    def _draw_base(self, level: HeistLevel, alive: np.ndarray, size: int) -> np.ndarray:
        sc = self.scene(size)
        canvas = sc.background(level.background_index, self.use_backgrounds).copy()
        walls = level.walls
        for x in range(self.world_dim):  # Procgen's tile loop: x outer, y inner
            for y in range(self.world_dim):
                if walls[y, x]:
                    rows, cols, patch = sc.tiles[x, y]
                    canvas[rows, cols] = patch
        for k in range(level.ent_type.size):
            if not alive[k]:
                continue
            t, th = int(level.ent_type[k]), int(level.ent_theme[k])
            rect = sc.geo.entity_rect(level.ent_x[k], level.ent_y[k], level.ent_rx[k], level.ent_ry[k])
            if self.monochrome:
                qtblit.fill_rect(canvas, rect, qtblit.color_for_type(t, th))
            else:
                qtblit.scale_blit(canvas, self.sprites[t, th], rect)
        return canvas

    # -- dynamic layer ------------------------------------------------------------------------------
    def draw_layers(self, frames: np.ndarray, agents: np.ndarray, has_keys: np.ndarray,
                    num_keys: np.ndarray) -> None:
        """Draw the agent and the held ring keys onto 64 px ``frames`` (N, 64, 64, 3) holding the bases.

        ``agents`` is the packed agent state (N, 5): x, y, vx, vy, rotation. (Copy the bases in with NumPy:
        an element-wise copy inside the kernel is far slower than a memcpy.)
        """
        sc = self.scene(64)
        compose_kernel(frames, agents, has_keys, num_keys, self.layer_sprites, self.layer_dims, sc.params)

    def render_view(self, level: HeistLevel, alive: np.ndarray, ax: float, ay: float, rot: float,
                    has_keys: np.ndarray, size: int = 512) -> np.ndarray:
        """A ``size`` px view of one env: the same scene at a larger scale (nearest-neighbour)."""
        sc = self.scene(size)
        canvas = self.base_image(level, alive, size).copy()
        draw_layer(canvas, F32(ax), F32(ay), F32(rot), has_keys, level.num_keys, self.layer_sprites,
                   self.layer_dims, sc.params)
        return canvas

    def agent_pixel(self, x: float, y: float, size: int = 64) -> tuple[float, float]:
        """``(row, col)`` of the agent sprite's centre on a ``size`` px frame."""
        g = self.scene(size).geo
        col = float(F32(x) * g.unit - g.x_off)
        row = float((g.view_dim - F32(y)) * g.unit + g.y_off)
        return row, col

