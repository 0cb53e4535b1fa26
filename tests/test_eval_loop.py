"""The experiment's evaluation loop plays LeRobot's episodes without policy compute on finished envs; baselines
play the same episodes."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.factory import make_env_pre_post_processors
from lerobot.policies.factory import make_pre_post_processors
from lerobot.scripts.lerobot_eval import eval_policy_all

from lerobot_blindfold.envs.configs import BlindfoldMazeEnv
from lerobot_blindfold.experiments.evaluate import RandomPolicy, evaluate_baseline
from lerobot_blindfold.experiments.rollout import eval_policy_compact
from lerobot_blindfold.policies.blindfolded_bc import BlindfoldedBCConfig, BlindfoldedBCPolicy

pytestmark = pytest.mark.usefixtures("one_torch_thread")
MOVES = torch.tensor([1, 3, 5, 7])


class PixelWalkPolicy(BlindfoldedBCPolicy):
    """Runs the real network (its GRU state included), then moves by a hash of the frame: a deterministic random
    walk, so some maze episodes end early and some time out, the same in any batch composition."""

    def select_action(self, batch, **kwargs) -> torch.Tensor:
        super().select_action(batch)
        frame = batch["observation.image"]
        h = (frame * 255).round().flatten(1).to(torch.int64) * torch.arange(frame[0].numel()) % 9973
        return MOVES[h.sum(dim=1) % 4].unsqueeze(-1)


def _config(**kw) -> BlindfoldedBCConfig:
    return BlindfoldedBCConfig(
        device="cpu", hidden_dim=8, impala_channels=[4], action_head="categorical", discrete_action_selection="argmax",
        input_features={"observation.image": PolicyFeature(FeatureType.VISUAL, (3, 64, 64))},
        output_features={"action": PolicyFeature(FeatureType.ACTION, (1,))}, **kw,
    )


def test_compact_loop_plays_lerobots_episodes_with_fewer_policy_frames() -> None:
    env_cfg = BlindfoldMazeEnv(train_levels="0:100")
    cfg = _config()
    torch.manual_seed(0)
    policy = PixelWalkPolicy(cfg).eval()
    pre, post = make_pre_post_processors(cfg)
    env_pre, env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=cfg)
    env = env_cfg.create_envs(n_envs=6)["train_levels"][0]
    with torch.no_grad():
        info = eval_policy_all(envs={"train_levels": {0: env}}, policy=policy, env_preprocessor=env_pre,
                               env_postprocessor=env_post, preprocessor=pre, postprocessor=post, n_episodes=11,
                               max_episodes_rendered=0, start_seed=1000)
    ref = info["per_task"][0]["metrics"]
    timings: dict[str, float] = {}
    ours = eval_policy_compact(env, policy, env_pre, env_post, pre, post, 11, 1000, timings)
    assert 0 < sum(ours["successes"]) < 11  # some episodes end early, some time out: the case that matters
    assert ours["successes"] == ref["successes"]
    assert ours["sum_rewards"] == ref["sum_rewards"]
    assert ours["pc_success"] == pytest.approx(info["per_group"]["train_levels"]["pc_success"])
    assert timings["policy_frames"] < 2 * 6 * 500  # finished envs cost no policy frames
    assert timings["policy"] > 0 and timings["env"] > 0 and timings["processors"] > 0


@pytest.mark.parametrize("memory", ["episode", "window"])
def test_keep_envs_keeps_the_remaining_envs_recurrent_state(memory) -> None:
    cfg = _config(rollout_memory=memory, history=3)
    torch.manual_seed(0)
    policy = BlindfoldedBCPolicy(cfg).eval()
    frames = [torch.randn(4, 3, 64, 64) for _ in range(4)]
    part = []
    with torch.inference_mode():
        policy.reset()
        keep = torch.tensor([True, False, True, True])
        for k, f in enumerate(frames):
            if k == 2:
                policy.keep_envs(keep)
            rows = f if k < 2 else f[keep]
            policy.select_action({"observation.image": rows})
            part.append(policy._hidden if memory == "episode" else torch.stack(tuple(policy._window), 1))
        assert policy._batch_size == 3
        with pytest.raises(ValueError, match="keep_envs"):
            policy.keep_envs(torch.tensor([True, False]))
    # The same envs' state as if nobody had been dropped.
    policy.reset()
    with torch.inference_mode():
        for f in frames:
            policy.select_action({"observation.image": f})
    whole = policy._hidden if memory == "episode" else torch.stack(tuple(policy._window), 1)
    rows = whole[:, keep] if memory == "episode" else whole[keep]
    torch.testing.assert_close(part[-1], rows, rtol=1e-4, atol=1e-5)


def test_baselines_play_the_same_levels_deterministically() -> None:
    env_cfg = BlindfoldMazeEnv(train_levels="0:100", unseen_levels="1000:max")
    a = evaluate_baseline("random-moves", env_cfg, n_episodes=4, batch_size=4, seed=1000, rng_seed=0)
    b = evaluate_baseline("random-moves", env_cfg, n_episodes=4, batch_size=4, seed=1000, rng_seed=0)
    assert a == b  # same seeds, same episodes
    assert set(a) == {"train_levels", "unseen_levels"} and a["train_levels"]["n_episodes"] == 4
    for suite in a.values():
        assert np.isclose(suite["score"], 10 * suite["success"])
    space = env_cfg.create_envs(n_envs=1)["train_levels"][0].single_action_space
    moves = RandomPolicy("random-moves", env_cfg, space, 0).select_action({"x": torch.zeros(500, 1)})
    assert set(moves.flatten().tolist()) == {1, 3, 5, 7}
    anything = RandomPolicy("random", env_cfg, space, 0).select_action({"x": torch.zeros(2000, 1)})
    assert set(anything.flatten().tolist()) == set(range(15))
    with pytest.raises(ValueError, match="baseline 'nope'"):
        RandomPolicy("nope", env_cfg, space, 0)
