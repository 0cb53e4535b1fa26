"""The contract between a batched game core (maze, heist) and the thin layers above it.

A core is a pure NumPy state machine for ``num_envs`` games. It knows levels, dynamics and pixels; it
does not know about level-seed streams, timeouts, auto-reset, gymnasium or LeRobot (see ``gym_env``).
Coordinates follow Procgen: world ``(x, y)`` with y pointing up, ``grid[y, x]``.
"""

from __future__ import annotations

from typing import ClassVar, Protocol

import numpy as np

DISTRIBUTION_MODES = ("easy", "hard")
NUM_ACTIONS = 15  # Procgen's Discrete(15) combos
MAX_LEVEL = 2**31 - 1  # Procgen's level seeds live in [0, 2^31 - 1)


class GameCore(Protocol):
    """What ``gym_env`` and the experts use. Implemented by ``MazeCore`` and ``HeistCore``."""

    name: ClassVar[str]  # "maze" | "heist"
    timeout: ClassVar[int]  # 500 for maze, 1000 for heist
    num_envs: int
    world_dim: int  # W: the world is W x W cells
    level_seed: np.ndarray  # int64 (N,): the level each env plays
    cur_time: np.ndarray  # int32 (N,): steps taken in the current episode

    def __init__(
        self,
        num_envs: int,
        distribution_mode: str = "easy",
        use_backgrounds: bool = True,
        use_monochrome_assets: bool = False,
    ) -> None: ...

    def reset(self, env_ids: np.ndarray, level_seeds: np.ndarray) -> None:
        """(Re)generate the given envs' levels from their seeds; their ``cur_time`` becomes 0."""

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance every env by one Procgen step (``cur_time += 1`` first).

        ``actions``: int (N,) in [0, 15). Returns ``(reward float32 (N,), goal_reached bool (N,))``.
        Never resets; the caller resets finished envs (goal or ``cur_time >= timeout``).
        """

    def observe(self) -> np.ndarray:
        """The 64x64 observations, uint8 (N, 64, 64, 3), bit-exact with Procgen 0.10.7."""

    def render(self, i: int, size: int = 512) -> np.ndarray:
        """A ``size x size`` RGB view of env ``i`` for humans (not bit-exact)."""

    # Level queries for experts, blindfolds and metrics.
    def walls(self, i: int) -> np.ndarray:
        """bool (W, W) indexed ``[y, x]``: True where the cell is a wall."""

    def agent_cell(self, i: int) -> tuple[int, int]:
        """The ``(x, y)`` cell holding the agent's centre."""

    def goal_cell(self, i: int) -> tuple[int, int]:
        """The ``(x, y)`` cell of the cheese (maze) or the gem (heist)."""

    def agent_pixel(self, i: int, size: int = 64) -> tuple[float, float]:
        """``(row, col)`` of the agent sprite's centre on a ``size x size`` frame (64 or 512)."""
