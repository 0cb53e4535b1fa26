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
from contextlib import AbstractContextManager as ContextManager
from pathlib import Path
from typing import Any

import numpy as np

from lerobot_blindfold.interrupts import held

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
    # allow_nan=False: Infinity or NaN would make a file no JSON reader accepts; fail before writing it instead.
    _atomic_write_bytes(path, json.dumps(obj, indent=1, sort_keys=True, allow_nan=False).encode())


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
    """One writer per folder: an exclusive ``fcntl.flock`` on a lock file (``<parent>/.<name>.lock`` unless ``path``
    names another), held for the whole run. The OS drops the lock when the process dies, even by SIGKILL, so a
    stale file never blocks a resume; the holder deletes the file as it lets go, so a finished run and a refused
    one leave none behind. ``holder`` and ``flag`` word the refusal for the command that takes it."""

    def __init__(self, root: Path, path: Path | None = None, holder: str = "another recorder",
                 flag: str = "--dataset.root") -> None:
        self.root = root
        self.path = path or root.parent / f".{root.name}.lock"
        self.holder, self.flag = holder, flag
        self._fd: int | None = None

    def __enter__(self) -> DatasetLock:
        import fcntl

        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)  # OSError (a read-only folder): the caller's
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                pid = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
                os.close(fd)  # the file is the holder's: it stays, and we created nothing
                raise DatasetBusyError(
                    f"{self.root} is being written by {self.holder} (pid {pid}, lock {self.path}); "
                    f"wait for it to finish or choose another {self.flag}"
                ) from None
            # A holder that let go between our open and our flock deleted the file we locked: lock the new one,
            # or two processes would each hold a lock on a different file of the same name.
            try:
                if os.stat(self.path).st_ino == os.fstat(fd).st_ino:
                    break
            except FileNotFoundError:
                pass
            os.close(fd)
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        self._fd = fd
        return self

    def __exit__(self, *exc: object) -> None:
        import fcntl

        if self._fd is None:
            return
        try:  # delete while still holding it: whoever opens the name next makes a fresh file
            os.unlink(self.path)
        except OSError:  # gone already, or its folder became read-only: the lock is released all the same
            pass
        fcntl.flock(self._fd, fcntl.LOCK_UN)
        os.close(self._fd)
        self._fd = None


class DatasetBusyError(RuntimeError):
    """Another process holds the dataset's lock."""


def _read_json(root: Path, rel: str, action: str) -> Any:
    """``root/rel`` parsed, or a one-line ValueError naming the file (missing, unreadable, not JSON)."""
    path = root / rel
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"cannot {action} {root}: {rel} is missing") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"cannot {action} {root}: {rel} is not valid JSON ({err})") from None


def read_meta(root: Path, action: str = "resume") -> dict[str, Any]:
    """``meta/blindfold.json`` of the dataset at ``root``, checked to hold what the recorder writes there (the
    settings and a row per episode); ``action`` ("resume", "read") words the refusal."""
    rel = f"meta/{META_FILE}"
    if not (root / rel).is_file():
        raise FileNotFoundError(f"{root} is not a lerobot-blindfold dataset (no {rel})")
    meta = _read_json(root, rel, action)
    required = {"env": dict, "expert": dict, "blindfold": dict, "episodes": list}
    for key, kind in required.items():
        if not isinstance(meta, dict) or not isinstance(meta.get(key), kind):
            raise ValueError(f"cannot {action} {root}: {rel} has no {key!r} {kind.__name__}; it is not a "
                             "recording's meta")
    if not all(isinstance(ep, dict) and {"name", "success"} <= ep.keys() for ep in meta["episodes"]):
        raise ValueError(f"cannot {action} {root}: {rel} has an episode row without 'name' and 'success'")
    return meta


def check_consistent(root: Path, meta_rows: int, action: str = "resume") -> None:
    """Refuse to build on (or read) a dataset whose files disagree: every parquet file must have a readable
    footer, the data files' rows must add up to info.json's total_frames, the episode files' to total_episodes,
    and blindfold.json must hold one row per episode. ``action`` ("resume", "read") words the refusal."""
    import pyarrow.parquet as pq

    info = _read_json(root, "meta/info.json", action)
    for key in ("total_frames", "total_episodes"):
        if not isinstance(info, dict) or not isinstance(info.get(key), int):
            raise ValueError(f"cannot {action} {root}: meta/info.json has no integer {key!r}")

    def rows(sub: str) -> int:
        total = 0
        for path in sorted((root / sub).rglob("*.parquet")):
            try:
                total += pq.read_metadata(path).num_rows
            except Exception as err:  # noqa: BLE001  (pyarrow raises several kinds for a torn file)
                raise ValueError(f"cannot {action} {root}: {path.relative_to(root)} is unreadable ({err})") from None
        return total

    for sub, key in (("data", "total_frames"), ("meta/episodes", "total_episodes")):
        found = rows(sub)
        if found != info[key]:
            raise ValueError(f"cannot {action} {root}: {sub}/ holds {found} rows but meta/info.json says "
                             f"{key}={info[key]}")
    if meta_rows != info["total_episodes"]:
        raise ValueError(f"cannot {action} {root}: meta/{META_FILE} lists {meta_rows} episodes but meta/info.json "
                         f"says total_episodes={info['total_episodes']}")


# -- leaving the file system as it was -----------------------------------------------------------------------
def first_missing(path: Path) -> Path | None:
    """The outermost of ``path`` and its ancestors that does not exist yet (what ``mkdir -p path`` would make)."""
    missing = None
    for folder in [path.absolute(), *path.absolute().parents]:
        if folder.exists():
            break
        missing = folder
    return missing


def remove_made(path: Path, made: Path | None) -> None:
    """Undo ``mkdir -p path`` up to ``made`` (``first_missing`` before it), removing only empty folders: a file
    another process put there since keeps its folder."""
    if made is None:
        return
    for folder in [path.absolute(), *path.absolute().parents]:
        try:
            folder.rmdir()
        except OSError:
            return
        if folder == made.absolute():
            return


def uninterrupted() -> ContextManager[None]:
    """Hold Ctrl-C off for the block (a batch append is made whole or not at all), then deliver it; in a worker
    thread (the experiment's recordings) the same for the experiment's stop (``interrupts.held``)."""
    return held()


def os_error_line(err: OSError) -> str:
    """An OS error as one line naming its path: our own refusals carry their sentence, the system's a path."""
    if err.filename is None:
        return str(err)
    paths = " -> ".join(str(p) for p in (err.filename, err.filename2) if p is not None)
    return f"{paths}: {err.strerror or err}"
