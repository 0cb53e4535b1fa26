"""``--robot.type=blindfold_sim_peg``: the MuJoCo peg insertion sim as a LeRobot robot (config only)."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.robots.config import RobotConfig

from lerobot_blindfold.envs.peg_config import parse_shapes


@RobotConfig.register_subclass("blindfold_sim_peg")
@dataclass(kw_only=True)
class BlindfoldSimPegRobotConfig(RobotConfig):
    """Two wrist cameras ``wrist_1``, ``wrist_2`` and the 19 state values; six float actions (x, y, z, roll,
    pitch, yaw in [-1, 1]: the env's end-effector deltas). Episode k plays reset seed ``seed + k``."""

    shapes: str = "square"
    """Shapes played in turn (comma-separated), as the env's ``shapes``."""
    image_size: int = 480
    """Side of the wrist images (px); markers need 256 or more."""
    board_markers: bool = True
    """ArUco markers on the board (what ``--robot.blindfold.type=marker_hole_mask`` needs)."""
    hole_masks: bool = False
    """Also hand the operator view the sim's exact segmentation masks (for ``hole_mask``); off, the operator
    view holds only what a real camera gives, so the marker path is the real one."""
    hole_yaw_deg: float = 0.0
    max_steps: int = 100
    """Start the next episode after this many steps (or on success)."""
    seed: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not parse_shapes(self.shapes, "shapes"):
            raise ValueError("--robot.shapes is empty; name at least one shape")
        if not 16 <= self.image_size <= 1024 or self.max_steps < 1:
            raise ValueError(f"--robot.image_size={self.image_size} must be in [16, 1024] and "
                             f"--robot.max_steps={self.max_steps} >= 1")

    @property
    def env_options(self) -> dict:
        """The env's kwargs (what scripted experts are told)."""
        return {"shapes": list(parse_shapes(self.shapes, "shapes")), "image_size": self.image_size,
                "board_markers": self.board_markers, "hole_yaw_deg": self.hole_yaw_deg,
                "max_steps": self.max_steps}
