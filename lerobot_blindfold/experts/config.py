"""``--expert.type=informed|blindfolded|human|random``: which demonstrator drives the env (the scripted ones
played optimally or human-like: ``--expert.player=optimal|humanlike``)."""

from __future__ import annotations

import abc
import importlib
import inspect
from dataclasses import dataclass
from typing import Any

import draccus

from lerobot_blindfold.envs.configs import game_envs

from .base import Expert, RandomExpert
from .boltzmann import check_beta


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


PLAYERS = ("optimal", "humanlike")


def _scripted(kind: str, game: str, env_options: dict[str, Any] | None, player: str = "optimal",
              beta: float | None = None) -> Expert:
    """The ``kind`` expert that ``game``'s facts name (``facts.experts``), imported only now, as the ``player``
    asked for: the optimal one, or the human-like one at ``beta`` (None: the beta calibrated for it)."""
    experts = {name: cls.facts.experts for name, cls in game_envs().items()}
    if kind not in experts.get(game, {}):
        games = sorted(g for g, kinds in experts.items() if kind in kinds)
        raise ValueError(f"no {kind} scripted expert for {game!r}; available for: {games}")
    cls = _load(experts[game][kind])
    accepted = inspect.signature(cls).parameters
    options = {k: v for k, v in (env_options or {}).items() if k in accepted}
    if player == "humanlike":
        if "beta" not in accepted or not hasattr(cls, "HUMANLIKE_BETA"):
            raise ValueError(f"--expert.player=humanlike: the {kind} expert of {game!r} has no human-like player; "
                             f"choose --expert.player=optimal")
        options["beta"] = cls.HUMANLIKE_BETA if beta is None else beta
    return cls(**options)


def humanlike_beta(kind: str, game: str) -> float | None:
    """The rationality the ``kind`` expert of ``game`` is calibrated to as a human-like player (None: it has none)."""
    path = {name: cls.facts.experts for name, cls in game_envs().items()}.get(game, {}).get(kind)
    return None if path is None else getattr(_load(path), "HUMANLIKE_BETA", None)


@dataclass
class ScriptedExpertConfig(ExpertConfig):
    """A scripted expert, played optimally or as a noisy, human-like person."""

    player: str = "optimal"
    """"optimal": the shortest-path player (informed: the shortest path to the goal; blindfolded: the nearest
    frontier until the goal is seen, then the shortest known path); "humanlike": a Boltzmann-rational player
    (each move drawn with probability proportional to exp(-beta x its cost-to-go), seeded per episode),
    calibrated on the training levels to the paper's people's steps per demonstration (docs/measurements.md). Maze and heist."""
    beta: float | None = None
    """The human-like player's rationality (0: random moves; larger: closer to optimal); None: its calibrated
    value. Only with --expert.player=humanlike."""

    def __post_init__(self) -> None:
        if self.player not in PLAYERS:
            raise ValueError(f"--expert.player={self.player!r} is not valid; choose one of {list(PLAYERS)}")
        if self.beta is not None and self.player != "humanlike":
            raise ValueError(f"--expert.beta={self.beta} sets the human-like player's rationality; add "
                             "--expert.player=humanlike or drop --expert.beta")
        try:
            check_beta(self.beta)
        except ValueError as err:
            raise ValueError(f"--expert.{err}") from None

    def build(self, game: str, env_options: dict[str, Any] | None = None) -> Expert:
        return _scripted(self.type, game, env_options, self.player, self.beta)


@ExpertConfig.register_subclass("informed")
@dataclass
class InformedExpertConfig(ScriptedExpertConfig):
    """A scripted expert that reads the whole level state (shortest paths, the hole's yaw)."""


@ExpertConfig.register_subclass("blindfolded")
@dataclass
class BlindfoldedExpertConfig(ScriptedExpertConfig):
    """A scripted expert that sees only the blindfolded view (and remembers it) and has to explore."""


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
