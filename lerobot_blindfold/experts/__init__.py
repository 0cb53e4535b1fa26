"""Experts: who drives the env while demonstrations are recorded (scripted informed / blindfolded ones, a human).

`base` (NumPy only) holds the `Expert` interface the game-side experts implement; `config` is the
`--expert.type=` choice (draccus). Import from the submodules, so that a game-side expert never loads draccus.
"""
