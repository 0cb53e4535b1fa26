"""Procgen's per-level random numbers: ``std::mt19937`` and the helpers of ``randgen.cpp``.

NumPy's legacy MT19937 seeding is ``init_genrand``, so ``random_raw()`` yields the very stream
that ``std::mt19937(seed)`` does. Each helper below consumes draws exactly as Procgen's does.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TypeVar

import numpy as np

T = TypeVar("T")

_TWO_32 = float(2**32)


def mt19937(seed: int) -> np.random.MT19937:
    """A generator in the state ``std::mt19937(seed)`` starts in."""
    bitgen = np.random.MT19937(0)
    bitgen._legacy_seeding(int(seed) & 0xFFFFFFFF)
    return bitgen


class LevelRng:
    """The level generator of one Procgen game (``RandGen``), seeded per level."""

    __slots__ = ("_bitgen", "draws")

    def __init__(self, seed: int) -> None:
        self._bitgen = mt19937(seed)
        self.draws = 0  # raw draws so far; tests compare it with Procgen's serialized state

    def raw(self) -> int:
        self.draws += 1
        return int(self._bitgen.random_raw())

    def randn(self, n: int) -> int:
        return self.raw() % n

    def randint(self, lo: int, hi: int) -> int:
        return lo + self.raw() % (hi - lo)

    def rand01(self) -> np.float32:
        return np.float32(self.raw() / _TWO_32)

    def choose_one(self, items: Sequence[T]) -> T:
        return items[self.randn(len(items))]

    def choose_n(self, items: Sequence[T], n: int) -> list[T]:
        rest = list(items)
        if n > len(rest):
            return rest
        return [rest.pop(self.randn(len(rest))) for _ in range(n)]

    def rand_pos(self, r: float, lo: float, hi: float) -> np.float32:
        """A float32 coordinate in [lo + r, hi - r], as ``BasicAbstractGame::rand_pos``."""
        r, lo, hi = np.float32(r), np.float32(lo), np.float32(hi)
        if hi - lo <= np.float32(2) * r:
            return np.float32((hi + lo) / np.float32(2))
        return np.float32((hi - lo - np.float32(2) * r) * self.rand01() + r) + lo


class SeedStream:
    """Level seeds of one env of a Procgen vector env (``vecgame.cpp``).

    The master ``mt19937(rand_seed)`` gives env ``n`` its own generator ``mt19937(master())``; every reset
    of that env draws ``lo + u % (hi - lo)`` from it.
    """

    def __init__(self, env_rng_seed: int, num_levels: int, start_level: int) -> None:
        self._bitgen = mt19937(env_rng_seed)
        if num_levels > 0:
            self.lo, self.hi = start_level, start_level + num_levels
        else:
            self.lo, self.hi = 0, 2**31 - 1

    def reseed(self, seed: int) -> None:
        """Restart the stream as if its generator had been seeded with ``seed``."""
        self._bitgen = mt19937(seed)

    def next(self) -> int:
        return self.lo + int(self._bitgen.random_raw()) % (self.hi - self.lo)


def seed_streams(rand_seed: int, num_envs: int, num_levels: int, start_level: int) -> list[SeedStream]:
    """One :class:`SeedStream` per env, drawn from the master generator in env order."""
    master = mt19937(rand_seed)
    return [SeedStream(int(master.random_raw()), num_levels, start_level) for _ in range(num_envs)]
