"""Randomized Kruskal mazes, as Procgen's ``MazeGen`` builds them (shared by maze and heist)."""

from __future__ import annotations

import numpy as np

from .rng import LevelRng

WALL = 51
SPACE = 100


def kruskal_maze(rng: LevelRng, dim: int) -> tuple[np.ndarray, list[int]]:
    """A perfect maze of odd side ``dim`` in maze-local coordinates.

    Returns ``(grid, free_cells)``: ``grid[y, x]`` is ``SPACE`` or ``WALL`` (int32, ``dim x dim``) and
    ``free_cells`` lists ``dim * y + x`` of the open squares in the order they were opened. Draws one
    ``randn`` per wall slot, in Procgen's order.
    """
    grid = np.full((dim, dim), WALL, dtype=np.int32)
    label = list(range(dim * dim))
    members: dict[int, list[int]] = {i: [i] for i in range(dim * dim)}
    walls: list[tuple[int, int, int, int]] = []
    for i in range(1, dim - 1, 2):
        for j in range(0, dim, 2):
            walls.append((i - 1, j, i + 1, j))
    for i in range(0, dim, 2):
        for j in range(1, dim - 1, 2):
            walls.append((i, j - 1, i, j + 1))

    free_cells: list[int] = []

    def open_cell(x: int, y: int) -> None:
        if grid[y, x] == WALL:
            grid[y, x] = SPACE
            free_cells.append(dim * y + x)

    while walls:
        n = rng.randn(len(walls))
        x1, y1, x2, y2 = walls[n]
        mx, my = (x1 + x2) // 2, (y1 + y2) // 2
        c1, c2, mid = dim * y1 + x1, dim * y2 + x2, dim * my + mx
        if grid[my, mx] == WALL and label[c1] != label[c2]:
            open_cell(x1, y1)
            open_cell(mx, my)
            open_cell(x2, y2)
            target = label[c2]
            for src in (label[c1], label[mid]):
                if src == target:
                    continue
                for m in members.pop(src):
                    label[m] = target
                    members[target].append(m)
        del walls[n]
    return grid, free_cells
