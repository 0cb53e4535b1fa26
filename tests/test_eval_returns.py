"""Episode returns through LeRobot's evaluation loop count their own episode only (never a reward of the next one).

LeRobot 0.6.1's ``eval_policy`` sums rewards up to one step *past* each episode's end (``done_indices + 1``). With
same-step auto-reset that step is the next episode's first, so a level solved in one step was credited 20. The
suites of ``blindfold_maze`` / ``blindfold_heist`` freeze finished envs instead; these tests build one-step levels
and a policy that solves them again at once, and run them through ``eval_policy_all``.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.factory import make_env_pre_post_processors
from lerobot.policies.factory import make_pre_post_processors
from lerobot.scripts.lerobot_eval import eval_policy_all

from lerobot_blindfold.envs.configs import BlindfoldHeistEnv, BlindfoldMazeEnv
from lerobot_blindfold.policies.blindfolded_bc import BlindfoldedBCConfig, BlindfoldedBCPolicy
from lerobot_blindfold.procgen.maze import GOAL, SPACE, WALL

UP, NOOP = 5, 4  # Procgen action indices


class FixedActionPolicy(BlindfoldedBCPolicy):
    """A real PreTrainedPolicy that always plays one action (as a clone that memorised a tiny level would)."""

    action = UP

    def select_action(self, batch, **kwargs) -> torch.Tensor:
        return torch.full((batch["observation.image"].shape[0], 1), self.action, dtype=torch.int64)


def _one_step_levels(env, game: str) -> None:
    """Every level the env's first envs start (reset or auto-reset) is solved by one step of
    ``FixedActionPolicy.action``; the last env's level never is, so the rollout runs on after the others end."""
    core = env.core
    reset = core.reset
    slow = core.num_envs - 1

    def reset_one_step(env_ids, level_seeds) -> None:
        reset(env_ids, level_seeds)
        for i in np.atleast_1d(env_ids).tolist():
            if game == "maze":  # the cheese one cell above the start (none at all in the slow env)
                grid = np.where(core.walls(i), WALL, SPACE).astype(np.uint8)
                x, y = core.agent_cell(i)
                if i != slow:
                    grid[y + 1, x] = GOAL
                core.set_grid(i, grid)
            elif i != slow:  # the gem under the agent
                core.move_gem(i, core.agent_cell(i))

    core.reset = reset_one_step


def _policy(action: int) -> tuple[FixedActionPolicy, object, object, BlindfoldedBCConfig]:
    cfg = BlindfoldedBCConfig(
        device="cpu", hidden_dim=8, impala_channels=[4], action_head="categorical",
        input_features={"observation.image": PolicyFeature(FeatureType.VISUAL, (3, 64, 64))},
        output_features={"action": PolicyFeature(FeatureType.ACTION, (1,))},
    )
    policy = FixedActionPolicy(cfg)
    policy.action = action
    pre, post = make_pre_post_processors(cfg)
    return policy, pre, post, cfg


@pytest.mark.parametrize(("game", "cls", "action"), [("maze", BlindfoldMazeEnv, UP), ("heist", BlindfoldHeistEnv, NOOP)])
def test_returns_never_include_the_next_episode(game, cls, action) -> None:
    env_cfg = cls(train_levels="0:4", unseen_levels="1000:max")
    env = env_cfg.create_envs(n_envs=4)["train_levels"][0]
    _one_step_levels(env, game)
    policy, pre, post, policy_cfg = _policy(action)
    env_pre, env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=policy_cfg)
    with torch.no_grad():
        info = eval_policy_all(
            envs={"train_levels": {0: env}}, policy=policy, env_preprocessor=env_pre, env_postprocessor=env_post,
            preprocessor=pre, postprocessor=post, n_episodes=8, max_episodes_rendered=0, start_seed=0,
        )
    episodes = info["per_task"][0]["metrics"]
    assert episodes["successes"] == [True, True, True, False] * 2  # solved at the first step, but the slow env
    # keeps the rollout going: the step after each success (the next episode's, solved again) is not counted.
    assert episodes["sum_rewards"] == [10.0, 10.0, 10.0, 0.0] * 2, episodes["sum_rewards"]
    agg = info["per_group"]["train_levels"]
    assert agg["avg_sum_reward"] == pytest.approx(10 * agg["pc_success"] / 100) == pytest.approx(7.5)


def test_frozen_env_replays_its_ending_until_reset() -> None:
    env = BlindfoldMazeEnv(train_levels="0:1").create_envs(n_envs=2)["train_levels"][0]
    obs, info = env.reset(seed=[0, 0])  # level 0: the cheese one move up
    level = info["level_seed"].copy()
    end_obs, rew, term, trunc, info = env.step(np.full(2, UP))
    assert term.all() and (rew == 10).all() and info["final_info"]["is_success"].all()
    for _ in range(3):  # no auto-reset: the ending replays with reward 0
        again, rew, term, trunc, info = env.step(np.full(2, UP))
        assert (rew == 0).all() and term.all() and not trunc.any()
        assert info["final_info"]["is_success"].all() and (info["level_seed"] == level).all()
        np.testing.assert_array_equal(again["pixels"], end_obs["pixels"])
    fresh, _ = env.reset(seed=[0, 0])  # thawed: the level again from its start
    np.testing.assert_array_equal(fresh["pixels"], obs["pixels"])
    _, rew, term, _, _ = env.step(np.full(2, UP))
    assert term.all() and (rew == 10).all()
