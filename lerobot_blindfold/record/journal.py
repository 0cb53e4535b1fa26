"""Crash-safe recording: finished episodes go to a journal first, then into the LeRobotDataset in batches.

LeRobot's writer keeps parquet files open (no footer until ``finalize()``) and buffers episode metadata, so a
killed process leaves a dataset that cannot be loaded (huggingface/lerobot#2495). Here every finished
episode is written atomically to ``<root>/.journal/`` (npz + rename) before anything else; a batch of them
is then appended to the dataset between a snapshot of its consistent state and ``finalize()``. A crash
inside that window is undone on the next start by restoring the snapshot, and the journal is replayed.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

JOURNAL_DIR = ".journal"
DISCARDED_FILE = "discarded.jsonl"  # one JSON line per attempt not kept (keep_failed=false)
SNAPSHOT_DIR = ".snapshot"
META_FILE = "blindfold.json"  # meta/<this>: the recording's settings and one row per episode
SNAPSHOT_META = ("info.json", "stats.json", "tasks.parquet", META_FILE)


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def atomic_write_json(path: Path, obj: Any) -> None:
    _atomic_write_bytes(path, json.dumps(obj, indent=1, sort_keys=True).encode())


class Journal:
    """Finished-but-not-yet-in-the-dataset episodes (and failed attempts, so a resume skips them)."""

    def __init__(self, root: Path) -> None:
        self.dir = root / JOURNAL_DIR
        self.dir.mkdir(parents=True, exist_ok=True)
        self.failed_log = self.dir / DISCARDED_FILE

    def add(self, name: str, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        """Store one finished episode under ``name`` (unique per planned episode)."""
        import io

        buf = io.BytesIO()
        np.savez(buf, **arrays, __meta__=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8))
        _atomic_write_bytes(self.dir / f"{name}.npz", buf.getvalue())

    def discard(self, meta: dict[str, Any]) -> None:
        """Log an attempt that was not kept (a failed episode with ``keep_failed=false``)."""
        with open(self.failed_log, "a") as f:
            f.write(json.dumps(meta) + "\n")
            f.flush()
            os.fsync(f.fileno())

    def discarded(self) -> list[dict[str, Any]]:
        return discarded_attempts(self.dir.parent)

    def pending(self) -> list[Path]:
        return sorted(self.dir.glob("*.npz"))

    @staticmethod
    def load(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files if k != "__meta__"}
            meta = json.loads(z["__meta__"].tobytes().decode())
        return arrays, meta

    def __iter__(self) -> Iterator[tuple[Path, dict[str, np.ndarray], dict[str, Any]]]:
        for path in self.pending():
            arrays, meta = self.load(path)
            yield path, arrays, meta


def take_snapshot(root: Path) -> None:
    """Remember the dataset's consistent state: its meta files and the list of every file under it."""
    snap = root / SNAPSHOT_DIR
    if snap.exists():
        shutil.rmtree(snap)
    tmp = root / (SNAPSHOT_DIR + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    for name in SNAPSHOT_META:
        src = root / "meta" / name
        if src.exists():
            shutil.copy2(src, tmp / name)
    files = sorted(str(p.relative_to(root)) for p in _dataset_files(root))
    (tmp / "files.json").write_text(json.dumps(files))
    os.replace(tmp, snap)


def drop_snapshot(root: Path) -> None:
    shutil.rmtree(root / SNAPSHOT_DIR, ignore_errors=True)


def restore_snapshot(root: Path) -> bool:
    """Undo a batch append that was interrupted; True if there was one to undo."""
    snap = root / SNAPSHOT_DIR
    if not snap.exists():
        shutil.rmtree(root / (SNAPSHOT_DIR + ".tmp"), ignore_errors=True)
        return False
    keep = set(json.loads((snap / "files.json").read_text()))
    for path in _dataset_files(root):
        if str(path.relative_to(root)) not in keep:
            path.unlink()
    for name in SNAPSHOT_META:
        saved = snap / name
        target = root / "meta" / name
        if saved.exists():
            shutil.copy2(saved, target)
        elif target.exists():
            target.unlink()
    shutil.rmtree(root / "images", ignore_errors=True)  # LeRobot's staging PNGs of the lost batch
    drop_snapshot(root)
    return True


def _dataset_files(root: Path) -> Iterator[Path]:
    for sub in ("data", "meta", "videos"):
        base = root / sub
        if base.exists():
            yield from (p for p in base.rglob("*") if p.is_file())


def discarded_attempts(root: Path) -> list[dict[str, Any]]:
    """The attempts a recording at ``root`` did not keep (read only; nothing is created)."""
    path = root / JOURNAL_DIR / DISCARDED_FILE
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:  # a torn last line from a kill mid-write
            continue
    return out


class DatasetLock:
    """One writer per dataset root: an exclusive ``fcntl.flock`` on ``<parent>/.<name>.lock``, held for the whole
    recording (the OS drops it when the process dies, even by SIGKILL, so a stale lock never blocks a resume)."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.path = root.parent / f".{root.name}.lock"
        self._fh: Any = None

    def __enter__(self) -> DatasetLock:
        import fcntl

        self.path.parent.mkdir(parents=True, exist_ok=True)
        fh = open(self.path, "a+")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip() or "unknown"
            fh.close()
            raise DatasetBusyError(
                f"{self.root} is being written by another recorder (pid {holder}, lock {self.path}); "
                "wait for it to finish or choose another --dataset.root"
            ) from None
        fh.seek(0)
        fh.truncate()
        fh.write(str(os.getpid()))
        fh.flush()
        self._fh = fh
        return self

    def __exit__(self, *exc: object) -> None:
        import fcntl

        fcntl.flock(self._fh, fcntl.LOCK_UN)
        self._fh.close()


class DatasetBusyError(RuntimeError):
    """Another process holds the dataset's lock."""


def check_consistent(root: Path, meta_rows: int) -> None:
    """Refuse to build on a dataset whose files disagree: every parquet file must have a readable footer, the
    data files' rows must add up to info.json's total_frames, the episode files' to total_episodes, and
    blindfold.json must hold one row per episode."""
    import pyarrow.parquet as pq

    info = json.loads((root / "meta" / "info.json").read_text())

    def rows(sub: str) -> int:
        total = 0
        for path in sorted((root / sub).rglob("*.parquet")):
            try:
                total += pq.read_metadata(path).num_rows
            except Exception as err:  # noqa: BLE001  (pyarrow raises several kinds for a torn file)
                raise ValueError(f"cannot resume {root}: {path.relative_to(root)} is unreadable ({err})") from None
        return total

    for sub, key in (("data", "total_frames"), ("meta/episodes", "total_episodes")):
        found = rows(sub)
        if found != info[key]:
            raise ValueError(f"cannot resume {root}: {sub}/ holds {found} rows but meta/info.json says {key}={info[key]}")
    if meta_rows != info["total_episodes"]:
        raise ValueError(f"cannot resume {root}: meta/blindfold.json lists {meta_rows} episodes but meta/info.json "
                         f"says total_episodes={info['total_episodes']}")
