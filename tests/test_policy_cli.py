"""End-to-end: the real `lerobot-train --policy.type=blindfolded_bc` on a recorded maze dataset, then the real
`lerobot-eval --policy.path=CHECKPOINT` on `blindfold_maze` with per-suite results. Offline, CPU, tiny sizes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

BIN = Path(sys.executable).parent
OFFLINE = ["--policy.push_to_hub=false", "--wandb.enable=false", "--policy.device=cpu"]
LEVELS = ["--env.type=blindfold_maze", "--env.train_levels=0:3", "--env.unseen_levels=1000:max"]
SUITES = ("train_levels", "unseen_levels")


def cli_env(tmp: Path) -> dict[str, str]:
    from lerobot_blindfold.procgen.assets import assets_dir

    env = dict(os.environ)
    env.update({
        "LEROBOT_BLINDFOLD_ASSETS": str(assets_dir()),  # resolved before XDG_CACHE_HOME moves below
        "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1", "WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1",
        "HF_HOME": str(tmp / "hf"), "HF_LEROBOT_HOME": str(tmp / "hf" / "lerobot"), "TMPDIR": str(tmp / "tmp"),
        "XDG_CACHE_HOME": str(tmp / "xdg"), "MUJOCO_GL": env.get("MUJOCO_GL", "egl"),
    })
    (tmp / "tmp").mkdir(exist_ok=True)
    return env


def run_cli(name: str, args: list[str], tmp: Path, timeout: int = 400) -> str:
    proc = subprocess.run([str(BIN / name), *args], cwd=tmp, env=cli_env(tmp), capture_output=True, text=True,
                          timeout=timeout)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"{name} failed ({proc.returncode}):\n{out[-4000:]}"
    return out


@pytest.fixture(scope="module")
def maze_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small maze dataset written by the project's recorder: the informed expert, 3 levels x 1 episode."""
    from lerobot_blindfold.envs.procgen_configs import BlindfoldMazeEnv
    from lerobot_blindfold.experts.config import InformedExpertConfig
    from lerobot_blindfold.record.recorder import RecordConfig, RecordDatasetConfig, Recorder

    root = tmp_path_factory.mktemp("maze") / "demos"
    cfg = RecordConfig(
        env=BlindfoldMazeEnv(train_levels="0:3"), expert=InformedExpertConfig(),
        dataset=RecordDatasetConfig(repo_id="local/maze_demos", root=str(root), episodes_per_level=1),
        keep_failed=False, progress=False,
    )
    Recorder(cfg).run()
    return root


@pytest.mark.slow
def test_lerobot_train_then_lerobot_eval_on_blindfold_maze(maze_dataset: Path, tmp_path: Path) -> None:
    info = json.loads((maze_dataset / "meta" / "info.json").read_text())
    assert info["features"]["action"]["dtype"] == "int64" and info["total_episodes"] == 3

    train_log = run_cli("lerobot-train", [
        "--dataset.repo_id=local/maze_demos", f"--dataset.root={maze_dataset}", "--policy.type=blindfolded_bc",
        *OFFLINE, "--policy.hidden_dim=32", "--policy.history=4", "--policy.impala_channels=[8,16,16]",
        "--batch_size=4", "--steps=4", "--log_freq=2", "--save_freq=4", "--num_workers=0",
        f"--output_dir={tmp_path / 'train'}",
    ], tmp_path)
    assert "nll:" in train_log and "accuracy:" in train_log  # the policy's own metrics reach lerobot's log
    ckpt = tmp_path / "train" / "checkpoints" / "last" / "pretrained_model"
    config = json.loads((ckpt / "config.json").read_text())
    assert config["type"] == "blindfolded_bc" and config["action_head"] == "categorical"
    for name in ("model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json"):
        assert (ckpt / name).is_file(), name

    # The saved GRU weights are the trained ones (from_pretrained is non-strict: a missing key would stay random).
    from safetensors.torch import load_file

    from lerobot_blindfold.policies.blindfolded_bc import BlindfoldedBCPolicy

    saved = load_file(str(ckpt / "model.safetensors"))
    loaded = BlindfoldedBCPolicy.from_pretrained(ckpt).state_dict()
    assert set(saved) == set(loaded) and any(k.startswith("model.gru.") for k in saved)
    assert all(torch.equal(saved[k], loaded[k]) for k in saved)

    run_cli("lerobot-eval", [
        f"--policy.path={ckpt}", "--policy.device=cpu", *LEVELS, "--eval.n_episodes=2", "--eval.batch_size=2",
        "--eval.use_async_envs=false", f"--output_dir={tmp_path / 'eval'}",
    ], tmp_path)
    result = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert set(SUITES) <= set(result["per_group"])
    for suite in SUITES:
        group = result["per_group"][suite]
        assert group["n_episodes"] == 2
        episodes = [t for t in result["per_task"] if t["task_group"] == suite][0]["metrics"]
        # Success is the env's own flag: it must agree with the +10 cheese reward, episode by episode.
        assert episodes["successes"] == [r >= 10.0 for r in episodes["sum_rewards"]]
        assert group["pc_success"] == pytest.approx(100.0 * sum(episodes["successes"]) / 2)


@pytest.mark.slow
def test_lerobot_train_on_peg_schema_video_cameras_and_state(tmp_path: Path) -> None:
    """Two 128x128 wrist cameras stored as video + a state vector + 6-D continuous actions: the ResNet-10 /
    Gaussian path through the real lerobot-train, then the checkpoint drives select_action on a dataset frame."""
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.datasets import LeRobotDataset
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    from synthetic_data import write_memory_dataset

    root = tmp_path / "peg"
    write_memory_dataset(root, repo_id="local/peg_like", n_episodes=2, episode_len=5, image_size=128, state_dim=7,
                         continuous_action_dim=6, use_videos=True,
                         camera_keys=("observation.images.wrist_1", "observation.images.wrist_2"))
    run_cli("lerobot-train", [
        "--dataset.repo_id=local/peg_like", f"--dataset.root={root}", "--policy.type=blindfolded_bc", *OFFLINE,
        "--policy.hidden_dim=16", "--policy.history=2", "--policy.image_embed_dim=16", "--batch_size=2",
        "--steps=2", "--log_freq=1", "--save_freq=2", "--num_workers=0", f"--output_dir={tmp_path / 'train'}",
    ], tmp_path)
    ckpt = tmp_path / "train" / "checkpoints" / "last" / "pretrained_model"
    cfg = PreTrainedConfig.from_pretrained(ckpt)
    assert (cfg.action_head, cfg.resolved_image_encoder()) == ("gaussian", "resnet10")
    cfg.pretrained_path = ckpt
    ds = LeRobotDataset("local/peg_like", root=root)
    policy = make_policy(cfg, ds_meta=ds.meta)
    pre, post = make_pre_post_processors(cfg, pretrained_path=str(ckpt))
    frame = ds[0]
    obs = {k: frame[k] for k in cfg.input_features} | {"task": frame["task"]}
    with torch.inference_mode():
        action = post(policy.select_action(pre(obs)))
    assert action.shape == (1, 6) and action.dtype == torch.float32 and torch.isfinite(action).all()
