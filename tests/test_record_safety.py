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
from lerobot_blindfold.envs.configs import game_blindfold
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
    # Another --blindfold.type is named as the type, not as a setting only one of the two types has.
    ({"blindfold": LocalViewConfig(radius=0.2)}, "blindfold.type"),
    ({"blindfold": NoiseConfig(max_noise=50)}, "blindfold.type"),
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
    ("--blindfold.radius=-1", "--blindfold.radius=-1.0 must be a finite number > 0"),
    ("--blindfold.radius=0", "--blindfold.radius=0.0 must be a finite number > 0"),
    # inf would be stored as Infinity in meta/blindfold.json, which no JSON reader accepts.
    ("--blindfold.radius=inf", "--blindfold.radius=inf must be a finite number > 0"),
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
    # No radius: the game's own, from its env config's facts (the authors' GUI: 1/8 maze, 1/6 heist).
    assert game_blindfold(LocalViewConfig(), "maze").steps("maze")[0].radius == 1 / 8
    assert game_blindfold(LocalViewConfig(), "heist").steps("heist")[0].radius == 1 / 6
    assert game_blindfold(LocalViewConfig(radius=0.3), "maze").radius == 0.3


def test_a_local_view_without_a_radius_and_one_with_the_games_radius_resume_each_other(tmp_path) -> None:
    """A dataset written with radius None (the game's own: the recorder CLI's --blindfold.type=local_view, and the
    experiment's blindfolded arm before the radii moved into the games' facts) and one asking for the game's
    radius record the same frames; another radius is still refused."""
    root = tmp_path / "ds"
    Recorder(cfg(root, blindfold=LocalViewConfig())).run()
    assert json.loads((root / "meta" / "blindfold.json").read_text())["blindfold"] == {"type": "local_view",
                                                                                     "radius": None}
    assert Recorder(cfg(root, blindfold=LocalViewConfig(radius=1 / 8), resume=True, repeats=2)).run()["episodes"] == 6
    with pytest.raises(ValueError, match=r"cannot resume .*: blindfold.radius is 0.2 here but 0.125 in the dataset"):
        Recorder(cfg(root, blindfold=LocalViewConfig(radius=0.2), resume=True, repeats=3)).run()
    assert Recorder(cfg(root, blindfold=LocalViewConfig(), resume=True, repeats=2)).run()["episodes"] == 6


# -- issue 26: nothing written where it does not belong ---------------------------------------------------------
def files_under(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (names relative to it) with its bytes: "left as it was" compares these."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _no_root_override() -> None:
    """preexec_fn: a root child loses the capabilities that let root write into read-only folders, so it meets
    file modes as a user does (CI runs as root). Other users meet them anyway."""
    if os.geteuid() == 0:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        for cap in (1, 2, 3):  # CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH, CAP_FOWNER
            libc.prctl(24, cap, 0, 0, 0)  # PR_CAPBSET_DROP: gone from the bounding set, so after exec


@pytest.fixture
def read_only(tmp_path):
    """``make(folder)``: makes ``folder`` and everything under it read-only for a child started with
    ``preexec_fn=_no_root_override`` (skips when this system cannot make that so); modes restored after."""
    made: list[Path] = []

    def make(folder: Path) -> None:
        for path in [folder, *folder.rglob("*")]:
            path.chmod(path.stat().st_mode & ~0o222)
            made.append(path)
        probe = subprocess.run([sys.executable, "-c", f"open({str(folder / 'probe')!r}, 'w')"],
                               preexec_fn=_no_root_override, capture_output=True)
        if probe.returncode == 0:
            (folder / "probe").unlink()
            pytest.skip("cannot make a folder read-only for a child process here")

    yield make
    for path in made:
        path.chmod(path.stat().st_mode | 0o200)


def test_a_huge_plan_is_refused_at_once_with_no_file_left(tmp_path, monkeypatch) -> None:
    from lerobot_blindfold.record import sources

    made: list[tuple] = []  # every episode the plan makes (a list built up front made 2e20 and ran out of memory)
    real_seed = sources.episode_seed
    monkeypatch.setattr(sources, "episode_seed", lambda *a: made.append(a) or real_seed(*a))
    root = tmp_path / "ds"
    with pytest.raises(ValueError, match=r"refusing to plan 199999999999999999998 episodes \(--env.train_levels=0:2 x "
                                         r"--dataset.episodes_per_level=99999999999999999999\); a dataset holds at "
                                         r"most 1000000"):
        Recorder(cfg(root, env=BlindfoldMazeEnv(train_levels="0:2"), repeats=99999999999999999999))  # the check
    assert made == []  # refused from the plan's size alone, before a single episode was made
    assert list(tmp_path.iterdir()) == []
    # The plan is lazy: its length is a product, an episode is made when it is asked for.
    plan = Recorder(cfg(root, env=BlindfoldMazeEnv(train_levels="0:1000000", unseen_levels="2000000:max"))).plan
    assert len(plan) == 1_000_000 and plan[999_999].task == 999_999 and list(plan[:2]) == [plan[0], plan[1]]


def test_the_level_cap_is_refused_before_anything_is_created(tmp_path) -> None:
    root = tmp_path / "new" / "ds"  # its parent does not exist either: nothing may make it
    proc = record_cli(root, "--env.train_levels=0:2000000", "--env.unseen_levels=3000000:max")
    assert proc.returncode != 0
    assert last_line(proc).startswith("error: refusing to plan 2000000 episodes (--env.train_levels=0:2000000 x "
                                      "--dataset.episodes_per_level=1)")
    assert list(tmp_path.iterdir()) == []  # no dataset, no lock file, no parent folder
    proc = record_cli(root)  # the corrected command, as a first recording (no --resume needed)
    assert proc.returncode == 0, proc.stderr
    assert json.loads((root / "meta" / "info.json").read_text())["total_episodes"] == 3
    assert sorted(p.name for p in root.parent.iterdir()) == ["ds"]  # the lock file went with its holder


def test_a_creation_that_fails_removes_the_folders_it_made(tmp_path, monkeypatch) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device", str(tmp_path / "a"))

    monkeypatch.setattr(LeRobotDataset, "create", full_disk)
    with pytest.raises(OSError, match="No space left"):
        Recorder(cfg(tmp_path / "a" / "b" / "ds")).run()
    assert list(tmp_path.iterdir()) == []  # no a/b made on the way, no staging folder, no lock file
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "keep.txt").write_text("someone's file")
    with pytest.raises(OSError, match="No space left"):
        Recorder(cfg(tmp_path / "mine" / "new" / "ds")).run()
    assert [p.name for p in (tmp_path / "mine").iterdir()] == ["keep.txt"]  # only what it made is gone


def test_a_read_only_parent_is_one_line_and_leaves_nothing(tmp_path, read_only) -> None:
    parent = tmp_path / "ro"
    parent.mkdir()
    read_only(parent)
    args = [sys.executable, "-m", "lerobot_blindfold.record.recorder", "--env.type=blindfold_maze",
            "--env.train_levels=0:3", "--expert.type=informed", f"--dataset.root={parent / 'ds'}", "--progress=false"]
    proc = subprocess.run(args, env={**os.environ, "HF_HUB_OFFLINE": "1"}, capture_output=True, text=True,
                          timeout=300, preexec_fn=_no_root_override)
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines() == [f"error: cannot write {parent / 'ds'}: {parent} is read-only; "
                                                "choose another --dataset.root or make it writable"]
    assert list(parent.iterdir()) == []


def test_a_read_only_dataset_is_refused_before_an_episode_is_recorded(tmp_path, read_only) -> None:
    root = tmp_path / "ds"
    Recorder(cfg(root)).run()
    before = files_under(root)
    read_only(root)
    args = [sys.executable, "-m", "lerobot_blindfold.record.recorder", "--env.type=blindfold_maze",
            "--env.train_levels=0:3", "--expert.type=informed", f"--dataset.repo_id={REPO}",
            f"--dataset.root={root}", "--progress=false", "--resume=true", "--dataset.episodes_per_level=2"]
    proc = subprocess.run(args, env={**os.environ, "HF_HUB_OFFLINE": "1"}, capture_output=True, text=True,
                          timeout=300, preexec_fn=_no_root_override)
    assert proc.returncode == 1 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert last_line(proc).startswith(f"error: cannot write {root}: {root}") and "is read-only" in last_line(proc)
    assert "record maze" not in proc.stderr  # refused before the first episode (its progress line)
    assert files_under(root) == before


def test_user_errors_on_the_root_are_one_line_or_just_work(tmp_path) -> None:
    file_root = tmp_path / "a_file"
    file_root.write_text("not a dataset")
    proc = record_cli(file_root)
    assert proc.returncode == 1 and proc.stderr.strip().splitlines() == [
        f"error: --dataset.root={file_root} is a file, not a folder; choose another --dataset.root"]
    # An empty folder (made by hand beforehand) is a new dataset's root, with or without --resume.
    for resume in (False, True):
        empty = tmp_path / f"empty_{resume}"
        empty.mkdir()
        assert Recorder(cfg(empty, resume=resume)).run()["episodes"] == 3
    # A damaged blindfold.json is named in the refusal (not only json's "Expecting value").
    root = tmp_path / "empty_False"
    (root / "meta" / "blindfold.json").write_text("garbage")
    with pytest.raises(ValueError, match=r"cannot resume .*empty_False: meta/blindfold.json is not valid JSON "
                                         r"\(Expecting value"):
        Recorder(cfg(root, resume=True)).run()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "empty_False", "empty_True"]  # no lock files


def test_sigint_while_recording_leaves_a_loadable_dataset_with_every_finished_episode(tmp_path) -> None:
    import signal
    import time

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path / "ds"
    args = [sys.executable, "-m", "lerobot_blindfold.record.recorder", "--env.type=blindfold_maze",
            "--env.train_levels=0:20000", "--env.unseen_levels=100000:max", "--expert.type=informed",
            f"--dataset.repo_id={REPO}", f"--dataset.root={root}", "--progress=false",
            "--dataset.flush_every=100000"]  # every finished episode stays in the journal until the end
    # A shell's background job inherits SIGINT ignored, and Python then never raises KeyboardInterrupt: give the
    # child the default, as a terminal's Ctrl-C meets it.
    proc = subprocess.Popen(args, env={**os.environ, "HF_HUB_OFFLINE": "1"}, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    journal = root / ".journal"
    deadline = time.monotonic() + 600  # a bound on the wait only (a busy machine starts LeRobot slowly)
    while len(list(journal.glob("*.npz"))) < 3 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    finished = len(list(journal.glob("*.npz")))
    proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=600)
    finally:
        proc.kill()  # never left running, whatever failed
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert lines[-1].startswith(f"error: interrupted (Ctrl-C): {root} holds ") and "Traceback" not in err
    meta = json.loads((root / "meta" / "blindfold.json").read_text())
    assert finished >= 3 and len(meta["episodes"]) >= finished  # every episode finished before the signal
    assert lines[-1].startswith(f"error: interrupted (Ctrl-C): {root} holds {len(meta['episodes'])} episodes")
    ds = LeRobotDataset(REPO, root=root)  # loads at once, no resume needed
    assert ds.num_episodes == len(meta["episodes"]) and ds.num_frames == sum(ep["length"] for ep in meta["episodes"])
    assert list(journal.glob("*.npz")) == [] and not (root / ".snapshot").exists()
    assert not (tmp_path / ".ds.lock").exists()
