"""Scripted heist experts: an informed one (reads the level) and a blindfolded one (explores what it sees).

Both plan on the grid (breadth-first paths through open cells; a locked door counts as open once its key is
held) and share one :class:`Steering`: heist has inertia, so the agent is driven toward the centre of the
last cell of the path's first straight run with a short look-ahead on each axis's exact dynamics
(``v' = 0.45 v + 0.3375 u``, ``x' = x + v'``). Braking is nearly instant in heist (one reverse step turns
full speed into -0.07 cells/step), so stopping on each corner costs little and never overshoots into the
walls of a junction; along a corridor the walls themselves keep the agent in line.

- :class:`InformedHeistExpert` (``privileged``) reads the core: walls, keys, doors, the gem, the agent's
  position and velocity. It fetches key 0, opens door 0, key 1, ..., then takes the gem.
- :class:`BlindfoldedHeistExpert` reads only the view (:mod:`heist_perception`): the lit disc, its centre and
  radius. It keeps a map of what it has seen, remembers the keys it picked up (it passed close enough to
  surely touch one, or its pixels changed, or the key display shows it; the display is usually outside the
  disc), goes for the gem once it knows a way there, else for a key it can reach, else to the nearest
  frontier (a cell next to an unknown one, or one not yet seen whole). Its velocity is its own last
  displacement. It matches sprites pixel for pixel, so it reads ``local_view`` / ``none`` views, not noisy ones.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any, ClassVar

import numpy as np

from .base import Expert
from .boltzmann import boltzmann_choice, check_beta, distance_field
from .heist_perception import HeistPerception

Cell = tuple[int, int]
STEPS: tuple[Cell, ...] = ((-1, 0), (0, -1), (0, 1), (1, 0))  # grid neighbours, (dx, dy) with y up
DECAY = 0.45  # 0.9 * (1 - mixrate): velocity kept from one step to the next
THRUST = 0.3375  # 0.9 * mixrate * maxspeed: velocity added by a pressed direction
HORIZON = 4  # look-ahead steps of the axis controller
CENTRED = 0.2  # within this of a cell's centre (per axis) the agent has stood on the cell
# A key lies within 0.125 of its cell's centre and is touched at |dx| < 0.375 + 0.375, |dy| < 0.375 + 0.2321:
# an agent this close to the centre (per axis, with a margin) has surely picked it up.
PICKUP_REACH = (0.6, 0.47)
UNKNOWN, OPEN, WALL, LOCK = 0, 1, 2, 3


def action_index(ux: int, uy: int) -> int:
    """Procgen's index of pressing (ux, uy) in {-1, 0, 1}^2 (y up): 1 LEFT, 3 DOWN, 5 UP, 7 RIGHT, ..."""
    return (ux + 1) * 3 + (uy + 1)


def bfs_cells(start: Cell, goals: set[Cell], passable: Callable[[Cell], bool],
              order: Iterable[Cell] = STEPS) -> list[Cell] | None:
    """A shortest 4-connected path ``[start, ..., goal]`` to any of ``goals`` through passable cells."""
    order = list(order)
    if start in goals:
        return [start]
    prev: dict[Cell, Cell] = {start: start}
    queue = deque([start])
    while queue:
        cell = queue.popleft()
        for dx, dy in order:
            nxt = (cell[0] + dx, cell[1] + dy)
            if nxt in prev or not passable(nxt):
                continue
            prev[nxt] = cell
            if nxt in goals:
                path = [nxt]
                while path[-1] != start:
                    path.append(prev[path[-1]])
                return path[::-1]
            queue.append(nxt)
    return None


class Steering:
    """Turns a cell path and the agent's position/velocity into a move, one axis look-ahead per axis."""

    def __init__(self, horizon: int = HORIZON) -> None:
        seqs = np.array(list(itertools.product((-1, 0, 1), repeat=horizon)), dtype=np.float64)  # (S, H)
        # Velocity and displacement after t+1 steps are linear in v0 and the inputs.
        pow_ = DECAY ** np.arange(1, horizon + 1)
        self._vel_v0 = pow_
        self._disp_v0 = np.cumsum(pow_)
        vel_u = np.zeros((seqs.shape[0], horizon))
        for t in range(horizon):
            for s in range(t + 1):
                vel_u[:, t] += DECAY ** (t - s) * THRUST * seqs[:, s]
        self._vel_u = vel_u
        self._disp_u = np.cumsum(vel_u, axis=1)
        self._first = seqs[:, 0].astype(np.int64)

    def axis_costs(self, err: float, v: float) -> np.ndarray:
        """Best cost over the horizon for each first input -1, 0, +1, to settle ``err`` ahead at rest."""
        disp = self._disp_v0 * v + self._disp_u
        vel = self._vel_v0 * v + self._vel_u
        cost = np.abs(err - disp).sum(axis=1) + 0.5 * np.abs(vel[:, -1])
        return np.array([cost[self._first == u].min() for u in (-1, 0, 1)])

    @staticmethod
    def waypoint(path: list[Cell]) -> Cell:
        """The last cell of the path's first straight run (where the path turns, or ends)."""
        if len(path) < 2:
            return path[0]
        d = (path[1][0] - path[0][0], path[1][1] - path[0][1])
        j = 1
        while j + 1 < len(path) and (path[j + 1][0] - path[j][0], path[j + 1][1] - path[j][1]) == d:
            j += 1
        return path[j]

    def act(self, pos: tuple[float, float], vel: tuple[float, float], path: list[Cell]) -> int:
        tx, ty = self.waypoint(path)
        cx = self.axis_costs(tx + 0.5 - pos[0], vel[0])
        cy = self.axis_costs(ty + 0.5 - pos[1], vel[1])
        total = cx[:, None] + cy[None, :]
        total[1, 1] = np.inf  # heist's recorded moves never include "no input"
        ix, iy = np.unravel_index(int(np.argmin(total)), total.shape)
        return action_index(int(ix) - 1, int(iy) - 1)


class CellChooser:
    """The human-like heist player's route: on entering a cell it draws the neighbour to head for, Boltzmann-
    rational in 1 + that neighbour's distance to the target, and keeps it until it stands in another cell (heist
    moves a fraction of a cell per step, so a choice per step would only jitter)."""

    def __init__(self, beta: float) -> None:
        self.beta = beta
        self.reset(np.random.default_rng(0))

    def reset(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.at: Cell | None = None
        self.towards: Cell | None = None

    def path(self, me: Cell, targets: set[Cell], passable: Callable[[Cell], bool], w: int) -> list[Cell] | None:
        """``[me, chosen neighbour, ...]``: the chosen step, then a shortest path from it; None if no target can
        be reached."""
        grid = np.array([[passable((x, y)) for x in range(w)] for y in range(w)])
        dist = distance_field(grid, targets)
        if me in targets:
            return [me]
        if not np.isfinite(dist[me[1], me[0]]):
            return None
        if self.at != me or self.towards is None or not np.isfinite(dist[self.towards[1], self.towards[0]]):
            options = [(me[0] + dx, me[1] + dy) for dx, dy in STEPS]
            options = [c for c in options if 0 <= c[0] < w and 0 <= c[1] < w and (passable(c) or c in targets)]
            costs = np.array([1.0 + dist[c[1], c[0]] for c in options])
            self.at, self.towards = me, options[boltzmann_choice(self.rng, costs, self.beta)]
        rest = bfs_cells(self.towards, targets, passable) or [self.towards]
        return [me, *rest]


class InformedHeistExpert(Expert):
    """Reads the level state and takes shortest paths: key 0, door 0, key 1, ..., then the gem. ``beta=None``:
    optimally; a number: the human-like player, its route drawn cell by cell (``CellChooser``)."""

    privileged = True
    HUMANLIKE_BETA: ClassVar[float] = 0.62
    """Calibrated so that its steps are the optimal player's x 2.04, the paper's sighted maze people over a
    shortest path (28.6 / 14.0 steps; the paper has no heist figure; docs/measurements.md)."""

    def __init__(self, beta: float | None = None) -> None:
        self.steering = Steering()
        self.beta = check_beta(beta)
        self.chooser = None if self.beta is None else CellChooser(self.beta)

    def reset(self, seed: int) -> None:
        if self.chooser is not None:
            self.chooser.reset(np.random.default_rng(seed))

    def act(self, view: dict[str, np.ndarray], env: Any | None = None) -> int:
        if env is None:
            raise ValueError("the informed heist expert needs the env (it reads the level state)")
        core = getattr(env, "core", None)
        if core is None or getattr(core, "name", None) != "heist":
            raise TypeError(f"the informed heist expert reads a HeistEnv's core; got {type(env).__name__}")
        walls = core.walls(0)
        w = walls.shape[0]
        held = core.has_keys(0)
        locked = {cell for theme, cell, alive in core.doors(0) if alive and not held[theme]}
        lying = [(theme, cell) for theme, cell, alive in core.keys(0) if alive]
        target = min(lying)[1] if lying else core.goal_cell(0)

        def passable(c: Cell) -> bool:
            return 0 <= c[0] < w and 0 <= c[1] < w and not walls[c[1], c[0]] and c not in locked

        pos = (float(core.agent_x[0]), float(core.agent_y[0]))
        start = (int(math.floor(pos[0])), int(math.floor(pos[1])))
        if self.chooser is not None:
            path = self.chooser.path(start, {target}, passable, w)
        else:
            path = bfs_cells(start, {target}, passable)
        if path is None:
            raise RuntimeError(f"no path from {start} to {target}; the level breaks heist's key order")
        return self.steering.act(pos, (float(core.agent_vx[0]), float(core.agent_vy[0])), path)


class BlindfoldedHeistExpert(Expert):
    """Explores from the blindfolded view only, with a memory of the map, the keys, the locks and the gem.

    Ties between equally near frontiers are broken by a per-episode seeded RNG, so repeated demonstrations
    of one level differ while each stays reproducible.
    """

    HUMANLIKE_BETA: ClassVar[float] = 1.05
    """Calibrated so that its steps are the optimal explorer's x 1.20, the paper's blindfolded maze people over
    our optimal maze explorer (51.6 / 43.1 steps; the paper has no heist figure; docs/measurements.md)."""

    def __init__(
        self, distribution_mode: str = "easy", use_backgrounds: bool = True, use_monochrome_assets: bool = False,
        beta: float | None = None,
    ) -> None:
        self.perception = HeistPerception(distribution_mode, use_backgrounds, use_monochrome_assets)
        self.w = self.perception.w
        self.steering = Steering()
        self.beta = check_beta(beta)
        self.chooser = None if self.beta is None else CellChooser(self.beta)
        self.reset(0)

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        if self.chooser is not None:
            self.chooser.reset(np.random.default_rng([seed, 1]))  # its own stream: the optimal draws stay as they were
        self.map = np.full((self.w, self.w), UNKNOWN, np.int8)  # [y, x]
        self.lock_theme = np.full((self.w, self.w), -1, np.int8)
        self.keys: dict[int, Cell] = {}  # theme -> cell, keys seen lying and not picked up
        self.held: set[int] = set()
        self.gem: Cell | None = None
        self.done: set[Cell] = set()  # cells stood on (whatever lies there is picked up or seen)
        self.prev: tuple[float, float] | None = None
        # What each pixel last showed of keys and the gem, so that partial glimpses add up.
        n_pix = self.perception.size ** 2
        self.seen_px = np.zeros(n_pix, bool)
        self.item_px = np.full(n_pix, -1, np.int64)

    # -- memory ---------------------------------------------------------------------------------------
    def _remember(self, sight) -> None:
        for (x, y), kind in sight.cells.items():
            if kind == "wall":
                self.map[y, x], self.lock_theme[y, x] = WALL, -1
            elif kind == "open":
                self.map[y, x], self.lock_theme[y, x] = OPEN, -1
            else:
                self.map[y, x], self.lock_theme[y, x] = LOCK, kind[1]
        self.seen_px[sight.pixels] = True
        self.item_px[sight.pixels] = sight.pixel_item
        not_open = {(int(x), int(y)) for y, x in zip(*np.nonzero(self.map != OPEN), strict=True)}
        keys, gem = self.perception.items(np.arange(self.item_px.size), self.item_px, not_open)
        for theme in set(self.keys) - set(keys):
            self.held.add(theme)  # a key's pixels change only when it is picked up
        self.keys = {theme: cell for theme, cell in keys.items() if theme not in self.held}
        if gem is not None:
            self.gem = gem

    def _passable(self, c: Cell) -> bool:
        if not (0 <= c[0] < self.w and 0 <= c[1] < self.w):
            return False
        kind = self.map[c[1], c[0]]
        return kind == OPEN or (kind == LOCK and int(self.lock_theme[c[1], c[0]]) in self.held)

    def _frontier(self) -> set[Cell]:
        """Cells to go and look from: next to an unknown cell, or not yet seen whole (an item may hide there)."""
        unknown = np.pad(self.map == UNKNOWN, 1, constant_values=False)
        near = unknown[:-2, 1:-1] | unknown[2:, 1:-1] | unknown[1:-1, :-2] | unknown[1:-1, 2:]
        ys, xs = np.nonzero(near | ~self.perception.complete_cells(self.seen_px))
        return {(x, y) for x, y in zip(xs.tolist(), ys.tolist(), strict=True)
                if self._passable((x, y)) and (x, y) not in self.done}

    # -- acting ---------------------------------------------------------------------------------------
    def act(self, view: dict[str, np.ndarray], env: Any | None = None) -> int:
        radius = view.get("view_radius")
        sight = self.perception.look(view["pixels"], view["agent_center"],
                                     None if radius is None else float(radius), sorted(self.held),
                                     view.get("view_lit"))
        pos = sight.agent
        me = sight.agent_cell
        vel = (0.0, 0.0) if self.prev is None else (pos[0] - self.prev[0], pos[1] - self.prev[1])
        self.prev = pos
        self.held |= sight.ring
        self._remember(sight)
        if abs(pos[0] - me[0] - 0.5) < CENTRED and abs(pos[1] - me[1] - 0.5) < CENTRED:
            self.done.add(me)
        for theme, (x, y) in list(self.keys.items()):
            if abs(pos[0] - x - 0.5) < PICKUP_REACH[0] and abs(pos[1] - y - 0.5) < PICKUP_REACH[1]:
                self.held.add(theme)
                del self.keys[theme]
                self.item_px[self.item_px == theme] = -1
        if self.chooser is not None:
            return self._humanlike(me, pos, vel)
        order = [STEPS[i] for i in self.rng.permutation(len(STEPS))]
        path = None
        if self.gem is not None:
            path = bfs_cells(me, {self.gem}, self._passable, order)
        for theme in sorted(self.keys):
            if path is None:
                path = bfs_cells(me, {self.keys[theme]}, self._passable, order)
        if path is None:
            frontier = self._frontier()
            if frontier:
                path = bfs_cells(me, frontier, self._passable, order)
        if path is None:  # nothing reachable is left to explore: forget what was stood on and look again
            self.done.clear()
            return action_index(*[(-1, 0), (0, -1), (0, 1), (1, 0)][int(self.rng.integers(4))])
        return self.steering.act(pos, vel, path)

    def _humanlike(self, me: Cell, pos: tuple[float, float], vel: tuple[float, float]) -> int:
        """The optimal explorer's targets in its order (the gem, a key, the frontier), reached by the chooser."""
        assert self.chooser is not None
        path = None
        if self.gem is not None:
            path = self.chooser.path(me, {self.gem}, self._passable, self.w)
        for theme in sorted(self.keys):
            if path is None:
                path = self.chooser.path(me, {self.keys[theme]}, self._passable, self.w)
        if path is None:
            frontier = self._frontier()
            if frontier:
                path = self.chooser.path(me, frontier, self._passable, self.w)
        if path is None:
            self.done.clear()
            return action_index(*STEPS[int(self.rng.integers(4))])
        return self.steering.act(pos, vel, path)
