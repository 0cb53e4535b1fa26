"""lerobot-blindfold: blindfolded experts for LeRobot.

Importing the package registers the gymnasium ids (``lerobot_blindfold/Maze-v0``, ``.../Heist-v0``, ...);
it stays light: no torch, no LeRobot, no MuJoCo until an env or policy is used.
"""

from lerobot_blindfold import registration as _registration

__version__ = "0.1.0"

_registration.register_gym_envs()
