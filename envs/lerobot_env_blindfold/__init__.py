"""LeRobot discovers this distribution by name and imports it: register the core's env configs and gym ids."""

import lerobot_blindfold.envs.configs  # noqa: F401  (registers blindfold_maze, blindfold_heist, ...)
