"""``--robot.type=blindfolded``: any LeRobot robot, with a blindfold on what its operator sees (config only)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from lerobot.robots.config import RobotConfig

from lerobot_blindfold.blindfolds.config import BlindfoldConfig, LocalViewConfig


class InnerRobotConfig:
    """The choice type of ``--robot.inner``: every registered robot except the wrapper itself.

    draccus builds the parser for a choice field from *every* registered choice, recursively; typed as
    ``RobotConfig``, ``inner`` would offer ``blindfolded`` again, whose ``inner`` offers it again, for ever.
    This class speaks draccus' ChoiceType protocol over RobotConfig's registry minus the wrapper.
    """

    @classmethod
    def get_known_choices(cls) -> dict[str, Any]:
        return {k: v for k, v in RobotConfig.get_known_choices().items() if v is not BlindfoldedRobotConfig}

    @classmethod
    def get_choice_class(cls, name: str) -> Any:
        choices = cls.get_known_choices()
        if name not in choices:
            raise KeyError(
                f"--robot.inner.type={name!r} is not a robot that can be blindfolded; choose one of {sorted(choices)}"
            )
        return choices[name]

    @classmethod
    def get_choice_name(cls, subcls: type) -> str:
        return RobotConfig.get_choice_name(subcls)  # ValueError for anything else (draccus relies on that)

    @classmethod
    def default_choice_name(cls) -> str | None:
        return None


@RobotConfig.register_subclass("blindfolded")
@dataclass(kw_only=True)
class BlindfoldedRobotConfig(RobotConfig):
    """``--robot.inner.type=<robot> --robot.inner.<field>=...`` is the real (or sim) robot; the dataset gets its
    raw observations, the operator (window, Rerun display, our teleoperators) the blindfolded ones."""

    inner: InnerRobotConfig  # an instance of a RobotConfig subclass (see InnerRobotConfig)
    """The robot being driven (any registered robot type but this one)."""
    blindfold: BlindfoldConfig = field(default_factory=LocalViewConfig)
    """What the operator may see: local_view (maze, heist), noise (any camera), hole_mask (the peg sim),
    marker_hole_mask (the hole placed from ArUco markers on the board: the peg sim or a real robot), none."""
    center: tuple[float, float] = (0.5, 0.5)
    """Centre of the local_view disc, (row, col) as fractions of the image, for robots that do not report where
    the agent is (a real camera); a sim game reports its agent instead."""
    window: bool = True
    """Show the blindfolded camera images in a pygame window (SDL_VIDEODRIVER=dummy on a headless machine)."""
    window_size: int = 512
    """Side of the window's view area in pixels."""
    mask_display: bool = True
    """Blindfold the camera images LeRobot sends to its display (``--display_data=true``); the data stay raw."""
    dump_view: str | None = None
    """At disconnect, write the last operator view (masked) and the raw images it came from to this .npz file."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if len(self.center) != 2 or not all(0.0 <= float(c) <= 1.0 for c in self.center):
            raise ValueError(f"--robot.center={self.center!r} must be (row, col) fractions in [0, 1]")
