"""What a run may do with its --output_dir: write only into a new or empty folder or an experiment folder of its
own (``check_output_dir``), and, in an existing one, what a rerun may change: the checks that keep a resume from
mixing results made with other settings, and the stage timings it adds to (not replaces)."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from lerobot_blindfold.experiments.config import upgrade_config
from lerobot_blindfold.folders import EXPERIMENT_MARKER, is_experiment, read_only_folder, what_it_holds

DRIVER_LOCK = ".driver.lock"  # the running driver's lock file, at the top of its folder

# Settings a rerun on the same output folder may change: they add stages or change how jobs run, never what a
# cached stage holds (steps/epochs may grow: runs continue). Every other field must match the folder's config.json.
RESUMABLE_FIELDS = {"preset", "output_dir", "parallel", "launcher", "ray", "train_launcher", "processes_per_run",
                    "seeds", "arms", "baselines", "steps", "epochs", "stop_patience", "forecast"}


def check_output_dir(out: Path) -> None:
    """Refuse, in one line naming --output_dir and before anything is written, a folder that is not the
    experiment's to write: a file, a folder holding anything but an experiment (a LeRobotDataset, someone's files;
    ``folders.is_experiment`` says what an experiment folder is, older ones included), or one it may not write."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"--output_dir={out} is a file, not a folder; choose another --output_dir")
    if out.is_dir() and not is_experiment(out):
        held = what_it_holds(out, ignore=(DRIVER_LOCK,))
        if held:
            raise ValueError(f"--output_dir={out} holds {held}, not an experiment (no {EXPERIMENT_MARKER}); an "
                             "experiment writes only into a new or empty folder or its own: choose another --output_dir")
    read_only = read_only_folder(out)
    if read_only is not None:
        raise PermissionError(f"cannot write --output_dir={out}: {read_only} is read-only; choose another "
                              "--output_dir or make it writable")


class AccumulatedTimings(dict):
    """Seconds per stage summed over every driver run into the folder: a rerun that only reuses the cache adds
    its fraction of a second to results.json's timings_s instead of replacing the time the work took."""

    def __init__(self, earlier: dict[str, float]) -> None:
        super().__init__(earlier)
        self.earlier = dict(earlier)

    def __setitem__(self, key: str, seconds: float) -> None:
        super().__setitem__(key, self.earlier.get(key, 0.0) + seconds)


def earlier_timings(results_json: Path) -> dict[str, float]:
    """The timings_s of the folder's last results.json; none when it is missing or damaged (it is rewritten)."""
    try:
        timings = json.loads(results_json.read_text()).get("timings_s", {})
    except (OSError, ValueError, AttributeError):
        return {}
    return {k: float(v) for k, v in timings.items() if isinstance(v, (int, float)) and math.isfinite(v)}


def flat(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """A nested config dict with dotted keys (``policy.history``), so a refusal names the exact field."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def check_resume(out: Path, config: dict[str, Any]) -> None:
    """Everything cached in the output folder was made with its config.json: refuse a rerun whose settings
    would change what a cached stage holds, naming the field; seeds, arms, baselines and launchers may change
    (new stages are made, old ones reused), and more --steps continues every run from its last checkpoint.
    `config`: the rerun's config, as ``config.encode_config`` writes it.
    Also refused, naming the file: a cached JSON that does not parse (the resume would stop on it later), and
    a link that leads out of the folder (a resume writes only inside its --output_dir)."""
    path = out / "config.json"
    if not path.exists():
        return
    base = out.resolve()
    for folder, dirs, files in os.walk(out):
        for name in dirs + files:
            entry = Path(folder) / name
            if entry.is_symlink() and not entry.resolve().is_relative_to(base):
                raise ValueError(f"cannot resume {out}: {entry.relative_to(out)} links to "
                                 f"{entry.resolve()}, outside the folder; a resume writes only inside its "
                                 "--output_dir (replace the link by what it points to)")
    cached = [path, *sorted((out / "evals").rglob("*.json")),
              *sorted(out.glob("runs/*/*/early_stop.json"))]
    for cache in cached:
        try:
            json.loads(cache.read_text())
        except (UnicodeDecodeError, json.JSONDecodeError) as err:
            raise ValueError(f"cannot resume {out}: {cache.relative_to(out)} is not valid JSON ({err}); "
                             "delete it to redo that stage") from None
    # A config.json written before the env was nested (--game, --train_levels) compares as the env it stood for.
    old, new = flat(upgrade_config(json.loads(path.read_text()))), flat(config)
    for key in sorted(set(old) | set(new)):
        if key.split(".")[0] not in RESUMABLE_FIELDS and old.get(key) != new.get(key):
            raise ValueError(
                f"cannot resume {out}: --{key}={new.get(key)!r} here but {old.get(key)!r} in its "
                "config.json (its datasets, checkpoints or evaluations were made with that); rerun with the "
                "old value or choose another --output_dir"
            )
    for key in ("steps", "epochs"):
        counted = (old.get("epochs") is None) == (key == "steps")  # the one the runs were trained by
        if counted and old.get("lr_schedule") == "cosine" and new.get(key) != old.get(key):
            # the runs' lr reached zero at their old last step: a longer run would go on at lr 0
            raise ValueError(f"cannot resume {out}: --{key}={new.get(key)} here but {old.get(key)} in its "
                             "config.json, and its runs' cosine lr schedule ends at their last step; keep "
                             f"--{key}={old.get(key)} or choose another --output_dir")
        if counted and (new.get(key) or 0) < (old.get(key) or 0):
            raise ValueError(f"cannot resume {out}: --{key}={new.get(key)} is fewer than the {old.get(key)} "
                             "its runs were trained for; choose another --output_dir")
    if (old.get("epochs") is None) != (new.get("epochs") is None):
        raise ValueError(f"cannot resume {out}: it was trained by "
                         f"{'--steps' if old.get('epochs') is None else '--epochs'}; keep that")
