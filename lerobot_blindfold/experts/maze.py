"""Scripted maze experts: an informed one (shortest path) and a blindfolded one (explores what it sees).

The blindfolded expert never touches the env. It reads the operator's 64x64 view after the blindfold: the
pixels inside the lit disc, the disc's centre (where the agent is drawn) and its radius. It recognises a wall
cell or the cheese by their exact sprite pixels (a person knows what a wall looks like), keeps a map of what
it has seen, and walks to the nearest unexplored frontier until the cheese comes into view.
"""

from __future__ import annotations

from collections import deque
from typing import Any, ClassVar

import numpy as np

from lerobot_blindfold.procgen import qtblit
from lerobot_blindfold.procgen.maze import WORLD_DIMS

from .base import Expert
from .boltzmann import boltzmann_choice, check_beta, distance_field

# Procgen indices of the four maze moves, and their (dx, dy) with y up.
MOVES: dict[int, tuple[int, int]] = {1: (-1, 0), 3: (0, -1), 5: (0, 1), 7: (1, 0)}
UNKNOWN, OPEN, WALL = 0, 1, 2


def bfs_path(passable, start: tuple[int, int], goals: set[tuple[int, int]], order: list[int]) -> list[int] | None:
    """Moves (Procgen indices) of a shortest path from ``start`` to any of ``goals`` through passable cells.

    ``order`` is the order neighbours are tried in, which breaks ties between equally short paths.
    """
    if start in goals:
        return []
    prev: dict[tuple[int, int], tuple[tuple[int, int], int]] = {start: (start, -1)}
    queue = deque([start])
    while queue:
        cell = queue.popleft()
        for action in order:
            dx, dy = MOVES[action]
            nxt = (cell[0] + dx, cell[1] + dy)
            if nxt in prev or not passable(nxt):
                continue
            prev[nxt] = (cell, action)
            if nxt in goals:
                path = []
                while nxt != start:
                    nxt, a = prev[nxt]
                    path.append(a)
                return path[::-1]
            queue.append(nxt)
    return None


def humanlike_move(rng: np.random.Generator, beta: float, dist: np.ndarray, me: tuple[int, int],
                   blocked) -> int:
    """A Boltzmann-rational maze move: cost-to-go 1 + the distance left from where the move leads (a blocked
    move stays put), drawn with probability proportional to exp(-beta x cost)."""
    costs = []
    for dx, dy in MOVES.values():
        nxt = (me[0] + dx, me[1] + dy)
        x, y = me if blocked(nxt) else nxt
        costs.append(1.0 + dist[y, x])
    return list(MOVES)[boltzmann_choice(rng, np.array(costs), beta)]


class InformedMazeExpert(Expert):
    """Reads the level (walls, agent, cheese). ``beta=None``: takes the shortest path (unique in a perfect maze);
    a number: the human-like player, each move Boltzmann-rational in its distance to the cheese."""

    privileged = True
    HUMANLIKE_BETA: ClassVar[float] = 1.1
    """The beta calibrated to the paper's sighted people (28.6 steps per maze demonstration; docs/measurements.md)."""

    def __init__(self, beta: float | None = None) -> None:
        self.beta = check_beta(beta)
        self.reset(0)

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self._field: tuple[tuple[int, int], bytes, np.ndarray] | None = None  # (goal, walls, distances)

    def act(self, view: dict[str, np.ndarray], env: Any | None = None) -> int:
        if env is None:
            raise ValueError("the informed maze expert needs the env (it reads the level state)")
        walls = env.walls()
        w = walls.shape[0]

        def passable(c: tuple[int, int]) -> bool:
            return 0 <= c[0] < w and 0 <= c[1] < w and not walls[c[1], c[0]]

        if self.beta is not None:
            goal, key = env.goal_cell(), walls.tobytes()
            if self._field is None or self._field[:2] != (goal, key):  # one level per episode: computed once
                self._field = (goal, key, distance_field(~walls, [goal]))
            return humanlike_move(self.rng, self.beta, self._field[2], env.agent_cell(), lambda c: not passable(c))
        path = bfs_path(passable, env.agent_cell(), {env.goal_cell()}, list(MOVES))
        if not path:
            raise RuntimeError("no path to the cheese; the level is not a perfect maze")
        return path[0]


class MazePerception:
    """What the 64x64 maze frame shows of each cell: wall sprite pixels, cheese sprite pixels, sprite extents.

    Built from the same Qt-exact primitives that draw the frame, for one world size and asset style.
    """

    def __init__(self, world_dim: int, use_backgrounds: bool = True, mono: bool = False, size: int = 64) -> None:
        self.w, self.size = world_dim, size
        self.geom = qtblit.Geometry.make(world_dim, size)
        # Which cell's wall tile finally owns each pixel (tiles overlap by RENDER_EPS; later ones win).
        owner = np.full((size, size), -1, np.int64)
        wall_ref = np.zeros((size, size, 3), np.uint8)
        sand = qtblit.premultiplied_sprite("maze_wall")
        for x in range(world_dim):
            for y in range(world_dim):
                rect = self.geom.tile_rect(x, y)
                if mono:
                    x0, x1 = qtblit.fill_span(rect[0], rect[2], size)
                    y0, y1 = qtblit.fill_span(rect[1], rect[3], size)
                    owner[y0:y1, x0:x1] = y * world_dim + x
                    wall_ref[y0:y1, x0:x1] = qtblit.color_for_type(51)
                    continue
                ty1, tx1, rows, cols = qtblit.blit_indices(rect, sand.shape, (size, size, 3))
                owner[ty1 : ty1 + rows.size, tx1 : tx1 + cols.size] = y * world_dim + x
                wall_ref[ty1 : ty1 + rows.size, tx1 : tx1 + cols.size] = sand[rows[:, None], cols[None, :], :3]
        self.wall_ref = wall_ref
        self.cell_pixels = [np.flatnonzero(owner.ravel() == c) for c in range(world_dim * world_dim)]
        # The cheese's fully opaque pixels look the same over any background.
        cheese = qtblit.premultiplied_sprite("maze_goal")
        self.cheese_pixels: list[np.ndarray] = []
        self.cheese_rgb: list[np.ndarray] = []
        for c in range(world_dim * world_dim):
            y, x = divmod(c, world_dim)
            if mono:
                pix = self.cell_pixels[c]
                self.cheese_pixels.append(pix)
                self.cheese_rgb.append(np.tile(np.array(qtblit.color_for_type(2), np.uint8), (pix.size, 1)))
                continue
            ty1, tx1, rows, cols = qtblit.blit_indices(self.geom.tile_rect(x, y), cheese.shape, (size, size, 3))
            opaque = cheese[rows[:, None], cols[None, :], 3] == 255
            rr, cc = np.nonzero(opaque)
            self.cheese_pixels.append((ty1 + rr) * size + (tx1 + cc))
            self.cheese_rgb.append(cheese[rows[rr], cols[cc], :3])
        ys, xs = np.mgrid[0:size, 0:size]
        self._pix_rc = np.stack([ys.ravel() + 0.5, xs.ravel() + 0.5], axis=1)
        # Padded (cells, pixels) tables so one look at the frame is a few array operations.
        self._cells_pix, self._cells_ok = _pad(self.cell_pixels)
        self._cheese_pix, self._cheese_ok = _pad(self.cheese_pixels)
        self._cheese_ref = np.zeros(self._cheese_pix.shape + (3,), np.uint8)
        for c, rgb in enumerate(self.cheese_rgb):
            self._cheese_ref[c, : len(rgb)] = rgb
        self._wall_ref_cells = self.wall_ref.reshape(-1, 3)[self._cells_pix]
        self._cell_xy = [(c % world_dim, c // world_dim) for c in range(world_dim * world_dim)]
        self._cell_centre = np.array(
            [self._centre_px(c % world_dim, c // world_dim) for c in range(world_dim * world_dim)]
        )

    def _centre_px(self, x: int, y: int) -> tuple[float, float]:
        left, top, w, h = self.geom.entity_rect(x + 0.5, y + 0.5, 0.5, 0.5)
        return top + h / 2, left + w / 2

    def agent_cell(self, center_frac: np.ndarray) -> tuple[int, int]:
        """The cell whose sprite is centred at ``center_frac`` (row, col fractions of the frame)."""
        row, col = float(center_frac[0]) * self.size, float(center_frac[1]) * self.size
        u = float(self.geom.unit)
        x = int(np.floor((col + float(self.geom.x_off)) / u))
        y = int(np.floor(float(self.geom.view_dim) - (row - float(self.geom.y_off)) / u))
        return x, y

    def agent_pixels(self, cell: tuple[int, int]) -> np.ndarray:
        left, top, w, h = self.geom.entity_rect(cell[0] + 0.5, cell[1] + 0.5, 0.5, 0.5)
        x0, x1 = qtblit.fill_span(left, w, self.size)
        y0, y1 = qtblit.fill_span(top, h, self.size)
        return (np.arange(y0, y1)[:, None] * self.size + np.arange(x0, x1)[None, :]).ravel()

    def look(self, frame: np.ndarray, center_frac: np.ndarray, radius_frac: float | None,
             lit: np.ndarray | None = None) -> dict:
        """Classify every fully visible cell: ``{(x, y): WALL | OPEN}`` and the cheese cell if seen. Visible:
        inside the disc of ``radius_frac`` (None: no disc) and, where a blindfold says which pixels it left lit
        (``lit``, the view's ``view_lit``: a bool mask of the frame), lit."""
        flat = frame.reshape(-1, 3)
        me = self.agent_cell(center_frac)
        cells = np.arange(self.w * self.w)
        centre = np.array([center_frac[0] * self.size, center_frac[1] * self.size])
        radius = np.inf
        if radius_frac is not None:
            # Only cells near the disc can be inside it; test those pixels against the disc.
            radius = radius_frac * self.size - 1.0  # one pixel of margin: the mask tests pixel centres
            near = np.linalg.norm(self._cell_centre - centre, axis=1) <= radius + float(self.geom.unit)
            cells = cells[near]
        pix, ok = self._cells_pix[cells], self._cells_ok[cells]
        cpix, cok = self._cheese_pix[cells], self._cheese_ok[cells]
        if radius_frac is None and lit is None:
            usable = ok.any(axis=1)
            cheese_seen = cok.any(axis=1)
        else:
            mine = np.zeros(self.size * self.size, bool)
            mine[self.agent_pixels(me)] = True  # its own sprite hides its cell, which it stands in anyway
            inside = np.square(self._pix_rc - centre).sum(axis=1) <= radius * radius
            if lit is not None:
                inside &= np.asarray(lit, bool).reshape(-1)
            inside |= mine
            usable = (inside[pix] | ~ok).all(axis=1) & ok.any(axis=1)
            cheese_seen = (inside[cpix] | ~cok).all(axis=1) & cok.any(axis=1)
        wall = ((flat[pix] == self._wall_ref_cells[cells]).all(axis=2) | ~ok).all(axis=1)
        cheese_same = ((flat[cpix] == self._cheese_ref[cells]).all(axis=2) | ~cok).all(axis=1)
        seen: dict[tuple[int, int], int] = {}
        for k in np.flatnonzero(usable).tolist():
            seen[self._cell_xy[int(cells[k])]] = WALL if wall[k] else OPEN
        seen[me] = OPEN
        hits = np.flatnonzero(usable & ~wall & cheese_seen & cheese_same)
        cheese = self._cell_xy[int(cells[hits[0]])] if hits.size else None
        return {"cells": seen, "cheese": cheese, "agent": me}


def _pad(lists: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Pad index arrays to one length: ``(table, valid)``; padding points at pixel 0 and is masked out."""
    length = max(1, max(len(x) for x in lists))
    table = np.zeros((len(lists), length), np.int64)
    valid = np.zeros((len(lists), length), bool)
    for i, x in enumerate(lists):
        table[i, : len(x)] = x
        valid[i, : len(x)] = True
    return table, valid


class BlindfoldedMazeExpert(Expert):
    """Explores from the blindfolded view only: nearest frontier first, then straight to the cheese.

    ``beta=None``: the optimal explorer; ties between equally near frontiers are broken by a per-episode seeded
    RNG, so repeated demonstrations of one level differ while each stays reproducible. A number: the human-like
    player, each move Boltzmann-rational in the distance (through cells it knows are open) to what it heads for,
    the cheese once seen, else the nearest frontier; a step into an unknown cell reaches the frontier.
    """

    HUMANLIKE_BETA: ClassVar[float] = 2.5
    """The beta calibrated to the paper's blindfolded people (51.6 steps per maze demonstration; docs/measurements.md)."""

    def __init__(
        self, distribution_mode: str = "easy", use_backgrounds: bool = True, use_monochrome_assets: bool = False,
        beta: float | None = None,
    ) -> None:
        self.perception = MazePerception(WORLD_DIMS[distribution_mode], use_backgrounds, use_monochrome_assets)
        self.w = self.perception.w
        self.beta = check_beta(beta)
        self.rng = np.random.default_rng(0)
        self.reset(0)

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.map = np.full((self.w, self.w), UNKNOWN, np.int8)  # [y, x]
        self.cheese: tuple[int, int] | None = None
        self.last: tuple[tuple[int, int], int] | None = None  # (cell, action) of the previous step

    def _known(self, c: tuple[int, int]) -> int:
        if not (0 <= c[0] < self.w and 0 <= c[1] < self.w):
            return WALL
        return int(self.map[c[1], c[0]])

    def act(self, view: dict[str, np.ndarray], env: Any | None = None) -> int:
        radius = view.get("view_radius")
        seen = self.perception.look(view["pixels"], view["agent_center"], None if radius is None else float(radius),
                                    view.get("view_lit"))
        me = seen["agent"]
        if self.last is not None and self.last[0] == me:  # the move was blocked: that cell is a wall
            dx, dy = MOVES[self.last[1]]
            if 0 <= me[0] + dx < self.w and 0 <= me[1] + dy < self.w:  # (the border is a wall already)
                self.map[me[1] + dy, me[0] + dx] = WALL
        for (x, y), kind in seen["cells"].items():
            if self.map[y, x] != WALL or kind == WALL:
                self.map[y, x] = kind
        if seen["cheese"] is not None:
            self.cheese = seen["cheese"]
        if self.beta is not None:
            action = self._humanlike(me)
            self.last = (me, action)
            return action
        order = list(self.rng.permutation(list(MOVES)))
        passable = lambda c: self._known(c) == OPEN  # noqa: E731
        path = None
        if self.cheese is not None:
            path = bfs_path(passable, me, {self.cheese}, order)
        if path is None:
            padded = np.pad(self.map, 1, constant_values=WALL)
            unknown_next = (
                (padded[:-2, 1:-1] == UNKNOWN) | (padded[2:, 1:-1] == UNKNOWN)
                | (padded[1:-1, :-2] == UNKNOWN) | (padded[1:-1, 2:] == UNKNOWN)
            )
            ys, xs = np.nonzero((self.map == OPEN) & unknown_next)
            frontier = set(zip(xs.tolist(), ys.tolist(), strict=True))
            path = bfs_path(passable, me, frontier, order) if frontier else None
        if not path:
            # Nothing left to explore in what it knows: step into the unknown (or anywhere) at random.
            options = [a for a in order if self._known((me[0] + MOVES[a][0], me[1] + MOVES[a][1])) != WALL]
            action = int(options[0] if options else order[0])
        else:
            action = int(path[0])
        self.last = (me, action)
        return action

    def _humanlike(self, me: tuple[int, int]) -> int:
        open_ = self.map == OPEN
        goals = [self.cheese] if self.cheese is not None else []
        dist = distance_field(open_, goals) if goals else None
        if dist is None or not np.isfinite(dist[me[1], me[0]]):  # no known way to the cheese: explore
            padded = np.pad(self.map, 1, constant_values=WALL)
            unknown_next = (
                (padded[:-2, 1:-1] == UNKNOWN) | (padded[2:, 1:-1] == UNKNOWN)
                | (padded[1:-1, :-2] == UNKNOWN) | (padded[1:-1, 2:] == UNKNOWN)
            )
            ys, xs = np.nonzero(open_ & unknown_next)
            dist = distance_field(open_, zip(xs.tolist(), ys.tolist(), strict=True))
            dist = np.where(self.map == UNKNOWN, 0.0, dist)  # stepping into the unknown is exploring
        if not np.isfinite(dist[me[1], me[0]]):  # nothing known is left to explore: any move not into a wall
            dist = np.where(self.map == WALL, np.inf, 0.0)
            dist[me[1], me[0]] = 1.0
        return humanlike_move(self.rng, self.beta, dist, me, lambda c: self._known(c) == WALL)
