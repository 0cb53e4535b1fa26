"""``--robot.type=blindfold_sim_maze|blindfold_sim_heist``: a Procgen game as a LeRobot robot (configs only)."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.robots.config import RobotConfig

from lerobot_blindfold.levels import LevelRange
from lerobot_blindfold.procgen.core import DISTRIBUTION_MODES
from lerobot_blindfold.procgen.heist import HeistCore
from lerobot_blindfold.procgen.maze import MazeCore


@dataclass(kw_only=True)
class _SimGameConfig(RobotConfig):
    levels: str = "0:200"
    """Level seeds to play, 'lo:hi' (hi exclusive): episode k plays level lo + (k mod (hi - lo))."""
    distribution_mode: str = "easy"
    """Procgen difficulty: "easy" (the paper's) or "hard"."""
    use_backgrounds: bool = True
    use_monochrome_assets: bool = False
    max_steps: int | None = None
    """Start the next level after this many env steps (None: the game's own timeout)."""
    step_noop: bool = False
    """Step the env on the no-op action 4 (False: a tick without a move leaves the game as it is, as the
    authors' GUI did; the tick is still recorded by lerobot-record)."""

    game = MazeCore.name

    def __post_init__(self) -> None:
        super().__post_init__()
        LevelRange.parse(self.levels)
        if self.distribution_mode not in DISTRIBUTION_MODES:
            raise ValueError(
                f"distribution_mode={self.distribution_mode!r} is not valid; choose one of {list(DISTRIBUTION_MODES)}"
            )
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"max_steps={self.max_steps} must be >= 1 (or None)")

    @property
    def level_range(self) -> LevelRange:
        return LevelRange.parse(self.levels)

    @property
    def env_options(self) -> dict:
        """The env's kwargs, which scripted experts need too (they recognise sprites of one style)."""
        return {
            "distribution_mode": self.distribution_mode,
            "use_backgrounds": self.use_backgrounds,
            "use_monochrome_assets": self.use_monochrome_assets,
        }


@RobotConfig.register_subclass("blindfold_sim_maze")
@dataclass(kw_only=True)
class BlindfoldSimMazeRobotConfig(_SimGameConfig):
    """Procgen maze: a 64x64 camera ``pixels`` and a float ``action`` (a Procgen index, moves 1/3/5/7)."""

    game = MazeCore.name


@RobotConfig.register_subclass("blindfold_sim_heist")
@dataclass(kw_only=True)
class BlindfoldSimHeistRobotConfig(_SimGameConfig):
    """Procgen heist: a 64x64 camera ``pixels`` and a float ``action`` (a Procgen index, 0-8)."""

    game = HeistCore.name


from . import config_sim_peg  # noqa: E402, F401  (registers --robot.type=blindfold_sim_peg with the plugin's import)
