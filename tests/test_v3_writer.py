"""``record.v3_writer``: appends that LeRobot 0.6.1 reads back exactly, in the format its own writer produces.

Datasets are created with ``LeRobotDataset.create(..., use_videos=False)``; episodes are written by the fast
writer, by LeRobot's (``resume`` / ``add_frame`` / ``save_episode`` / ``finalize``) or both in turn, then loaded
with ``LeRobotDataset(repo_id, root=...)`` offline and compared frame by frame.
"""

from __future__ import annotations

import hashlib
import io
import json
import re
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from lerobot.datasets.compute_stats import get_feature_stats
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from PIL import Image

from lerobot_blindfold.record import v3_writer
from lerobot_blindfold.record.v3_writer import append_episodes

FPS = 15
FEATURES = {
    "observation.image": {"dtype": "image", "shape": (16, 16, 3), "names": ["height", "width", "channels"]},
    "action": {"dtype": "int64", "shape": (1,), "names": ["action"]},
    "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
    "next.done": {"dtype": "bool", "shape": (1,), "names": None},
    "state": {"dtype": "float32", "shape": (3,), "names": ["x", "y", "z"]},
}


def make_episode(rng: np.random.Generator, length: int, side: int = 16, noise: bool = False) -> dict[str, np.ndarray]:
    if noise:  # incompressible frames, to fill data files quickly
        image = rng.integers(0, 256, (length, side, side, 3), dtype=np.uint8)
    else:  # game-like: flat blocks plus a few textured pixels
        blocks = rng.integers(0, 256, (length, side // 4, side // 4, 3), dtype=np.uint8)
        image = blocks.repeat(4, axis=1).repeat(4, axis=2)
        image[:, :3, :3] = rng.integers(0, 256, (length, 3, 3, 3), dtype=np.uint8)
    return {
        "observation.image": image,
        "action": rng.integers(0, 15, (length, 1)).astype(np.int64),
        "next.reward": rng.random((length, 1)).astype(np.float32),
        "next.done": (np.arange(length) == length - 1)[:, None],
        "state": rng.normal(size=(length, 3)).astype(np.float32),
    }


def create(tmp_path: Path, name: str, side: int = 16, **kwargs) -> tuple[str, Path]:
    features = {**FEATURES, "observation.image": {**FEATURES["observation.image"], "shape": (side, side, 3)}}
    root = tmp_path / name
    ds = LeRobotDataset.create(repo_id=f"local/{name}", fps=FPS, features=features, root=root, use_videos=False)
    if kwargs:  # chunks_size / data_files_size_in_mb
        ds.meta.update_chunk_settings(**kwargs)
    ds.finalize()
    return f"local/{name}", root


def lerobot_append(repo_id: str, root: Path, episodes: list[tuple[dict[str, np.ndarray], str]]) -> None:
    ds = LeRobotDataset.resume(repo_id, root=root)
    for arrays, task in episodes:
        for t in range(len(arrays["action"])):
            ds.add_frame({key: value[t] for key, value in arrays.items()} | {"task": task})
        ds.save_episode()
    ds.finalize()


def check_frames(repo_id: str, root: Path, written: list[tuple[dict[str, np.ndarray], str]]) -> LeRobotDataset:
    """Load offline and compare every frame with what was written, in order."""
    ds = LeRobotDataset(repo_id, root=root)
    assert len(ds) == sum(len(a["action"]) for a, _ in written)
    assert ds.meta.total_episodes == len(written) == ds.num_episodes
    assert ds.meta.total_tasks == len({task for _, task in written})
    index = 0
    for ep, (arrays, task) in enumerate(written):
        row = ds.meta.episodes[ep]
        assert (row["dataset_from_index"], row["dataset_to_index"]) == (index, index + len(arrays["action"]))
        assert row["tasks"] == [task]
        for t in range(len(arrays["action"])):
            item = ds[index]
            assert (int(item["episode_index"]), int(item["frame_index"]), int(item["index"])) == (ep, t, index)
            assert item["task"] == task
            assert float(item["timestamp"]) == pytest.approx(t / FPS, abs=1e-6)
            image = (item["observation.image"] * 255).round().byte().permute(1, 2, 0).numpy()
            np.testing.assert_array_equal(image, arrays["observation.image"][t])
            assert int(item["action"]) == arrays["action"][t, 0]
            assert float(item["next.reward"]) == arrays["next.reward"][t, 0]
            assert bool(item["next.done"]) == arrays["next.done"][t, 0]
            np.testing.assert_array_equal(item["state"].numpy(), arrays["state"][t])
            index += 1
    return ds


def file_digests(root: Path) -> dict[str, str]:
    files = (root / "data").rglob("*.parquet")
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


def decode(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)))


def is_loose_stat(column: str, image_keys: list[str]) -> bool:
    """Image mean/std: LeRobot accumulates them in float32, ours are exact."""
    key, stat = column.removeprefix("stats/").rsplit("/", 1)
    return key in image_keys and stat in ("mean", "std")


def assert_same_as_lerobot(ref: Path, fast: Path, image_keys: list[str]) -> None:
    """Both single-batch datasets hold the same episodes: compare every file LeRobot wrote."""
    assert json.loads((fast / "meta/info.json").read_text()) == json.loads((ref / "meta/info.json").read_text())
    tasks = "meta/tasks.parquet"
    assert pq.read_table(fast / tasks).equals(pq.read_table(ref / tasks))
    assert pq.read_schema(fast / tasks).metadata == pq.read_schema(ref / tasks).metadata  # the pandas index

    data = "data/chunk-000/file-000.parquet"
    data_ref, data_fast = pq.read_table(ref / data), pq.read_table(fast / data)
    assert data_fast.schema.remove_metadata().equals(data_ref.schema.remove_metadata())
    hf_ref, hf_fast = (json.loads(t.schema.metadata[b"huggingface"])["info"] for t in (data_ref, data_fast))
    assert hf_fast == hf_ref  # the datasets.Features LeRobot loads with
    row_groups = pq.ParquetFile(fast / data).metadata.num_row_groups
    assert row_groups == pq.ParquetFile(ref / data).metadata.num_row_groups  # one per episode
    assert data_fast.drop(image_keys).equals(data_ref.drop(image_keys))
    for key in image_keys:
        for a, b in zip(data_ref.column(key).to_pylist(), data_fast.column(key).to_pylist(), strict=True):
            assert a["path"] == b["path"]
            np.testing.assert_array_equal(decode(b["bytes"]), decode(a["bytes"]))

    episodes = "meta/episodes/chunk-000/file-000.parquet"
    eps_ref, eps_fast = pq.read_table(ref / episodes), pq.read_table(fast / episodes)
    assert eps_fast.schema.equals(eps_ref.schema)  # same columns, same order, same types
    for name in eps_ref.column_names:
        a, b = eps_ref.column(name).to_pylist(), eps_fast.column(name).to_pylist()
        if not name.startswith("stats/"):
            assert a == b, name
        elif is_loose_stat(name, image_keys):
            np.testing.assert_allclose(b, a, atol=1e-3, err_msg=name)
        else:
            np.testing.assert_allclose(b, a, rtol=1e-6, atol=1e-9, err_msg=name)

    stats_ref, stats_fast = (json.loads((r / "meta/stats.json").read_text()) for r in (ref, fast))
    assert stats_fast.keys() == stats_ref.keys()
    for key in stats_ref:
        assert stats_fast[key].keys() == stats_ref[key].keys()
        for stat in stats_ref[key]:
            loose = is_loose_stat(f"stats/{key}/{stat}", image_keys)
            np.testing.assert_allclose(stats_fast[key][stat], stats_ref[key][stat], rtol=1e-6,
                                       atol=1e-3 if loose else 1e-9, err_msg=f"{key}/{stat}")


def test_same_format_as_lerobot_writer(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    # 120 frames: LeRobot samples 100 of them for image stats; 1 frame: its small-sample stats rule.
    episodes = [(make_episode(rng, n), task) for n, task in [(4, "go"), (1, "stay"), (120, "go"), (6, "stay")]]
    ref_id, ref = create(tmp_path, "ref")
    lerobot_append(ref_id, ref, episodes)
    fast_id, fast = create(tmp_path, "fast")
    assert append_episodes(fast, episodes) == [0, 1, 2, 3]
    assert_same_as_lerobot(ref, fast, ["observation.image"])
    check_frames(fast_id, fast, episodes)


def test_two_cameras_one_channel_first(tmp_path: Path) -> None:
    features = {
        "top": {"dtype": "image", "shape": (8, 12, 3), "names": ["height", "width", "channels"]},
        "wrist": {"dtype": "image", "shape": (3, 10, 6), "names": ["channels", "height", "width"]},
        "joints": {"dtype": "float64", "shape": (2,), "names": None},
    }
    rng = np.random.default_rng(8)
    episodes = [({"top": rng.integers(0, 256, (t, 8, 12, 3), dtype=np.uint8),
                  "wrist": rng.integers(0, 256, (t, 3, 10, 6), dtype=np.uint8),  # channel-first, as declared
                  "joints": rng.normal(size=(t, 2))}, "reach") for t in (3, 5)]
    roots = {}
    for name in ("ref", "fast"):
        roots[name] = tmp_path / name
        LeRobotDataset.create(repo_id=f"local/{name}", fps=FPS, features=features, root=roots[name],
                              use_videos=False).finalize()
    ds = LeRobotDataset.resume("local/ref", root=roots["ref"])
    for arrays, task in episodes:
        for t in range(len(arrays["joints"])):
            ds.add_frame({key: value[t] for key, value in arrays.items()} | {"task": task})
        ds.save_episode()
    ds.finalize()
    append_episodes(roots["fast"], episodes)
    assert_same_as_lerobot(roots["ref"], roots["fast"], ["top", "wrist"])
    loaded = LeRobotDataset("local/fast", root=roots["fast"])
    item = loaded[4]  # episode 1, frame 1
    assert tuple(item["wrist"].shape) == (3, 10, 6)
    np.testing.assert_array_equal((item["wrist"] * 255).round().byte().numpy(), episodes[1][0]["wrist"][1])
    # LeRobot's loader turns float64 lists into float32 tensors; the stored column matched LeRobot's above.
    np.testing.assert_array_equal(item["joints"].numpy(), episodes[1][0]["joints"][1].astype(np.float32))


def test_rollback_of_an_interrupted_append(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The recorder's snapshot (record/journal.py) undoes a batch killed before info.json was rewritten."""
    from lerobot_blindfold.record.journal import restore_snapshot, take_snapshot

    repo_id, root = create(tmp_path, "crash")
    rng = np.random.default_rng(9)
    first = [(make_episode(rng, 4), "a")]
    append_episodes(root, first)
    before = sorted(p.relative_to(root) for p in root.rglob("*") if p.is_file())
    take_snapshot(root)
    real = v3_writer._write_json

    def die_at_info(path: Path, obj: object, durable: bool) -> None:
        if path.name == "info.json":
            raise KeyboardInterrupt  # killed after the data, episodes, tasks and stats files were written
        real(path, obj, durable)

    monkeypatch.setattr(v3_writer, "_write_json", die_at_info)
    with pytest.raises(KeyboardInterrupt):
        append_episodes(root, [(make_episode(rng, 3), "b")])
    monkeypatch.undo()
    assert restore_snapshot(root)
    assert sorted(p.relative_to(root) for p in root.rglob("*") if p.is_file()) == before
    second = [(make_episode(rng, 5), "c")]
    assert append_episodes(root, second) == [1]
    check_frames(repo_id, root, first + second)


def test_interleaved_with_lerobot_writer_and_new_files_only(tmp_path: Path) -> None:
    # chunks_size=2: the five batches below roll over into chunk-001 and chunk-002.
    repo_id, root = create(tmp_path, "mixed", chunks_size=2)
    rng = np.random.default_rng(1)
    written: list[tuple[dict[str, np.ndarray], str]] = []
    steps = [
        ("lerobot", [(5, "a"), (3, "a")]),
        ("fast", [(4, "a"), (7, "b")]),
        ("fast", [(2, "c")]),
        ("lerobot", [(6, "b"), (2, "d")]),
        ("fast", [(3, "d"), (5, "e")]),
    ]
    for writer, spec in steps:
        batch = [(make_episode(rng, n), task) for n, task in spec]
        before = file_digests(root)
        if writer == "lerobot":
            lerobot_append(repo_id, root, batch)
        else:
            first = len(written)
            assert append_episodes(root, batch) == list(range(first, first + len(batch)))
            after = file_digests(root)
            assert {k: after[k] for k in before} == before  # existing data files untouched
            assert len(after) == len(before) + 1
        written += batch
    ds = check_frames(repo_id, root, written)
    assert list(ds.meta.tasks.index) == ["a", "b", "c", "d", "e"]
    expected = ["chunk-000/file-000.parquet", "chunk-000/file-001.parquet", "chunk-001/file-000.parquet",
                "chunk-001/file-001.parquet", "chunk-002/file-000.parquet"]
    for sub in ("data", "meta/episodes"):  # one new file per batch, whichever writer, chunks rolling over
        assert sorted(str(p.relative_to(root / sub)) for p in (root / sub).rglob("*.parquet")) == expected
    # Dataset stats cover every frame, whichever writer wrote it.
    stats = json.loads((root / "meta/stats.json").read_text())
    actions = np.concatenate([a["action"][:, 0] for a, _ in written]).astype(np.float64)
    assert stats["action"]["count"] == [len(actions)]
    np.testing.assert_allclose(stats["action"]["mean"], [actions.mean()], rtol=1e-9)
    np.testing.assert_allclose(stats["action"]["std"], [actions.std()], rtol=1e-9)
    assert stats["index"]["max"] == [len(actions) - 1]


def test_delta_timestamps_pad_at_episode_starts(tmp_path: Path) -> None:
    repo_id, root = create(tmp_path, "delta")
    rng = np.random.default_rng(2)
    episodes = [(make_episode(rng, 4), "x"), (make_episode(rng, 5), "x")]
    append_episodes(root, episodes)
    ds = LeRobotDataset(repo_id, root=root, delta_timestamps={"observation.image": [-2 / FPS, -1 / FPS, 0.0]})
    for ep, (arrays, _) in enumerate(episodes):
        start = 0 if ep == 0 else len(episodes[0][0]["action"])
        for t in range(len(arrays["action"])):
            item = ds[start + t]
            assert item["observation.image_is_pad"].tolist() == [t < 2, t < 1, False]
            frames = (item["observation.image"] * 255).round().byte().permute(0, 2, 3, 1).numpy()
            for k, delta in enumerate((-2, -1, 0)):  # padded steps repeat the episode's first frame
                np.testing.assert_array_equal(frames[k], arrays["observation.image"][max(t + delta, 0)])


def test_large_batch_splits_data_files(tmp_path: Path) -> None:
    repo_id, root = create(tmp_path, "split", side=64, data_files_size_in_mb=1)
    rng = np.random.default_rng(3)
    episodes = [(make_episode(rng, 40, side=64, noise=True), "noise") for _ in range(3)]  # ~0.5 MB each
    append_episodes(root, episodes)
    files = sorted(p.name for p in (root / "data/chunk-000").glob("*.parquet"))
    assert files == ["file-000.parquet", "file-001.parquet"]
    check_frames(repo_id, root, episodes)
    episodes_table = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet")
    assert episodes_table.column("data/file_index").to_pylist() == [0, 0, 1]


@pytest.mark.parametrize(
    ("values", "dtype"),
    [(np.array([[3], [1], [4], [1], [5], [9], [2]]), np.int64), (np.array([[0.25, -1.0]]), np.float32),
     (np.random.default_rng(4).normal(size=(50, 3)), np.float32), (np.array([[False], [True], [True]]), np.bool_),
     (np.arange(11)[:, None] / 15.0, np.float64)],
)
def test_numeric_stats_match_lerobot(values: np.ndarray, dtype: type) -> None:
    values = values.astype(dtype)
    # LeRobot buffers shape-(1,) features as (T,) and keeps the feature axis otherwise.
    ref = get_feature_stats(values[:, 0] if values.shape[1] == 1 else values, axis=0, keepdims=values.shape[1] == 1)
    ours = v3_writer._numeric_stats(values)
    assert list(ours) == list(ref)
    for key in ref:
        expected = np.asarray(ref[key], dtype=np.float64)
        np.testing.assert_allclose(ours[key], expected, rtol=1e-7, atol=1e-12, err_msg=key)


def test_image_stats_match_lerobot() -> None:
    frames = make_episode(np.random.default_rng(5), 130)["observation.image"]
    ours = v3_writer._image_stats(frames)
    idx = np.round(np.linspace(0, 129, 100)).astype(int)  # LeRobot's sample of 130 frames
    ref = get_feature_stats(frames[idx].transpose(0, 3, 1, 2), axis=(0, 2, 3), keepdims=True)
    assert ours["count"].tolist() == [100]
    for key in ref:
        if key == "count":
            continue
        expected = np.squeeze(np.asarray(ref[key]) / 255.0, axis=0)
        np.testing.assert_allclose(ours[key], expected, atol=1e-4 if key in ("mean", "std") else 1e-9, err_msg=key)
    exact = frames[idx].reshape(-1, 3).astype(np.float64) / 255.0
    np.testing.assert_allclose(ours["mean"].ravel(), exact.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(ours["std"].ravel(), exact.std(axis=0), rtol=1e-9)


def test_pngs_decode_to_the_frames() -> None:
    frames = np.random.default_rng(6).integers(0, 256, (20, 7, 5, 3), dtype=np.uint8)
    for threads in (1, 2):
        pngs = v3_writer._encode_pngs([frames[:5], frames[5:]], 1, threads)
        decoded = [np.asarray(Image.open(io.BytesIO(b)).convert("RGB")) for b in pngs]
        np.testing.assert_array_equal(np.stack(decoded), frames)


def test_bad_input_is_refused(tmp_path: Path) -> None:
    repo_id, root = create(tmp_path, "bad")
    good = make_episode(np.random.default_rng(7), 3)
    cases = [
        ({**good, "action": good["action"].astype(np.int32)}, "x", "dtype int32; expected int64"),
        ({k: v for k, v in good.items() if k != "state"}, "x", "missing features ['state']"),
        ({**good, "extra": good["action"]}, "x", "unexpected features ['extra']"),
        ({**good, "state": good["state"][:2]}, "x", "share one length"),
        ({**good, "observation.image": good["observation.image"][:, :8]}, "x", "expected uint8 (T, 16, 16, 3)"),
        (good, "", "non-empty string"),
    ]
    for arrays, task, message in cases:
        with pytest.raises(ValueError, match=re.escape(message)):
            append_episodes(root, [(arrays, task)])
    with pytest.raises(ValueError, match="compress_level=12"):
        append_episodes(root, [(good, "x")], compress_level=12)
    with pytest.raises(FileNotFoundError, match="no meta/info.json"):
        append_episodes(tmp_path / "nothing", [(good, "x")])
    assert json.loads((root / "meta/info.json").read_text())["total_episodes"] == 0  # nothing was written

    # A file already at the next data index (e.g. an orphan of a crash) is never overwritten.
    orphan = root / "data/chunk-000/file-000.parquet"
    orphan.parent.mkdir(parents=True)
    orphan.write_bytes(b"not ours")
    with pytest.raises(FileExistsError, match="never overwrites"):
        append_episodes(root, [(good, "x")])
    assert orphan.read_bytes() == b"not ours"

    video_root = tmp_path / "video"
    LeRobotDataset.create(repo_id="local/video", fps=FPS, root=video_root, use_videos=True,
                          features={"cam": {"dtype": "video", "shape": (8, 8, 3), "names": None}}).finalize()
    with pytest.raises(ValueError, match="feature 'cam' has dtype 'video'"):
        append_episodes(video_root, [({"cam": np.zeros((2, 8, 8, 3), np.uint8)}, "x")])
