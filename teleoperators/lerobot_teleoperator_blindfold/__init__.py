"""LeRobot discovers this distribution by name and imports it: register the core's teleoperator configs.

``--teleop.type=blindfold_keyboard`` (a person at the game window) and ``--teleop.type=blindfold_scripted``
(``--teleop.expert=informed|blindfolded|random``); LeRobot imports the classes when it builds one.
"""

import lerobot_blindfold.teleop.config_keyboard  # noqa: F401
import lerobot_blindfold.teleop.config_scripted  # noqa: F401
