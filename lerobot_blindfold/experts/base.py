"""The expert interface shared by scripted and human demonstrators."""

from __future__ import annotations

import abc
import enum
from typing import Any, ClassVar

import numpy as np


class EpisodeControl(enum.Enum):
    """What a human operator may answer instead of an action (``None`` stops the recording)."""

    RERECORD = "rerecord"  # start this episode again from its first frame (same level, same seed)
    SKIP = "skip"  # end this episode now and keep nothing of it (logged as not kept, like a failure)


class Expert(abc.ABC):
    """A demonstrator. It sees ``view``, the operator's (blindfolded) observation, and acts.

    Only experts with ``privileged = True`` (the informed ones) are handed the env, to read the level state;
    the recorder passes ``env=None`` to every other expert, so a blindfolded expert cannot peek.
    """

    privileged: ClassVar[bool] = False
    needs_render: ClassVar[bool] = False  # wants the 512 px human render in its view (humans)

    def reset(self, seed: int) -> None:
        """Start a new episode; ``seed`` makes any randomness of the expert reproducible."""

    @abc.abstractmethod
    def act(self, view: dict[str, np.ndarray], env: Any | None = None) -> Any:
        """The next action (the env's native action: a Procgen index, a 6-D array), an ``EpisodeControl`` (a
        person re-recording or skipping the episode), or None to stop recording."""

    def close(self) -> None:
        """Release windows or devices."""


class RandomExpert(Expert):
    """Uniform random actions from a fixed list (a baseline, and a cheap expert for tests)."""

    def __init__(self, actions: tuple[int, ...]) -> None:
        self.actions = np.asarray(actions)
        self.rng = np.random.default_rng(0)

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def act(self, view: dict[str, np.ndarray], env: Any | None = None) -> int:
        return int(self.rng.choice(self.actions))
