"""LeRobot policies defined by lerobot-blindfold (importing this registers them with LeRobot)."""

from lerobot_blindfold.policies import blindfolded_bc  # noqa: F401  (registers --policy.type=blindfolded_bc)
