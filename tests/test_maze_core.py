"""Fast unit tests of the NumPy maze core (``procgen.maze``) and its Qt-exact primitives (``procgen.qtblit``).

The golden values come from real Procgen 0.10.7 (spec sections 2.3, 4.1 and 6); the oracle-trace parity
tests live in ``test_procgen_parity.py``.
"""

from __future__ import annotations

import hashlib
from collections import deque

import numpy as np
import pytest

from lerobot_blindfold.procgen import assets, qtblit
from lerobot_blindfold.procgen.maze import GOAL, MazeCore, generate_level
from lerobot_blindfold.procgen.mazegen import SPACE, WALL
from lerobot_blindfold.procgen.rng import seed_streams

needs_assets = pytest.mark.skipif(
    not all((assets.assets_dir() / rel).is_file() for rel in assets.FILES.values()),
    reason="Procgen assets not fetched (run lerobot-blindfold-fetch-assets)",
)

LEFT, DOWN, NOOP, UP, RIGHT = 1, 3, 4, 5, 7

# seed, mode, maze_dim, margin, background, bg_pct_x, goal (x, y), RNG draws, open squares (spec 2.3)
GOLDEN_LEVELS = [
    (0, "easy", 3, 6, 0, 0.548814, (6, 7), 8, 7),
    (1, "easy", 11, 2, 5, 0.417022, (8, 11), 64, 71),
    (2, "easy", 11, 2, 6, 0.435995, (5, 2), 64, 71),
    (0, "hard", 13, 6, 0, 0.548814, (6, 11), 88, 97),
    (1, "hard", 3, 11, 5, 0.417022, (13, 12), 8, 7),
]


@pytest.mark.parametrize(
    ("seed", "mode", "dim", "margin", "bg", "pct", "goal", "draws", "opened"), GOLDEN_LEVELS
)
def test_golden_levels(seed, mode, dim, margin, bg, pct, goal, draws, opened) -> None:
    level = generate_level(seed, mode)
    assert (level.maze_dim, level.margin, level.background_index) == (dim, margin, bg)
    assert level.bg_pct_x == pytest.approx(pct, abs=1e-6)
    assert level.goal == goal and level.grid[goal[1], goal[0]] == GOAL
    assert level.rng_draws == draws
    assert int((level.grid != WALL).sum()) == opened


def _reachable(open_mask: np.ndarray, start: tuple[int, int]) -> int:
    seen = {start}
    todo = deque([start])
    while todo:
        x, y = todo.popleft()
        for nx, ny in ((x - 1, y), (x + 1, y), (x, y - 1), (x, y + 1)):
            if 0 <= ny < open_mask.shape[0] and 0 <= nx < open_mask.shape[1] and open_mask[ny, nx]:
                if (nx, ny) not in seen:
                    seen.add((nx, ny))
                    todo.append((nx, ny))
    return len(seen)


@pytest.mark.parametrize("mode", ["easy", "hard"])
def test_levels_are_centred_perfect_mazes(mode: str) -> None:
    dims = set()
    for seed in range(60):
        level = generate_level(seed * 7919 + 3, mode)
        d, m, k = level.maze_dim, level.margin, (level.maze_dim - 1) // 2
        dims.add(d)
        open_mask = level.grid != WALL
        assert int(open_mask.sum()) == 2 * (k + 1) ** 2 - 1
        assert not open_mask[:m].any() and not open_mask[m + d :].any()  # outside the maze: all wall
        assert not open_mask[:, :m].any() and not open_mask[:, m + d :].any()
        # a perfect maze is a tree: connected, with (cells - 1) corridors
        assert _reachable(open_mask, (m, m)) == open_mask.sum()
        assert level.goal != (m, m) and int((level.grid == GOAL).sum()) == 1
        assert level.rng_draws >= 3 + 2 * k * (k + 1) + 1  # prefix, maze_dim, one per wall, goal draw(s)
    assert min(dims) == 3 and all(d % 2 == 1 for d in dims) and len(dims) > 4


@needs_assets
@pytest.mark.parametrize(("mode", "digest"), [("easy", "3cd857a0cbfc9c8f"), ("hard", "db1f95079be8ebdf")])
def test_golden_trajectory_hash(mode: str, digest: str) -> None:
    """Spec 6: num=8, num_levels=200, rand_seed=77, 600 random steps; obs, reward and first hashed."""
    streams = seed_streams(77, 8, 200, 0)
    core = MazeCore(8, mode)
    core.reset(np.arange(8), np.array([s.next() for s in streams]))
    actions = np.random.RandomState(0)
    h = hashlib.sha256()
    for _ in range(600):
        reward, goal = core.step(actions.randint(0, 15, size=8))
        done = goal | (core.cur_time >= core.timeout)
        for i in np.flatnonzero(done):
            core.reset([i], [streams[i].next()])
        h.update(core.observe().tobytes())
        h.update(reward.tobytes())
        h.update(done.tobytes())
    assert h.hexdigest()[:16] == digest


@needs_assets
@pytest.mark.parametrize(("mode", "bg", "mono"), [("easy", True, False), ("hard", False, True)])
def test_batched_equals_single_cores(mode: str, bg: bool, mono: bool) -> None:
    n, rng = 5, np.random.default_rng(3)
    batch = MazeCore(n, mode, bg, mono)
    singles = [MazeCore(1, mode, bg, mono) for _ in range(n)]
    seeds = rng.integers(0, 2**31 - 1, n)
    batch.reset(np.arange(n), seeds)
    for i, core in enumerate(singles):
        core.reset([0], [seeds[i]])
    for t in range(300):
        acts = rng.choice([LEFT, DOWN, UP, RIGHT, NOOP, 0, 8, 12], size=n)
        if t % 97 == 50:  # a mid-episode reset of some envs
            ids = np.array([1, 3])
            new = rng.integers(0, 2**31 - 1, 2)
            batch.reset(ids, new)
            for i, s in zip(ids, new, strict=True):
                singles[i].reset([0], [s])
        rew, goal = batch.step(acts)
        obs = batch.observe()
        for i, core in enumerate(singles):
            r1, g1 = core.step(acts[i : i + 1])
            assert r1[0] == rew[i] and g1[0] == goal[i]
            assert np.array_equal(core.observe()[0], obs[i])
            assert core.agent_cell(0) == batch.agent_cell(i)
        np.testing.assert_array_equal(batch.cur_time, [c.cur_time[0] for c in singles])


def _path(walls: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> list[int]:
    """Actions of a shortest path (BFS) from start to goal."""
    moves = {LEFT: (-1, 0), RIGHT: (1, 0), UP: (0, 1), DOWN: (0, -1)}
    prev: dict[tuple[int, int], tuple[tuple[int, int], int]] = {}
    todo, seen = deque([start]), {start}
    while todo:
        cur = todo.popleft()
        for a, (dx, dy) in moves.items():
            nxt = (cur[0] + dx, cur[1] + dy)
            if not walls[nxt[1], nxt[0]] and nxt not in seen:
                seen.add(nxt)
                prev[nxt] = (cur, a)
                todo.append(nxt)
    out, cur = [], goal
    while cur != start:
        cur, a = prev[cur]
        out.append(a)
    return out[::-1]


@needs_assets
def test_dynamics_reward_mirror_and_eaten_cheese() -> None:
    core = MazeCore(1, "easy", use_backgrounds=False)
    core.reset([0], [1])
    level = core.level(0)
    start = core.agent_cell(0)
    assert start == (level.margin, level.margin)
    # the start cell's left and bottom neighbours are the wall ring: moves there are blocked
    for a in (LEFT, DOWN, NOOP, 9, 14):
        reward, goal = core.step(np.array([a]))
        assert core.agent_cell(0) == start and reward[0] == 0 and not goal[0]
    assert core.mirror[0] == 0
    plan = _path(core.walls(0), core.agent_cell(0), core.goal_cell(0))
    before = core.observe()
    for k, a in enumerate(plan):
        reward, goal = core.step(np.array([a]))
        assert bool(goal[0]) == (k == len(plan) - 1)
        if a in (RIGHT, LEFT):
            assert core.mirror[0] == (a == RIGHT)
    assert reward[0] == np.float32(10.0) and core.agent_cell(0) == core.goal_cell(0)
    assert core.cur_time[0] == 5 + len(plan)
    # not reset: the cheese is gone from the grid and from the picture (only the mouse is left on its tile)
    after = core.observe()[0]
    left, top, w, h = qtblit.Geometry.make(15).tile_rect(*core.goal_cell(0))
    tile = (slice(round(top), round(top + h)), slice(round(left), round(left + w)))
    def colours(name: str) -> set[tuple[int, ...]]:
        return {tuple(c) for c in qtblit.premultiplied_sprite(name)[..., :3].reshape(-1, 3)}

    cheese_only = colours("maze_goal") - colours("maze_agent") - colours("maze_wall")
    def has_cheese(frame: np.ndarray) -> bool:
        return any(tuple(c) in cheese_only for c in frame[tile].reshape(-1, 3))
    assert has_cheese(before[0]) and not has_cheese(after)
    core.reset([0], [1])
    assert core.agent_cell(0) == start and core.cur_time[0] == 0 and core.mirror[0] == 0


@needs_assets
def test_blocked_right_move_still_mirrors() -> None:
    core = MazeCore(1, "easy")
    for seed in range(50):
        core.reset([0], [seed])
        x, y = core.agent_cell(0)
        if core.walls(0)[y, x + 1]:
            core.step(np.array([RIGHT]))
            assert core.agent_cell(0) == (x, y) and core.mirror[0] == 1
            core.step(np.array([UP]))  # vertical moves keep the flag
            assert core.mirror[0] == 1
            core.step(np.array([LEFT]))
            assert core.mirror[0] == 0
            return
    pytest.fail("no level with a wall right of the start in 50 seeds")


@needs_assets
def test_render_and_agent_pixel() -> None:
    core = MazeCore(2, "hard")
    core.reset(np.arange(2), np.array([4, 9]))
    core.step(np.array([UP, RIGHT]))
    obs = core.observe()
    for i in range(2):
        big = core.render(i, 512)
        assert big.shape == (512, 512, 3) and big.dtype == np.uint8
        for frame, size in ((obs[i], 64), (big, 512)):
            r, c = core.agent_pixel(i, size)
            cell = size / core.world_dim
            x, y = core.agent_cell(i)
            assert c == pytest.approx((x + 0.5) * cell, abs=0.01)
            assert r == pytest.approx((core.world_dim - y - 0.5) * cell, abs=0.01)
        # the mouse's grey body appears in the 512 render around agent_pixel
        rows, cols = np.nonzero((big == np.array([187, 203, 204])).all(-1))
        r, c = core.agent_pixel(i, 512)
        assert rows.size and np.abs(rows - r).max() < 512 / 25 and np.abs(cols - c).max() < 512 / 25


def test_bad_input_raises_clear_errors() -> None:
    with pytest.raises(ValueError, match=r"'medium'.*easy.*hard"):
        MazeCore(2, "medium")
    with pytest.raises(ValueError, match=r"'memory'.*easy.*hard"):
        generate_level(0, "memory")
    core = MazeCore(2, "easy", use_backgrounds=False)
    core.reset(np.arange(2), np.array([0, 1]))
    for bad in (15, -1):
        with pytest.raises(ValueError, match=rf"action {bad} .*0\.\.14"):
            core.step(np.array([4, bad]))
    with pytest.raises(ValueError, match="shape"):
        core.step(np.array([4]))
    with pytest.raises(ValueError, match="env index 2"):
        core.walls(2)
    assert core.cur_time.tolist() == [0, 0]  # rejected steps change nothing


def test_geometry_matches_procgen_float32() -> None:
    # spec 4.1: unit, view_dim, x_off and the (1 + 2 eps) tile size, all float32
    table = (
        (9, 7.1111112, 9.0, 0.0, 7.3955555),
        (15, 4.2666669, 14.999999, 2.0345e-6, 4.4373336),
        (13, 4.9230771, 12.999999, 2.3475e-6, 5.12),
        (25, 2.56, 25.0, 0.0, 2.6623998),
    )
    for w, unit, view, off, tile in table:
        g = qtblit.Geometry.make(w, 64)
        assert float(g.unit) == pytest.approx(unit, rel=1e-7)
        assert float(g.view_dim) == pytest.approx(view, rel=1e-7)
        assert float(g.x_off) == pytest.approx(off, abs=2e-10) and (off == 0) == (g.x_off == 0)
        assert g.tile_rect(0, 0)[2] == pytest.approx(tile, rel=1e-6)


def test_qt_round_blend_and_monochrome_colours() -> None:
    assert [qtblit.q_round(v) for v in (-2.5, -2.4, -0.5, -2e-6, 0.49, 0.5, 3.5)] == [-2, -2, 0, 0, 0, 1, 4]
    dst = np.arange(256, dtype=np.uint8).reshape(-1, 1).repeat(3, 1)
    clear = np.zeros((256, 4), np.uint8)
    assert np.array_equal(qtblit.blend_over(dst, clear), dst)  # alpha 0 is the identity
    solid = np.full((256, 4), 255, np.uint8)
    solid[:, :3] = 7
    assert (qtblit.blend_over(dst, solid) == 7).all()
    assert qtblit.color_for_type(WALL) == (191, 127, 63)
    assert qtblit.color_for_type(0) == (127, 255, 127) and qtblit.color_for_type(2) == (127, 127, 255)
    assert qtblit.color_for_type(1, 0) == (255, 191, 191) and qtblit.color_for_type(9) == (191, 63, 191)
    assert SPACE == 100 and WALL == 51


def test_scale_blit_samples_nearest_and_clips() -> None:
    src = np.zeros((4, 4, 4), np.uint8)
    src[..., 3] = 255
    src[..., 0] = np.arange(4)[None, :] * 10  # column id in red
    src[..., 1] = np.arange(4)[:, None] * 10  # row id in green
    canvas = np.zeros((8, 8, 3), np.uint8)
    qtblit.scale_blit(canvas, src, (-2.0, 1.0, 8.0, 8.0))  # 2x upscale, hanging off the left and bottom
    assert canvas[0].sum() == 0  # row 0 untouched
    np.testing.assert_array_equal(canvas[1, :6, 0], [10, 10, 20, 20, 30, 30])
    np.testing.assert_array_equal(canvas[1:8, 0, 1], [0, 0, 10, 10, 20, 20, 30])
