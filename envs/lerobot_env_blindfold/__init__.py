"""LeRobot discovers this distribution by name and imports it: register the core's env configs and gym ids."""

import lerobot_blindfold.envs.configs  # noqa: F401  (registers blindfold_maze, blindfold_heist, ...)
from lerobot_blindfold import lerobot_patches

lerobot_patches.apply()  # this package's LeRobot patches, in one place (see lerobot_patches)
