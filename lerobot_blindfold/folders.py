"""Whose a folder is, for the commands that write into one: ``lerobot-blindfold-experiment`` writes only into an
empty or new folder or an experiment folder of its own, and ``lerobot-blindfold-record`` never into an
experiment's folder (an experiment's datasets live in its ``data/`` folder, never at its top).

An experiment folder is recognised by its marker, ``experiment.json`` at its top, which the experiment writes
before anything else goes in. A folder written before the marker existed is recognised by its ``config.json``:
a JSON object with the experiment's own ``preset``, ``arms`` and ``seeds`` (every version wrote those three; a
LeRobot checkpoint's or policy's ``config.json`` has none of them), and without a LeRobotDataset's
``meta/info.json``. A resume of such a folder writes the marker.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

EXPERIMENT_MARKER = "experiment.json"
MARKER_CONTENT = {"written_by": "lerobot-blindfold-experiment", "format": 1}
LEGACY_CONFIG_KEYS = ("preset", "arms", "seeds")
DATASET_INFO = Path("meta") / "info.json"  # every LeRobotDataset has it


def is_experiment(folder: Path) -> bool:
    """Whether ``folder`` is an experiment's: its marker, or an older experiment's config.json (module docstring)."""
    marker = folder / EXPERIMENT_MARKER
    if marker.is_file():
        return _json_object(marker).get("written_by") == MARKER_CONTENT["written_by"]
    config = _json_object(folder / "config.json")
    return all(key in config for key in LEGACY_CONFIG_KEYS) and not (folder / DATASET_INFO).exists()


def mark_experiment(folder: Path) -> None:
    """Write the marker (atomically: a kill leaves the folder marked or as it was)."""
    marker = folder / EXPERIMENT_MARKER
    if marker.is_file() and is_experiment(folder):
        return
    tmp = marker.with_name(marker.name + ".tmp")
    tmp.write_text(json.dumps(MARKER_CONTENT, indent=1) + "\n")
    os.replace(tmp, marker)


def what_it_holds(folder: Path, ignore: tuple[str, ...] = ()) -> str | None:
    """What ``folder`` holds, in a few words ("a LeRobotDataset (meta/info.json)", "notes.txt", "3 entries (a, b,
    c)"); None when it is empty but for the names in ``ignore``."""
    entries = sorted(p.name for p in folder.iterdir() if p.name not in ignore)
    if not entries:
        return None
    if (folder / DATASET_INFO).is_file():
        return f"a LeRobotDataset ({DATASET_INFO})"
    if len(entries) == 1:
        return entries[0]
    return f"{len(entries)} entries ({', '.join(entries[:3])}{', ...' if len(entries) > 3 else ''})"


def read_only_folder(path: Path) -> Path | None:
    """The folder that writing the folder ``path`` starts in, when it may not be written: ``path`` itself when it
    exists, else the nearest existing folder on the way to it (where it would be made); None when writable."""
    path = path.absolute()
    existing = next(p for p in [path, *path.parents] if p.exists())
    return existing if existing.is_dir() and not os.access(existing, os.W_OK | os.X_OK) else None


def _json_object(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def on_path(err: OSError, folder: Path) -> bool:
    """Whether an OS error is about ``folder``, a path inside it or a folder on the way to it (so that its line
    can name the flag that chose ``folder``)."""
    if err.filename is None:
        return False
    path, folder = Path(os.fsdecode(err.filename)).absolute(), folder.absolute()
    return path == folder or folder in path.parents or path in folder.parents
