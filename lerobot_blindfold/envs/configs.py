"""Every LeRobot env config the package defines; importing this module registers them."""

from lerobot_blindfold.envs.peg_config import BlindfoldPegEnv
from lerobot_blindfold.envs.procgen_configs import BlindfoldHeistEnv, BlindfoldMazeEnv

__all__ = ["BlindfoldHeistEnv", "BlindfoldMazeEnv", "BlindfoldPegEnv"]
