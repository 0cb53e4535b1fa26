"""``lerobot-blindfold-record``: raw frames in the dataset, masked frames for the operator, crash safety."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from lerobot_blindfold.blindfolds.config import LocalViewConfig, NoBlindfoldConfig
from lerobot_blindfold.blindfolds.masks import disc_mask
from lerobot_blindfold.envs.procgen_configs import BlindfoldMazeEnv
from lerobot_blindfold.experts.config import BlindfoldedExpertConfig, InformedExpertConfig, RandomExpertConfig
from lerobot_blindfold.procgen.gym_env import MazeEnv
from lerobot_blindfold.record.recorder import RecordConfig, RecordDatasetConfig, Recorder

REPO = "local/test_demos"


def load(root: Path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(REPO, root=root)


def episodes_of(ds) -> dict[int, dict[str, np.ndarray]]:
    frames = ds.hf_dataset.with_format("numpy")[:]
    out = {}
    for ep in np.unique(frames["episode_index"]):
        sel = frames["episode_index"] == ep
        out[int(ep)] = {k: v[sel] for k, v in frames.items() if k != "observation.image"}
        out[int(ep)]["frames"] = np.stack(
            [np.asarray(ds[int(i)]["observation.image"].permute(1, 2, 0) * 255).round().astype(np.uint8)
             for i in np.flatnonzero(sel)]
        )
    return out


def make_cfg(root: Path, expert, blindfold, levels: str = "0:6", repeats: int = 1, **kw) -> RecordConfig:
    return RecordConfig(
        env=BlindfoldMazeEnv(train_levels=levels),
        expert=expert,
        blindfold=blindfold,
        dataset=RecordDatasetConfig(repo_id=REPO, root=str(root), episodes_per_level=repeats,
                                    flush_every=kw.pop("flush_every", 50)),
        progress=False,
        **kw,
    )


class Spy:
    """Wraps an expert and keeps every view it was shown."""

    def __init__(self, inner) -> None:
        self.inner, self.views = inner, []
        self.privileged, self.needs_render = inner.privileged, inner.needs_render

    def reset(self, seed: int) -> None:
        self.inner.reset(seed)

    def act(self, view, env=None):
        self.views.append({k: np.array(v, copy=True) for k, v in view.items()})
        return self.inner.act(view, env)

    def close(self) -> None:
        pass


def test_dataset_keeps_raw_frames_while_the_operator_sees_the_blindfold(tmp_path, monkeypatch) -> None:
    cfg = make_cfg(tmp_path / "ds", BlindfoldedExpertConfig(), LocalViewConfig())
    spy = Spy(cfg.expert.build("maze", cfg.env.gym_kwargs))
    monkeypatch.setattr(type(cfg.expert), "build", lambda self, game, opts=None: spy)
    Recorder(cfg).run()
    ds = load(tmp_path / "ds")
    eps = episodes_of(ds)
    assert len(eps) == 6
    meta = json.loads((tmp_path / "ds" / "meta" / "blindfold.json").read_text())
    assert meta["expert"]["type"] == "blindfolded" and meta["blindfold"]["type"] == "local_view"
    env = MazeEnv()
    view_i = 0
    for ep, rows in eps.items():
        level = int(meta["episodes"][ep]["task"])
        assert (rows["level_seed"] == level).all()
        obs, _ = env.reset(options={"level_seed": level})
        for t, action in enumerate(rows["action"]):
            np.testing.assert_array_equal(rows["frames"][t], obs["pixels"])  # raw, unmasked
            shown = spy.views[view_i]["pixels"]
            view_i += 1
            row, col = env.agent_pixel(64)
            keep = disc_mask(64, 64, (row, col), 64 / 8)
            np.testing.assert_array_equal(shown[keep], obs["pixels"][keep])
            assert not shown[~keep].any()  # the operator saw black outside the disc
            assert obs["pixels"][~keep].any()  # ... where the dataset keeps the level
            obs, reward, term, trunc, _ = env.step(int(action))
            assert bool(rows["next.done"][t]) == (term or trunc)
            assert rows["next.reward"][t] == reward
        assert term  # the blindfolded expert solved it
    assert view_i == len(spy.views)


def test_keep_failed_false_keeps_only_successes(tmp_path) -> None:
    cfg = make_cfg(tmp_path / "ds", RandomExpertConfig(), NoBlindfoldConfig(), levels="0:12", max_steps=30,
                   keep_failed=False)
    summary = Recorder(cfg).run()
    meta = json.loads((tmp_path / "ds" / "meta" / "blindfold.json").read_text())
    assert 0 < summary["kept"] < 12
    assert all(ep["success"] for ep in meta["episodes"])
    assert load(tmp_path / "ds").num_episodes == summary["kept"]
    # Resuming does not retry the discarded attempts: nothing left to do.
    cfg.resume = True
    assert Recorder(cfg).run()["kept"] == 0


def test_existing_root_needs_resume_and_matching_config(tmp_path) -> None:
    root = tmp_path / "ds"
    Recorder(make_cfg(root, InformedExpertConfig(), NoBlindfoldConfig(), levels="0:2")).run()
    with pytest.raises(FileExistsError, match="--resume=true"):
        Recorder(make_cfg(root, InformedExpertConfig(), NoBlindfoldConfig(), levels="0:2")).run()
    with pytest.raises(ValueError, match="cannot resume"):
        Recorder(make_cfg(root, BlindfoldedExpertConfig(), NoBlindfoldConfig(), levels="0:2", resume=True)).run()


def test_a_crash_inside_an_append_is_rolled_back_and_replayed(tmp_path, monkeypatch) -> None:
    from lerobot_blindfold.record import v3_writer

    root = tmp_path / "ds"
    cfg = make_cfg(root, InformedExpertConfig(), NoBlindfoldConfig(), levels="0:10", flush_every=4)
    original = v3_writer._write_json
    calls = {"info": 0}

    def dies_before_the_second_commit(path, obj, durable):
        if path.name == "info.json":
            calls["info"] += 1
            if calls["info"] == 2:  # the second batch: data, episodes and stats written, totals not yet
                raise KeyboardInterrupt("simulated crash")
        return original(path, obj, durable)

    monkeypatch.setattr(v3_writer, "_write_json", dies_before_the_second_commit)
    with pytest.raises(KeyboardInterrupt):
        Recorder(cfg).run()
    monkeypatch.setattr(v3_writer, "_write_json", original)
    assert (root / ".snapshot").exists()
    assert len(list((root / "data").rglob("*.parquet"))) == 2  # the half-appended batch's file is there
    cfg.resume = True
    Recorder(cfg).run()
    ds = load(root)
    meta = json.loads((root / "meta" / "blindfold.json").read_text())
    names = [ep["name"] for ep in meta["episodes"]]
    assert ds.num_episodes == 10 and sorted(names) == sorted(set(names)) and len(names) == 10
    assert [ep["episode_index"] for ep in meta["episodes"]] == list(range(10))
    assert sorted(np.unique(ds.hf_dataset.with_format("numpy")["level_seed"]).tolist()) == list(range(10))


def test_episodes_already_appended_are_not_replayed_from_the_journal(tmp_path, monkeypatch) -> None:
    """A kill after an append committed but before its journal entries were deleted must not duplicate them."""
    root = tmp_path / "ds"
    cfg = make_cfg(root, InformedExpertConfig(), NoBlindfoldConfig(), levels="0:6", flush_every=3)
    monkeypatch.setattr("pathlib.Path.unlink", lambda self, missing_ok=False: None)  # journal entries stay
    Recorder(cfg).run()
    monkeypatch.undo()
    assert len(list((root / ".journal").glob("*.npz"))) == 6
    cfg.resume = True
    Recorder(cfg).run()
    assert load(root).num_episodes == 6
    assert not list((root / ".journal").glob("*.npz"))


def test_sigkill_mid_recording_then_resume(tmp_path) -> None:
    root = tmp_path / "ds"
    args = [
        sys.executable, "-m", "lerobot_blindfold.record.recorder", "--env.type=blindfold_maze",
        "--env.train_levels=0:40", "--expert.type=blindfolded", "--blindfold.type=local_view",
        f"--dataset.repo_id={REPO}", f"--dataset.root={root}", "--dataset.episodes_per_level=2",
        "--dataset.flush_every=7", "--progress=false",
    ]
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    meta_path = root / "meta" / "blindfold.json"
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        done = len(json.loads(meta_path.read_text())["episodes"]) if meta_path.exists() else 0
        journaled = len(list((root / ".journal").glob("*.npz"))) if (root / ".journal").exists() else 0
        if done >= 7 and journaled >= 2:
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the recording finished before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = len(json.loads(meta_path.read_text())["episodes"])
    assert before < 80
    out = subprocess.run([*args, "--resume=true"], env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    ds = load(root)
    meta = json.loads(meta_path.read_text())
    names = [ep["name"] for ep in meta["episodes"]]
    assert ds.num_episodes == 80 and len(set(names)) == 80
    per_episode = ds.hf_dataset.with_format("numpy")[:]
    assert len(np.unique(per_episode["episode_index"])) == 80
    assert not list((root / ".journal").glob("*.npz"))


def test_lerobot_dataset_viz_opens_the_dataset(tmp_path) -> None:
    root = tmp_path / "ds"
    Recorder(make_cfg(root, InformedExpertConfig(), NoBlindfoldConfig(), levels="0:2")).run()
    out = subprocess.run(
        [str(Path(sys.executable).with_name("lerobot-dataset-viz")), "--repo-id", REPO, "--root", str(root),
         "--episode-index", "1", "--save", "1", "--output-dir", str(tmp_path / "viz"), "--num-workers", "0"],
        env={**os.environ, "HF_HUB_OFFLINE": "1"}, capture_output=True, text=True, timeout=300,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    rrd = list((tmp_path / "viz").glob("*.rrd"))
    assert rrd and rrd[0].stat().st_size > 1000


class Operator(Spy):
    """A person who re-records level 1 after 3 steps (once) and skips level 2 after 2 steps."""

    def __init__(self, inner) -> None:
        super().__init__(inner)
        self.level, self.steps, self.redone = None, 0, False

    def reset(self, seed: int) -> None:
        super().reset(seed)
        self.steps = 0

    def act(self, view, env=None):
        from lerobot_blindfold.experts.base import EpisodeControl

        self.steps += 1
        if self.level == 1 and self.steps == 4 and not self.redone:
            self.redone = True
            return EpisodeControl.RERECORD
        if self.level == 2 and self.steps == 3:
            return EpisodeControl.SKIP
        return super().act(view, env)


def test_operator_rerecords_and_skips_episodes(tmp_path, monkeypatch) -> None:
    ref_cfg = make_cfg(tmp_path / "ref", InformedExpertConfig(), NoBlindfoldConfig(), levels="0:4")
    Recorder(ref_cfg).run()
    ref = episodes_of(load(tmp_path / "ref"))

    cfg = make_cfg(tmp_path / "ds", InformedExpertConfig(), NoBlindfoldConfig(), levels="0:4")
    op = Operator(cfg.expert.build("maze", cfg.env.gym_kwargs))
    monkeypatch.setattr(type(cfg.expert), "build", lambda self, game, opts=None: op)
    import lerobot_blindfold.record.recorder as recorder

    original = recorder.Recorder._episode

    def episode(self, env, expert, blindfold, spec):
        op.level = int(spec.task)
        return original(self, env, expert, blindfold, spec)

    monkeypatch.setattr(recorder.Recorder, "_episode", episode)
    Recorder(cfg).run()
    meta = json.loads((tmp_path / "ds" / "meta" / "blindfold.json").read_text())
    assert [int(ep["task"]) for ep in meta["episodes"]] == [0, 1, 3]  # level 2 skipped
    eps = episodes_of(load(tmp_path / "ds"))
    for ours, theirs in zip(eps.values(), [ref[0], ref[1], ref[3]]):  # the re-recorded level 1 starts afresh
        np.testing.assert_array_equal(ours["action"], theirs["action"])
        np.testing.assert_array_equal(ours["frames"], theirs["frames"])
    skipped = [json.loads(line) for line in (tmp_path / "ds" / ".journal" / "discarded.jsonl").read_text().splitlines()]
    assert [(int(d["task"]), d["skipped"], d["length"]) for d in skipped] == [(2, True, 2)]
