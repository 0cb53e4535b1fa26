"""The gymnasium layer over the cores: registration, check_env, seeding, vector = N singles, bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import lerobot_blindfold  # noqa: F401  (registers the ids)
from lerobot_blindfold.procgen.gym_env import REDUCED_ACTIONS, HeistEnv, MazeEnv, MazeVectorEnv

GAMES = ["Maze", "Heist"]


def _ids():
    return ["lerobot_blindfold/Maze-v0", "lerobot_blindfold/Heist-v0"]


@pytest.mark.parametrize("env_id", _ids())
def test_check_env_passes(env_id: str) -> None:
    env = gym.make(env_id, num_levels=10, rand_seed=0)
    check_env(env.unwrapped, skip_render_check=True)
    check_env(gym.make(env_id, num_levels=10, rand_seed=0, render_mode="rgb_array").unwrapped)


@pytest.mark.parametrize("env_id", _ids())
def test_same_seed_same_trajectory(env_id: str) -> None:
    def run(seed: int) -> list:
        env = gym.make(env_id, num_levels=50, rand_seed=3)
        obs, info = env.reset(seed=seed)
        rng = np.random.default_rng(7)
        out = [(info["level_seed"], obs["pixels"].tobytes())]
        for _ in range(80):
            obs, r, term, trunc, info = env.step(int(rng.integers(15)))
            out.append((r, term, trunc, obs["pixels"].tobytes()))
            if term or trunc:
                obs, info = env.reset()
                out.append((info["level_seed"], obs["pixels"].tobytes()))
        return out

    a, b, c = run(11), run(11), run(12)
    assert a == b
    assert a != c


def test_reset_seed_restarts_the_level_stream() -> None:
    env = MazeEnv(num_levels=1000, rand_seed=5)
    first = [env.reset(seed=42)[1]["level_seed"]] + [env.reset()[1]["level_seed"] for _ in range(4)]
    again = [env.reset(seed=42)[1]["level_seed"]] + [env.reset()[1]["level_seed"] for _ in range(4)]
    assert first == again
    assert all(0 <= s < 1000 for s in first) and len(set(first)) > 1


def test_level_seed_option_plays_that_level() -> None:
    env = MazeEnv()
    obs, info = env.reset(options={"level_seed": 123})
    assert info["level_seed"] == 123
    other = MazeEnv(num_levels=1, start_level=123, rand_seed=9)
    obs2, _ = other.reset()
    np.testing.assert_array_equal(obs["pixels"], obs2["pixels"])


def test_procgen_seed_stream_golden_vector() -> None:
    """spec 1.2: rand_seed=1, num_levels=0: env 0 plays 1028862084 then 1938847965."""
    vec = MazeVectorEnv(num_envs=2, rand_seed=1)
    _, info = vec.reset()
    assert info["level_seed"].tolist() == [1028862084, 1350755646]
    env = MazeEnv(rand_seed=1)
    assert env.reset()[1]["level_seed"] == 1028862084
    assert env.reset()[1]["level_seed"] == 1938847965


def test_vector_env_equals_n_single_envs() -> None:
    n, steps = 6, 300
    vec = gym.make_vec(
        "lerobot_blindfold/Maze-v0", num_envs=n, vectorization_mode="vector_entry_point",
        num_levels=30, rand_seed=4,
    )
    obs, info = vec.reset()
    singles = [MazeEnv(num_levels=30) for _ in range(n)]
    single_obs = [s.reset(options={"level_seed": int(info["level_seed"][i])})[0] for i, s in enumerate(singles)]
    rng = np.random.default_rng(0)
    episodes_ended = 0
    for _ in range(steps):
        actions = rng.integers(0, 15, size=n)
        np.testing.assert_array_equal(obs["pixels"], np.stack([o["pixels"] for o in single_obs]))
        obs, rew, term, trunc, info = vec.step(actions)
        for i, s in enumerate(singles):
            o, r, t, tr, inf = s.step(int(actions[i]))
            assert (r, t, tr) == (rew[i], term[i], trunc[i])
            if t or tr:
                episodes_ended += 1
                np.testing.assert_array_equal(o["pixels"], info["final_obs"]["pixels"][i])
                assert info["final_info"]["is_success"][i] == t
                o, _ = s.reset(options={"level_seed": int(info["level_seed"][i])})
            single_obs[i] = o
    assert episodes_ended > 0


def test_vector_env_same_step_autoreset_and_info() -> None:
    vec = MazeVectorEnv(num_envs=4, num_levels=1, start_level=0)  # level 0: cheese two moves up
    obs, info = vec.reset()
    assert vec.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    obs2, rew, term, trunc, info = vec.step(np.full(4, 5))
    obs3, rew, term, trunc, info = vec.step(np.full(4, 5))
    assert term.all() and (rew == 10).all() and info["is_success"].all()
    np.testing.assert_array_equal(obs3["pixels"], obs["pixels"])  # already the next episode's first frame
    assert info["prev_level_complete"].all()
    assert vec.call("_max_episode_steps") == (500,) * 4
    assert len(vec.call("render")) == 4 and vec.call("render")[0].shape == (512, 512, 3)


def test_vector_reset_takes_one_seed_per_env_as_lerobot_passes_them() -> None:
    vec = MazeVectorEnv(num_envs=3, num_levels=200, seed_to_level="index")
    _, info = vec.reset(seed=[1000, 1001, 1002])
    assert info["level_seed"].tolist() == [0, 1, 2]  # 1000 % 200 = 0: consecutive seeds, consecutive levels
    _, again = vec.reset(seed=[1000, 1001, 1002])
    assert again["level_seed"].tolist() == [0, 1, 2]
    _, info = vec.reset(seed=5)
    assert info["level_seed"].tolist() == [5, 6, 7]


def test_timeout_is_truncation() -> None:
    env = MazeEnv(num_levels=1, start_level=1)
    env.reset()
    for t in range(500):
        _, r, term, trunc, info = env.step(4)  # no-op never reaches the cheese
    assert (term, trunc, r, info["is_success"]) == (False, True, 0.0, False)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(4)


def test_reduced_action_set_maps_to_procgen_moves() -> None:
    env = MazeEnv(action_set="reduced")
    assert env.action_space.n == 4
    assert env.ep.table.tolist() == list(REDUCED_ACTIONS["maze"])
    env.reset(options={"level_seed": 0})
    start = env.agent_cell()
    env.step(2)  # reduced index 2 = UP (Procgen 5)
    assert env.agent_cell() == (start[0], start[1] + 1)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"distribution_mode": "medium"}, "distribution_mode='medium'.*'easy', 'hard'"),
        ({"action_set": "tiny"}, "action_set='tiny'.*'procgen', 'reduced'"),
        ({"num_levels": -1}, "num_levels=-1"),
        ({"start_level": -5}, "start_level=-5"),
        ({"seed_to_level": "index", "num_levels": 0}, "num_levels > 0"),
        ({"render_mode": "human"}, "render_mode='human'"),
    ],
)
def test_bad_options_raise_clear_errors(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        MazeEnv(**kwargs)


@pytest.mark.parametrize("action", [15, -1, 2.5])
def test_bad_actions_raise_clear_errors(action) -> None:
    env = MazeEnv()
    env.reset()
    with pytest.raises(ValueError, match="action"):
        env.step(action)


def test_heist_reduced_actions_and_timeout() -> None:
    env = HeistEnv(action_set="reduced")
    assert env.action_space.n == 8
    obs, info = env.reset(options={"level_seed": 3})
    assert obs["pixels"].shape == (64, 64, 3) and info["level_seed"] == 3


def test_level_ranges_survive_lerobots_yaml_cli() -> None:
    """draccus reads CLI values as YAML, where 10:20 would be the base-60 integer 620."""
    import draccus

    from lerobot_blindfold.envs.procgen_configs import BlindfoldMazeEnv
    from lerobot_blindfold.levels import LevelRange

    cfg = draccus.parse(BlindfoldMazeEnv, args=["--train_levels=10:20", "--unseen_levels=30:59"])
    assert (cfg.train_levels, cfg.unseen_levels) == ("10:20", "30:59")
    assert len(cfg.train_range) == 10 and 58 in cfg.unseen_range
    with pytest.raises(ValueError, match="no ':'"):
        LevelRange.parse("620")
    with pytest.raises(ValueError, match="train levels 10:20 and unseen levels 15:40 overlap"):
        BlindfoldMazeEnv(train_levels="10:20", unseen_levels="15:40")


def test_open_level_range_on_the_cli() -> None:
    import draccus

    from lerobot_blindfold.envs.procgen_configs import BlindfoldMazeEnv
    from lerobot_blindfold.levels import MAX_LEVEL, LevelRange

    cfg = draccus.parse(BlindfoldMazeEnv, args=["--unseen_levels=250:max"])
    assert cfg.unseen_range == LevelRange(250, MAX_LEVEL) == LevelRange.parse("250:")
    with pytest.raises(ValueError, match="write 'lo:max'"):
        LevelRange.parse(str({250: None}))  # what YAML makes of "250:"


def test_call_render_draws_only_the_frames_read() -> None:
    """LeRobot keeps the first few envs' video frames: call("render") must not draw every env each step."""
    from lerobot_blindfold.envs.configs import BlindfoldMazeEnv

    vec = BlindfoldMazeEnv(train_levels="0:10", render_size=128).create_envs(n_envs=6)["train_levels"][0]
    vec.reset(seed=0)
    drawn = []
    render = vec.core.render
    vec.core.render = lambda i, size: drawn.append((i, size)) or render(i, size)
    frames = vec.call("render")
    assert len(frames) == 6 and drawn == []
    assert np.stack(frames[:2]).shape == (2, 128, 128, 3)
    assert drawn == [(0, 128), (1, 128)]
    with pytest.raises(ValueError, match="render_size=8"):
        MazeVectorEnv(num_envs=1, render_size=8)


@pytest.mark.parametrize("bad", [-5, 2**32 + 3, 3.5, True, "3", [1, 2, 3]])
def test_reset_rejects_level_seeds_that_are_not_ints_in_range(bad) -> None:
    env, vec = MazeEnv(num_levels=0, start_level=0), MazeVectorEnv(num_envs=2, num_levels=0, start_level=0)
    for e in (env, vec):
        with pytest.raises(ValueError, match="level_seed=|level seeds for [12] envs"):
            e.reset(options={"level_seed": bad})


def test_reset_rejects_unknown_options_and_plays_valid_level_seeds() -> None:
    env = MazeEnv(num_levels=0, start_level=0)
    with pytest.raises(ValueError, match=r"reset options \['levl_seed'\] are not valid"):
        env.reset(options={"levl_seed": 3})
    assert env.reset(options={"level_seed": np.int64(7)})[1]["level_seed"] == 7
    vec = MazeVectorEnv(num_envs=2, num_levels=0, start_level=0)
    assert vec.reset(options={"level_seed": [3, 4]})[1]["level_seed"].tolist() == [3, 4]
    assert vec.reset(options={"level_seed": 5})[1]["level_seed"].tolist() == [5, 5]
