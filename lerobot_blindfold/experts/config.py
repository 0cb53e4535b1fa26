"""``--expert.type=informed|blindfolded|human|random``: which demonstrator drives the env."""

from __future__ import annotations

import abc
import importlib
import inspect
from dataclasses import dataclass
from typing import Any

import draccus

from lerobot_blindfold.envs.configs import game_envs

from .base import Expert, RandomExpert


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
        """The expert for ``game`` (an env config's ``facts.name``); ``env_options`` are the env's kwargs
        (difficulty, asset style), which an expert may need to recognise what it sees."""


def _scripted(kind: str, game: str, env_options: dict[str, Any] | None) -> Expert:
    """The ``kind`` expert that ``game``'s facts name (``facts.experts``), imported only now."""
    experts = {name: cls.facts.experts for name, cls in game_envs().items()}
    if kind not in experts.get(game, {}):
        games = sorted(g for g, kinds in experts.items() if kind in kinds)
        raise ValueError(f"no {kind} scripted expert for {game!r}; available for: {games}")
    cls = _load(experts[game][kind])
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
        moves = {name: cls.facts.moves for name, cls in game_envs().items() if cls.facts.moves is not None}
        if game not in moves:
            raise ValueError(f"random expert supports {sorted(moves)}, not {game!r}")
        return RandomExpert(moves[game])
