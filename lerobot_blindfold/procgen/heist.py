"""``HeistCore``: Procgen 0.10.7 heist for N envs as NumPy arrays (levels, float32 physics, 64x64 pixels).

Levels come from :mod:`heist_gen` (cached by seed), each step runs the compiled kernel of
:mod:`heist_physics` over the whole batch, and :mod:`heist_render` draws the observations. Each env keeps
the draws its level RNG would make during play (one ``step_rand_int`` per step), so the axis order of the
sub-steps, and with it every position, matches Procgen bit for bit.
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import ClassVar

import numpy as np

from .core import DISTRIBUTION_MODES, NUM_ACTIONS
from .heist_gen import (
    EXIT, KEY, LOCKED_DOOR, MAX_KEYS, MAX_SCAN_ENTITIES, WORLD_DIM, HeistLevel, generate_heist_level,
)
from .heist_physics import (
    AROT, AVX, AVY, AX, AY, DOOR0, EALIVE, ETHEME, ETYPE, EX, EY, MAX_DOORS, NDOOR, NENT, SRAND,
    STATUS_BAD_ACTION, STATUS_NEED_DRAWS, TIME, step_kernel,
)
from .heist_render import HeistRenderer
from .rng import mt19937

RAW_CHUNK = 1000  # level-RNG draws kept per env: one per step, and an episode lasts at most 1000 steps
CACHE_LEVELS = 2048  # generated levels kept by seed (about 5 KiB each)


class _CachedLevel:
    """A generated level and the draws its RNG makes during play."""

    __slots__ = ("level", "raws")

    def __init__(self, level: HeistLevel, raws: np.ndarray) -> None:
        self.level = level
        self.raws = raws


def _play_draws(seed: int, skip: int, count: int) -> np.ndarray:
    """Draws ``skip .. skip+count`` of level ``seed``'s RNG (generation consumed the first ``skip``)."""
    bitgen = mt19937(seed)
    if skip:
        bitgen.random_raw(skip)
    return np.asarray(bitgen.random_raw(count), dtype=np.uint32)


class HeistCore:
    """Batched heist. Follows :class:`lerobot_blindfold.procgen.core.GameCore`."""

    name: ClassVar[str] = "heist"
    timeout: ClassVar[int] = 1000

    def __init__(
        self,
        num_envs: int,
        distribution_mode: str = "easy",
        use_backgrounds: bool = True,
        use_monochrome_assets: bool = False,
    ) -> None:
        if distribution_mode not in DISTRIBUTION_MODES:
            raise ValueError(
                f"unknown distribution_mode {distribution_mode!r}; valid: {list(DISTRIBUTION_MODES)}"
            )
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r} must be a positive integer")
        n, W, E = int(num_envs), WORLD_DIM[distribution_mode], MAX_SCAN_ENTITIES
        self.num_envs = n
        self.distribution_mode = distribution_mode
        self.world_dim = W
        self.level_seed = np.zeros(n, dtype=np.int64)
        # Packed state, in the layout the compiled kernels use (column names in heist_physics):
        # the agent (entity 0 in Procgen's list) ...
        self._agent = np.zeros((n, 5), dtype=np.float32)
        # ... then keys, locks and the gem in list order (erased ones stay in place, marked dead) ...
        self._ent_f = np.zeros((n, E, 4), dtype=np.float32)
        self._ent_i = np.zeros((n, E, 3), dtype=np.int8)
        # ... then the key-ring display, which only depends on num_keys.
        self.num_keys = np.zeros(n, dtype=np.int64)
        self._has_keys = np.zeros((n, MAX_KEYS), dtype=bool)
        self._ints = np.zeros((n, DOOR0 + MAX_DOORS), dtype=np.int32)
        self._walls = np.ones((n, W, W), dtype=np.uint8)
        self._raws = np.zeros((n, RAW_CHUNK), dtype=np.uint32)
        self._gen_draws = np.zeros(n, dtype=np.int64)
        self._reward = np.zeros(n, dtype=np.float32)
        self._flags = np.zeros((n, 2), dtype=bool)  # gem reached, static image stale
        # Read-only views with GameCore's names.
        self.cur_time = self._ints[:, TIME]
        self.step_rand_int = self._ints[:, SRAND]
        self.agent_x, self.agent_y = self._agent[:, AX], self._agent[:, AY]
        self.agent_vx, self.agent_vy = self._agent[:, AVX], self._agent[:, AVY]
        self.agent_rot = self._agent[:, AROT]
        self._levels: list[HeistLevel | None] = [None] * n
        self._edits = itertools.count(1)  # cache identities of levels edited by move_gem
        self._cache: dict[int, _CachedLevel] = {}
        self.renderer = HeistRenderer(W, use_backgrounds, use_monochrome_assets)
        self._base = np.zeros((n, 64, 64, 3), dtype=np.uint8)
        self._base_dirty = np.zeros(n, dtype=bool)
        self._any_dirty = False
        self.reset(np.arange(n), np.zeros(n, dtype=np.int64))  # a valid state before the first reset

    # -- levels -------------------------------------------------------------------------------------
    def _cached(self, seed: int) -> _CachedLevel:
        entry = self._cache.get(seed)
        if entry is None:
            level = generate_heist_level(seed, self.distribution_mode)
            entry = _CachedLevel(level, _play_draws(seed, level.gen_draws, RAW_CHUNK))
            if len(self._cache) >= CACHE_LEVELS:
                self._cache.pop(next(iter(self._cache)))  # oldest first
            self._cache[seed] = entry
        return entry

    def reset(self, env_ids: np.ndarray, level_seeds: np.ndarray) -> None:
        env_ids = np.asarray(env_ids, dtype=np.int64).reshape(-1)
        level_seeds = np.asarray(level_seeds, dtype=np.int64).reshape(-1)
        if env_ids.shape != level_seeds.shape:
            raise ValueError(f"got {env_ids.size} env ids but {level_seeds.size} level seeds")
        bad = (env_ids < 0) | (env_ids >= self.num_envs)
        if bad.any():
            raise ValueError(f"env id {int(env_ids[bad][0])} is out of range; valid: 0..{self.num_envs - 1}")
        bad = (level_seeds < -(2**31)) | (level_seeds >= 2**31)
        if bad.any():  # Procgen seeds are int32 (sequential levels can wrap below 0)
            raise ValueError(f"level seed {int(level_seeds[bad][0])} is out of range; valid: -2**31..2**31-1")
        if self._raws.shape[1] != RAW_CHUNK:  # drop the extra draws of envs that played past the timeout
            self._raws = self._raws[:, :RAW_CHUNK].copy()  # (step re-fetches them if still needed)
        for i, seed in zip(env_ids.tolist(), level_seeds.tolist(), strict=True):
            entry = self._cached(seed)
            lv = entry.level
            m = lv.ent_type.size
            self._levels[i] = lv
            self.level_seed[i] = seed
            self._walls[i] = lv.walls
            self._agent[i] = (lv.agent_xy[0], lv.agent_xy[1], 0, 0, 0)
            self._ent_f[i] = 0
            self._ent_f[i, :m] = np.stack([lv.ent_x, lv.ent_y, lv.ent_rx, lv.ent_ry], axis=1)
            self._ent_i[i] = 0
            self._ent_i[i, :m, ETYPE] = lv.ent_type
            self._ent_i[i, :m, ETHEME] = lv.ent_theme
            self._ent_i[i, :m, EALIVE] = 1
            doors = np.flatnonzero(lv.ent_type == LOCKED_DOOR)[::-1]  # pushes visit doors last-first
            self._ints[i] = 0
            self._ints[i, NENT], self._ints[i, NDOOR] = m, doors.size
            self._ints[i, DOOR0 : DOOR0 + doors.size] = doors
            self.num_keys[i] = lv.num_keys
            self._has_keys[i] = False
            self._raws[i] = entry.raws
            self._gen_draws[i] = lv.gen_draws
            self._base[i] = self.renderer.base_image(lv, self._ent_i[i, :m, EALIVE].astype(bool))
            self._base_dirty[i] = False

    # -- dynamics -----------------------------------------------------------------------------------
    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = np.asarray(actions)
        if a.shape != (self.num_envs,) or a.dtype.kind not in "iu":
            raise ValueError(
                f"actions must be integers of shape ({self.num_envs},) in [0, {NUM_ACTIONS}); "
                f"got shape {a.shape}, dtype {a.dtype}"
            )
        a = a.astype(np.int64, copy=False)
        args = (self._walls, self._agent, self._ent_f, self._ent_i, self._has_keys, self._ints)
        status = step_kernel(a, *args, self._raws, self._reward, self._flags)
        if status == STATUS_NEED_DRAWS:  # a caller that does not reset at the timeout
            self._extend_draws()
            status = step_kernel(a, *args, self._raws, self._reward, self._flags)
        if status <= STATUS_BAD_ACTION:
            bad = int(a[STATUS_BAD_ACTION - status])
            raise ValueError(f"action {bad} is out of range; valid actions are 0..{NUM_ACTIONS - 1}")
        if status > 0:
            self._base_dirty |= self._flags[:, 1]
            self._any_dirty = True
        return self._reward.copy(), self._flags[:, 0].copy()

    def _extend_draws(self) -> None:
        """Past the timeout (a caller that does not reset): fetch the next chunk of every env's RNG draws."""
        have = self._raws.shape[1]
        more = np.stack([
            _play_draws(int(s), int(g) + have, RAW_CHUNK) for s, g in zip(self.level_seed, self._gen_draws)
        ])
        self._raws = np.concatenate([self._raws, more], axis=1)

    # -- pixels -------------------------------------------------------------------------------------
    def _alive(self, i: int) -> np.ndarray:
        return self._ent_i[i, : self._ints[i, NENT], EALIVE].astype(bool)

    def observe(self) -> np.ndarray:
        if self._any_dirty:
            for i in np.flatnonzero(self._base_dirty).tolist():
                self._base[i] = self.renderer.base_image(self._levels[i], self._alive(i))
            self._base_dirty[:] = False
            self._any_dirty = False
        obs = self._base.copy()  # a fresh array for the caller; the per-step layer is drawn into it
        self.renderer.draw_layers(obs, self._agent, self._has_keys, self.num_keys)
        return obs

    def render(self, i: int, size: int = 512) -> np.ndarray:
        i = self._env(i)
        ax, ay, _, _, rot = self._agent[i].tolist()
        return self.renderer.render_view(self._levels[i], self._alive(i), ax, ay, rot, self._has_keys[i], size)

    # -- queries ------------------------------------------------------------------------------------
    def _env(self, i: int) -> int:
        if not 0 <= int(i) < self.num_envs:
            raise ValueError(f"env index {i} is out of range; valid: 0..{self.num_envs - 1}")
        return int(i)

    def walls(self, i: int) -> np.ndarray:
        return self._walls[self._env(i)].astype(bool)

    def agent_state(self) -> np.ndarray:
        """(num_envs, 5) float32 copy: every env's agent x, y, vx, vy and rotation."""
        return self._agent.copy()

    def agent_cell(self, i: int) -> tuple[int, int]:
        i = self._env(i)
        return int(np.floor(self.agent_x[i])), int(np.floor(self.agent_y[i]))

    def _cells_of(self, i: int, kind: int) -> list[tuple[int, tuple[int, int], bool]]:
        i = self._env(i)
        out = []
        for k in range(int(self._ints[i, NENT])):
            t, theme, alive = self._ent_i[i, k].tolist()
            if t == kind:
                cell = (int(np.floor(self._ent_f[i, k, EX])), int(np.floor(self._ent_f[i, k, EY])))
                out.append((theme, cell, bool(alive)))
        return sorted(out)

    def goal_cell(self, i: int) -> tuple[int, int]:
        return self._cells_of(i, EXIT)[0][1]

    def keys(self, i: int) -> list[tuple[int, tuple[int, int], bool]]:
        """``(theme, (x, y) cell, still lying there)`` of each key, by theme (0 blue, 1 green, 2 red)."""
        return self._cells_of(i, KEY)

    def doors(self, i: int) -> list[tuple[int, tuple[int, int], bool]]:
        """``(theme, (x, y) cell, still locked)`` of each locked door, by theme."""
        return self._cells_of(i, LOCKED_DOOR)

    def has_keys(self, i: int) -> tuple[bool, ...]:
        """Which of the level's ``num_keys`` keys the agent holds."""
        i = self._env(i)
        return tuple(bool(v) for v in self._has_keys[i, : int(self.num_keys[i])])

    def agent_pixel(self, i: int, size: int = 64) -> tuple[float, float]:
        i = self._env(i)
        return self.renderer.agent_pixel(float(self.agent_x[i]), float(self.agent_y[i]), size)

    def move_gem(self, i: int, cell: tuple[int, int]) -> None:
        """Put env ``i``'s gem at the centre of ``cell`` (state and picture), the rest of the level unchanged.

        For counterfactual checks (two levels that differ only far from the agent), as ``MazeCore.set_grid``.
        """
        i = self._env(i)
        level = self._levels[i]
        k = int(np.flatnonzero(level.ent_type == EXIT)[0])
        ent_x, ent_y = level.ent_x.copy(), level.ent_y.copy()
        ent_x[k], ent_y[k] = np.float32(cell[0] + 0.5), np.float32(cell[1] + 0.5)
        # A negative seed of its own: pictures are cached by seed, and the original level's must stay valid.
        self._levels[i] = dataclasses.replace(level, ent_x=ent_x, ent_y=ent_y, seed=-next(self._edits))
        self._ent_f[i, k, EX], self._ent_f[i, k, EY] = ent_x[k], ent_y[k]
        self._base[i] = self.renderer.base_image(self._levels[i], self._alive(i))

    def rng_draws(self, i: int) -> int:
        """Raw draws the level RNG has made so far (generation plus one per step), as Procgen's state."""
        i = self._env(i)
        return int(self._gen_draws[i] + self.cur_time[i])
