"""Scripted maze experts: they solve levels, and the blindfolded one only uses what the blindfold shows."""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_blindfold.blindfolds.config import LocalViewConfig
from lerobot_blindfold.envs.procgen_configs import BlindfoldMazeEnv
from lerobot_blindfold.experts.maze import BlindfoldedMazeExpert, InformedMazeExpert, MazePerception
from lerobot_blindfold.procgen.gym_env import MazeEnv
from lerobot_blindfold.procgen.maze import GOAL, WALL
from lerobot_blindfold.procgen.mazegen import SPACE
from lerobot_blindfold.record.procgen_source import ProcgenSource

SOURCE = ProcgenSource(BlindfoldMazeEnv())


def run(env: MazeEnv, expert, blindfold, level: int, seed: int = 0, limit: int = 500) -> tuple[bool, list[int]]:
    obs, _ = env.reset(options={"level_seed": level})
    expert.reset(seed)
    actions = []
    for _ in range(limit):
        view = blindfold(SOURCE.view(env, obs, False))
        a = expert.act(view, env if expert.privileged else None)
        actions.append(a)
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            return term, actions
    return False, actions


def test_informed_expert_takes_the_shortest_path() -> None:
    env, expert = MazeEnv(), InformedMazeExpert()
    none = LocalViewConfig(radius=10.0).pipeline("maze")  # sees everything
    for level in range(30):
        ok, actions = run(env, expert, none, level)
        assert ok
        core = env.core
        walls = core.walls(0)
        # BFS distance from the start cell to the cheese equals the number of moves taken.
        start = (int(core.margin[0]), int(core.margin[0]))
        dist = {start: 0}
        frontier = [start]
        while frontier:
            nxt = []
            for x, y in frontier:
                for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                    c = (x + dx, y + dy)
                    if c not in dist and 0 <= min(c) and max(c) < 15 and not walls[c[1], c[0]]:
                        dist[c] = dist[(x, y)] + 1
                        nxt.append(c)
            frontier = nxt
        assert len(actions) == dist[core.goal_cell(0)]


def test_blindfolded_expert_solves_levels_and_explores_more() -> None:
    env = MazeEnv()
    blind, informed = BlindfoldedMazeExpert(), InformedMazeExpert()
    bf = BlindfoldMazeEnv.facts.blindfold.pipeline("maze")
    results = [run(env, blind, bf, level, seed=level) for level in range(40)]
    informed_steps = [len(run(env, informed, bf, level)[1]) for level in range(40)]
    assert all(ok for ok, _ in results)
    assert np.mean([len(a) for _, a in results]) > 1.5 * np.mean(informed_steps)


def test_blindfolded_expert_never_gets_the_env() -> None:
    assert not BlindfoldedMazeExpert.privileged and InformedMazeExpert.privileged
    with pytest.raises(ValueError, match="needs the env"):
        InformedMazeExpert().act({}, None)


def test_perception_reads_walls_and_cheese_exactly() -> None:
    env = MazeEnv()
    perception = MazePerception(15)
    for level in range(20):
        obs, _ = env.reset(options={"level_seed": level})
        seen = perception.look(obs["pixels"], np.array(env.agent_pixel(64)) / 64, None)
        walls = env.walls()
        assert seen["agent"] == env.agent_cell()
        assert seen["cheese"] == env.goal_cell()
        for (x, y), kind in seen["cells"].items():
            assert (kind == 2) == bool(walls[y, x]), (level, x, y)
        assert len(seen["cells"]) == 15 * 15


def _far_cells(core, grid: np.ndarray, radius_cells: float) -> list[tuple[int, int]]:
    ax, ay = core.agent_cell(0)
    return [
        (x, y)
        for y in range(grid.shape[0])
        for x in range(grid.shape[1])
        if grid[y, x] == SPACE and np.hypot(x - ax, y - ay) > radius_cells
    ]


def test_levels_differing_outside_the_view_give_the_same_actions_until_seen() -> None:
    """Move the cheese to another far cell: the blindfolded expert must act identically until either cheese
    cell enters its view; the informed expert reacts at once. At least one level must then diverge."""
    bf = BlindfoldMazeEnv.facts.blindfold.pipeline("maze")
    perception = MazePerception(15)
    diverged = 0
    for level in range(60):
        a, b = MazeEnv(), MazeEnv()
        a.reset(options={"level_seed": level})
        b.reset(options={"level_seed": level})
        grid = b.core.grid(0)
        gx, gy = b.goal_cell()
        candidates = _far_cells(b.core, grid, 4.0)
        if np.hypot(gx - b.agent_cell()[0], gy - b.agent_cell()[1]) <= 4.0 or not candidates:
            continue
        nx, ny = candidates[len(candidates) // 2]
        grid[gy, gx], grid[ny, nx] = SPACE, GOAL
        b.core.set_grid(0, grid)
        ea, eb = BlindfoldedMazeExpert(), BlindfoldedMazeExpert()
        ea.reset(level)
        eb.reset(level)
        obs_a, obs_b = a.core.observe()[0], b.core.observe()[0]
        for _ in range(200):
            va = bf(SOURCE.view(a, {"pixels": obs_a}, False))
            vb = bf(SOURCE.view(b, {"pixels": obs_b}, False))
            changed = [(gx, gy), (nx, ny)]
            me = perception.agent_cell(va["agent_center"])
            if any(np.hypot(c[0] - me[0], c[1] - me[1]) <= 3.0 for c in changed) or a.agent_cell() != b.agent_cell():
                break  # the difference may be in view now
            np.testing.assert_array_equal(va["pixels"], vb["pixels"])  # identical views ...
            act_a, act_b = ea.act(va), eb.act(vb)
            assert act_a == act_b  # ... give identical actions
            obs_a, _, ta, _, _ = a.step(act_a)
            obs_b, _, tb, _, _ = b.step(act_b)
            obs_a, obs_b = obs_a["pixels"], obs_b["pixels"]
            if ta or tb:
                break
        if a._done or b._done:
            continue
        # Let both go on from where they are: different cheeses should make them part ways somewhere.
        tails = []
        for env, expert, obs in ((a, ea, obs_a), (b, eb, obs_b)):
            acts = []
            for _ in range(300):
                act = expert.act(bf(SOURCE.view(env, {"pixels": obs}, False)))
                acts.append(act)
                o, _, term, trunc, _ = env.step(act)
                obs = o["pixels"]
                if term or trunc:
                    break
            tails.append(acts)
        acts_a, acts_b = tails
        diverged += acts_a != acts_b
    assert diverged > 0


def test_perception_reads_only_the_pixels_a_blindfold_says_it_lit() -> None:
    """``view_lit`` (a blindfold's mask of lit pixels): all lit reads as the whole frame; half lit, every cell
    read lies in the lit half (but the agent's own), and each is read right."""
    env, perception = MazeEnv(), MazePerception(15)
    for level in range(10):
        obs, _ = env.reset(options={"level_seed": level})
        centre = np.array(env.agent_pixel(64)) / 64
        whole = perception.look(obs["pixels"], centre, None)
        assert perception.look(obs["pixels"], centre, None, np.ones((64, 64), bool)) == whole
        lit = np.zeros((64, 64), bool)
        lit[:, :32] = True
        half = perception.look(obs["pixels"], centre, None, lit)
        walls = env.walls()
        assert 0 < len(half["cells"]) < len(whole["cells"])
        index = {xy: i for i, xy in enumerate(perception._cell_xy)}
        for (x, y), kind in half["cells"].items():
            assert (kind == 2) == bool(walls[y, x])
            if (x, y) != half["agent"]:  # every pixel it was read from is lit: columns 0-31
                i = index[(x, y)]
                assert (perception._cells_pix[i][perception._cells_ok[i]] % 64 < 32).all(), (level, x, y)
        assert half["cheese"] in (None, env.goal_cell())


def test_blindfolded_expert_explores_behind_a_mask_it_is_told_of() -> None:
    """Behind a view that lights only a 3-cell square around the agent (as ``view_lit``, no radius), the
    blindfolded expert still solves every level, and explores more than with the whole frame in sight."""
    env, blind = MazeEnv(), BlindfoldedMazeExpert()

    def square(view: dict) -> dict:
        r, c = (np.asarray(view["agent_center"]) * 64).astype(int)
        lit = np.zeros((64, 64), bool)
        lit[max(0, r - 6):r + 6, max(0, c - 6):c + 6] = True
        pixels = view["pixels"].copy()
        pixels[~lit] = 0
        return {**view, "pixels": pixels, "view_lit": lit}

    everything = LocalViewConfig(radius=10.0).pipeline("maze")
    masked = [run(env, blind, square, level, seed=level) for level in range(20)]
    seen = [run(env, blind, everything, level, seed=level) for level in range(20)]
    assert all(ok for ok, _ in masked)
    assert np.mean([len(a) for _, a in masked]) > np.mean([len(a) for _, a in seen])
