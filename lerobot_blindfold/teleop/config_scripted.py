"""``--teleop.type=blindfold_scripted``: a scripted expert drives a sim robot (config only)."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.teleoperators.config import TeleoperatorConfig

SCRIPTED_EXPERTS = ("informed", "blindfolded", "random")
PLAYERS = ("optimal", "humanlike")  # experts.config.PLAYERS (a config module imports no expert code)


@TeleoperatorConfig.register_subclass("blindfold_scripted")
@dataclass(kw_only=True)
class BlindfoldScriptedTeleopConfig(TeleoperatorConfig):
    """One of the project's experts acting on the view our robot publishes: the masked view under
    ``--robot.type=blindfolded``; the informed expert reads the sim env instead."""

    expert: str = "blindfolded"
    """"informed" (reads the level), "blindfolded" (explores what it is shown) or "random"."""
    player: str = "optimal"
    """How "informed" and "blindfolded" play (``--expert.player`` of the recorder): "optimal" or "humanlike"."""
    seed: int = 0
    """Base seed of the expert's per-episode randomness."""

    def __post_init__(self) -> None:
        if self.expert not in SCRIPTED_EXPERTS:
            raise ValueError(f"--teleop.expert={self.expert!r} is not valid; choose one of {list(SCRIPTED_EXPERTS)}")
        if self.player not in PLAYERS:
            raise ValueError(f"--teleop.player={self.player!r} is not valid; choose one of {list(PLAYERS)}")
        if self.player != "optimal" and self.expert == "random":
            raise ValueError("--teleop.player sets how informed and blindfolded play; the random expert has none")
