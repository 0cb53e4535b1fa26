"""Blindfolds: masks on what the operator sees (never on what is recorded).

`masks` (NumPy only) draws them; `steps` wraps them as LeRobot processor steps; `config` is the
`--blindfold.type=` choice. Import from the submodules, so that a simulator-side user of `masks` never loads LeRobot.
"""
