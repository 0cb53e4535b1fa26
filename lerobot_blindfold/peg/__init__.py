"""Peg insertion in MuJoCo: a Franka Panda (gym-hil's model) inserting 10 peg shapes, blindfolded or not.

Importing this package only sets ``MUJOCO_GL=egl`` (if unset) so that MuJoCo, imported later by the
submodules, renders headless; ``lerobot_blindfold.peg.env`` holds the gymnasium env.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

GAME = "peg"
"""The name experts, blindfolds and the env config know this simulator by (``BlindfoldPegEnv.facts.name``)."""
