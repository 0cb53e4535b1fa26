"""The package's LeRobot patches: applied by the plugins, exact, and skipped with a warning when a target moved."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest
import torch
from lerobot.datasets.dataset_reader import DatasetReader
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_blindfold import lerobot_patches
from lerobot_blindfold.blindfolds.config import LocalViewConfig
from lerobot_blindfold.envs.procgen_configs import BlindfoldMazeEnv
from lerobot_blindfold.experts.config import BlindfoldedExpertConfig
from lerobot_blindfold.lerobot_patches import FrameTable
from lerobot_blindfold.record.recorder import RecordConfig, RecordDatasetConfig, Recorder

WINDOW = {"observation.image": [k / 15 for k in range(-5, 1)], "action": [k / 15 for k in range(-5, 1)]}


@pytest.fixture(scope="module")
def maze_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("patch") / "maze"
    Recorder(RecordConfig(
        env=BlindfoldMazeEnv(train_levels="0:4"), expert=BlindfoldedExpertConfig(), blindfold=LocalViewConfig(),
        dataset=RecordDatasetConfig(repo_id="local/maze", root=str(root), episodes_per_level=1),
        keep_failed=False, progress=False,
    )).run()
    return root


def test_plugins_apply_the_patches() -> None:
    importlib.import_module("lerobot_policy_blindfolded_bc")
    assert getattr(DatasetReader.get_item, "_blindfold_frame_table", False)
    assert "frame_table" in lerobot_patches._APPLIED


def test_frame_table_items_are_bit_identical_to_lerobots(maze_root) -> None:
    lerobot_patches.apply()
    fast = LeRobotDataset("local/maze", root=maze_root, delta_timestamps=WINDOW)
    slow = LeRobotDataset("local/maze", root=maze_root, delta_timestamps=WINDOW)
    slow._ensure_reader()._blindfold_table_tried = True  # LeRobot's own path for this one
    n = len(fast)
    assert n > 20
    for i in [*range(0, n, 3), n - 1]:
        a, b = fast[i], slow[i]
        assert a.keys() == b.keys()
        for key in a:
            if isinstance(a[key], torch.Tensor):
                assert a[key].dtype == b[key].dtype and a[key].shape == b[key].shape, key
                assert torch.equal(a[key], b[key]), (i, key)
            else:
                assert a[key] == b[key]
    assert isinstance(fast._ensure_reader().hf_dataset, FrameTable)
    assert not isinstance(slow._ensure_reader().hf_dataset, FrameTable)


def test_frame_table_keeps_lerobots_path_over_budget(maze_root, monkeypatch) -> None:
    ds = LeRobotDataset("local/maze", root=maze_root)
    assert FrameTable.build(ds._ensure_reader().hf_dataset, budget_bytes=1000) is None
    lerobot_patches.apply()
    monkeypatch.setenv("LEROBOT_BLINDFOLD_FRAME_TABLE_MB", "0")  # read when the dataset is first indexed
    ds[0]
    assert not isinstance(ds._ensure_reader().hf_dataset, FrameTable)


@pytest.mark.parametrize(("available", "tabled"), [(1000, False), (2**40, True)])
def test_without_a_setting_the_budget_is_a_share_of_the_memory_available(maze_root, monkeypatch, available,
                                                                        tabled) -> None:
    monkeypatch.delenv("LEROBOT_BLINDFOLD_FRAME_TABLE_MB", raising=False)
    monkeypatch.setattr(lerobot_patches, "default_frame_table_bytes", lambda: available)
    lerobot_patches.apply()
    ds = LeRobotDataset("local/maze", root=maze_root)
    ds[0]
    assert isinstance(ds._ensure_reader().hf_dataset, FrameTable) == tabled
    meminfo = Path("/proc/meminfo")
    if meminfo.exists():  # a quarter of MemAvailable (it moves a little between the two reads)
        kb = next(int(line.split()[1]) for line in meminfo.read_text().splitlines() if line.startswith("MemAvailable"))
        monkeypatch.undo()
        assert lerobot_patches.default_frame_table_bytes() == pytest.approx(kb * 1024 / 4, rel=0.05)


def test_a_moved_target_warns_and_is_skipped(monkeypatch) -> None:
    def moved() -> None:
        raise AttributeError("DatasetReader has no get_item")

    monkeypatch.setattr(lerobot_patches, "PATCHES", {"moved": moved})
    with pytest.warns(UserWarning, match="patch 'moved' skipped"):
        lerobot_patches.apply()
    assert "moved" not in lerobot_patches._APPLIED


@pytest.mark.parametrize(("cli", "args", "message"), [
    ("lerobot-train", ["--policy.type=blindfolded_bc", "--policy.history=0", "--dataset.repo_id=x/y"],
     "error: history=0 must be a positive integer"),
    ("lerobot-eval", ["--env.type=blindfold_maze", "--env.train_levels=10:5", "--policy.path=x"],
     "error: level range '10:5' is empty or out of [0, 2147483647); write 'lo:hi' with 0 <= lo < hi"),
    ("lerobot-record", ["--robot.type=blindfolded", "--robot.inner.type=blindfold_sim_maze",
                        "--teleop.type=blindfold_scripted", "--teleop.expert=foo", "--dataset.repo_id=x/y",
                        "--dataset.single_task=t"],
     "error: --teleop.expert='foo' is not valid; choose one of ['informed', 'blindfolded', 'random']"),
])
def test_plugin_config_errors_are_the_last_line_of_lerobots_clis(tmp_path, cli, args, message) -> None:
    import os
    import subprocess
    import sys
    from pathlib import Path

    proc = subprocess.run([str(Path(sys.executable).with_name(cli)), *args], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300, env={**os.environ, "HF_HUB_OFFLINE": "1"})
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines()[-1] == message, proc.stderr[-1500:]
    assert "Traceback" not in proc.stderr


def test_level_ranges_stay_literal_on_lerobots_cli() -> None:
    import draccus

    from lerobot_blindfold.envs.procgen_configs import BlindfoldMazeEnv

    assert "level_ranges_literal" in lerobot_patches._APPLIED
    assert draccus.parse(BlindfoldMazeEnv, args=["--train_levels=10:20"]).train_levels == "10:20"  # not 620


def test_rebind_replaces_a_module_global_until_undone_and_warns_when_it_moved(monkeypatch) -> None:
    import sys
    import types

    module = types.ModuleType("fake_lerobot_script")
    module.show = lambda x: f"shown {x}"
    monkeypatch.setitem(sys.modules, "fake_lerobot_script", module)
    undo = lerobot_patches.rebind("fake_lerobot_script", "show", lambda original: lambda x: original(f"masked {x}"))
    assert module.show("frame") == "shown masked frame"
    undo()
    assert module.show("frame") == "shown frame"
    assert lerobot_patches.rebind("not_loaded_module", "show", lambda o: o) is None
    with pytest.warns(UserWarning, match="fake_lerobot_script.moved not found"):
        assert lerobot_patches.rebind("fake_lerobot_script", "moved", lambda o: o) is None


def test_gym_hil_patch_lets_its_controller_run_on_mujoco4() -> None:
    """gym-hil's own env (the peg benchmark's reference) fails on MuJoCo 4 without the patch, steps with it."""
    pytest.importorskip("gym_hil")
    import subprocess
    import sys

    code = (
        "import os, sys; os.environ.setdefault('MUJOCO_GL', 'egl')\n"
        "import gymnasium as gym, numpy as np\n"
        "from lerobot_blindfold import lerobot_patches\n"
        "if sys.argv[1] == 'patched': assert lerobot_patches.gym_hil_mujoco4()\n"
        "import gym_hil\n"
        "env = gym.make('gym_hil/PandaPickCubeBase-v0', image_obs=False, disable_env_checker=True).unwrapped\n"
        "env.reset(seed=0)\n"
        "obs, *_ = env.step(np.full(7, 0.1, np.float32))\n"
        "print('stepped', type(obs).__name__)\n"
    )
    runs = {m: subprocess.run([sys.executable, "-c", code, m], capture_output=True, text=True, timeout=120)
            for m in ("plain", "patched")}
    assert runs["patched"].returncode == 0 and "stepped" in runs["patched"].stdout, runs["patched"].stderr[-2000:]
    assert runs["plain"].returncode != 0 and "mj_fullM" in runs["plain"].stderr
