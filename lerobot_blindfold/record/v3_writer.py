"""Fast appends of whole episodes to a LeRobotDataset v3 directory, in the on-disk format LeRobot 0.6.1 writes.

LeRobot's own writer spends ~200 ms per episode (a PNG file per frame, ``datasets.map`` to embed them,
fingerprinting, stats over histogram bins). ``append_episodes`` writes a batch of in-memory episodes at once:
PNG bytes are encoded in memory and embedded in the ``datasets.Image`` struct, the frame table is built with
pyarrow, per-episode stats follow LeRobot's definitions (``compute_episode_stats``) without its per-value
histograms, and the dataset stats are merged with LeRobot's own ``aggregate_stats``.

Every call writes NEW files only: one data parquet file (more if the batch exceeds ``data_files_size_in_mb``) and
one ``meta/episodes`` parquet file, at the chunk/file indices after the last episode's, exactly as a
``LeRobotDataset.resume`` writer would. Then it rewrites ``meta/tasks.parquet`` (only if new tasks appear),
``meta/stats.json`` and, last, ``meta/info.json``. Each file goes through a temporary name and a rename, so a
kill leaves either the old or the new file under the final name (``record/journal.py`` undoes a half-done batch).

Supported features: ``image`` (uint8 RGB) and numeric features of shape ``(1,)`` or ``(n,)``. Video, string and
language features, and numeric features of two or more dimensions, are refused.
"""

from __future__ import annotations

import json
import os
import struct
import zlib
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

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

PNG_COMPRESS_LEVEL = 1  # zlib level; LeRobot uses PIL at 6: same pixels, ~10% larger files, 2x faster
QUANTILE_BINS = 5000  # LeRobot's RunningQuantileStats histogram resolution
STAT_KEYS = ("min", "max", "mean", "std", "count", *(f"q{int(q * 100):02d}" for q in DEFAULT_QUANTILES))
_EPISODE_INDEX_COLUMNS = ("data/chunk_index", "data/file_index", "dataset_from_index", "dataset_to_index")
_META_INDEX_COLUMNS = ("meta/episodes/chunk_index", "meta/episodes/file_index")
_pool: ThreadPoolExecutor | None = None


# -- stats ----------------------------------------------------------------------------------------
def _hist_quantiles(levels: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Quantiles of a sample given as sorted distinct ``levels`` with ``counts``, by LeRobot's method.

    LeRobot bins the values into 5000 bins spanning [min - 1e-10, max + 1e-10] (in the values' dtype) and
    interpolates linearly inside the bin where the cumulative count reaches q * count. Binning the distinct
    levels with their counts gives the same histogram as binning every value.
    """
    lo, hi = levels[0], levels[-1]
    edges = np.linspace(lo - 1e-10, hi + 1e-10, QUANTILE_BINS + 1)
    bins = np.clip(np.searchsorted(edges, levels, side="right") - 1, 0, QUANTILE_BINS - 1)
    cum = np.cumsum(np.bincount(bins, weights=counts, minlength=QUANTILE_BINS))
    total = float(counts.sum())
    out = np.empty(len(DEFAULT_QUANTILES))
    for j, q in enumerate(DEFAULT_QUANTILES):
        target = q * total
        i = int(np.searchsorted(cum, target))
        if i == 0 or i >= QUANTILE_BINS:
            out[j] = edges[0] if i == 0 else edges[-1]
            continue
        in_bin = cum[i] - cum[i - 1]
        step = edges[i + 1] - edges[i]  # in the edges' dtype, as LeRobot subtracts them
        out[j] = edges[i] if in_bin == 0 else float(edges[i]) + (target - cum[i - 1]) / in_bin * float(step)
    return out


def _numeric_stats(values: np.ndarray) -> dict[str, np.ndarray]:
    """Per-dimension stats of a (T, D) array, as ``get_feature_stats(..., axis=0)`` computes them."""
    batch = values.astype(np.result_type(values.dtype, np.float32), copy=False)
    t, d = batch.shape
    if t < 2:  # LeRobot's small-sample rule: no histogram, quantiles are the mean
        mean = batch.mean(axis=0).astype(np.float64)
        stats = {"min": batch.min(axis=0), "max": batch.max(axis=0), "mean": mean, "std": batch.std(axis=0)}
        stats.update({k: mean.copy() for k in STAT_KEYS[5:]})
    else:
        mean = np.mean(batch, axis=0)
        std = np.sqrt(np.maximum(0, np.mean(batch**2, axis=0) - mean**2))
        stats = {"min": batch.min(axis=0), "max": batch.max(axis=0), "mean": mean, "std": std}
        qs = np.stack([_hist_quantiles(*np.unique(batch[:, i], return_counts=True)) for i in range(d)], axis=1)
        stats.update({k: qs[j] for j, k in enumerate(STAT_KEYS[5:])})
    stats = {k: np.asarray(v, dtype=np.float64) for k, v in stats.items()}
    stats["count"] = np.array([t], dtype=np.int64)
    return {k: stats[k] for k in STAT_KEYS}


def _image_stats(frames: np.ndarray) -> dict[str, np.ndarray]:
    """Per-channel stats in [0, 1] of (T, H, W, 3) uint8 frames, shaped (3, 1, 1) like LeRobot's.

    The frames are LeRobot's sample (``sample_indices``: every frame up to 100, then a spread subset), and
    large images are strided down the way ``auto_downsample_height_width`` does. Min, max and quantiles
    follow LeRobot's definitions exactly; mean and std are exact (LeRobot accumulates in float32).
    """
    sample = frames[sample_indices(len(frames))]
    h, w = sample.shape[1:3]
    if max(h, w) >= 300:
        step = int(w / 150) if w > h else int(h / 150)
        sample = sample[:, ::step, ::step]
    channels = sample.shape[-1]
    counts = np.stack([np.bincount(sample[..., c].ravel(), minlength=256) for c in range(channels)])
    levels = np.arange(256, dtype=np.float32)
    n = counts.sum(axis=1)
    mean = counts @ levels.astype(np.float64) / n
    var = counts @ (levels.astype(np.float64) ** 2) / n - mean**2
    per_channel: dict[str, list[Any]] = {k: [] for k in STAT_KEYS if k != "count"}
    for c in range(channels):
        present = counts[c] > 0
        lv, ct = levels[present], counts[c][present]
        per_channel["min"].append(lv[0])
        per_channel["max"].append(lv[-1])
        for k, v in zip(STAT_KEYS[5:], _hist_quantiles(lv, ct), strict=True):
            per_channel[k].append(v)
    stats = {k: np.asarray(v, dtype=np.float64) / 255.0 for k, v in per_channel.items()}
    stats["mean"] = mean / 255.0
    stats["std"] = np.sqrt(np.maximum(var, 0.0)) / 255.0
    stats = {k: v.reshape(channels, 1, 1) for k, v in stats.items()}
    stats["count"] = np.array([len(sample)], dtype=np.int64)
    return {k: stats[k] for k in STAT_KEYS}


# -- encoding -------------------------------------------------------------------------------------
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _png_chunk(tag: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))


def _encode_pngs(frames: np.ndarray, compress_level: int, threads: int) -> list[bytes]:
    """Lossless RGB8 PNGs of (N, H, W, 3) uint8 frames, the bytes LeRobot embeds (any PNG decoder reads them).

    Why not PIL: its per-call overhead and adaptive row filters cost 3-4x more per 64x64 frame than one zlib
    call on unfiltered rows, which also compresses game frames (flat colour runs) a little better.
    """
    n, h, w, _ = frames.shape
    rows = np.zeros((n, h, 1 + 3 * w), dtype=np.uint8)  # filter byte 0 ("None") before every row
    rows[:, :, 1:] = frames.reshape(n, h, 3 * w)
    head = _PNG_SIGNATURE + _png_chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    tail = _png_chunk(b"IEND", b"")

    def one(i: int) -> bytes:
        return head + _png_chunk(b"IDAT", zlib.compress(rows[i], compress_level)) + tail

    global _pool
    if threads <= 1 or n < 16:
        return [one(i) for i in range(n)]
    if _pool is None or _pool._max_workers != threads:  # zlib releases the GIL while it compresses
        _pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="v3_writer_png")
    return list(_pool.map(one, range(n), chunksize=max(1, n // (4 * threads))))


# -- validation -----------------------------------------------------------------------------------
def _user_features(features: dict[str, dict]) -> dict[str, dict]:
    user = {k: ft for k, ft in features.items() if k not in DEFAULT_FEATURES}
    for key, ft in user.items():
        dtype, shape = ft["dtype"], tuple(ft["shape"])
        if dtype == "image":
            if len(shape) != 3 or 3 not in (shape[0], shape[-1]):
                raise ValueError(f"image feature {key!r} has shape {shape}; only RGB (H, W, 3) or (3, H, W) is supported")
        elif dtype in ("video", "string", "language"):
            raise ValueError(
                f"feature {key!r} has dtype {dtype!r}; v3_writer supports 'image' and numeric dtypes "
                "(use LeRobot's writer for videos)"
            )
        elif len(shape) != 1:
            raise ValueError(f"numeric feature {key!r} has shape {shape}; v3_writer supports (1,) or (n,) only")
    return user


def _check_episode(n: int, arrays: Mapping[str, np.ndarray], task: str, user: dict[str, dict]) -> dict[str, np.ndarray]:
    """Return the episode's arrays in storage layout: images (T, H, W, 3) uint8, numerics (T, n)."""
    if not isinstance(task, str) or not task:
        raise ValueError(f"episode {n}: task must be a non-empty string, got {task!r}")
    missing, extra = sorted(set(user) - set(arrays)), sorted(set(arrays) - set(user))
    if missing or extra:
        raise ValueError(f"episode {n}: missing features {missing}, unexpected features {extra}; expected {sorted(user)}")
    lengths = {len(np.asarray(a)) for a in arrays.values()}
    if len(lengths) != 1 or 0 in lengths:
        raise ValueError(f"episode {n}: features must share one length >= 1, got lengths {sorted(lengths)}")
    (t,) = lengths
    out = {}
    for key, ft in user.items():
        a, shape = np.asarray(arrays[key]), tuple(ft["shape"])
        if ft["dtype"] == "image":
            hwc = shape if shape[-1] == 3 else (shape[1], shape[2], shape[0])
            if a.shape[1:] != hwc and a.shape[1:] == (3, *hwc[:2]):  # channel-first input, as LeRobot accepts
                a = a.transpose(0, 2, 3, 1)
            if a.dtype != np.uint8 or a.shape[1:] != hwc:
                raise ValueError(f"episode {n}: {key!r} is {a.dtype} {a.shape}; expected uint8 (T, {', '.join(map(str, hwc))})")
            out[key] = np.ascontiguousarray(a)
        else:
            if a.dtype != np.dtype(ft["dtype"]):
                raise ValueError(f"episode {n}: {key!r} has dtype {a.dtype}; expected {ft['dtype']}")
            if a.shape[1:] != shape and not (shape == (1,) and a.ndim == 1):
                raise ValueError(f"episode {n}: {key!r} has shape {a.shape}; expected (T, {shape[0]})")
            out[key] = a.reshape(t, shape[0])
    return out


# -- dataset state --------------------------------------------------------------------------------
def _write_atomic(path: Path, write: Any, durable: bool) -> None:
    """``write(tmp_path)`` then rename over ``path``; with ``durable`` the bytes reach the disk first."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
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
    """The last episode's row (indices only), checked against ``info.json``."""
    if info["total_episodes"] == 0:
        return None
    files = sorted((root / EPISODES_DIR).glob("*/*.parquet"))
    if not files:
        raise ValueError(f"{root}: info.json counts {info['total_episodes']} episodes but {EPISODES_DIR} is empty")
    columns = ["episode_index", *_EPISODE_INDEX_COLUMNS, *_META_INDEX_COLUMNS]
    try:
        table = pq.read_table(files[-1], columns=columns)
    except (pa.ArrowInvalid, OSError) as err:  # e.g. a LeRobot writer that was never finalized
        raise ValueError(f"{files[-1]} is unreadable ({err}); was the last LeRobot writer finalized?") from err
    last = {k: int(v) for k, v in table.slice(table.num_rows - 1).to_pylist()[0].items()}
    if last["episode_index"] != info["total_episodes"] - 1 or last["dataset_to_index"] != info["total_frames"]:
        raise ValueError(
            f"{root}: info.json says {info['total_episodes']} episodes / {info['total_frames']} frames but the last "
            f"episode row is #{last['episode_index']} ending at frame {last['dataset_to_index']}"
        )
    return last


def _tasks(root: Path, info: dict[str, Any]) -> list[str]:
    if info["total_tasks"] == 0:
        return []
    tasks = pd.read_parquet(root / DEFAULT_TASKS_PATH)
    return [str(t) for t in tasks.sort_values("task_index").index]


def _episodes_schema(features: dict[str, dict]) -> pa.Schema:
    """The ``meta/episodes`` schema LeRobot's writer produces (pyarrow's inference on its Python lists)."""
    fields = [
        pa.field("episode_index", pa.int64()),
        pa.field("tasks", pa.list_(pa.string())),
        pa.field("length", pa.int64()),
        *(pa.field(k, pa.int64()) for k in _EPISODE_INDEX_COLUMNS),
    ]
    for key, ft in features.items():
        value = pa.float64()
        for _ in range(3 if ft["dtype"] == "image" else 1):
            value = pa.list_(value)
        fields += [pa.field(f"stats/{key}/{s}", pa.list_(pa.int64()) if s == "count" else value) for s in STAT_KEYS]
    fields += [pa.field(k, pa.int64()) for k in _META_INDEX_COLUMNS]
    return pa.schema(fields)


# -- tables ---------------------------------------------------------------------------------------
def _frame_table(
    schema: pa.Schema,
    features: dict[str, dict],
    eps: list[dict[str, np.ndarray]],
    pngs: dict[str, list[list[bytes]]],
    first: list[tuple[int, int, int]],
    fps: int,
) -> pa.Table:
    """The data-file rows of ``eps``; ``first[i]`` is (episode_index, first frame index, task_index)."""
    lengths = [len(next(iter(e.values()))) for e in eps]
    frame_index = np.concatenate([np.arange(t, dtype=np.int64) for t in lengths])
    columns: dict[str, pa.Array] = {
        "timestamp": pa.array((frame_index / fps).astype(np.float32)),  # LeRobot: frame_index / fps, stored float32
        "frame_index": pa.array(frame_index),
        "episode_index": pa.array(np.repeat(np.array([f[0] for f in first], dtype=np.int64), lengths)),
        "index": pa.array(np.concatenate([np.arange(f[1], f[1] + t, dtype=np.int64) for f, t in zip(first, lengths)])),
        "task_index": pa.array(np.repeat(np.array([f[2] for f in first], dtype=np.int64), lengths)),
    }
    for key, ft in features.items():
        if key in columns:
            continue
        field = schema.field(key)
        if ft["dtype"] == "image":
            data = [b for ep in pngs[key] for b in ep]
            paths = [IMAGE_FILE_PATTERN.format(frame_index=i) for t in lengths for i in range(t)]
            columns[key] = pa.StructArray.from_arrays(
                [pa.array(data, pa.binary()), pa.array(paths, pa.string())], fields=list(field.type)
            )
        else:
            values = np.concatenate([e[key] for e in eps])
            if tuple(ft["shape"]) == (1,):
                columns[key] = pa.array(values[:, 0], type=field.type)
            else:
                columns[key] = pa.FixedSizeListArray.from_arrays(pa.array(values.ravel()), type=field.type)
    return pa.Table.from_arrays([columns[name] for name in schema.names], schema=schema)


def _episode_stats(features: dict[str, dict], ep: dict[str, np.ndarray], index: tuple[int, int, int], fps: int) -> dict:
    """``compute_episode_stats`` of one episode (the default columns as LeRobot buffers them)."""
    t = len(next(iter(ep.values())))
    frames = np.arange(t, dtype=np.int64)
    defaults = {
        "timestamp": (frames / fps)[:, None],  # Python floats in LeRobot's buffer: float64
        "frame_index": frames[:, None],
        "episode_index": np.full((t, 1), index[0], dtype=np.int64),
        "index": (frames + index[1])[:, None],
        "task_index": np.full((t, 1), index[2], dtype=np.int64),
    }
    return {
        key: _image_stats(ep[key]) if ft["dtype"] == "image" else _numeric_stats(defaults[key] if key in defaults else ep[key])
        for key, ft in features.items()
    }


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

    ``episodes``: ``(arrays, task)`` pairs, ``arrays`` mapping every non-default feature key to its values
    stacked over the T frames: images uint8 (T, H, W, 3), numerics in the feature's dtype, (T, *shape) or
    (T,) for shape (1,). ``root`` must hold a finalized dataset (``LeRobotDataset.create(..., use_videos=False)``
    and ``finalize()``, with or without episodes). ``threads`` encode PNGs in parallel; ``durable`` fsyncs
    each file before it is renamed into place.
    """
    root = Path(root)
    if not (root / INFO_PATH).is_file():
        raise FileNotFoundError(f"{root} is not a LeRobotDataset: no {INFO_PATH}")
    if not 0 <= compress_level <= 9:
        raise ValueError(f"compress_level={compress_level} must be in 0..9")
    info = json.loads((root / INFO_PATH).read_text(encoding="utf-8"))
    if info.get("codebase_version") != "v3.0":
        raise ValueError(f"{root} is a {info.get('codebase_version')!r} dataset; only 'v3.0' is supported")
    features = {k: {**ft, "shape": tuple(ft["shape"])} for k, ft in info["features"].items()}
    user = _user_features(features)
    eps = [_check_episode(n, arrays, task, user) for n, (arrays, task) in enumerate(episodes)]
    if not eps:
        return []

    last = _last_episode(root, info)
    chunks = info["chunks_size"]
    if last is None:
        data_cf, meta_cf = (0, 0), (0, 0)
    else:
        data_cf = update_chunk_file_indices(last["data/chunk_index"], last["data/file_index"], chunks)
        meta_cf = update_chunk_file_indices(last["meta/episodes/chunk_index"], last["meta/episodes/file_index"], chunks)
    tasks = _tasks(root, info)
    task_index = {t: i for i, t in enumerate(tasks)}
    for _, task in episodes:
        task_index.setdefault(task, len(task_index))

    # Indices: (episode_index, first frame's global index, task_index) per episode.
    lengths = [len(next(iter(e.values()))) for e in eps]
    starts = np.cumsum([info["total_frames"], *lengths])
    index = [(info["total_episodes"] + i, int(starts[i]), task_index[task]) for i, (_, task) in enumerate(episodes)]

    image_keys = [k for k, ft in user.items() if ft["dtype"] == "image"]
    pngs: dict[str, list[list[bytes]]] = {}
    for key in image_keys:
        flat = _encode_pngs(np.concatenate([e[key] for e in eps]), compress_level, threads)
        bounds = np.cumsum([0, *lengths])
        pngs[key] = [flat[a:b] for a, b in zip(bounds[:-1], bounds[1:])]

    # Data files: a new one whenever the batch would pass data_files_size_in_mb (LeRobot's rule, on raw bytes).
    limit = info["data_files_size_in_mb"] * 1024**2
    sizes = [sum(e[k].nbytes for k in user if k not in pngs) + sum(len(b) for k in pngs for b in pngs[k][i])
             for i, e in enumerate(eps)]
    groups, size, cf = [[0]], sizes[0], [data_cf]
    for i in range(1, len(eps)):
        if size + sizes[i] >= limit:
            groups.append([])
            cf.append(update_chunk_file_indices(*cf[-1], chunks))
            size = 0
        groups[-1].append(i)
        size += sizes[i]
    targets = [root / info["data_path"].format(chunk_index=c, file_index=f) for c, f in cf]
    meta_path = root / DEFAULT_EPISODES_PATH.format(chunk_index=meta_cf[0], file_index=meta_cf[1])
    for path in [*targets, meta_path]:
        if path.exists():
            raise FileExistsError(f"{path} already exists; v3_writer never overwrites dataset files")

    schema = get_hf_features_from_features(features).arrow_schema
    for group, path in zip(groups, targets):
        table = _frame_table(schema, features, [eps[i] for i in group], {k: [v[i] for i in group] for k, v in pngs.items()},
                             [index[i] for i in group], info["fps"])

        def write(tmp: Path, table: pa.Table = table, group: list[int] = group) -> None:
            with pq.ParquetWriter(tmp, schema=schema, compression="snappy", use_dictionary=True) as writer:
                offset = 0
                for i in group:  # one row group per episode, like LeRobot's writer
                    writer.write_table(table.slice(offset, lengths[i]))
                    offset += lengths[i]

        _write_atomic(path, write, durable)

    ep_stats = [_episode_stats(features, e, index[i], info["fps"]) for i, e in enumerate(eps)]
    rows = []
    for g, group in enumerate(groups):
        for i in group:
            row: dict[str, Any] = {
                "episode_index": index[i][0], "tasks": [episodes[i][1]], "length": lengths[i],
                "data/chunk_index": cf[g][0], "data/file_index": cf[g][1],
                "dataset_from_index": index[i][1], "dataset_to_index": index[i][1] + lengths[i],
            }
            for key, st in ep_stats[i].items():
                row.update({f"stats/{key}/{s}": v.tolist() for s, v in st.items()})
            rows.append(row | {"meta/episodes/chunk_index": meta_cf[0], "meta/episodes/file_index": meta_cf[1]})
    episodes_table = pa.Table.from_pylist(rows, schema=_episodes_schema(features))
    _write_atomic(meta_path, lambda p: pq.write_table(episodes_table, p, compression="snappy"), durable)

    if len(task_index) > len(tasks):
        names = list(task_index)
        frame = pd.DataFrame({"task_index": np.arange(len(names), dtype=np.int64)}, index=pd.Index(names, name="task"))
        _write_atomic(root / DEFAULT_TASKS_PATH, frame.to_parquet, durable)

    old = load_stats(root)
    stats = aggregate_stats(([old] if old is not None else []) + ep_stats)
    _write_json(root / STATS_PATH, serialize_dict(stats), durable)

    info["total_episodes"] += len(eps)
    info["total_frames"] += sum(lengths)
    info["total_tasks"] = len(task_index)
    info["splits"] = {"train": f"0:{info['total_episodes']}"}
    _write_json(root / INFO_PATH, info, durable)  # last: the totals commit the batch
    return [i[0] for i in index]
