"""LeRobot discovers this distribution by name and imports it: register the core's robot configs.

``--robot.type=blindfolded`` (any robot, blindfolded operator) and ``--robot.type=blindfold_sim_maze`` /
``blindfold_sim_heist`` (the games as robots); LeRobot imports the classes when it builds one.
"""

import lerobot_blindfold.robots.config_blindfolded  # noqa: F401
import lerobot_blindfold.robots.config_sim  # noqa: F401
