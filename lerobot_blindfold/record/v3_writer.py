"""Fast appends of whole episodes to a LeRobotDataset v3 directory, in the on-disk format LeRobot 0.6.1 writes.

LeRobot's writer spends ~200 ms per episode (a PNG file per frame, ``datasets.map`` to embed them back,
fingerprints, per-value histograms for the stats). ``append_episodes`` takes a batch of in-memory episodes:
PNGs are encoded in memory into the ``datasets.Image`` struct (bytes, path), the frame table is built with
pyarrow, per-episode stats follow ``compute_episode_stats`` (same sample, same histogram quantiles) and the
dataset stats are merged with LeRobot's own ``aggregate_stats``.

Every call writes NEW files only: one data parquet file (more if the batch passes ``data_files_size_in_mb``)
and one ``meta/episodes`` parquet file, at the chunk/file indices after the last episode's, as a
``LeRobotDataset.resume`` writer would. Then it rewrites ``meta/tasks.parquet`` (only if new tasks appear),
``meta/stats.json`` and, last, ``meta/info.json``. Each file is written under a temporary name and renamed,
so a kill leaves whole files only; ``record/journal.py`` rolls a half-done batch back.

Supported features: ``image`` (uint8 RGB) and numeric features of shape ``(1,)`` or ``(n,)``. Video, string and
language features and numeric features of two or more dimensions are refused.
"""

from __future__ import annotations

import functools
import json
import os
import struct
import zlib
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from lerobot.datasets.compute_stats import DEFAULT_QUANTILES, aggregate_stats, sample_indices
from lerobot.datasets.feature_utils import get_hf_features_from_features
from lerobot.datasets.io_utils import load_stats
from lerobot.datasets.utils import (
    DEFAULT_EPISODES_PATH,
    DEFAULT_TASKS_PATH,
    EPISODES_DIR,
    IMAGE_FILE_PATTERN,
    INFO_PATH,
    STATS_PATH,
    serialize_dict,
    update_chunk_file_indices,
)
from lerobot.utils.constants import DEFAULT_FEATURES

Episode = tuple[Mapping[str, np.ndarray], str]

PNG_COMPRESS_LEVEL = 1  # zlib level (LeRobot: PIL at 6); the pixels are the same at any level
QUANTILE_BINS = 5000  # LeRobot's RunningQuantileStats histogram resolution
STAT_KEYS = ("min", "max", "mean", "std", "count", *(f"q{int(q * 100):02d}" for q in DEFAULT_QUANTILES))
_QUANTILES = np.array(DEFAULT_QUANTILES)
_DATA_COLUMNS = ("data/chunk_index", "data/file_index", "dataset_from_index", "dataset_to_index")
_META_COLUMNS = ("meta/episodes/chunk_index", "meta/episodes/file_index")
_pool: tuple[int, ThreadPoolExecutor] | None = None
_STATS_MEMO: dict[tuple[str, tuple[int, ...], bytes], dict[str, np.ndarray]] = {}


# -- stats ----------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=1024)
def _edges(dtype: str, lo: float, hi: float) -> np.ndarray:
    """LeRobot's bin edges for values in [lo, hi] of ``dtype`` (cached: most episodes share their ranges)."""
    scalar = np.dtype(dtype).type
    edges = np.linspace(scalar(lo) - 1e-10, scalar(hi) + 1e-10, QUANTILE_BINS + 1)
    edges.flags.writeable = False
    return edges


def _hist_quantiles(levels: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Quantiles of a sample given as sorted distinct ``levels`` with ``counts``, by LeRobot's method.

    LeRobot bins the values into 5000 bins spanning [min - 1e-10, max + 1e-10] (in the values' dtype) and
    interpolates linearly inside the first bin where the cumulative count reaches q * count (the lowest edge
    when that is bin 0). Only the bins holding a level matter, so this works on the levels alone.
    """
    edges = _edges(levels.dtype.str, float(levels[0]), float(levels[-1]))
    bins = np.minimum(np.searchsorted(edges, levels, side="right") - 1, QUANTILE_BINS - 1)  # nondecreasing
    cum = np.cumsum(counts, dtype=np.float64)
    targets = _QUANTILES * cum[-1]
    b = bins[np.searchsorted(cum, targets)]  # the bin where the cumulative histogram reaches each target
    first, last = np.searchsorted(bins, b, side="left"), np.searchsorted(bins, b, side="right") - 1
    before = np.where(first > 0, cum[first - 1], 0.0)
    step = edges[b + 1] - edges[b]  # in the edges' dtype, as LeRobot subtracts them
    inside = edges[b].astype(np.float64) + (targets - before) / (cum[last] - before) * step.astype(np.float64)
    return np.where(b == 0, np.float64(edges[0]), inside)


def _numeric_stats(values: np.ndarray) -> dict[str, np.ndarray]:
    """Per-dimension stats of a (T, D) array, as ``get_feature_stats(..., axis=0)`` computes them."""
    batch = values.astype(np.result_type(values.dtype, np.float32), copy=False)
    t, d = batch.shape
    stats = {"min": batch.min(axis=0), "max": batch.max(axis=0)}
    if t < 2:  # LeRobot's small-sample rule: no histogram, every quantile is the mean
        stats |= {"mean": batch.mean(axis=0), "std": batch.std(axis=0)}
        stats |= {k: stats["mean"].copy() for k in STAT_KEYS[5:]}
    else:
        mean = np.mean(batch, axis=0)
        stats |= {"mean": mean, "std": np.sqrt(np.maximum(0, np.mean(batch**2, axis=0) - mean**2))}
        qs = np.stack([_hist_quantiles(*np.unique(batch[:, i], return_counts=True)) for i in range(d)], axis=1)
        stats |= {k: qs[j] for j, k in enumerate(STAT_KEYS[5:])}
    stats = {k: np.asarray(v, dtype=np.float64) for k, v in stats.items()}
    return {k: np.array([t], dtype=np.int64) if k == "count" else stats[k] for k in STAT_KEYS}


def _numeric_stats_cached(values: np.ndarray) -> dict[str, np.ndarray]:
    """``_numeric_stats``, memoised on the values: frame_index, timestamp, done flags, constant task or level
    columns repeat across the episodes of a batch whenever lengths repeat (callers never mutate the result)."""
    key = (values.dtype.str, values.shape, values.tobytes())
    if key not in _STATS_MEMO:
        if len(_STATS_MEMO) >= 4096:
            _STATS_MEMO.clear()
        _STATS_MEMO[key] = _numeric_stats(values)
    return _STATS_MEMO[key]


def _channel_counts(frames: np.ndarray) -> np.ndarray:
    """(3, 256) counts of each channel's values over (N, H, W, 3) uint8 frames."""
    n, h, w, _ = frames.shape
    if n * h * w < 1 << 24:  # OpenCV's float32 counts are exact below 2**24; it is ~3x faster than bincount
        image = np.ascontiguousarray(frames).reshape(n * h, w, 3)
        return np.stack([cv2.calcHist([image], [c], None, [256], [0, 256])[:, 0] for c in range(3)]).astype(np.int64)
    return np.stack([np.bincount(frames[..., c].ravel(), minlength=256) for c in range(3)])


def _image_stats(frames: np.ndarray) -> dict[str, np.ndarray]:
    """Per-channel stats in [0, 1] of (T, H, W, 3) uint8 frames, shaped (3, 1, 1) like LeRobot's.

    The frames are LeRobot's sample (``sample_indices``: all up to 100, then a spread subset), strided down
    when large as ``auto_downsample_height_width`` does. Min, max and quantiles equal LeRobot's; mean and
    std are exact, where LeRobot accumulates in float32 (they differ by ~1e-5).
    """
    pick = sample_indices(len(frames))
    sample = frames if len(pick) == len(frames) else frames[pick]
    h, w = sample.shape[1:3]
    if max(h, w) >= 300:
        step = int(w / 150) if w > h else int(h / 150)
        sample = sample[:, ::step, ::step]
    counts = _channel_counts(sample)
    levels = np.arange(256, dtype=np.float32)
    n = counts.sum(axis=1)
    mean = counts @ levels.astype(np.float64) / n
    std = np.sqrt(np.maximum(counts @ levels.astype(np.float64) ** 2 / n - mean**2, 0.0))
    per_channel = []
    for c in range(3):
        present = levels[counts[c] > 0]
        quantiles = _hist_quantiles(present, counts[c][counts[c] > 0])
        per_channel.append([present[0], present[-1], mean[c], std[c], *quantiles])
    table = np.asarray(per_channel, dtype=np.float64).T / 255.0  # rows: min, max, mean, std, quantiles
    stats = dict(zip([k for k in STAT_KEYS if k != "count"], table.reshape(-1, 3, 1, 1), strict=True))
    return {k: np.array([len(sample)], dtype=np.int64) if k == "count" else stats[k] for k in STAT_KEYS}


# -- PNG ------------------------------------------------------------------------------------------
def _png_chunk(tag: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))


def _encode_pngs(batches: list[np.ndarray], compress_level: int, threads: int) -> list[bytes]:
    """Lossless RGB8 PNGs of the frames of (T, H, W, 3) uint8 ``batches`` (PIL, so LeRobot, decodes them exactly).

    Why not PIL: its per-call overhead and adaptive row filters cost 3-4x more per 64x64 frame than one zlib
    call over unfiltered rows, which also compresses game frames (flat colour runs) a little better.
    """
    global _pool
    n, (h, w, _) = sum(len(b) for b in batches), batches[0].shape[1:]
    rows = np.empty((n, h, 1 + 3 * w), dtype=np.uint8)
    rows[:, :, 0] = 0  # filter type "None" before every row
    offset = 0
    for frames in batches:
        rows[offset : offset + len(frames), :, 1:] = frames.reshape(len(frames), h, 3 * w)
        offset += len(frames)
    head = b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    tail = _png_chunk(b"IEND", b"")

    def one(i: int) -> bytes:
        return head + _png_chunk(b"IDAT", zlib.compress(rows[i], compress_level)) + tail

    def span(lo: int, hi: int) -> list[bytes]:
        return [one(i) for i in range(lo, hi)]

    if threads <= 1 or n < 16:
        return span(0, n)
    if _pool is None or _pool[0] != threads:  # zlib releases the GIL while it compresses
        _pool = (threads, ThreadPoolExecutor(max_workers=threads, thread_name_prefix="v3_writer_png"))
    cuts = np.linspace(0, n, 4 * threads + 1).astype(int)  # a few spans per thread: little overhead, fair share
    jobs = [_pool[1].submit(span, lo, hi) for lo, hi in zip(cuts[:-1], cuts[1:])]
    return [png for job in jobs for png in job.result()]


# -- input ----------------------------------------------------------------------------------------
@dataclass
class _Episode:
    arrays: dict[str, np.ndarray]  # images (T, H, W, 3) uint8, numerics (T, n)
    task: str
    length: int
    index: int = 0  # episode_index
    start: int = 0  # global index of its first frame
    task_index: int = 0
    pngs: dict[str, list[bytes]] = field(default_factory=dict)


def _user_features(features: dict[str, dict]) -> dict[str, dict]:
    user = {k: ft for k, ft in features.items() if k not in DEFAULT_FEATURES}
    for key, ft in user.items():
        dtype, shape = ft["dtype"], ft["shape"]
        if dtype == "image" and (len(shape) != 3 or 3 not in (shape[0], shape[-1])):
            raise ValueError(f"image feature {key!r} has shape {shape}; only RGB (H, W, 3) or (3, H, W) is supported")
        if dtype in ("video", "string", "language"):
            raise ValueError(f"feature {key!r} has dtype {dtype!r}; v3_writer supports 'image' and numeric dtypes "
                             "(use LeRobot's writer for videos)")
        if dtype != "image" and len(shape) != 1:
            raise ValueError(f"numeric feature {key!r} has shape {shape}; v3_writer supports (1,) or (n,) only")
    return user


def _episode(n: int, arrays: Mapping[str, np.ndarray], task: str, user: dict[str, dict]) -> _Episode:
    if not isinstance(task, str) or not task:
        raise ValueError(f"episode {n}: task must be a non-empty string, got {task!r}")
    missing, extra = sorted(set(user) - set(arrays)), sorted(set(arrays) - set(user))
    if missing or extra:
        raise ValueError(f"episode {n}: missing features {missing}, unexpected features {extra}; "
                         f"expected {sorted(user)}")
    lengths = sorted({np.shape(a)[0] if np.ndim(a) else 0 for a in arrays.values()})
    if len(lengths) != 1 or lengths[0] == 0:
        raise ValueError(f"episode {n}: features must share one length >= 1, got lengths {lengths}")
    t, out = lengths[0], {}
    for key, ft in user.items():
        a, shape = np.asarray(arrays[key]), ft["shape"]
        if ft["dtype"] == "image":
            hwc = shape if shape[-1] == 3 else (shape[1], shape[2], shape[0])
            if a.shape[1:] != hwc and a.shape[1:] == (3, *hwc[:2]):  # channel-first input, as LeRobot accepts
                a = a.transpose(0, 2, 3, 1)
            if a.dtype != np.uint8 or a.shape[1:] != hwc:
                raise ValueError(f"episode {n}: {key!r} is {a.dtype} {a.shape}; expected uint8 (T, {hwc[0]}, "
                                 f"{hwc[1]}, 3)")
            out[key] = np.ascontiguousarray(a)
        else:
            if a.dtype != np.dtype(ft["dtype"]):
                raise ValueError(f"episode {n}: {key!r} has dtype {a.dtype}; expected {ft['dtype']}")
            if a.shape[1:] != shape and not (shape == (1,) and a.ndim == 1):
                raise ValueError(f"episode {n}: {key!r} has shape {a.shape}; expected (T, {shape[0]})")
            out[key] = a.reshape(t, shape[0])
    return _Episode(out, task, t)


# -- files ----------------------------------------------------------------------------------------
def _write_atomic(path: Path, write: Callable[[Path], Any], durable: bool) -> None:
    """``write(tmp)`` then rename ``tmp`` to ``path``; with ``durable`` the bytes reach the disk first."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")  # not matched by LeRobot's "*/*.parquet" globs
    write(tmp)
    if durable:
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    os.replace(tmp, path)


def _write_json(path: Path, obj: Any, durable: bool) -> None:
    text = json.dumps(obj, indent=4, ensure_ascii=False)  # LeRobot's write_json layout
    _write_atomic(path, lambda p: p.write_text(text, encoding="utf-8"), durable)


def _last_episode(root: Path, info: dict[str, Any]) -> dict[str, int] | None:
    """The last episode's index columns, checked against ``info.json``."""
    if info["total_episodes"] == 0:
        return None
    files = sorted((root / EPISODES_DIR).glob("*/*.parquet"))
    if not files:
        raise ValueError(f"{root}: info.json counts {info['total_episodes']} episodes but {EPISODES_DIR} is empty")
    try:
        table = pq.read_table(files[-1], columns=["episode_index", *_DATA_COLUMNS, *_META_COLUMNS])
    except (pa.ArrowInvalid, OSError) as err:  # e.g. a LeRobot writer that was never finalized
        raise ValueError(f"{files[-1]} is unreadable ({err}); was the last LeRobot writer finalized?") from err
    last = {k: int(v) for k, v in table.slice(table.num_rows - 1).to_pylist()[0].items()}
    if last["episode_index"] != info["total_episodes"] - 1 or last["dataset_to_index"] != info["total_frames"]:
        raise ValueError(f"{root}: info.json says {info['total_episodes']} episodes / {info['total_frames']} frames "
                         f"but the last episode row is #{last['episode_index']} ending at {last['dataset_to_index']}")
    return last


def _episodes_schema(features: dict[str, dict]) -> pa.Schema:
    """The ``meta/episodes`` schema of LeRobot's writer (pyarrow's inference on its Python lists)."""
    fields = [pa.field("episode_index", pa.int64()), pa.field("tasks", pa.list_(pa.string())),
              pa.field("length", pa.int64()), *(pa.field(k, pa.int64()) for k in _DATA_COLUMNS)]
    for key, ft in features.items():
        value = pa.list_(pa.float64())
        if ft["dtype"] == "image":  # (3, 1, 1)
            value = pa.list_(pa.list_(value))
        fields += [pa.field(f"stats/{key}/{s}", pa.list_(pa.int64()) if s == "count" else value) for s in STAT_KEYS]
    return pa.schema(fields + [pa.field(k, pa.int64()) for k in _META_COLUMNS])


def _defaults(ep: _Episode, fps: int) -> dict[str, np.ndarray]:
    """The default columns of ``ep`` as LeRobot buffers them: (T, 1); timestamps are float64 there."""
    frames = np.arange(ep.length, dtype=np.int64)[:, None]
    return {"timestamp": frames / fps, "frame_index": frames, "episode_index": np.full_like(frames, ep.index),
            "index": frames + ep.start, "task_index": np.full_like(frames, ep.task_index)}


def _frame_table(schema: pa.Schema, features: dict[str, dict], eps: list[_Episode], fps: int) -> pa.Table:
    """The data-file rows of ``eps``, in ``schema``'s column order."""
    columns: dict[str, pa.Array] = {}
    per_ep = [_defaults(ep, fps) | ep.arrays for ep in eps]
    for key, ft in features.items():
        if ft["dtype"] == "image":
            data = [b for ep in eps for b in ep.pngs[key]]
            paths = [IMAGE_FILE_PATTERN.format(frame_index=i) for ep in eps for i in range(ep.length)]
            columns[key] = pa.StructArray.from_arrays(  # datasets.Image storage; path is the staged file's name
                [pa.array(data, pa.binary()), pa.array(paths, pa.string())], fields=list(schema.field(key).type))
            continue
        values = np.concatenate([cols[key] for cols in per_ep])
        if key == "timestamp":
            values = values.astype(np.float32)
        if ft["shape"] == (1,):
            columns[key] = pa.array(values[:, 0], type=schema.field(key).type)
        else:
            columns[key] = pa.FixedSizeListArray.from_arrays(pa.array(values.ravel()), type=schema.field(key).type)
    return pa.Table.from_arrays([columns[name] for name in schema.names], schema=schema)


def _write_data(path: Path, table: pa.Table, lengths: list[int], durable: bool) -> None:
    def write(tmp: Path) -> None:
        with pq.ParquetWriter(tmp, schema=table.schema, compression="snappy", use_dictionary=True) as writer:
            offset = 0
            for length in lengths:  # one row group per episode, as LeRobot's writer leaves them
                writer.write_table(table.slice(offset, length))
                offset += length

    _write_atomic(path, write, durable)


# -- the writer -----------------------------------------------------------------------------------
def append_episodes(
    root: str | Path,
    episodes: Sequence[Episode],
    *,
    compress_level: int = PNG_COMPRESS_LEVEL,
    threads: int = 2,
    durable: bool = True,
) -> list[int]:
    """Append whole episodes to the LeRobotDataset v3 at ``root``; return their episode indices.

    ``episodes``: ``(arrays, task)`` pairs; ``arrays`` maps every non-default feature key to its values stacked
    over the episode's T frames: images uint8 (T, H, W, 3), numerics in the feature's dtype as (T, *shape),
    or (T,) for shape (1,). ``root`` holds a finalized dataset (``LeRobotDataset.create(..., use_videos=False)``
    then ``finalize()``, with or without episodes). ``threads`` encode PNGs in parallel; ``durable`` fsyncs
    each file before it is renamed into place.
    """
    root = Path(root)
    if not 0 <= compress_level <= 9:
        raise ValueError(f"compress_level={compress_level} must be in 0..9")
    info = _read_info(root)
    features = {k: {**ft, "shape": tuple(ft["shape"])} for k, ft in info["features"].items()}
    user = _user_features(features)
    eps = [_episode(n, arrays, task, user) for n, (arrays, task) in enumerate(episodes)]
    if not eps:
        return []
    last = _last_episode(root, info)
    tasks, known = _number_episodes(root, info, eps)
    for key in (k for k, ft in user.items() if ft["dtype"] == "image"):
        flat = iter(_encode_pngs([ep.arrays[key] for ep in eps], compress_level, threads))
        for ep in eps:
            ep.pngs[key] = [next(flat) for _ in range(ep.length)]
    groups, meta_cf = _file_groups(info, last, eps)
    paths = [root / info["data_path"].format(chunk_index=c, file_index=f) for (c, f), _ in groups]
    meta_path = root / DEFAULT_EPISODES_PATH.format(chunk_index=meta_cf[0], file_index=meta_cf[1])
    for path in [*paths, meta_path]:
        if path.exists():
            raise FileExistsError(f"{path} already exists; v3_writer never overwrites dataset files")
    ep_stats = _write_episode_files(features, info["fps"], groups, paths, meta_path, meta_cf, durable)
    _write_meta(root, info, eps, tasks, known, ep_stats, durable)
    return [ep.index for ep in eps]


def _read_info(root: Path) -> dict[str, Any]:
    if not (root / INFO_PATH).is_file():
        raise FileNotFoundError(f"{root} is not a LeRobotDataset: no {INFO_PATH}")
    info = json.loads((root / INFO_PATH).read_text(encoding="utf-8"))
    if info.get("codebase_version") != "v3.0":
        raise ValueError(f"{root} is a {info.get('codebase_version')!r} dataset; only 'v3.0' is supported")
    return info


def _number_episodes(root: Path, info: dict[str, Any], eps: list[_Episode]) -> tuple[dict[str, int], int]:
    """Give each episode its index, first frame and task index, continuing the dataset; (tasks, how many known)."""
    tasks: dict[str, int] = {}
    if info["total_tasks"] > 0:
        frame = pd.read_parquet(root / DEFAULT_TASKS_PATH)
        tasks = {str(t): int(i) for t, i in zip(frame.index, frame["task_index"], strict=True)}
    known = len(tasks)
    start = info["total_frames"]
    for n, ep in enumerate(eps):
        if ep.task not in tasks:
            tasks[ep.task] = max(tasks.values(), default=-1) + 1
        ep.index, ep.start, ep.task_index = info["total_episodes"] + n, start, tasks[ep.task]
        start += ep.length
    return tasks, known


def _file_groups(info: dict[str, Any], last: dict[str, Any] | None, eps: list[_Episode]
                 ) -> tuple[list[tuple[tuple[int, int], list[_Episode]]], tuple[int, int]]:
    """Episodes grouped by data file (the next file once one would reach data_files_size_in_mb, counted on raw
    bytes), files continuing after the last episode's (LeRobot's resume rule); and the episodes-meta file."""
    chunks = info["chunks_size"]
    data_cf = (0, 0) if last is None else update_chunk_file_indices(*(last[k] for k in _DATA_COLUMNS[:2]), chunks)
    meta_cf = (0, 0) if last is None else update_chunk_file_indices(*(last[k] for k in _META_COLUMNS), chunks)
    limit, size, groups = info["data_files_size_in_mb"] * 1024**2, 0, [(data_cf, [])]
    for ep in eps:
        ep_size = sum(a.nbytes for k, a in ep.arrays.items() if k not in ep.pngs)
        ep_size += sum(len(png) for pngs in ep.pngs.values() for png in pngs)
        if groups[-1][1] and size + ep_size >= limit:
            groups.append((update_chunk_file_indices(*groups[-1][0], chunks), []))
            size = 0
        groups[-1][1].append(ep)
        size += ep_size
    return groups, meta_cf


def _write_episode_files(features: dict[str, dict], fps: int, groups: list, paths: list[Path], meta_path: Path,
                         meta_cf: tuple[int, int], durable: bool) -> list[dict[str, Any]]:
    """The data files and the episodes-meta file; returns each episode's stats."""
    schema = get_hf_features_from_features(features).arrow_schema
    rows, ep_stats = [], []
    for path, ((chunk, file), group) in zip(paths, groups, strict=True):
        _write_data(path, _frame_table(schema, features, group, fps), [ep.length for ep in group], durable)
        for ep in group:
            values = _defaults(ep, fps) | ep.arrays
            stats = {k: _image_stats(values[k]) if ft["dtype"] == "image" else _numeric_stats_cached(values[k])
                     for k, ft in features.items()}
            ep_stats.append(stats)
            rows.append({
                "episode_index": ep.index, "tasks": [ep.task], "length": ep.length,
                "data/chunk_index": chunk, "data/file_index": file,
                "dataset_from_index": ep.start, "dataset_to_index": ep.start + ep.length,
                **{f"stats/{k}/{s}": v.tolist() for k, st in stats.items() for s, v in st.items()},
                "meta/episodes/chunk_index": meta_cf[0], "meta/episodes/file_index": meta_cf[1],
            })
    table = pa.Table.from_pylist(rows, schema=_episodes_schema(features))
    _write_atomic(meta_path, lambda p: pq.write_table(table, p, compression="snappy"), durable)
    return ep_stats


def _write_meta(root: Path, info: dict[str, Any], eps: list[_Episode], tasks: dict[str, int], known: int,
                ep_stats: list[dict[str, Any]], durable: bool) -> None:
    """Tasks, merged stats, then info.json: the totals, written last, make the batch part of the dataset."""
    if len(tasks) > known:  # the layout of LeRobot's write_tasks (a pandas frame indexed by task)
        frame = pd.DataFrame({"task_index": np.array(list(tasks.values()), dtype=np.int64)},
                             index=pd.Index(list(tasks), name="task"))
        _write_atomic(root / DEFAULT_TASKS_PATH, frame.to_parquet, durable)
    old = load_stats(root)
    merged = aggregate_stats(([old] if old is not None else []) + ep_stats)  # LeRobot's merge
    _write_json(root / STATS_PATH, serialize_dict(merged), durable)
    info["total_episodes"] += len(eps)
    info["total_frames"] = eps[-1].start + eps[-1].length
    info["total_tasks"] = len(tasks)
    info["splits"] = {"train": f"0:{info['total_episodes']}"}
    _write_json(root / INFO_PATH, info, durable)
