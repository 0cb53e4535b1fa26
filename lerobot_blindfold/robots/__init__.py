"""LeRobot robots: the blindfolded wrapper and sim-backed game robots.

* ``config_blindfolded`` / ``blindfolded``: ``--robot.type=blindfolded``, any robot with a blindfolded operator.
* ``config_sim`` / ``sim``: ``--robot.type=blindfold_sim_maze|blindfold_sim_heist``, the games as robots.

The config modules (imported by the ``lerobot_robot_blindfold`` plugin) are light; LeRobot's factory imports
the robot classes from ``blindfolded`` and ``sim`` when it builds one.
"""
