"""``--blindfold.type=...`` for the command line: a draccus choice that builds the processor steps."""

from __future__ import annotations

import abc
from dataclasses import dataclass

import draccus
from lerobot.processor import DataProcessorPipeline, ProcessorStep

from .steps import HoleMaskBlindfold, LocalViewBlindfold, NoBlindfold, NoiseBlindfold

# The authors' GUI: radius = min(h, w) // 8 (maze) and // 6 (heist) on the 512 px render.
DEFAULT_RADIUS = {"maze": 1 / 8, "heist": 1 / 6}


@dataclass
class BlindfoldConfig(draccus.ChoiceRegistry, abc.ABC):
    """What the operator is allowed to see."""

    @property
    def type(self) -> str:
        return self.get_choice_name(self.__class__)

    @abc.abstractmethod
    def steps(self, game: str) -> list[ProcessorStep]:
        """The processor steps for ``game`` ("maze", "heist", "peg")."""

    def pipeline(self, game: str) -> DataProcessorPipeline:
        """A pipeline from an observation dict to the operator's observation dict."""
        return DataProcessorPipeline(
            steps=self.steps(game),
            name="blindfold",
            to_transition=lambda obs: {"observation": obs},
            to_output=lambda transition: transition["observation"],
        )


@BlindfoldConfig.register_subclass("none")
@dataclass
class NoBlindfoldConfig(BlindfoldConfig):
    def steps(self, game: str) -> list[ProcessorStep]:
        return [NoBlindfold()]


@BlindfoldConfig.register_subclass("local_view")
@dataclass
class LocalViewConfig(BlindfoldConfig):
    radius: float | None = None
    """Visible disc radius as a fraction of the frame width; None: 1/8 for maze, 1/6 for heist (the authors' GUI)."""

    def __post_init__(self) -> None:
        if self.radius is not None and not self.radius > 0:
            raise ValueError(f"--blindfold.radius={self.radius!r} must be > 0 (a fraction of the frame width), or "
                             "left out for the game's default")

    def steps(self, game: str) -> list[ProcessorStep]:
        if self.radius is None and game not in DEFAULT_RADIUS:
            raise ValueError(f"local_view has no default radius for {game!r}; games with one: {sorted(DEFAULT_RADIUS)}")
        return [LocalViewBlindfold(radius=self.radius if self.radius is not None else DEFAULT_RADIUS[game])]


@BlindfoldConfig.register_subclass("noise")
@dataclass
class NoiseConfig(BlindfoldConfig):
    max_noise: int = 100
    """Per-pixel noise U[0, max_noise] (the paper: 0, 100, 170, 200)."""
    seed: int = 0
    """Noise seed (the recorder offsets it per episode)."""

    def __post_init__(self) -> None:
        if not 0 <= self.max_noise <= 255:
            raise ValueError(f"--blindfold.max_noise={self.max_noise!r} must be in [0, 255]")

    def steps(self, game: str) -> list[ProcessorStep]:
        return [NoiseBlindfold(max_noise=self.max_noise, seed=self.seed)]


@BlindfoldConfig.register_subclass("hole_mask")
@dataclass
class HoleMaskConfig(BlindfoldConfig):
    max_noise: int = 0
    """Optional noise on top of the hole mask (0: none)."""

    def __post_init__(self) -> None:
        if not 0 <= self.max_noise <= 255:
            raise ValueError(f"--blindfold.max_noise={self.max_noise!r} must be in [0, 255]")

    def steps(self, game: str) -> list[ProcessorStep]:
        if game != "peg":
            raise ValueError(f"hole_mask is for the peg insertion env, not {game!r}; use local_view or noise")
        steps: list[ProcessorStep] = [HoleMaskBlindfold()]
        if self.max_noise:
            steps.append(NoiseBlindfold(max_noise=self.max_noise))
        return steps
