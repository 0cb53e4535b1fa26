"""Heist level generation, draw for draw as Procgen 0.10.7 (``heist.cpp`` + ``MazeGen::generate_maze_with_doors``).

:func:`generate_heist_level` turns a level seed into a :class:`HeistLevel`: the world grid, the entity list
(agent first, then keys/locks/gem in scan order, then the key-ring display), the background choice and the
level RNG left exactly where Procgen leaves it, so that play can keep drawing from it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .mazegen import SPACE, WALL, kruskal_maze
from .rng import LevelRng

# Procgen object ids (object-ids.h) used inside the padded maze array.
EXIT_OBJ = 52
AGENT_OBJ = 53
DOOR_OBJ = 200
KEY_OBJ = 300

# Entity types (heist.cpp, basic-abstract-game).
PLAYER = 0
LOCKED_DOOR = 1
KEY = 2
EXIT = 9
KEY_ON_RING = 11

WORLD_DIM = {"easy": 9, "hard": 13}
NUM_BACKGROUNDS = 9
MAX_KEYS = 3
MAX_SCAN_ENTITIES = 2 * MAX_KEYS + 1  # keys, doors and the gem

F32 = np.float32
AGENT_R = F32(0.375)
KEY_ASPECT = F32(84 / 52)  # asset_aspect_ratios holds width * 1.0 / height as a float
GEM_ASPECT = F32(70 / 48)
RING_KEY_R = F32(0.03)


@dataclass
class HeistLevel:
    """One generated heist level. Entity arrays cover the keys, locks and gem in Procgen's list order."""

    seed: int  # the level seed; negative for a level edited by HeistCore.move_gem
    world_dim: int
    walls: np.ndarray  # bool (W, W), [y, x]
    background_index: int
    bg_pct_x: np.float32
    difficulty: int
    num_keys: int
    num_doors: int
    offset: tuple[int, int]
    agent_xy: tuple[np.float32, np.float32]
    ent_type: np.ndarray  # int8 (M,): KEY, LOCKED_DOOR or EXIT
    ent_theme: np.ndarray  # int8 (M,)
    ent_x: np.ndarray  # float32 (M,)
    ent_y: np.ndarray
    ent_rx: np.ndarray
    ent_ry: np.ndarray
    ring_x: np.ndarray  # float32 (num_keys,): key-display entities, absolute screen coordinates
    ring_y: np.ndarray
    ring_rx: np.float32
    ring_ry: np.float32
    rng: LevelRng  # the level RNG after generation (play keeps drawing from it)

    @property
    def gen_draws(self) -> int:
        return self.rng.draws


def _neighbors(arr: np.ndarray, a: int, idx: int, kind: int) -> list[int]:
    """Padded-array neighbours of ``idx`` holding ``kind``, in MazeGen order (-x, -y, +y, +x)."""
    out = []
    for n in (idx - 1, idx - a, idx + a, idx + 1):
        x, y = n % a, n // a
        if 0 < x < a - 1 and 0 < y < a - 1 and arr[n] == kind:
            out.append(n)
    return out


def _expand(arr: np.ndarray, a: int, s0: set[int], s1: set[int], target: int) -> int:
    """``MazeGen::expand_to_type``: breadth-first rounds over sorted sets; returns the first target cell or -1."""
    curr = sorted(s0)
    while curr:
        nxt: set[int] = set()
        for elem in curr:
            found = _neighbors(arr, a, elem, target)
            for j in _neighbors(arr, a, elem, SPACE):
                if j not in s0 and j not in s1:
                    nxt.add(j)
                    s1.add(j)
            if found:  # checked only after the element's open neighbours were added
                return found[0]
        curr = sorted(nxt)
    return -1


def _maze_with_doors(rng: LevelRng, dim: int, num_keys: int) -> tuple[np.ndarray, int]:
    """The padded ``(dim+2)^2`` object array of ``generate_maze_with_doors`` and the number of doors."""
    a = dim + 2
    local, _ = kruskal_maze(rng, dim)
    padded = np.full((a, a), WALL, dtype=np.int32)
    padded[1:-1, 1:-1] = local
    arr = padded.ravel()

    forks = [i for i in range(a * a) if arr[i] == SPACE and len(_neighbors(arr, a, i, SPACE)) > 2]
    chosen = rng.choose_n(forks, num_keys)
    num_doors = len(chosen)
    for i in chosen:
        arr[i] = DOOR_OBJ

    space = [i for i in range(a * a) if arr[i] == SPACE and 0 < i % a < a - 1 and 0 < i // a < a - 1]
    while True:  # no agent next to a door: there might be no room for the key
        agent = rng.choose_one(space)
        if not _neighbors(arr, a, agent, DOOR_OBJ):
            break
    arr[agent] = AGENT_OBJ

    s0 = {agent}
    for k in range(num_doors + 1):
        s1: set[int] = set()
        found = -1
        if k < num_doors:
            found = _expand(arr, a, s0, s1, DOOR_OBJ)
            arr[found] = DOOR_OBJ + k + 1
            s0 |= s1
        _expand(arr, a, s0, s1, -999)
        cell = rng.choose_one(sorted(s1))
        arr[cell] = EXIT_OBJ if k == num_doors else KEY_OBJ + k + 1
        s0 |= s1
        if found >= 0:
            s0.add(found)
    return padded, num_doors


def _collides(ax: np.float32, ay: np.float32, arx: np.float32, ary: np.float32,
              bx: np.float32, by: np.float32, brx: np.float32, bry: np.float32) -> bool:
    """``has_collision`` with margin 0, in float32."""
    return bool(abs(ax - bx) < arx + brx and abs(ay - by) < ary + bry)


def generate_heist_level(seed: int, distribution_mode: str) -> HeistLevel:
    """Generate the heist level ``seed`` exactly as Procgen 0.10.7 does."""
    if distribution_mode not in WORLD_DIM:
        raise ValueError(f"unknown distribution_mode {distribution_mode!r}; valid: {sorted(WORLD_DIM)}")
    W = WORLD_DIM[distribution_mode]
    rng = LevelRng(seed)
    bg_pct_x = rng.rand01()
    background_index = rng.randn(NUM_BACKGROUNDS)
    rng.rand01()  # provisional agent position (random_agent_start), overwritten below
    rng.rand01()
    difficulty = rng.randn((W - 5) // 2 + 1)
    num_keys = min(difficulty + rng.randn(2), MAX_KEYS)
    dim = 2 * difficulty + 5
    padded, num_doors = _maze_with_doors(rng, dim, num_keys)
    off_x = rng.randn(W - dim + 1)
    off_y = rng.randn(W - dim + 1)

    walls = np.ones((W, W), dtype=bool)
    # Entities collected in list order; the agent waits at (-1, -1) until the scan reaches its cell.
    agent_x, agent_y = F32(-1), F32(-1)
    ents: list[tuple[int, int, np.float32, np.float32, np.float32, np.float32]] = []  # type, theme, x, y, rx, ry

    def overlaps(ex: np.float32, ey: np.float32) -> bool:
        """``has_agent_collision || has_any_collision`` of a spawn candidate (r = 0.375 on both axes)."""
        if _collides(ex, ey, AGENT_R, AGENT_R, agent_x, agent_y, AGENT_R, AGENT_R):
            return True
        return any(_collides(ex, ey, AGENT_R, AGENT_R, x, y, rx, ry) for _, _, x, y, rx, ry in ents)

    def spawn(x: int, y: int) -> tuple[np.float32, np.float32]:
        """``spawn_entity(0.375, ..., x, y, 1, 1)``: a random spot in the cell, redrawn on overlap (<= 100x)."""
        ex, ey = rng.rand_pos(AGENT_R, x, x + 1), rng.rand_pos(AGENT_R, y, y + 1)
        count = 0
        while overlaps(ex, ey) and count < 100:
            ex, ey = rng.rand_pos(AGENT_R, x, x + 1), rng.rand_pos(AGENT_R, y, y + 1)
            count += 1
        return ex, ey

    for i in range(dim):  # heist.cpp scans x (outer) then y (inner)
        for j in range(dim):
            x, y = off_x + i, off_y + j
            obj = int(padded[j + 1, i + 1])
            if obj != WALL:
                walls[y, x] = False
            if obj >= KEY_OBJ:  # match_aspect_ratio sets ry only after the spawn
                ex, ey = spawn(x, y)
                ents.append((KEY, obj - KEY_OBJ - 1, ex, ey, AGENT_R, F32(AGENT_R / KEY_ASPECT)))
            elif obj >= DOOR_OBJ:
                ents.append((LOCKED_DOOR, obj - DOOR_OBJ - 1, F32(x + 0.5), F32(y + 0.5), F32(0.5), F32(0.5)))
            elif obj == EXIT_OBJ:
                ex, ey = spawn(x, y)
                ents.append((EXIT, 0, ex, ey, AGENT_R, F32(AGENT_R / GEM_ASPECT)))
            elif obj == AGENT_OBJ:
                agent_x, agent_y = F32(x + 0.5), F32(y + 0.5)
    cols = list(zip(*ents)) if ents else [()] * 6

    ring_r = float(RING_KEY_R)  # the float 0.03f promoted to double, as in heist.cpp
    ring_x = np.array([1 - ring_r * (2 * i + 1.25) for i in range(num_keys)], dtype=np.float32)
    ring_y = np.full(num_keys, ring_r * 0.75, dtype=np.float32)

    return HeistLevel(
        seed=int(seed), world_dim=W, walls=walls, background_index=background_index, bg_pct_x=bg_pct_x,
        difficulty=difficulty, num_keys=num_keys, num_doors=num_doors, offset=(off_x, off_y),
        agent_xy=(agent_x, agent_y),
        ent_type=np.array(cols[0], dtype=np.int8), ent_theme=np.array(cols[1], dtype=np.int8),
        ent_x=np.array(cols[2], dtype=np.float32), ent_y=np.array(cols[3], dtype=np.float32),
        ent_rx=np.array(cols[4], dtype=np.float32), ent_ry=np.array(cols[5], dtype=np.float32),
        ring_x=ring_x, ring_y=ring_y, ring_rx=RING_KEY_R, ring_ry=F32(RING_KEY_R / KEY_ASPECT), rng=rng,
    )
