"""Gymnasium envs for the Procgen ports: a single env and a vector env over the same batched core.

Both follow Procgen 0.10.7's episode rules: every reset draws a level seed from a per-env stream
(``num_levels``/``start_level``/``rand_seed``, as ``vecgame.cpp``), reaching the goal gives reward 10 and
``terminated``, the timeout (500 maze, 1000 heist) gives ``truncated``. The vector env auto-resets in the
same step (gymnasium's ``SAME_STEP``), so its observations, rewards and dones equal Procgen's ``observe()``
after ``act()``, frame for frame; the single env is the same core with N=1 and waits for ``reset()``.

Observation: ``{"pixels": uint8 (64, 64, 3)}``. Action: ``Discrete(15)`` with Procgen's indices
(``action_set="procgen"``) or the paper's moves (``"reduced"``: maze LEFT, DOWN, UP, RIGHT; heist adds the four
diagonals). ``info``: ``level_seed``, ``prev_level_seed``, ``prev_level_complete``, ``is_success``.
``reset(seed=s)`` restarts the level stream from ``s`` (same seed, same levels); with
``seed_to_level="index"`` it instead plays level ``start_level + s % num_levels`` (even coverage for evaluation
suites); ``reset(options={"level_seed": L})`` plays level ``L``.

``freeze_finished=True`` (the vector env, as LeRobot's evaluation suites use it) turns auto-reset off: an env whose
episode ended keeps its terminal frame, reward 0 and its final ``terminated``/``truncated``/``is_success`` until the
next ``reset()``. LeRobot's rollout steps every env until the slowest one ends and sums rewards one step past each
episode's end; with same-step auto-reset that step belongs to the next episode (a second reward of 10 on a level
solved in one step), and the finished env would keep playing episodes nobody counts.

Version: v0 (Procgen 0.10.7 semantics).
"""

from __future__ import annotations

import secrets
from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode

from .core import DISTRIBUTION_MODES, MAX_LEVEL, NUM_ACTIONS, GameCore
from .rng import SeedStream, seed_streams

# The paper's action subsets, as Procgen indices (spec §1.4): 1 LEFT, 3 DOWN, 5 UP, 7 RIGHT; 0/2/6/8 diagonals.
REDUCED_ACTIONS: dict[str, tuple[int, ...]] = {
    "maze": (1, 3, 5, 7),
    "heist": (0, 1, 2, 3, 5, 6, 7, 8),
}
ACTION_SETS = ("procgen", "reduced")
SEED_TO_LEVEL = ("stream", "index")
RENDER_SIZE = 512


def _check_choice(name: str, value: Any, choices: tuple) -> None:
    if value not in choices:
        raise ValueError(f"{name}={value!r} is not valid; choose one of {list(choices)}")


# Reset options other code passes that mean nothing here: LeRobot's rollout() marks each new rollout with this.
PASSED_THROUGH_OPTIONS = ("lerobot_new_rollout",)


class _Episodes:
    """Level seeds, timeouts and action decoding for N envs of one core: the logic both envs share."""

    def __init__(
        self,
        core_cls: type[GameCore],
        num_envs: int,
        num_levels: int,
        start_level: int,
        distribution_mode: str,
        rand_seed: int | None,
        use_backgrounds: bool,
        use_monochrome_assets: bool,
        action_set: str,
        seed_to_level: str,
    ) -> None:
        _check_choice("distribution_mode", distribution_mode, DISTRIBUTION_MODES)
        _check_choice("action_set", action_set, ACTION_SETS)
        _check_choice("seed_to_level", seed_to_level, SEED_TO_LEVEL)
        for name, value in (("num_envs", num_envs), ("num_levels", num_levels), ("start_level", start_level)):
            if not isinstance(value, (int, np.integer)) or value < 0:
                raise ValueError(f"{name}={value!r} must be a non-negative integer")
        if num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r} must be >= 1")
        if seed_to_level == "index" and num_levels == 0:
            raise ValueError("seed_to_level='index' needs num_levels > 0 (got num_levels=0)")
        self.core = core_cls(
            num_envs,
            distribution_mode=distribution_mode,
            use_backgrounds=use_backgrounds,
            use_monochrome_assets=use_monochrome_assets,
        )
        self.num_envs = num_envs
        self.num_levels, self.start_level = int(num_levels), int(start_level)
        self.seed_to_level = seed_to_level
        if rand_seed is None:
            rand_seed = secrets.randbits(31)  # Procgen's default: a fresh stream each time
        self.streams: list[SeedStream] = seed_streams(rand_seed, num_envs, self.num_levels, self.start_level)
        self.next_index = np.zeros(num_envs, dtype=np.int64)  # for seed_to_level="index"
        if action_set == "reduced":
            self.table = np.asarray(REDUCED_ACTIONS[core_cls.name], dtype=np.int64)
        else:
            self.table = np.arange(NUM_ACTIONS, dtype=np.int64)
        self.prev_level_seed = np.zeros(num_envs, dtype=np.int64)
        self.prev_level_complete = np.zeros(num_envs, dtype=np.int32)

    # -- levels -------------------------------------------------------------------------------------
    def _draw(self, i: int) -> int:
        if self.seed_to_level == "index":
            level = self.start_level + int(self.next_index[i]) % self.num_levels
            self.next_index[i] += 1
            return level
        return self.streams[i].next()

    def reseed(self, i: int, seed: int) -> None:
        """Restart env ``i``'s level sequence from ``seed``."""
        if self.seed_to_level == "index":
            self.next_index[i] = int(seed)
        else:
            self.streams[i].reseed(int(seed))

    def new_levels(self, env_ids: np.ndarray, level_seeds: np.ndarray | None = None) -> None:
        if level_seeds is None:
            level_seeds = np.array([self._draw(int(i)) for i in env_ids], dtype=np.int64)
        self.core.reset(np.asarray(env_ids, dtype=np.int64), np.asarray(level_seeds, dtype=np.int64))

    def level_option(self, options: dict | None) -> np.ndarray | None:
        """``options["level_seed"]`` (one int, or one per env) checked: ints in [0, 2^31 - 1), no other keys."""
        if not options:
            return None
        unknown = sorted(set(options) - {"level_seed", *PASSED_THROUGH_OPTIONS})
        if unknown:
            raise ValueError(f"reset options {unknown} are not valid; the only option is 'level_seed'")
        if "level_seed" not in options:
            return None
        raw = options["level_seed"]
        values = list(raw) if isinstance(raw, (list, tuple, np.ndarray)) else [raw]
        for v in values:
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or not 0 <= v < MAX_LEVEL:
                raise ValueError(f"level_seed={v!r} is not valid; level seeds are integers in [0, {MAX_LEVEL})")
        if len(values) not in (1, self.num_envs):
            raise ValueError(f"got {len(values)} level seeds for {self.num_envs} envs")
        return np.broadcast_to(np.asarray(values, dtype=np.int64), (self.num_envs,)).copy()

    # -- actions ------------------------------------------------------------------------------------
    def decode(self, actions: Any) -> np.ndarray:
        a = np.asarray(actions)
        if a.ndim == 2 and a.shape[1] == 1:
            a = a[:, 0]  # LeRobot hands (B, 1)
        a = a.reshape(-1)
        if a.shape[0] != self.num_envs:
            raise ValueError(f"expected {self.num_envs} actions, got shape {np.shape(actions)}")
        if not np.issubdtype(a.dtype, np.integer):
            if not np.all(np.isfinite(a)) or not np.all(a == np.round(a)):
                raise ValueError(f"actions must be integers, got {a.tolist()}")
        a = a.astype(np.int64)
        bad = (a < 0) | (a >= len(self.table))
        if bad.any():
            raise ValueError(
                f"action {int(a[bad][0])} is out of range; valid actions are 0..{len(self.table) - 1}"
            )
        return self.table[a]

    def info(self, success: np.ndarray) -> dict[str, np.ndarray]:
        return {
            "level_seed": self.core.level_seed.copy(),
            "prev_level_seed": self.prev_level_seed.copy(),
            "prev_level_complete": self.prev_level_complete.copy(),
            "is_success": success.copy(),
        }


class ProcgenVectorEnv(gym.vector.VectorEnv):
    """N Procgen games in one batched core, auto-resetting in the same step as Procgen does."""

    game: ClassVar[str]
    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": ["rgb_array"],
        "render_fps": 15,
        "autoreset_mode": AutoresetMode.SAME_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        num_levels: int = 0,
        start_level: int = 0,
        distribution_mode: str = "easy",
        rand_seed: int | None = None,
        use_backgrounds: bool = True,
        use_monochrome_assets: bool = False,
        action_set: str = "procgen",
        seed_to_level: str = "stream",
        render_mode: str | None = None,
        task: str | None = None,
        max_episode_steps: int | None = None,
        freeze_finished: bool = False,
        render_size: int = RENDER_SIZE,
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r} is not valid; choose one of [None, 'rgb_array']")
        self.core_cls = _core(self.game)
        timeout = self.core_cls.timeout
        if max_episode_steps is not None and not 1 <= max_episode_steps <= timeout:
            raise ValueError(f"max_episode_steps={max_episode_steps!r} must be in [1, {timeout}] (Procgen's timeout)")
        self.ep = _Episodes(
            self.core_cls, num_envs, num_levels, start_level, distribution_mode, rand_seed,
            use_backgrounds, use_monochrome_assets, action_set, seed_to_level,
        )
        self.core = self.ep.core
        self.num_envs = num_envs
        self.render_mode = render_mode
        self.task_description = task or f"procgen {self.core_cls.name}: reach the goal"
        self._max_episode_steps = max_episode_steps or timeout
        self.single_observation_space = spaces.Dict(
            {"pixels": spaces.Box(0, 255, (64, 64, 3), dtype=np.uint8)}
        )
        self.single_action_space = spaces.Discrete(len(self.ep.table))
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self._needs_reset = True
        if not isinstance(render_size, (int, np.integer)) or not 16 <= render_size <= 2048:
            raise ValueError(f"render_size={render_size!r} must be an integer in [16, 2048] (pixels)")
        self.render_size = int(render_size)
        self.freeze_finished = bool(freeze_finished)
        # freeze_finished: which envs ended, and what their ending step returned (replayed until reset).
        self._frozen = np.zeros(num_envs, dtype=bool)
        self._final_obs = np.zeros((num_envs, 64, 64, 3), dtype=np.uint8)
        self._final_goal = np.zeros(num_envs, dtype=bool)
        self._final_truncated = np.zeros(num_envs, dtype=bool)

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        # gymnasium's own seeding takes one int; LeRobot's rollout passes one seed per env.
        super().reset(seed=int(seed) if isinstance(seed, (int, np.integer)) else None)
        ids = np.arange(self.num_envs)
        if seed is not None:
            seeds = [seed + i for i in ids] if isinstance(seed, (int, np.integer)) else list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"got {len(seeds)} seeds for {self.num_envs} envs")
            for i, s in zip(ids, seeds, strict=True):
                if s is not None:
                    self.ep.reseed(int(i), int(s))
        self.ep.new_levels(ids, self.ep.level_option(options))
        self.ep.prev_level_seed[:] = self.core.level_seed
        self.ep.prev_level_complete[:] = 0
        self._needs_reset = False
        self._frozen[:] = False
        return {"pixels": self.core.observe()}, self.ep.info(np.zeros(self.num_envs, dtype=bool))

    def step(self, actions):
        if self._needs_reset:
            raise RuntimeError("call reset() before step()")
        reward, goal = self.core.step(self.ep.decode(actions))
        truncated = ~goal & (self.core.cur_time >= self._max_episode_steps)
        if self.freeze_finished:
            return self._step_frozen(reward, goal, truncated)
        done = goal | truncated
        self.ep.prev_level_seed[:] = self.core.level_seed
        self.ep.prev_level_complete[:] = goal
        info: dict[str, Any] = {}
        if done.any():
            ids = np.flatnonzero(done)
            final_obs = self.core.observe()  # the terminal frames, which Procgen never shows
            final_info = self.ep.info(goal)
            self.ep.new_levels(ids)
            info["final_obs"] = {"pixels": final_obs}
            info["_final_obs"] = done.copy()
            info["final_info"] = final_info
            info["_final_info"] = done.copy()
        obs = {"pixels": self.core.observe()}
        info.update(self.ep.info(goal))
        return obs, reward.astype(np.float32), goal.copy(), truncated, info

    def _step_frozen(self, reward: np.ndarray, goal: np.ndarray, truncated: np.ndarray):
        """``freeze_finished``: no auto-reset; envs that already ended replay their ending (reward 0)."""
        frozen = self._frozen
        goal = np.where(frozen, self._final_goal, goal)
        truncated = np.where(frozen, self._final_truncated, truncated)
        reward = np.where(frozen, 0.0, reward).astype(np.float32)
        obs = self.core.observe()
        obs[frozen] = self._final_obs[frozen]
        ending = ~frozen & (goal | truncated)
        if ending.any():
            self._final_obs[ending] = obs[ending]
            self._final_goal[ending] = goal[ending]
            self._final_truncated[ending] = truncated[ending]
            frozen |= ending
        self.ep.prev_level_seed[:] = self.core.level_seed
        self.ep.prev_level_complete[:] = goal
        done = goal | truncated
        info: dict[str, Any] = {}
        if done.any():  # LeRobot reads is_success from final_info
            info["final_obs"] = {"pixels": obs.copy()}
            info["_final_obs"] = done.copy()
            info["final_info"] = self.ep.info(goal)
            info["_final_info"] = done.copy()
        info.update(self.ep.info(goal))
        return {"pixels": obs}, reward, goal.copy(), truncated.copy(), info

    def render(self) -> tuple[np.ndarray, ...] | None:
        if self.render_mode != "rgb_array":
            return None
        return tuple(self.core.render(i, self.render_size) for i in range(self.num_envs))

    def call(self, name: str, *args: Any, **kwargs: Any) -> Any:
        """``VectorEnv.call`` as Sync/AsyncVectorEnv offer it (LeRobot's rollout uses it). ``call("render")`` is
        a lazy sequence: LeRobot keeps the first few envs' frames, so only those are drawn."""
        if name == "render":
            return _LazyFrames(self.core, self.num_envs, self.render_size)
        value = getattr(self, name)
        if callable(value):
            value = value(*args, **kwargs)
        return tuple(value for _ in range(self.num_envs))

    # Level queries, per env (experts, blindfolds, metrics).
    def __getattr__(self, name: str):
        if name in ("walls", "agent_cell", "goal_cell", "agent_pixel", "keys", "doors", "has_keys"):
            return getattr(self.core, name)
        raise AttributeError(name)


class _LazyFrames(Sequence):
    """The ``render_size`` views of a vector env's games, each drawn when it is read."""

    def __init__(self, core: GameCore, n: int, size: int) -> None:
        self.core, self.n, self.size = core, n, size

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int | slice) -> Any:
        if isinstance(i, slice):
            return tuple(self.core.render(j, self.size) for j in range(*i.indices(self.n)))
        if not -self.n <= i < self.n:
            raise IndexError(i)
        return self.core.render(i % self.n, self.size)


class ProcgenEnv(gym.Env):
    """One Procgen game: the batched core with N=1. Ends on the goal or the timeout; call ``reset()``."""

    game: ClassVar[str]
    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 15}

    def __init__(
        self,
        num_levels: int = 0,
        start_level: int = 0,
        distribution_mode: str = "easy",
        rand_seed: int | None = None,
        use_backgrounds: bool = True,
        use_monochrome_assets: bool = False,
        action_set: str = "procgen",
        seed_to_level: str = "stream",
        render_mode: str | None = None,
        task: str | None = None,
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r} is not valid; choose one of [None, 'rgb_array']")
        self.core_cls = _core(self.game)
        self.ep = _Episodes(
            self.core_cls, 1, num_levels, start_level, distribution_mode, rand_seed,
            use_backgrounds, use_monochrome_assets, action_set, seed_to_level,
        )
        self.core = self.ep.core
        self.render_mode = render_mode
        self.task_description = task or f"procgen {self.core_cls.name}: reach the goal"
        self.task = self.task_description
        self.observation_space = spaces.Dict({"pixels": spaces.Box(0, 255, (64, 64, 3), dtype=np.uint8)})
        self.action_space = spaces.Discrete(len(self.ep.table))
        self._done = True

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.ep.reseed(0, int(seed))
        self.ep.new_levels(np.array([0]), self.ep.level_option(options))
        self.ep.prev_level_seed[:] = self.core.level_seed
        self.ep.prev_level_complete[:] = 0
        self._done = False
        return {"pixels": self.core.observe()[0]}, self._info(False)

    def step(self, action):
        if self._done:
            raise RuntimeError("the episode has ended; call reset() before step()")
        reward, goal = self.core.step(self.ep.decode([action]))
        terminated = bool(goal[0])
        truncated = not terminated and int(self.core.cur_time[0]) >= self.core_cls.timeout
        self._done = terminated or truncated
        self.ep.prev_level_complete[:] = goal
        return {"pixels": self.core.observe()[0]}, float(reward[0]), terminated, truncated, self._info(terminated)

    def _info(self, success: bool) -> dict[str, Any]:
        return {k: v[0].item() for k, v in self.ep.info(np.array([success])).items()}

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self.core.render(0, RENDER_SIZE)

    # Level queries of the one game (experts, blindfolds, metrics).
    def walls(self) -> np.ndarray:
        return self.core.walls(0)

    def agent_cell(self) -> tuple[int, int]:
        return self.core.agent_cell(0)

    def goal_cell(self) -> tuple[int, int]:
        return self.core.goal_cell(0)

    def agent_pixel(self, size: int = 64) -> tuple[float, float]:
        return self.core.agent_pixel(0, size)

    def __getattr__(self, name: str):
        # Game-specific queries of the core (heist: keys, doors, has_keys), for env 0.
        if name in ("keys", "doors", "has_keys"):
            method = getattr(self.__dict__["core"], name)
            return lambda: method(0)
        raise AttributeError(name)


def _core(game: str) -> type[GameCore]:
    """The core class of ``game``, imported on first use so ``import lerobot_blindfold`` stays cheap."""
    if game == "maze":
        from .maze import MazeCore

        return MazeCore
    from .heist import HeistCore

    return HeistCore


class MazeVectorEnv(ProcgenVectorEnv):
    __doc__ = __doc__
    game = "maze"


class HeistVectorEnv(ProcgenVectorEnv):
    __doc__ = __doc__
    game = "heist"


class MazeEnv(ProcgenEnv):
    __doc__ = __doc__
    game = "maze"


class HeistEnv(ProcgenEnv):
    __doc__ = __doc__
    game = "heist"
