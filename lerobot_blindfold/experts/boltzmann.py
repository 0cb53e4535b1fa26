"""The human-like player's two pieces: grid distances to a goal, and a Boltzmann-rational choice among moves.

A Boltzmann-rational player (the usual model of a noisy person in inverse RL and in human-robot interaction)
picks move ``a`` with probability proportional to ``exp(-beta * Q(a))``, ``Q(a)`` the move's cost-to-go: one step
plus the distance left from where it leads. ``beta`` is its rationality: large, it plays the shortest path; 0, it
walks at random. The scripted experts use it with their own distances (the informed ones to the goal, the
blindfolded ones to the frontier or goal they are heading for), seeded per episode.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable

import numpy as np

Cell = tuple[int, int]


def distance_field(passable: np.ndarray, goals: Iterable[Cell]) -> np.ndarray:
    """Steps from every cell to the nearest of ``goals`` through ``passable`` cells (``[y, x]``), inf where none
    leads; 4-connected, a goal counts as reached even when it is not passable itself (a door, a frontier)."""
    h, w = passable.shape
    dist = np.full((h, w), np.inf)
    queue: deque[Cell] = deque()
    for x, y in goals:
        if 0 <= x < w and 0 <= y < h and dist[y, x] == np.inf:
            dist[y, x] = 0.0
            queue.append((x, y))
    while queue:
        x, y = queue.popleft()
        d = dist[y, x] + 1.0
        for nx, ny in ((x - 1, y), (x + 1, y), (x, y - 1), (x, y + 1)):
            if 0 <= nx < w and 0 <= ny < h and passable[ny, nx] and dist[ny, nx] == np.inf:
                dist[ny, nx] = d
                queue.append((nx, ny))
    return dist


def boltzmann_choice(rng: np.random.Generator, costs: np.ndarray, beta: float) -> int:
    """The index of the move drawn with probability proportional to ``exp(-beta * cost)``; moves of infinite cost
    are never drawn (at least one must be finite)."""
    costs = np.asarray(costs, dtype=np.float64)
    finite = np.isfinite(costs)
    if not finite.any():
        raise ValueError("no move has a finite cost-to-go")
    logits = np.where(finite, -beta * (costs - costs[finite].min()), -np.inf)
    p = np.exp(logits)
    return int(rng.choice(len(costs), p=p / p.sum()))


def check_beta(beta: float | None) -> float | None:
    """``beta`` if it is a rationality a player can have (a finite number >= 0), else a ValueError naming it."""
    if beta is not None and not (np.isfinite(beta) and beta >= 0):
        raise ValueError(f"beta={beta} is not a rationality; choose a finite number >= 0 (0: random moves; larger: "
                         "closer to the shortest path)")
    return beta
