"""Operators for LeRobot's own tools: teleoperators backed by our experts, and the pieces they share.

* ``link``: the operator's current (blindfolded) view, published by a robot and read by a teleoperator.
* ``game_input``: arrow keys, heist diagonals and a gamepad decoded to Procgen action indices.
* ``window``: the one pygame window of a process (the operator's screen).
* ``config_keyboard`` / ``keyboard``: ``--teleop.type=blindfold_keyboard`` (a person at the game window).
* ``config_scripted`` / ``scripted``: ``--teleop.type=blindfold_scripted`` (a scripted expert).

Importing this package is cheap: no LeRobot, no pygame; the config modules import LeRobot, the window
imports pygame when it opens.
"""
