"""What the recorder needs to know about an env family: its episodes, the operator's view, the dataset frame.

A source turns an env config into a plan of episodes (level seeds for the games), builds the view the
operator gets (before the blindfold) and the raw frame the dataset keeps. The two never share arrays.
"""

from __future__ import annotations

import importlib
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol, overload

import numpy as np


@dataclass(frozen=True)
class EpisodeSpec:
    """One planned demonstration: ``task`` (a level seed, a shape), its ``repeat`` index and its ``seed``."""

    task: int | str
    repeat: int
    seed: int

    @property
    def name(self) -> str:
        return f"{self.task}-r{self.repeat:03d}"


def episode_seed(base_seed: int, task: int | str, repeat: int) -> int:
    """A stable 31-bit seed per planned episode (independent of the order episodes are recorded in)."""
    return zlib.crc32(f"{base_seed}/{task}/{repeat}".encode()) & 0x7FFFFFFF


class Plan(Sequence[EpisodeSpec]):
    """Every episode to record, in order: ``repeats`` per task, each with its own stable seed. Lazy: an episode is
    made when it is asked for, so a plan costs nothing whatever its length (the recorder bounds the length)."""

    def __init__(self, tasks: Sequence[int | str], repeats: int, base_seed: int) -> None:
        self.tasks, self.repeats, self.base_seed = tasks, repeats, base_seed

    @property
    def size(self) -> int:
        """How many episodes (any integer; ``len()`` of a plan is limited to what an index can hold)."""
        return len(self.tasks) * self.repeats

    def __len__(self) -> int:
        return self.size

    @overload
    def __getitem__(self, index: int) -> EpisodeSpec: ...
    @overload
    def __getitem__(self, index: slice) -> list[EpisodeSpec]: ...
    def __getitem__(self, index: int | slice) -> EpisodeSpec | list[EpisodeSpec]:
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        if index < 0:
            index += len(self)
        if not 0 <= index < len(self):
            raise IndexError(f"episode {index} is outside the plan's {len(self)}")
        task, repeat = self.tasks[index // self.repeats], index % self.repeats
        return EpisodeSpec(task, repeat, episode_seed(self.base_seed, task, repeat))

    def __iter__(self):
        for task in self.tasks:
            for repeat in range(self.repeats):
                yield EpisodeSpec(task, repeat, episode_seed(self.base_seed, task, repeat))


class Source(Protocol):
    """One env family as the recorder sees it (``procgen_source.py``, ``peg_source.py``)."""

    game: str
    """The game's name, what the experts and blindfolds are built for (its env config's ``facts.name``)."""
    task_text: str
    """The task text of every frame the recorder writes (LeRobot's ``task``)."""
    fps: int
    tasks: Sequence[int | str]
    """What each episode plays (level seeds, shape names), lazy for a range of levels."""
    tasks_flag: str
    """The flag that chose ``tasks``, as the user wrote it (``--env.train_levels=0:200``), for messages."""

    def features(self, video: bool) -> dict[str, dict]:
        """The dataset's features (LeRobot's ``features`` dict); images as video when ``video``."""

    def plan(self, repeats: int, base_seed: int) -> Plan:
        """Every episode to record, in order: ``Plan(self.tasks, repeats, base_seed)``."""

    def make_env(self) -> Any:
        """A fresh gymnasium env for recording."""

    def reset(self, env: Any, spec: EpisodeSpec) -> dict[str, np.ndarray]:
        """Start ``spec``'s episode (its level or shape, its seed); the first observation."""

    def view(self, env: Any, obs: dict[str, np.ndarray], with_render: bool) -> dict[str, np.ndarray]:
        """The operator's view before the blindfold: copies, never ``obs``'s arrays (the blindfold paints it)."""

    def to_env_action(self, action: Any) -> Any:
        """An expert's action as the env (and the dataset) take it; a clear error for an invalid one."""

    def frame(self, obs: dict[str, np.ndarray], action: Any, reward: float, done: bool, spec: EpisodeSpec) -> dict:
        """The dataset row of one step: the raw observation, the action and its outcome."""

    def describe(self) -> dict[str, Any]:
        """Everything about the env that shapes an episode (stored in meta; a resume must match it)."""


def make_source(env_cfg: Any) -> Source:
    """The source an env config declares (``recorder_source``, "module:Class"): record/ names no game."""
    target = getattr(type(env_cfg), "recorder_source", None)
    if not target:
        from lerobot.envs.configs import EnvConfig

        recordable = sorted(n for n, c in EnvConfig.get_known_choices().items() if getattr(c, "recorder_source", None))
        raise ValueError(f"--env.type={getattr(env_cfg, 'type', env_cfg)!r} cannot be recorded; choose one of "
                         f"{recordable}")
    module, name = target.split(":")
    return getattr(importlib.import_module(module), name)(env_cfg)
