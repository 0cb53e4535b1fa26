"""``--expert.type=informed|blindfolded|human|random``: which demonstrator drives the env."""

from __future__ import annotations

import abc
import importlib
import inspect
from dataclasses import dataclass
from typing import Any

import draccus

from lerobot_blindfold.procgen.gym_env import REDUCED_ACTIONS

from .base import Expert, RandomExpert

# (expert type, game) -> "module:Class"; imported on use so the games' experts load only when needed.
SCRIPTED: dict[tuple[str, str], str] = {
    ("informed", "maze"): "lerobot_blindfold.experts.maze:InformedMazeExpert",
    ("blindfolded", "maze"): "lerobot_blindfold.experts.maze:BlindfoldedMazeExpert",
    ("informed", "heist"): "lerobot_blindfold.experts.heist:InformedHeistExpert",
    ("blindfolded", "heist"): "lerobot_blindfold.experts.heist:BlindfoldedHeistExpert",
    ("informed", "peg"): "lerobot_blindfold.experts.peg:InformedPegExpert",
    ("blindfolded", "peg"): "lerobot_blindfold.experts.peg:BlindfoldedPegExpert",
}
GAME_MOVES = REDUCED_ACTIONS  # the moves the scripted experts use: the envs' reduced action set


def _load(path: str) -> type:
    module, name = path.split(":")
    return getattr(importlib.import_module(module), name)


@dataclass
class ExpertConfig(draccus.ChoiceRegistry, abc.ABC):
    @property
    def type(self) -> str:
        return self.get_choice_name(self.__class__)

    @abc.abstractmethod
    def build(self, game: str, env_options: dict[str, Any] | None = None) -> Expert:
        """The expert for ``game`` ("maze", "heist", "peg"); ``env_options`` are the env's kwargs
        (difficulty, asset style), which an expert may need to recognise what it sees."""


def _scripted(kind: str, game: str, env_options: dict[str, Any] | None) -> Expert:
    key = (kind, game)
    if key not in SCRIPTED:
        games = sorted(g for k, g in SCRIPTED if k == kind)
        raise ValueError(f"no {kind} scripted expert for {game!r}; available for: {games}")
    cls = _load(SCRIPTED[key])
    accepted = inspect.signature(cls).parameters
    return cls(**{k: v for k, v in (env_options or {}).items() if k in accepted})


@ExpertConfig.register_subclass("informed")
@dataclass
class InformedExpertConfig(ExpertConfig):
    """A scripted expert that reads the whole level state (shortest paths, the hole's yaw)."""

    def build(self, game: str, env_options: dict[str, Any] | None = None) -> Expert:
        return _scripted("informed", game, env_options)


@ExpertConfig.register_subclass("blindfolded")
@dataclass
class BlindfoldedExpertConfig(ExpertConfig):
    """A scripted expert that sees only the blindfolded view (and remembers it) and has to explore."""

    def build(self, game: str, env_options: dict[str, Any] | None = None) -> Expert:
        return _scripted("blindfolded", game, env_options)


@ExpertConfig.register_subclass("human")
@dataclass
class HumanExpertConfig(ExpertConfig):
    """A person at the keyboard (or gamepad), shown the blindfolded view in a pygame window."""

    window_size: int = 512
    """Side of the window in pixels (peg: its height; the two wrist views side by side make it twice as wide)."""
    assist: bool = True
    """Peg: hold the axes the operator does not command, as the scripted experts do (level the peg, keep x, y
    and yaw where they were left). Without it the peg drifts and tilts on its own."""

    def build(self, game: str, env_options: dict[str, Any] | None = None) -> Expert:
        if game == "peg":
            return _load("lerobot_blindfold.experts.peg_human:PegKeyboardExpert")(window_size=self.window_size,
                                                                          assist=self.assist)
        from .human import HumanGameExpert

        return HumanGameExpert(game=game, window_size=self.window_size)


@ExpertConfig.register_subclass("random")
@dataclass
class RandomExpertConfig(ExpertConfig):
    """Uniformly random moves (a baseline)."""

    def build(self, game: str, env_options: dict[str, Any] | None = None) -> Expert:
        if game not in GAME_MOVES:
            raise ValueError(f"random expert supports {sorted(GAME_MOVES)}, not {game!r}")
        return RandomExpert(GAME_MOVES[game])
