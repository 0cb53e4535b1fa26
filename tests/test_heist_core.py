"""Fast checks of the heist core: golden levels, level structure, batching, input errors, blits, fallback."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from collections import deque

import numpy as np
import pytest

from lerobot_blindfold.procgen import heist_blit, qtblit
from lerobot_blindfold.procgen.heist import HeistCore
from lerobot_blindfold.procgen.heist_gen import generate_heist_level
from lerobot_blindfold.procgen.rng import mt19937, seed_streams

# Spec section 3.2, measured on procgen-mirror 0.10.7: keys and doors as (theme, x, y).
GOLDEN = [
    (0, "easy", 1, 2, 2, (1, 2), 0, (2.5, 8.5), (7, 4), [(0, 1, 5), (1, 3, 2)], [(0, 1, 4), (1, 5, 4)]),
    (1, "easy", 1, 2, 1, (0, 1), 5, (6.5, 2.5), (4, 7), [(0, 2, 5)], [(0, 4, 5)]),
    (2, "easy", 2, 3, 3, (0, 0), 6, (4.5, 6.5), (3, 0), [(0, 6, 7), (1, 4, 2), (2, 8, 0)],
     [(0, 4, 4), (1, 8, 2), (2, 2, 0)]),
    (0, "hard", 3, 3, 3, (0, 2), 0, (6.5, 12.5), (2, 2), [(0, 3, 10), (1, 4, 7), (2, 0, 3)],
     [(0, 4, 8), (1, 4, 4), (2, 4, 2)]),
]


@pytest.mark.parametrize("seed,mode,d,nkeys,ndoors,off,bg,agent,gem,keys,doors", GOLDEN)
def test_golden_levels(seed, mode, d, nkeys, ndoors, off, bg, agent, gem, keys, doors):
    level = generate_heist_level(seed, mode)
    assert (level.difficulty, level.num_keys, level.num_doors) == (d, nkeys, ndoors)
    assert level.offset == off and level.background_index == bg
    assert tuple(float(v) for v in level.agent_xy) == agent
    core = HeistCore(1, mode)
    core.reset(np.array([0]), np.array([seed]))
    assert core.goal_cell(0) == gem
    assert core.agent_cell(0) == (int(agent[0]), int(agent[1]))
    assert [(t, *cell) for t, cell, present in core.keys(0)] == keys
    assert [(t, *cell) for t, cell, present in core.doors(0)] == doors
    assert all(present for _, _, present in core.keys(0) + core.doors(0))
    assert core.has_keys(0) == (False,) * nkeys
    walls = core.walls(0)
    for _, (x, y), _ in core.keys(0) + core.doors(0):
        assert not walls[y, x]


def _reachable(walls: np.ndarray, start: tuple[int, int], closed: set[tuple[int, int]]) -> set[tuple[int, int]]:
    """Cells reachable from ``start`` through open cells, ``closed`` cells (locked doors) excluded."""
    W = walls.shape[0]
    seen, todo = {start}, deque([start])
    while todo:
        x, y = todo.popleft()
        for nx, ny in ((x - 1, y), (x + 1, y), (x, y - 1), (x, y + 1)):
            if 0 <= nx < W and 0 <= ny < W and not walls[ny, nx] and (nx, ny) not in closed | seen:
                seen.add((nx, ny))
                todo.append((nx, ny))
    return seen


@pytest.mark.parametrize("mode", ["easy", "hard"])
def test_key_k_is_reachable_before_door_k(mode):
    """Key k lies behind doors 0..k-1 exactly; the gem lies behind the last door."""
    core = HeistCore(1, mode)
    for seed in range(60):
        core.reset(np.array([0]), np.array([seed]))
        walls, start = core.walls(0), core.agent_cell(0)
        door = {t: cell for t, cell, _ in core.doors(0)}
        key = {t: cell for t, cell, _ in core.keys(0)}
        n = len(door)
        assert sorted(door) == list(range(n)) and set(door) <= set(key)
        targets = [key[k] for k in range(n)] + [core.goal_cell(0)]
        for k, target in enumerate(targets):
            opened = _reachable(walls, start, {door[j] for j in range(k, n)})
            assert target in opened, (seed, k)
            assert target != start
            if k > 0:  # not reachable while door k-1 is still locked
                assert target not in _reachable(walls, start, {door[j] for j in range(k - 1, n)}), (seed, k)


def _rollout(core: HeistCore, seeds: list[list[int]], actions: np.ndarray) -> list[tuple]:
    """Step ``core`` with ``actions``, resetting finished envs to their next seed; record everything."""
    n = core.num_envs
    nxt = [1] * n
    core.reset(np.arange(n), np.array([s[0] for s in seeds]))
    out = [(core.observe(),)]
    for a in actions:
        rew, goal = core.step(a)
        done = goal | (core.cur_time >= core.timeout)
        for i in np.flatnonzero(done):
            core.reset(np.array([i]), np.array([seeds[i][nxt[i] % len(seeds[i])]]))
            nxt[i] += 1
        out.append((core.observe(), rew, goal, core.agent_state(), core.cur_time.copy()))
    return out


def _persistent_actions(rs: np.random.RandomState, steps: int, n: int) -> np.ndarray:
    cur = rs.randint(0, 9, size=n)
    acts = []
    for _ in range(steps):
        change = rs.rand(n) < 0.1
        cur = np.where(change, rs.randint(0, 15, size=n), cur)
        acts.append(cur.copy())
    return np.array(acts)


def test_batch_equals_single_envs():
    rs = np.random.RandomState(3)
    n, steps = 5, 250
    seeds = [[int(s) for s in rs.randint(0, 10_000, size=4)] for _ in range(n)]
    actions = _persistent_actions(rs, steps, n)
    batch = _rollout(HeistCore(n, "easy"), seeds, actions)
    singles = [_rollout(HeistCore(1, "easy"), [seeds[i]], actions[:, i : i + 1]) for i in range(n)]
    for t, rec in enumerate(batch):
        for i in range(n):
            one = singles[i][t]
            np.testing.assert_array_equal(rec[0][i], one[0][0])
            for got, want in zip(rec[1:], one[1:], strict=True):
                np.testing.assert_array_equal(got[i], want[0])
    agent_paths = np.array([rec[3][:, :2] for rec in batch[1:]])
    assert np.ptp(agent_paths[:, :, 0]) > 1.0, "the agents should actually travel"


@pytest.mark.parametrize("mode,expected", [("easy", "aa4a5332046e5270"), ("hard", "1cebe853a475027e")])
def test_golden_trajectory_hash(mode, expected):
    """Spec section 6: 8 envs, 200 levels, rand_seed 77, 600 uniform random actions, real Procgen's hash."""
    n = 8
    streams = seed_streams(77, n, 200, 0)
    core = HeistCore(n, mode)
    core.reset(np.arange(n), np.array([s.next() for s in streams]))
    h, rs = hashlib.sha256(), np.random.RandomState(0)
    for _ in range(600):
        rew, goal = core.step(rs.randint(0, 15, size=n))
        done = goal | (core.cur_time >= core.timeout)
        for i in np.flatnonzero(done):
            core.reset(np.array([i]), np.array([streams[i].next()]))
        h.update(core.observe().tobytes())
        h.update(rew.astype(np.float32).tobytes())
        h.update(done.tobytes())
    assert h.hexdigest()[:16] == expected


def test_rng_keeps_drawing_during_play():
    core = HeistCore(2, "easy")
    core.reset(np.array([0, 1]), np.array([0, 0]))
    assert core.rng_draws(0) == 44 == generate_heist_level(0, "easy").gen_draws  # measured on Procgen
    for _ in range(7):
        core.step(np.array([4, 7]))
    assert core.rng_draws(0) == core.rng_draws(1) == 44 + 7
    assert (core.cur_time == 7).all()


def test_bad_input_raises_clear_errors():
    with pytest.raises(ValueError, match=r"'medium'.*easy.*hard"):
        HeistCore(1, "medium")
    with pytest.raises(ValueError, match=r"'medium'.*easy.*hard"):
        generate_heist_level(0, "medium")
    core = HeistCore(2, "easy")
    for bad in (15, -1):
        with pytest.raises(ValueError, match=rf"action {bad} is out of range.*0\.\.14"):
            core.step(np.array([4, bad]))
    assert (core.cur_time == 0).all(), "a rejected step must not advance any env"
    with pytest.raises(ValueError, match="integers"):
        core.step(np.array([4.0, 1.0]))
    with pytest.raises(ValueError, match="shape"):
        core.step(np.array([4]))
    with pytest.raises(ValueError, match="env index 5"):
        core.walls(5)


def test_play_past_timeout_keeps_rng_stream():
    """A caller that does not reset at 1000 steps still gets Procgen's next RNG draws."""
    core = HeistCore(1, "easy")
    core.reset(np.array([0]), np.array([3]))
    for _ in range(1003):
        core.step(np.array([4]))
    gen = generate_heist_level(3, "easy").gen_draws
    draws = mt19937(3).random_raw(gen + 1003)
    assert int(core.step_rand_int[0]) == int(draws[-1]) % 1_000_000


def test_scale_blend_matches_qtblit():
    rs = np.random.RandomState(0)
    sprite = qtblit.premultiplied_sprite("key_1")
    for _ in range(200):
        rect = tuple(float(np.float32(v)) for v in (rs.uniform(-8, 60), rs.uniform(-8, 60), rs.uniform(1, 12),
                                                     rs.uniform(1, 12)))
        base = rs.randint(0, 256, size=(64, 64, 3)).astype(np.uint8)
        want, got = base.copy(), base.copy()
        qtblit.scale_blit(want, sprite, rect)
        heist_blit.scale_blend(got, sprite.astype(np.int64), *rect)
        np.testing.assert_array_equal(got, want)


def test_render_views():
    core = HeistCore(2, "hard", use_monochrome_assets=True)
    core.reset(np.array([0, 1]), np.array([5, 6]))
    view = core.render(1, 512)
    assert view.shape == (512, 512, 3) and view.dtype == np.uint8
    row, col = core.agent_pixel(1, 512)
    r64, c64 = core.agent_pixel(1, 64)
    assert abs(row - 8 * r64) < 1e-3 and abs(col - 8 * c64) < 1e-3
    np.testing.assert_array_equal(view[int(row), int(col)], qtblit.color_for_type(0))  # the agent's colour
    np.testing.assert_array_equal(core.observe()[1][int(r64), int(c64)], qtblit.color_for_type(0))


@pytest.mark.skipif(sys.platform == "win32", reason="subprocess env handling")
def test_pure_python_fallback_matches_compiled():
    """With numba disabled the kernels run as plain Python and must give the same trajectory."""
    code = (
        "import hashlib, numpy as np\n"
        "from lerobot_blindfold.procgen.heist import HeistCore\n"
        "c = HeistCore(2, 'easy'); c.reset(np.arange(2), np.array([11, 12]))\n"
        "h = hashlib.sha256(); rs = np.random.RandomState(1)\n"
        "for t in range(60):\n"
        "    c.step(rs.randint(0, 9, size=2))\n"
        "    h.update(c.observe().tobytes()); h.update(c.agent_state().tobytes())\n"
        "print(h.hexdigest())\n"
    )
    env = dict(os.environ)
    compiled = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    env["NUMBA_DISABLE_JIT"] = "1"
    plain = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert compiled.stdout.strip() == plain.stdout.strip() != ""


def test_move_gem_edits_one_env_and_leaves_the_original_level_intact() -> None:
    core = HeistCore(2)
    core.reset(np.arange(2), np.array([7, 7]))
    before = core.observe().copy()
    gx, gy = core.goal_cell(0)
    walls = core.walls(0)
    new = next((x, y) for y in range(walls.shape[0]) for x in range(walls.shape[1])
               if not walls[y, x] and abs(x - gx) + abs(y - gy) > 3 and (x, y) != core.agent_cell(0)
               and (x, y) not in {c for _, c, _ in core.keys(0) + core.doors(0)})
    core.move_gem(0, new)
    assert core.goal_cell(0) == new and core.goal_cell(1) == (gx, gy)
    after = core.observe()
    assert not np.array_equal(after[0], before[0]) and np.array_equal(after[1], before[1])
    core.reset(np.array([0]), np.array([7]))  # the original level again: its cached picture is untouched
    assert core.goal_cell(0) == (gx, gy) and np.array_equal(core.observe()[0], before[0])
