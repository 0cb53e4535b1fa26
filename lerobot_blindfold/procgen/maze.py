"""``MazeCore``: Procgen 0.10.7 ``maze`` for N envs as NumPy arrays, bit-exact levels, dynamics and pixels.

Levels are generated in Procgen's exact RNG draw order (``bg_pct_x``, ``background_index``, ``maze_dim``,
Kruskal, goal redraws) and cached by ``(seed, mode, options)`` together with their static 64x64 base image
(black, background, sand walls, cheese). A step is a handful of array operations; the observation is the
cached base images plus one batched gather/blend/scatter of the mouse, whose footprint is precomputed for
every (cell, mirror). Only envs being reset run Python-level generation.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from . import qtblit
from .core import DISTRIBUTION_MODES, NUM_ACTIONS
from .mazegen import SPACE, WALL, kruskal_maze
from .rng import LevelRng

GOAL = 2
PLAYER = 0
REWARD = np.float32(10.0)
WORLD_DIMS = {"easy": 15, "hard": 25}
OBS_SIZE = 64
NUM_BACKGROUNDS = 9
_CACHE_MAX = 2048  # levels kept per process (~13 KB each at 64 px)

# Action decoding (Procgen set_action_xy, maze forces vy = 0 when vx != 0): moves and mirror updates.
_MOVE = np.array([a if a < 9 else 4 for a in range(NUM_ACTIONS)])
_VX = _MOVE // 3 - 1
_DX = _VX.astype(np.int64)
_DY = np.where(_VX != 0, 0, _MOVE % 3 - 1).astype(np.int64)
# _NEW_MIRROR[action, mirror]: vx > 0 sets the flag, vx < 0 clears it, anything else keeps it.
_NEW_MIRROR = np.array([[1, 1] if vx > 0 else [0, 0] if vx < 0 else [0, 1] for vx in _VX], dtype=np.int64)


@dataclass(frozen=True)
class MazeLevel:
    """One generated maze level (world coordinates, y up, ``grid[y, x]``)."""

    seed: int
    world_dim: int
    maze_dim: int
    margin: int
    background_index: int
    bg_pct_x: np.float32
    goal: tuple[int, int]  # (x, y)
    grid: np.ndarray  # uint8 (W, W): WALL / SPACE / GOAL
    rng_draws: int


def generate_level(seed: int, distribution_mode: str = "easy") -> MazeLevel:
    """``MazeGame::game_reset`` for one seed, in Procgen's RNG order."""
    world_dim = _world_dim(distribution_mode)
    rng = LevelRng(seed)
    bg_pct_x = rng.rand01()
    background_index = rng.randn(NUM_BACKGROUNDS)  # drawn even when backgrounds are off
    maze_dim = rng.randn((world_dim - 1) // 2) * 2 + 3
    margin = (world_dim - maze_dim) // 2
    local, free_cells = kruskal_maze(rng, maze_dim)
    m = rng.randn(len(free_cells))
    while free_cells[m] == 0:  # never on the start cell
        m = rng.randn(len(free_cells))
    gx, gy = free_cells[m] % maze_dim, free_cells[m] // maze_dim
    grid = np.full((world_dim, world_dim), WALL, dtype=np.uint8)
    grid[margin : margin + maze_dim, margin : margin + maze_dim] = local
    grid[margin + gy, margin + gx] = GOAL
    return MazeLevel(
        seed=int(seed), world_dim=world_dim, maze_dim=maze_dim, margin=margin,
        background_index=background_index, bg_pct_x=bg_pct_x, goal=(margin + gx, margin + gy),
        grid=grid, rng_draws=rng.draws,
    )


def _world_dim(distribution_mode: str) -> int:
    if distribution_mode not in WORLD_DIMS:
        raise ValueError(f"unknown distribution_mode {distribution_mode!r}; valid: {list(DISTRIBUTION_MODES)}")
    return WORLD_DIMS[distribution_mode]


class _Painter:
    """Static-scene and agent drawing for one (world size, canvas size, options), with cached tables."""

    _instances: ClassVar[dict[tuple[int, int, bool, bool], _Painter]] = {}

    @classmethod
    def get(cls, world_dim: int, size: int, use_backgrounds: bool, mono: bool) -> _Painter:
        key = (world_dim, size, use_backgrounds, mono)
        if key not in cls._instances:
            cls._instances[key] = cls(*key)
        return cls._instances[key]

    def __init__(self, world_dim: int, size: int, use_backgrounds: bool, mono: bool) -> None:
        self.w, self.size, self.use_backgrounds, self.mono = world_dim, size, use_backgrounds, mono
        self.geom = qtblit.Geometry.make(world_dim, size)
        shape = (size, size, 3)
        self._wall_color = qtblit.color_for_type(WALL)
        self._goal_color = qtblit.color_for_type(GOAL)
        self._agent_color = qtblit.color_for_type(PLAYER)
        self._cheese = qtblit.premultiplied_sprite("maze_goal")
        self._mouse = (qtblit.premultiplied_sprite("maze_agent"), qtblit.premultiplied_sprite("maze_agent", True))
        # Every wall tile lands in the same place for a given cell: precompute its slice and patch.
        self._tiles: list[tuple[slice, slice, np.ndarray | None]] = []
        sand = qtblit.premultiplied_sprite("maze_wall")
        for cell in range(world_dim * world_dim):
            x, y = divmod(cell, world_dim)  # x-outer / y-inner draw order, as draw_foreground
            rect = self.geom.tile_rect(x, y)
            if mono:
                x0, x1 = qtblit.fill_span(rect[0], rect[2], size)
                y0, y1 = qtblit.fill_span(rect[1], rect[3], size)
                self._tiles.append((slice(y0, max(y0, y1)), slice(x0, max(x0, x1)), None))
            else:
                ty1, tx1, rows, cols = qtblit.blit_indices(rect, sand.shape, shape)
                patch = np.ascontiguousarray(sand[rows[:, None], cols[None, :], :3])
                self._tiles.append((slice(ty1, ty1 + rows.size), slice(tx1, tx1 + cols.size), patch))
        self._backgrounds: dict[int, np.ndarray] = {}

    def _background(self, index: int) -> np.ndarray:
        if index not in self._backgrounds:
            canvas = np.zeros((self.size, self.size, 3), dtype=np.uint8)
            src = qtblit.premultiply(qtblit.load_rgba(f"background_{index}")).astype(np.uint8)
            qtblit.scale_blit(canvas, src, self.geom.background_rect(), opaque=True)
            self._backgrounds[index] = canvas
        return self._backgrounds[index]

    def static(self, grid: np.ndarray, background_index: int) -> np.ndarray:
        """Black fill, background, then walls and cheese in Procgen's order; uint8 (size, size, 3)."""
        if self.use_backgrounds:
            canvas = self._background(background_index).copy()
        else:
            canvas = np.zeros((self.size, self.size, 3), dtype=np.uint8)
        codes = grid.T.ravel()  # x-outer, y-inner
        for cell in np.flatnonzero(codes != SPACE):
            rows, cols, patch = self._tiles[cell]
            if codes[cell] == WALL:
                canvas[rows, cols] = self._wall_color if patch is None else patch
            elif self.mono:
                canvas[rows, cols] = self._goal_color
            else:
                x, y = divmod(int(cell), self.w)
                qtblit.scale_blit(canvas, self._cheese, self.geom.tile_rect(x, y))
        return canvas

    def agent_rect(self, x: int, y: int) -> qtblit.Rect:
        return self.geom.entity_rect(x + 0.5, y + 0.5, 0.5, 0.5)

    def draw_agent(self, canvas: np.ndarray, x: int, y: int, mirrored: bool) -> None:
        rect = self.agent_rect(x, y)
        if self.mono:
            qtblit.fill_rect(canvas, rect, self._agent_color)
        else:
            qtblit.scale_blit(canvas, self._mouse[int(mirrored)], rect)

    def agent_footprints(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Mouse footprints for every ``(cell * 2 + mirror)``, padded to one length by repeating entry 0.

        Returns local flat pixel indices ``int64 (C, L)``, premultiplied RGB ``uint16 (C, L, 3)`` and
        ``255 - alpha`` ``uint16 (C, L, 1)``. Transparent pixels are dropped (blending them is the identity);
        padding duplicates an entry with identical values, so the batched scatter stays order-independent.
        """
        shape = (self.size, self.size, 3)
        fps = []
        for cell in range(self.w * self.w):
            y, x = divmod(cell, self.w)
            for mirror in (0, 1):
                rect = self.agent_rect(x, y)
                if self.mono:
                    x0, x1 = qtblit.fill_span(rect[0], rect[2], self.size)
                    y0, y1 = qtblit.fill_span(rect[1], rect[3], self.size)
                    idx = (np.arange(y0, y1)[:, None] * self.size + np.arange(x0, x1)[None, :]).ravel()
                    rgb = np.tile(np.array(self._agent_color, np.int32), (idx.size, 1))
                    fps.append((idx, rgb, np.zeros((idx.size, 1), np.int32)))
                else:
                    fp = qtblit.footprint(rect, self._mouse[mirror], shape)
                    keep = fp.inv_alpha[:, 0] < 255
                    fps.append((fp.index[keep], fp.rgb[keep], fp.inv_alpha[keep]))
        length = max(1, max(f[0].size for f in fps))
        index = np.zeros((len(fps), length), np.int64)
        rgb = np.zeros((len(fps), length, 3), np.uint16)
        inv = np.full((len(fps), length, 1), 255, np.uint16)  # an empty footprint blends as the identity
        for k, (i, c, a) in enumerate(fps):
            if i.size:
                pad = length - i.size
                index[k] = np.concatenate([i, np.repeat(i[:1], pad)])
                rgb[k] = np.concatenate([c, np.repeat(c[:1], pad, axis=0)])
                inv[k] = np.concatenate([a, np.repeat(a[:1], pad, axis=0)])
        return index, rgb, inv


_LEVELS: OrderedDict[tuple[int, str, bool, bool], tuple[MazeLevel, np.ndarray]] = OrderedDict()
_FOOTPRINTS: dict[tuple[int, bool], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def _cached_level(seed: int, mode: str, use_backgrounds: bool, mono: bool) -> tuple[MazeLevel, np.ndarray]:
    """The level and its 64-px static base image, from an LRU cache keyed by seed, mode and options."""
    key = (int(seed) & 0xFFFFFFFF, mode, use_backgrounds, mono)
    hit = _LEVELS.get(key)
    if hit is not None:
        _LEVELS.move_to_end(key)
        return hit
    level = generate_level(seed, mode)
    painter = _Painter.get(level.world_dim, OBS_SIZE, use_backgrounds, mono)
    base = painter.static(level.grid, level.background_index)
    base.setflags(write=False)
    level.grid.setflags(write=False)
    _LEVELS[key] = (level, base)
    if len(_LEVELS) > _CACHE_MAX:
        _LEVELS.popitem(last=False)
    return level, base


class MazeCore:
    """Procgen maze for ``num_envs`` envs; see :class:`lerobot_blindfold.procgen.core.GameCore`."""

    name: ClassVar[str] = "maze"
    timeout: ClassVar[int] = 500

    def __init__(
        self,
        num_envs: int,
        distribution_mode: str = "easy",
        use_backgrounds: bool = True,
        use_monochrome_assets: bool = False,
    ) -> None:
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.world_dim = _world_dim(distribution_mode)
        self.num_envs = n = int(num_envs)
        self.distribution_mode = distribution_mode
        self.use_backgrounds = bool(use_backgrounds)
        self.use_monochrome_assets = bool(use_monochrome_assets)
        w = self.world_dim
        self.level_seed = np.zeros(n, np.int64)
        self.cur_time = np.zeros(n, np.int32)
        self.maze_dim = np.zeros(n, np.int64)
        self.margin = np.zeros(n, np.int64)
        self.x = np.zeros(n, np.int64)  # agent cell (x, y); its centre is at (x + 0.5, y + 0.5)
        self.y = np.zeros(n, np.int64)
        self.mirror = np.zeros(n, np.int64)  # Procgen's is_reflected (mouse faces right)
        self._levels: list[MazeLevel | None] = [None] * n
        # Grids padded with a WALL ring, so a move off the world needs no bounds test.
        self._stride = w + 2
        self._pgrid = np.full((n, w + 2, w + 2), WALL, np.uint8)
        self._pgrid_flat = self._pgrid.reshape(-1)
        self._pbase = np.arange(n, dtype=np.int64) * (w + 2) ** 2 + (w + 2) + 1  # index of cell (0, 0)
        self._base = np.zeros((n, OBS_SIZE, OBS_SIZE, 3), np.uint8)
        self._stale = np.zeros(n, bool)  # cheese eaten but env not reset: base image must drop the cheese
        self._painter = _Painter.get(w, OBS_SIZE, self.use_backgrounds, self.use_monochrome_assets)
        fkey = (w, self.use_monochrome_assets)
        if fkey not in _FOOTPRINTS:
            _FOOTPRINTS[fkey] = self._painter.agent_footprints()
        self._fp_index, self._fp_rgb, self._fp_inv = _FOOTPRINTS[fkey]
        self._pix_off = (np.arange(n, dtype=np.int64) * OBS_SIZE * OBS_SIZE)[:, None]
        self._reset_seen = np.zeros(n, bool)

    # ----------------------------------------------------------------------------------------- dynamics
    def reset(self, env_ids: np.ndarray, level_seeds: np.ndarray) -> None:
        env_ids = np.atleast_1d(np.asarray(env_ids, dtype=np.int64))
        level_seeds = np.atleast_1d(np.asarray(level_seeds, dtype=np.int64))
        if env_ids.shape != level_seeds.shape:
            raise ValueError(f"env_ids {env_ids.shape} and level_seeds {level_seeds.shape} must match in shape")
        if env_ids.size and (env_ids.min() < 0 or env_ids.max() >= self.num_envs):
            raise ValueError(f"env_ids {env_ids.tolist()} out of range; valid: 0..{self.num_envs - 1}")
        w = self.world_dim
        for i, seed in zip(env_ids.tolist(), level_seeds.tolist(), strict=True):
            level, base = _cached_level(
                seed, self.distribution_mode, self.use_backgrounds, self.use_monochrome_assets
            )
            self._levels[i] = level
            self._pgrid[i, 1 : w + 1, 1 : w + 1] = level.grid
            self._base[i] = base
            self.level_seed[i] = seed
            self.maze_dim[i] = level.maze_dim
            self.margin[i] = level.margin
            self.x[i] = self.y[i] = level.margin
            self.mirror[i] = 0
            self.cur_time[i] = 0
            self._stale[i] = False
            self._reset_seen[i] = True

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = self._check_actions(actions)
        self.cur_time += 1
        tx = self.x + _DX[a]
        ty = self.y + _DY[a]
        free = self._pgrid_flat[self._pbase + ty * self._stride + tx] != WALL
        self.x = np.where(free, tx, self.x)
        self.y = np.where(free, ty, self.y)
        self.mirror = _NEW_MIRROR[a, self.mirror]
        here = self._pbase + self.y * self._stride + self.x
        goal = self._pgrid_flat[here] == GOAL
        reward = goal.astype(np.float32) * REWARD
        if goal.any():  # Procgen clears the cheese when it is eaten
            self._pgrid_flat[here[goal]] = SPACE
            self._stale |= goal
        return reward, goal

    def _check_actions(self, actions: np.ndarray) -> np.ndarray:
        a = np.asarray(actions)
        if a.shape != (self.num_envs,):
            raise ValueError(f"actions must have shape ({self.num_envs},), got {a.shape}")
        if a.dtype.kind not in "iu":
            if a.dtype.kind == "f" and np.all(a == np.round(a)):
                a = a.astype(np.int64)
            else:
                raise ValueError(f"actions must be integers in [0, {NUM_ACTIONS}), got dtype {a.dtype}")
        bad = (a < 0) | (a >= NUM_ACTIONS)
        if bad.any():
            raise ValueError(f"action {a[bad][0]} out of range; valid actions: 0..{NUM_ACTIONS - 1}")
        if not self._reset_seen.all():
            raise RuntimeError(f"envs {np.flatnonzero(~self._reset_seen).tolist()} were never reset")
        return a

    # ------------------------------------------------------------------------------------------ pixels
    def observe(self) -> np.ndarray:
        if self._stale.any():
            self._redraw_stale()
        obs = self._base.copy()
        flat = obs.reshape(-1, 3)
        k = (self.y * self.world_dim + self.x) * 2 + self.mirror
        idx = self._fp_index[k] + self._pix_off
        t = flat[idx].astype(np.uint16) * self._fp_inv[k]
        flat[idx] = (self._fp_rgb[k] + ((t + (t >> 8) + 0x80) >> 8)).astype(np.uint8)
        return obs

    def _redraw_stale(self) -> None:
        w = self.world_dim
        for i in np.flatnonzero(self._stale).tolist():
            level = self._levels[i]
            assert level is not None
            self._base[i] = self._painter.static(self._pgrid[i, 1 : w + 1, 1 : w + 1], level.background_index)
            self._stale[i] = False

    def render(self, i: int, size: int = 512) -> np.ndarray:
        """The same scene drawn with the same Qt-exact primitives on a ``size`` canvas (not bit-exact vs Qt's
        antialiased 512-px render)."""
        level = self._level(i)
        w = self.world_dim
        painter = _Painter.get(w, int(size), self.use_backgrounds, self.use_monochrome_assets)
        canvas = painter.static(self._pgrid[i, 1 : w + 1, 1 : w + 1], level.background_index)
        painter.draw_agent(canvas, int(self.x[i]), int(self.y[i]), bool(self.mirror[i]))
        return canvas

    # ----------------------------------------------------------------------------------------- queries
    def _level(self, i: int) -> MazeLevel:
        if not 0 <= int(i) < self.num_envs:
            raise ValueError(f"env index {i} out of range; valid: 0..{self.num_envs - 1}")
        level = self._levels[int(i)]
        if level is None:
            raise RuntimeError(f"env {i} was never reset")
        return level

    def level(self, i: int) -> MazeLevel:
        """The generated level env ``i`` plays (its grid shows the cheese even after it is eaten)."""
        return self._level(i)

    def walls(self, i: int) -> np.ndarray:
        self._level(i)
        w = self.world_dim
        return self._pgrid[int(i), 1 : w + 1, 1 : w + 1] == WALL

    def grid(self, i: int) -> np.ndarray:
        """A copy of env ``i``'s current grid (WALL / SPACE / GOAL codes, ``[y, x]``; the cheese goes once eaten)."""
        self._level(i)
        w = self.world_dim
        return self._pgrid[int(i), 1 : w + 1, 1 : w + 1].copy()

    def agent_cell(self, i: int) -> tuple[int, int]:
        self._level(i)
        return int(self.x[i]), int(self.y[i])

    def goal_cell(self, i: int) -> tuple[int, int]:
        return self._level(i).goal

    def agent_pixel(self, i: int, size: int = 64) -> tuple[float, float]:
        self._level(i)
        geom = qtblit.Geometry.make(self.world_dim, int(size))
        left, top, w, h = geom.entity_rect(int(self.x[i]) + 0.5, int(self.y[i]) + 0.5, 0.5, 0.5)
        return top + h / 2.0, left + w / 2.0

    def set_grid(self, i: int, grid: np.ndarray) -> None:
        """Replace env ``i``'s grid (WALL / SPACE / GOAL codes, ``[y, x]``) and redraw its frame.

        For counterfactual checks (e.g. two levels that differ only far from the agent); the agent stays put.
        """
        level = self._level(i)
        w = self.world_dim
        grid = np.asarray(grid, dtype=np.uint8)
        if grid.shape != (w, w):
            raise ValueError(f"grid must have shape ({w}, {w}), got {grid.shape}")
        self._pgrid[i, 1 : w + 1, 1 : w + 1] = grid
        self._base[i] = self._painter.static(grid, level.background_index)
