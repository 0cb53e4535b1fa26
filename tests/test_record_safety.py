"""Nothing recorded is lost or mixed: one writer per dataset, resumes that check every setting and every file,
bad settings refused before anything is written, creation that survives a kill."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from lerobot_blindfold.blindfolds.config import LocalViewConfig, NoBlindfoldConfig, NoiseConfig
from lerobot_blindfold.envs.procgen_configs import BlindfoldMazeEnv
from lerobot_blindfold.experts.config import InformedExpertConfig
from lerobot_blindfold.record.journal import DatasetBusyError, DatasetLock
from lerobot_blindfold.record.recorder import RecordConfig, RecordDatasetConfig, Recorder

REPO = "local/test_safety"


def cfg(root: Path, env: BlindfoldMazeEnv | None = None, blindfold=None, **kw) -> RecordConfig:
    return RecordConfig(
        env=env or BlindfoldMazeEnv(train_levels="0:3"), expert=InformedExpertConfig(),
        blindfold=blindfold or NoBlindfoldConfig(),
        dataset=RecordDatasetConfig(repo_id=REPO, root=str(root), episodes_per_level=kw.pop("repeats", 1)),
        progress=False, **kw,
    )


def record_cli(root: Path, *extra: str) -> subprocess.CompletedProcess:
    args = [sys.executable, "-m", "lerobot_blindfold.record.recorder", "--env.type=blindfold_maze",
            "--env.train_levels=0:3", "--expert.type=informed", f"--dataset.repo_id={REPO}",
            f"--dataset.root={root}", "--progress=false", *extra]
    return subprocess.run(args, env={**os.environ, "HF_HUB_OFFLINE": "1"}, capture_output=True, text=True,
                          timeout=300)


def last_line(proc: subprocess.CompletedProcess) -> str:
    return proc.stderr.strip().splitlines()[-1]


def test_a_second_writer_is_refused_with_the_holders_pid(tmp_path) -> None:
    root = tmp_path / "ds"
    Recorder(cfg(root)).run()
    with DatasetLock(root):  # this process is the writer; a real second process tries to resume
        proc = record_cli(root, "--resume=true", "--dataset.episodes_per_level=2")
    assert proc.returncode != 0
    assert last_line(proc).startswith(f"error: {root} is being written by another recorder (pid {os.getpid()}")
    assert json.loads((root / "meta" / "info.json").read_text())["total_episodes"] == 3  # untouched
    with DatasetLock(root), pytest.raises(DatasetBusyError):
        Recorder(cfg(root, resume=True, repeats=2)).run()
    summary = Recorder(cfg(root, resume=True, repeats=2)).run()  # the lock is free again (the OS released it)
    assert summary["episodes"] == 6


@pytest.mark.parametrize(("change", "field"), [
    ({"env": BlindfoldMazeEnv(train_levels="0:3", use_monochrome_assets=True)}, "env.use_monochrome_assets"),
    ({"env": BlindfoldMazeEnv(train_levels="0:3", fps=30)}, "env.fps"),
    ({"max_steps": 3}, "max_steps"),
    ({"seed": 5}, "seed"),
    ({"keep_failed": False}, "keep_failed"),
    ({"blindfold": LocalViewConfig(radius=0.2)}, "blindfold.radius"),
])
def test_a_resume_with_a_changed_setting_names_the_field(tmp_path, change, field) -> None:
    root = tmp_path / "ds"
    Recorder(cfg(root)).run()
    before = (root / "meta" / "info.json").read_text()
    with pytest.raises(ValueError, match=rf"cannot resume .*: {field} is .* here but .* in the dataset"):
        Recorder(cfg(root, resume=True, repeats=2, **change)).run()
    assert (root / "meta" / "info.json").read_text() == before


def test_a_resume_over_a_torn_data_file_is_refused(tmp_path) -> None:
    root = tmp_path / "ds"
    Recorder(cfg(root)).run()
    data = sorted((root / "data").rglob("*.parquet"))[0]
    data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])  # truncate -s 50%
    with pytest.raises(ValueError, match=r"cannot resume .*data/.*\.parquet is unreadable"):
        Recorder(cfg(root, resume=True, repeats=2)).run()


def test_a_resume_whose_episode_rows_disagree_with_info_is_refused(tmp_path) -> None:
    root = tmp_path / "ds"
    Recorder(cfg(root)).run()
    meta_path = root / "meta" / "blindfold.json"
    meta = json.loads(meta_path.read_text())
    meta["episodes"].pop()
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="blindfold.json lists 2 episodes but meta/info.json says total_episodes=3"):
        Recorder(cfg(root, resume=True)).run()


@pytest.mark.parametrize(("flag", "message"), [
    ("--blindfold.radius=-1", "--blindfold.radius=-1.0 must be > 0"),
    ("--blindfold.radius=0", "--blindfold.radius=0.0 must be > 0"),
])
def test_bad_blindfold_settings_fail_before_anything_is_written(tmp_path, flag, message) -> None:
    root = tmp_path / "ds"
    proc = record_cli(root, "--blindfold.type=local_view", flag)
    assert proc.returncode != 0 and last_line(proc) == f"error: {message} (a fraction of the frame width), or " \
        "left out for the game's default"
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # not even the root


def test_settings_invalid_for_the_game_fail_before_anything_is_written(tmp_path) -> None:
    root = tmp_path / "ds"
    proc = record_cli(root, "--blindfold.type=hole_mask")
    assert proc.returncode != 0
    assert last_line(proc) == "error: hole_mask is for the peg insertion env, not 'maze'; use local_view or noise"
    assert not root.exists()
    with pytest.raises(ValueError, match="max_noise=300 must be in"):
        NoiseConfig(max_noise=300)
    proc = record_cli(root, "--dataset.episodes_per_level=0")
    assert last_line(proc) == "error: --dataset.episodes_per_level=0 must be >= 1"


def test_a_creation_killed_half_way_is_redone(tmp_path) -> None:
    root = tmp_path / "ds"
    staging = tmp_path / ".ds.creating"  # what a SIGKILL between LeRobotDataset.create and blindfold.json leaves
    (staging / "meta").mkdir(parents=True)
    (staging / "meta" / "info.json").write_text("{}")
    assert Recorder(cfg(root)).run()["episodes"] == 3
    assert not staging.exists() and (root / "meta" / "blindfold.json").exists()


def test_radius_zero_is_not_silently_the_default() -> None:
    with pytest.raises(ValueError, match="radius=0"):
        LocalViewConfig(radius=0)
    assert LocalViewConfig(radius=0.3).steps("maze")[0].radius == 0.3
    assert LocalViewConfig().steps("maze")[0].radius == 1 / 8
