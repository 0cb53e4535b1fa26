"""An experiment folder is self-contained: a copy or a move of it continues in itself and never writes into its
origin; a resume that would write outside its --output_dir, or build on a damaged cache, is refused in one line
naming the path; user errors on --output_dir and --arms end in one line before anything is written."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from lerobot_blindfold.experiments.run import parse_args, run_experiment
from lerobot_blindfold.record.journal import DatasetLock

from conftest import TINY_EXPERIMENT as TINY
from test_record_safety import _no_root_override, read_only  # noqa: F401  (read_only: a fixture)


def tree(folder: Path) -> dict[str, object]:
    """Every file's bytes and every link's target under ``folder``: "untouched" compares these."""
    out: dict[str, object] = {}
    for path in sorted(folder.rglob("*")):
        rel = str(path.relative_to(folder))
        if path.is_symlink():
            out[rel] = ("link", os.readlink(path))
        elif path.is_file():
            out[rel] = path.read_bytes()
    return out


def newest_checkpoint(run: Path) -> int:
    return max(int(p.name) for p in (run / "checkpoints").glob("[0-9]*"))


@pytest.mark.slow
def test_a_copied_then_moved_experiment_continues_in_itself(tiny_experiment, tmp_path) -> None:
    original, _ = tiny_experiment
    before = tree(original)
    steps = json.loads((original / "config.json").read_text())["steps"]
    fast = [*TINY, "--arms=[informed]", "--seeds=[0]"]  # one run continues (arms and seeds may change on a rerun)

    copy = tmp_path / "copy"
    shutil.copytree(original, copy, symlinks=True)  # as cp -a
    run_experiment([*fast, f"--steps={steps + 4}", f"--output_dir={copy}"])
    assert tree(original) == before  # byte for byte: no checkpoint, no `last` moved, no log line
    run = copy / "runs" / "informed" / "seed0"
    assert newest_checkpoint(run) == steps + 4
    assert (run / "checkpoints" / "last").resolve() == (run / "checkpoints" / f"{steps + 4:06d}").resolve()
    assert re.search(rf"informed \[\d+\] of {steps + 4}\b", (copy / "results.md").read_text())
    taken = json.loads((copy / "results.json").read_text())["timings_s"]["jobs_s"]

    moved = tmp_path / "moved"
    copy.rename(moved)  # its newest train_config.json now names a folder that is gone
    run_experiment([*fast, f"--steps={steps + 8}", f"--output_dir={moved}"])
    run = moved / "runs" / "informed" / "seed0"
    assert newest_checkpoint(run) == steps + 8 and not copy.exists()
    assert tree(original) == before
    config = json.loads((run / "checkpoints" / "last" / "pretrained_model" / "train_config.json").read_text())
    assert config["output_dir"] == str(run.resolve()) and config["dataset"]["root"].startswith(str(moved.resolve()))

    # A rerun that finds everything done keeps the time the work took (timings add up over the runs).
    grown = json.loads((moved / "results.json").read_text())["timings_s"]["jobs_s"]
    assert grown > taken
    stamps = {p: p.stat().st_mtime_ns for p in run.rglob("*.safetensors")}
    run_experiment([*fast, f"--steps={steps + 8}", f"--output_dir={moved}"])
    assert json.loads((moved / "results.json").read_text())["timings_s"]["jobs_s"] >= grown
    assert {p: p.stat().st_mtime_ns for p in run.rglob("*.safetensors")} == stamps
    assert sorted(p.name for p in tmp_path.iterdir()) == ["moved"]  # no lock file beside it
    assert not list(moved.glob("*.lock")) and not list(moved.glob(".*.lock"))


@pytest.mark.slow
def test_a_resume_that_would_write_outside_or_build_on_a_torn_cache_is_refused(tiny_experiment, tmp_path) -> None:
    original, _ = tiny_experiment
    before = tree(original)
    out = tmp_path / "copy"
    shutil.copytree(original, out, symlinks=True)
    shutil.rmtree(out / "data" / "informed")
    (out / "data" / "informed").symlink_to(original / "data" / "informed")  # a "copy" that shares the dataset
    copied = tree(out)
    with pytest.raises(SystemExit, match=rf"^error: cannot resume {re.escape(str(out))}: data/informed links to "
                                         rf"{re.escape(str(original.resolve()))}/data/informed, outside the folder"):
        run_experiment([*TINY, f"--output_dir={out}"])
    assert tree(out) == copied and tree(original) == before

    (out / "data" / "informed").unlink()
    shutil.copytree(original / "data" / "informed", out / "data" / "informed")
    torn = out / "evals" / "informed" / "seed0" / "00000004.json"
    torn.write_text('{"train_levels": {"sco')  # as a disk that filled up mid-write would leave it
    copied = tree(out)
    with pytest.raises(SystemExit, match=rf"^error: cannot resume {re.escape(str(out))}: evals/informed/seed0/00000004.json is not "
                                         r"valid JSON \(.*\); delete it to redo that stage$"):
        run_experiment([*TINY, f"--output_dir={out}"])
    assert tree(out) == copied

    # A second driver is told it is one, with the experiment's flag (not the recorder's words).
    with DatasetLock(out, path=out / ".driver.lock"), pytest.raises(
            SystemExit, match=rf"^error: {re.escape(str(out))} is being written by another lerobot-blindfold-experiment "
                              rf"\(pid {os.getpid()}, .*\); wait for it to finish or choose another --output_dir$"):
        run_experiment([*TINY, f"--output_dir={out}"])


def test_user_errors_on_output_dir_and_arms_are_one_line_before_anything(tmp_path, read_only) -> None:  # noqa: F811
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder")
    with pytest.raises(SystemExit, match=rf"^error: --output_dir={re.escape(str(a_file))} is a file, not a folder; choose another "
                                         r"--output_dir$"):
        run_experiment(["--preset=maze-tiny", f"--output_dir={a_file}"])
    for arm in ("blindfolded@nan", "blindfolded@inf"):  # nan passed `radius <= 0` and failed after the baselines
        with pytest.raises(SystemExit, match=rf"arm '{arm}': --blindfold.radius={arm[12:]} must be a finite number > 0"):
            parse_args(["--preset=maze-tiny", f"--arms=[informed,{arm}]", f"--output_dir={tmp_path / 'x'}"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]

    parent = tmp_path / "ro"
    parent.mkdir()
    read_only(parent)
    proc = subprocess.run([sys.executable, "-m", "lerobot_blindfold.experiments.run", "--preset=maze-tiny",
                           f"--output_dir={parent / 'exp'}"], env={**os.environ, "HF_HUB_OFFLINE": "1"},
                          capture_output=True, text=True, timeout=300, preexec_fn=_no_root_override)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == (f"error: cannot write --output_dir={parent / 'exp'}: {parent} is "
                                                    "read-only; choose another --output_dir or make it writable")
    assert list(parent.iterdir()) == []
