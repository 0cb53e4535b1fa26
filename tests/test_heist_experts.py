"""Scripted heist experts: they solve levels, and the blindfolded one only uses what the blindfold shows."""

from __future__ import annotations


import numpy as np
import pytest

from lerobot_blindfold.envs.procgen_configs import BlindfoldHeistEnv
from lerobot_blindfold.experts.config import BlindfoldedExpertConfig, InformedExpertConfig
from lerobot_blindfold.experts.heist import (
    LOCK, OPEN, UNKNOWN, WALL, BlindfoldedHeistExpert, InformedHeistExpert, Steering, bfs_cells,
)
from lerobot_blindfold.experts.heist_perception import HeistPerception
from lerobot_blindfold.procgen.gym_env import REDUCED_ACTIONS, HeistEnv
from lerobot_blindfold.procgen.heist_physics import EX, EY
from lerobot_blindfold.record.procgen_source import ProcgenSource

SOURCE = ProcgenSource(BlindfoldHeistEnv())
BLINDFOLD = BlindfoldHeistEnv.facts.blindfold.pipeline("heist")  # radius 1/6 of the frame, as the authors' GUI
VIEW_CELLS = 64 / 6 / (64 / 9)  # that radius in easy cells (1.5)


def view_of(env: HeistEnv, obs: dict) -> dict:
    return BLINDFOLD(SOURCE.view(env, obs, False))


def run(env: HeistEnv, expert, level: int, seed: int = 0, limit: int = 1000, check=None) -> tuple[bool, list[int]]:
    obs, _ = env.reset(options={"level_seed": level})
    expert.reset(seed)
    actions = []
    for _ in range(limit):
        a = expert.act(view_of(env, obs), env if expert.privileged else None)
        if check is not None:
            check(env, expert)
        actions.append(a)
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            return term, actions
    return False, actions


def test_informed_expert_solves_levels_with_heist_moves() -> None:
    env, expert = HeistEnv(), InformedHeistExpert()
    results = [run(env, expert, level) for level in range(40)]
    assert np.mean([ok for ok, _ in results]) >= 0.95
    moves = set(REDUCED_ACTIONS["heist"])
    assert all(set(actions) <= moves for _, actions in results)  # never "no input": the paper's 8 moves
    # Keys were collected in order: the episode could not have ended otherwise, and all keys are gone.
    assert not any(present for _, _, present in env.core.keys(0))


def test_blindfolded_expert_solves_levels_and_explores_more() -> None:
    env = HeistEnv()
    blind, informed = BlindfoldedHeistExpert(), InformedHeistExpert()
    levels = range(100, 130)
    results = [run(env, blind, level, seed=level) for level in levels]
    informed_steps = [len(run(env, informed, level)[1]) for level in levels]
    assert np.mean([ok for ok, _ in results]) >= 0.9
    assert all(set(actions) <= set(REDUCED_ACTIONS["heist"]) for _, actions in results)
    assert np.mean([len(a) for _, a in results]) > 1.3 * np.mean(informed_steps)


@pytest.mark.parametrize("options", [{"use_monochrome_assets": True}, {"use_backgrounds": False}])
def test_blindfolded_expert_reads_other_asset_styles(options: dict) -> None:
    env, expert = HeistEnv(**options), BlindfoldedHeistExpert(**options)
    assert all(run(env, expert, level, seed=level)[0] for level in range(8))


def test_blindfolded_expert_never_gets_the_env() -> None:
    assert not BlindfoldedHeistExpert.privileged and InformedHeistExpert.privileged
    with pytest.raises(ValueError, match="needs the env"):
        InformedHeistExpert().act({}, None)
    with pytest.raises(ValueError, match="distribution_mode"):
        BlindfoldedHeistExpert(distribution_mode="extreme")


def test_registry_builds_heist_experts_with_the_env_options() -> None:
    opts = {"distribution_mode": "hard", "use_backgrounds": False, "num_levels": 5}
    blind = BlindfoldedExpertConfig().build("heist", opts)
    assert isinstance(blind, BlindfoldedHeistExpert) and blind.w == 13
    assert isinstance(InformedExpertConfig().build("heist", opts), InformedHeistExpert)


def _truth(env: HeistEnv, x: int, y: int) -> object:
    if env.core.walls(0)[y, x]:
        return "wall"
    locked = {cell: theme for theme, cell, present in env.core.doors(0) if present}
    return ("lock", locked[(x, y)]) if (x, y) in locked else "open"


def test_perception_reads_the_whole_frame_exactly() -> None:
    env, perception = HeistEnv(), HeistPerception()
    for level in range(25):
        obs, _ = env.reset(options={"level_seed": level})
        sight = perception.look(obs["pixels"], np.array(env.agent_pixel(64)) / 64, None)
        assert len(sight.cells) == 81
        for (x, y), kind in sight.cells.items():
            assert kind == _truth(env, x, y), (level, x, y)
        assert sight.keys == {theme: cell for theme, cell, _ in env.core.keys(0)}
        assert sight.gem == env.goal_cell()
        assert sight.agent == pytest.approx((float(env.core.agent_x[0]), float(env.core.agent_y[0])), abs=1e-5)


def test_perception_reads_held_keys_off_the_key_display() -> None:
    """The display at the top right shows held keys; when it is in view, the perception reads them."""
    env, informed, perception = HeistEnv(), InformedHeistExpert(), HeistPerception()
    checked = 0
    for level in range(10):
        obs, _ = env.reset(options={"level_seed": level})
        for _ in range(200):
            held = {k for k, h in enumerate(env.core.has_keys(0)) if h}
            centre = np.array(env.agent_pixel(64)) / 64
            sight = perception.look(obs["pixels"], centre, None)
            if centre[0] > 0.25 or centre[1] < 0.6:  # the agent does not hide the display
                assert sight.ring == held
                checked += bool(held)
            obs, _, term, _, _ = env.step(informed.act({}, env))
            if term:
                break
    assert checked > 50


def test_blindfolded_memory_is_always_right() -> None:
    """Along its own trajectories, whatever the expert believes about cells, items and held keys is true."""
    code = {"wall": WALL, "open": OPEN}

    def check(env: HeistEnv, expert: BlindfoldedHeistExpert) -> None:
        held = {k for k, h in enumerate(env.core.has_keys(0)) if h}
        assert expert.held <= held
        for y, x in zip(*np.nonzero(expert.map != UNKNOWN), strict=True):
            truth = _truth(env, int(x), int(y))
            if expert.map[y, x] == LOCK and truth == "open":
                assert int(expert.lock_theme[y, x]) in held  # opened since it was last seen
            elif isinstance(truth, tuple):
                assert expert.map[y, x] == LOCK and expert.lock_theme[y, x] == truth[1]
            else:
                assert expert.map[y, x] == code[truth]
        lying = {theme: cell for theme, cell, present in env.core.keys(0)}
        assert all(lying[theme] == cell for theme, cell in expert.keys.items())
        assert expert.gem in (None, env.goal_cell())

    env, expert = HeistEnv(), BlindfoldedHeistExpert()
    for level in range(10):
        ok, _ = run(env, expert, level, seed=level, check=check)
        assert ok and expert.held == set(range(len(env.core.keys(0))))


def _route_cells(env: HeistEnv) -> int:
    """Cells on the shortest route start -> key 0 -> key 1 ... -> gem (door k opens once key k is held)."""
    core = env.core
    walls, w = core.walls(0), core.walls(0).shape[0]
    doors = {cell: theme for theme, cell, _ in core.doors(0)}
    stops = [cell for _, cell, _ in core.keys(0)] + [core.goal_cell(0)]
    here, total = core.agent_cell(0), 0
    for k, stop in enumerate(stops):
        path = bfs_cells(here, {stop}, lambda c, k=k: 0 <= min(c) and max(c) < w and not walls[c[1], c[0]]
                         and doors.get(c, -1) < k)
        total += len(path) - 1
        here = stop
    return total


def test_steering_follows_the_route_without_overshooting_or_dithering() -> None:
    """Heist's top speed is 0.61 cells/step (1.6 steps a cell): corners cost little and nothing oscillates."""
    env, expert = HeistEnv(), InformedHeistExpert()
    for level in range(40):
        env.reset(options={"level_seed": level})
        cells = _route_cells(env)
        ok, actions = run(env, expert, level)
        assert ok and len(actions) <= 2.2 * cells + 2, (level, len(actions), cells)
    assert Steering.waypoint([(0, 0), (1, 0), (2, 0), (2, 1), (2, 2)]) == (2, 0)
    assert Steering.waypoint([(3, 3)]) == (3, 3)


def _far_cells(env: HeistEnv, far_from: list[tuple[float, float]], dist: float) -> list[tuple[int, int]]:
    walls = env.core.walls(0)
    taken = {cell for _, cell, _ in env.core.keys(0)} | {cell for _, cell, _ in env.core.doors(0)}
    return [
        (x, y) for y in range(walls.shape[0]) for x in range(walls.shape[1])
        if not walls[y, x] and (x, y) not in taken
        and all(np.hypot(x + 0.5 - p[0], y + 0.5 - p[1]) > dist for p in far_from)
    ]


def _near(env: HeistEnv, cells: list[tuple[int, int]]) -> bool:
    """Whether any part of these cells may be inside the lit disc (radius + half a cell's diagonal)."""
    ax, ay = float(env.core.agent_x[0]), float(env.core.agent_y[0])
    return any(np.hypot(x + 0.5 - ax, y + 0.5 - ay) <= VIEW_CELLS + 0.75 for x, y in cells)


def test_levels_differing_outside_the_view_give_the_same_actions_until_seen() -> None:
    """Move the gem to another far cell: the blindfolded expert acts identically until either gem cell may
    be in its view, and the two runs part ways later; the informed expert reacts before it could see."""
    diverged, informed_early = 0, 0
    for level in range(40):
        a, b = HeistEnv(), HeistEnv()
        obs_a, _ = a.reset(options={"level_seed": level})
        obs_b, _ = b.reset(options={"level_seed": level})
        start = (float(b.core.agent_x[0]), float(b.core.agent_y[0]))
        old = b.goal_cell()
        candidates = _far_cells(b, [start, (old[0] + 0.5, old[1] + 0.5)], 4.0)
        if np.hypot(old[0] + 0.5 - start[0], old[1] + 0.5 - start[1]) <= 4.0 or not candidates:
            continue
        new = candidates[len(candidates) // 2]
        b.core.move_gem(0, new)
        obs_b = {"pixels": b.core.observe()[0]}
        changed = [old, new]
        ea, eb = BlindfoldedHeistExpert(), BlindfoldedHeistExpert()
        ea.reset(level)
        eb.reset(level)
        ended = False
        for _ in range(1000):
            if _near(a, changed) or _near(b, changed):
                break  # the difference may be in view now
            va, vb = view_of(a, obs_a), view_of(b, obs_b)
            np.testing.assert_array_equal(va["pixels"], vb["pixels"])  # identical views ...
            act_a, act_b = ea.act(va), eb.act(vb)
            assert act_a == act_b  # ... give identical actions
            obs_a, _, ta, _, _ = a.step(act_a)
            obs_b, _, tb, _, _ = b.step(act_b)
            assert a.agent_cell() == b.agent_cell()
            if ta or tb:
                ended = True
                break
        if not ended:  # from here the gems differ in view: the runs should part ways somewhere
            tails = []
            for env, expert, obs in ((a, ea, obs_a), (b, eb, obs_b)):
                acts = []
                for _ in range(400):
                    act = expert.act(view_of(env, obs))
                    acts.append(act)
                    obs, _, term, trunc, _ = env.step(act)
                    if term or trunc:
                        break
                tails.append(acts)
            diverged += tails[0] != tails[1]
        # The informed expert on the same pair: do its actions differ while neither gem cell is in view?
        a.reset(options={"level_seed": level})
        b.reset(options={"level_seed": level})
        b.core.move_gem(0, new)
        ia, ib = InformedHeistExpert(), InformedHeistExpert()
        for _ in range(1000):
            if _near(a, changed) or _near(b, changed):
                break
            act_a, act_b = ia.act({}, a), ib.act({}, b)
            if act_a != act_b:
                informed_early += 1
                break
            _, _, ta, _, _ = a.step(act_a)
            _, _, tb, _, _ = b.step(act_b)
            if ta or tb:
                break
    assert diverged > 0 and informed_early > 0


def test_perception_reads_only_the_pixels_a_blindfold_says_it_lit() -> None:
    """``view_lit``: all lit reads as the whole frame; with the right half dark, fewer cells are read, each
    right, and the gem is read only where it lies in the lit half."""
    env, perception = HeistEnv(), HeistPerception()
    for level in range(10):
        obs, _ = env.reset(options={"level_seed": level})
        centre = np.array(env.agent_pixel(64)) / 64
        whole = perception.look(obs["pixels"], centre, None)
        every = perception.look(obs["pixels"], centre, None, (), np.ones((64, 64), bool))
        assert every.cells == whole.cells and every.gem == whole.gem and every.keys == whole.keys
        lit = np.zeros((64, 64), bool)
        lit[:, :32] = True
        half = perception.look(obs["pixels"], centre, None, (), lit)
        assert len(half.cells) < len(whole.cells)
        for (x, y), kind in half.cells.items():
            assert kind == _truth(env, x, y), (level, x, y)
        assert half.gem in (None, env.goal_cell())
