"""``--env.type=blindfold_peg``: suites, features, validation, and ``lerobot-eval`` running a policy on it."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

if importlib.util.find_spec("gym_hil") is None:
    pytest.skip("the peg env loads the Panda from gym-hil (pip install --no-deps gym-hil)", allow_module_level=True)

from lerobot.envs.utils import env_to_policy_features, preprocess_observation  # noqa: E402

from lerobot_blindfold.envs.peg_config import BlindfoldPegEnv  # noqa: E402
from lerobot_blindfold.experts.peg import InformedPegExpert  # noqa: E402
from lerobot_blindfold.peg.shapes import SHAPES, TRAIN_SHAPES  # noqa: E402


def test_default_suites_are_the_papers_split() -> None:
    cfg = BlindfoldPegEnv()
    assert cfg.train_shape_list == TRAIN_SHAPES
    assert set(cfg.unseen_shape_list) == set(SHAPES) - set(TRAIN_SHAPES)
    assert cfg.gym_id == "lerobot_blindfold/PegInsertion-v0" and cfg.fps == 10


def test_bad_or_overlapping_shape_sets_are_refused() -> None:
    with pytest.raises(ValueError, match=r"overlap in \['star'\]"):
        BlindfoldPegEnv(train_shapes="square,star", unseen_shapes="star,plus")
    with pytest.raises(ValueError, match="blob.*circle"):
        BlindfoldPegEnv(train_shapes="square,blob")
    with pytest.raises(ValueError, match="obs_type"):
        BlindfoldPegEnv(obs_type="rgb")
    assert BlindfoldPegEnv(train_shapes=",".join(SHAPES)).unseen_shape_list == ()


def test_suites_match_the_declared_features_and_cycle_shapes() -> None:
    cfg = BlindfoldPegEnv(train_shapes="square,plus", unseen_shapes="circle", image_size=96, max_steps=30)
    suites = cfg.create_envs(n_envs=2)
    assert set(suites) == {"train_shapes", "unseen_shapes"}
    want = env_to_policy_features(cfg)
    for name, tasks in suites.items():
        vec = tasks[0]
        obs, _ = vec.reset(seed=[4, 5])
        got = preprocess_observation(obs)
        for key, feature in want.items():
            if key != "action":
                assert tuple(got[key].shape[1:]) == feature.shape, key
        assert vec.call("_max_episode_steps") == (30, 30)
        shapes = vec.call("shape")
        assert shapes == (("square", "plus") if name == "train_shapes" else ("circle", "circle"))
        vec.close()


def test_vector_env_reports_success_in_final_info() -> None:
    cfg = BlindfoldPegEnv(train_shapes="hexagon", unseen_shapes="", obs_type="agent_pos")
    vec = cfg.create_envs(n_envs=1)["train_shapes"][0]
    obs, _ = vec.reset(seed=[0])
    inner = vec.envs[0].unwrapped
    expert = InformedPegExpert()
    expert.reset(0)
    for _ in range(80):
        obs, reward, terminated, truncated, info = vec.step(expert.act({"agent_pos": obs["agent_pos"][0]}, inner)[None])
        if terminated[0]:
            break
    assert terminated[0] and reward[0] == 1.0
    assert bool(info["final_info"]["is_success"][0])
    vec.close()


def _tiny_act_checkpoint(path: Path) -> None:
    """A randomly initialised ACT for the peg features, saved with its processors (no download)."""
    import torch
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy
    from lerobot.policies.factory import make_pre_post_processors

    feats = env_to_policy_features(BlindfoldPegEnv())
    cfg = ACTConfig(
        input_features={k: v for k, v in feats.items() if k != "action"}, output_features={"action": feats["action"]},
        device="cpu", pretrained_backbone_weights=None, chunk_size=4, n_action_steps=4, dim_model=32, n_heads=2,
        dim_feedforward=64, n_encoder_layers=1, n_decoder_layers=1, n_vae_encoder_layers=1, latent_dim=4,
        push_to_hub=False,
    )
    ACTPolicy(cfg).save_pretrained(path)

    def stat(shape: tuple[int, ...], mean: float, std: float) -> dict:
        return {"mean": torch.full(shape, mean), "std": torch.full(shape, std),
                "min": torch.full(shape, -1.0), "max": torch.full(shape, 1.0)}

    stats = {"observation.state": stat((19,), 0.0, 1.0), "action": stat((6,), 0.0, 0.5),
             **{f"observation.images.{c}": stat((3, 1, 1), 0.5, 0.25) for c in ("wrist_1", "wrist_2")}}
    pre, post = make_pre_post_processors(cfg, dataset_stats=stats)
    pre.save_pretrained(path)
    post.save_pretrained(path)


@pytest.mark.slow
def test_lerobot_eval_runs_a_policy_on_blindfold_peg(tmp_path: Path) -> None:
    _tiny_act_checkpoint(tmp_path / "policy")
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl", "HF_HOME": str(tmp_path / "hf"),
           "WANDB_MODE": "disabled", "TMPDIR": str(tmp_path)}
    cmd = [
        str(Path(sys.executable).with_name("lerobot-eval")), f"--policy.path={tmp_path / 'policy'}",
        "--policy.device=cpu", "--env.type=blindfold_peg", "--env.discover_packages_path=lerobot_blindfold.envs",
        "--env.max_steps=4", "--env.train_shapes=square", "--env.unseen_shapes=circle", "--eval.n_episodes=1",
        "--eval.batch_size=1", "--eval.use_async_envs=false", f"--output_dir={tmp_path / 'eval'}",
    ]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert set(info["per_group"]) == {"train_shapes", "unseen_shapes"}
    for group in info["per_group"].values():
        assert group["n_episodes"] == 1 and group["pc_success"] == 0.0  # an untrained policy, 4 steps
    assert any(Path(p).exists() or (tmp_path / p).exists() for p in info["overall"]["video_paths"])
