"""LeRobot's own ``lerobot-record`` with our plugins: the dataset holds the raw frames, the operator saw masks.

Both tests replay the recorded actions in a fresh maze (the sim robot is deterministic: episode k plays
level k) to get the raw frame and the agent position of every tick, then check the dataset frame equals
the raw frame while what the operator was shown equals its blindfolded version.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lerobot_blindfold.blindfolds.masks import local_view
from lerobot_blindfold.procgen.gym_env import MazeEnv

RADIUS = 1 / 8  # local_view's maze default


def _replay(actions: np.ndarray) -> tuple[list[np.ndarray], list[tuple[float, float]]]:
    """Raw frames and agent centres the sim robot had before each recorded action."""
    env = MazeEnv(num_levels=200, start_level=0, seed_to_level="index", render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    frames, centers = [], []
    for a in actions.astype(int).tolist():
        frames.append(obs["pixels"])
        row, col = env.agent_pixel(64)
        centers.append((row / 64, col / 64))
        if a == 4:
            continue  # the sim robot does not step the no-op
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            obs, _ = env.reset()
    return frames, centers


def _load(root: Path, repo_id: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(repo_id, root=root)
    items = [ds[i] for i in range(ds.num_frames)]
    frames = np.stack([np.round(it["observation.images.pixels"].numpy().transpose(1, 2, 0) * 255) for it in items])
    actions = np.array([float(it["action"]) for it in items])
    episodes = np.array([int(it["episode_index"]) for it in items])
    return frames.astype(np.uint8), actions, episodes


def _check_raw(frames: np.ndarray, actions: np.ndarray) -> list[tuple[float, float]]:
    raw, centers = _replay(actions)
    assert set(actions.tolist()) <= {1.0, 3.0, 5.0, 7.0}
    for t, (got, want, center) in enumerate(zip(frames, raw, centers, strict=True)):
        assert np.array_equal(got, want), f"frame {t} is not the env's raw frame"
        assert not np.array_equal(got, local_view(got, center, RADIUS)), f"frame {t} looks masked"
    return centers


def test_record_in_process_masks_the_display_not_the_data(tmp_path, monkeypatch) -> None:
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    import lerobot.scripts.lerobot_record as lerobot_record
    from lerobot.configs.dataset import DatasetRecordConfig

    import lerobot_robot_blindfold  # noqa: F401  (record() from Python does no plugin discovery)
    import lerobot_teleoperator_blindfold  # noqa: F401
    from lerobot_blindfold.blindfolds.config import LocalViewConfig
    from lerobot_blindfold.robots.config_blindfolded import BlindfoldedRobotConfig
    from lerobot_blindfold.robots.config_sim import BlindfoldSimMazeRobotConfig
    from lerobot_blindfold.teleop.config_scripted import BlindfoldScriptedTeleopConfig
    from lerobot_blindfold.teleop.link import LINK

    shown: list[dict] = []
    monkeypatch.setattr(lerobot_record, "init_visualization", lambda *a, **k: None)  # no Rerun viewer here
    monkeypatch.setattr(lerobot_record, "shutdown_visualization", lambda *a, **k: None)
    monkeypatch.setattr(lerobot_record, "log_visualization_data",
                        lambda mode, observation=None, action=None, compress_images=False: shown.append(observation))
    cfg = lerobot_record.RecordConfig(
        robot=BlindfoldedRobotConfig(inner=BlindfoldSimMazeRobotConfig(calibration_dir=tmp_path),
                                     blindfold=LocalViewConfig(), window=True, calibration_dir=tmp_path),
        teleop=BlindfoldScriptedTeleopConfig(expert="blindfolded", calibration_dir=tmp_path),
        dataset=DatasetRecordConfig(repo_id="local/inproc", root=str(tmp_path / "ds"), single_task="cheese",
                                    fps=10, num_episodes=2, episode_time_s=1.2, reset_time_s=0, video=False,
                                    push_to_hub=False, no_stamp=True),
        display_data=True, play_sounds=False,
    )
    try:
        lerobot_record.record(cfg)
    finally:
        LINK.clear()
    frames, actions, episodes = _load(tmp_path / "ds", "local/inproc")
    assert set(episodes.tolist()) == {0, 1} and len(frames) == len(shown) >= 4
    centers = _check_raw(frames, actions)
    for t, (obs, raw, center) in enumerate(zip(shown, frames, centers, strict=True)):
        assert np.array_equal(obs["pixels"], local_view(raw, center, RADIUS)), f"display frame {t} is not masked"


@pytest.mark.slow
def test_lerobot_record_cli(tmp_path) -> None:
    """The real ``lerobot-record`` command, offline, discovering our plugins by distribution name."""
    env = dict(os.environ)
    env.update({
        "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1", "HF_HOME": str(tmp_path / "hf"),
        "HF_LEROBOT_HOME": str(tmp_path / "hf" / "lerobot"), "TMPDIR": str(tmp_path),
        "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy",
    })
    root, dump = tmp_path / "ds", tmp_path / "view.npz"
    cmd = [
        str(Path(sys.executable).with_name("lerobot-record")),
        "--robot.type=blindfolded", "--robot.inner.type=blindfold_sim_maze", "--robot.blindfold.type=local_view",
        f"--robot.dump_view={dump}",
        "--teleop.type=blindfold_scripted", "--teleop.expert=blindfolded",
        "--dataset.repo_id=local/cli_rec", f"--dataset.root={root}", "--dataset.single_task=find the cheese",
        "--dataset.push_to_hub=false", "--dataset.no_stamp=true", "--dataset.video=false",
        "--play_sounds=false", "--display_data=false",
        "--dataset.num_episodes=2", "--dataset.episode_time_s=2", "--dataset.reset_time_s=0", "--dataset.fps=10",
    ]
    proc = subprocess.run(cmd, env=env, stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    frames, actions, episodes = _load(root, "local/cli_rec")
    assert set(episodes.tolist()) == {0, 1}
    centers = _check_raw(frames, actions)
    view = np.load(dump)
    assert int(view["views_shown"]) == len(frames)  # one operator view per recorded tick
    assert np.array_equal(view["raw.pixels"], frames[-1])  # the last tick's raw frame is the last recorded one
    assert np.array_equal(view["masked.pixels"], local_view(frames[-1], centers[-1], RADIUS))
    assert np.array_equal(view["agent_center"], centers[-1])
    assert view["masked.render"].shape == (512, 512, 3) and view["masked.render"][0, 0].tolist() == [0, 0, 0]
