"""A signal to the experiment's driver alone (issue 34: ``kill PID``, ``timeout``, a process manager; not Ctrl-C
to the whole process group) stops it and every child at once: a recording puts its finished episodes into its
dataset, a training is stopped rather than waited for; the driver prints the command that resumes, and the
resumed experiment gives the results of one never interrupted."""

from __future__ import annotations

import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import TINY_EXPERIMENT as TINY

BOUND_S = 600  # a bound on each wait only (a busy machine starts LeRobot slowly); nothing is timed


def descendants(pid: int) -> dict[int, list[str]]:
    """The live processes below ``pid`` (children, theirs, ...) with their command lines, read from /proc."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue
        children.setdefault(int(text[text.rindex(")") + 2:].split()[1]), []).append(int(stat.parent.name))
    out: dict[int, list[str]] = {}
    todo = [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            if child not in out and alive(child):
                try:
                    out[child] = Path(f"/proc/{child}/cmdline").read_bytes().decode(errors="replace").split("\0")
                except OSError:
                    continue
                todo.append(child)
    return out


def alive(pid: int) -> bool:
    """Running, not a zombie (a dead child not yet reaped)."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return text[text.rindex(")") + 2] != "Z"


def start_driver(out: Path, log: Path) -> subprocess.Popen:
    # Its own session: the signal goes to its pid alone, as `kill PID` sends it. SIGINT as a terminal gives it (a
    # shell's background job inherits it ignored, and Python then never raises KeyboardInterrupt).
    with open(log, "w") as fh:
        return subprocess.Popen([sys.executable, "-m", "lerobot_blindfold.experiments.run", *TINY,
                                 f"--output_dir={out}"], stdout=fh, stderr=subprocess.STDOUT, text=True,
                                env={**os.environ, "HF_HUB_OFFLINE": "1"}, start_new_session=True,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def signal_when(proc: subprocess.Popen, signum: int, ready) -> dict[int, list[str]]:
    """Send ``signum`` to the driver's pid once ``ready(its descendants)``; its descendants then. Waits for its end."""
    deadline = time.monotonic() + BOUND_S
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            children = descendants(proc.pid)
            if ready(children):
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the driver ended before the moment to signal it"
        os.kill(proc.pid, signum)
        proc.wait(timeout=BOUND_S)
    finally:
        if proc.poll() is None:
            proc.kill()
    return children


def training(children: dict[int, list[str]]) -> list[Path]:
    """The output folders of the lerobot-train processes among ``children``."""
    return [Path(arg.split("=", 1)[1]) for cmd in children.values() if any(a.endswith("lerobot-train") for a in cmd)
            for arg in cmd if arg.startswith("--output_dir=")]


@pytest.mark.slow
def test_a_signal_to_the_driver_alone_stops_every_child_and_the_rerun_resumes(tiny_experiment, tmp_path) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    out, log = tmp_path / "exp", tmp_path / "driver.log"
    resume = f"to continue from it, run: {shlex.join(['lerobot-blindfold-experiment', *TINY, f'--output_dir={out}'])}"

    # SIGTERM while the demonstrations are recorded (in the driver's worker threads): the recorders stop and put
    # what they finished into their datasets; the driver ends with the command that continues.
    finished: dict[Path, int] = {}

    def recorded(_) -> bool:  # an episode is in a dataset's journal (the recorder appends 50 at a time)
        finished.update((root, len(list(root.glob(".journal/*.npz")))) for root in out.glob("data/[!.]*"))
        return any(finished.values())

    proc = start_driver(out, log)
    children = signal_when(proc, signal.SIGTERM, recorded)
    lines = log.read_text().strip().splitlines()
    assert proc.returncode == 128 + signal.SIGTERM and lines[-1].startswith("error: interrupted (SIGTERM); ")
    assert lines[-1].endswith(resume) and "Traceback" not in log.read_text(), lines[-5:]
    assert not [pid for pid in children if alive(pid)]
    kept = 0
    for root, journaled in finished.items():
        meta = json.loads((root / "meta" / "blindfold.json").read_text())
        assert not list(root.glob(".journal/*.npz")) and not (root / ".snapshot").exists(), root
        assert len(meta["episodes"]) >= journaled  # what it had finished is in the dataset, which loads
        if meta["episodes"]:  # a recorder stopped before its first episode has nothing LeRobot could load yet
            assert LeRobotDataset(f"local/{root.name}", root=root).num_episodes == len(meta["episodes"])
        kept += len(meta["episodes"])
    assert kept > 0

    # SIGINT while lerobot-train runs: the trainings are stopped, not waited for (they would go on to their last
    # step; lerobot-train takes seconds to start, so a stopped one has not got far).
    proc = start_driver(out, log)
    children = signal_when(proc, signal.SIGINT, training)
    lines = log.read_text().strip().splitlines()
    assert proc.returncode == 130 and lines[-1].startswith("error: interrupted (Ctrl-C); "), lines[-5:]
    assert lines[-1].endswith(resume) and "Traceback" not in log.read_text()
    assert not [pid for pid in children if alive(pid)]
    runs = training(children)
    assert runs and not [run for run in runs if (run / "checkpoints" / "000008").exists()], runs

    # The same command again resumes to the very results of an experiment never interrupted.
    proc = start_driver(out, log)
    assert proc.wait(timeout=BOUND_S) == 0, log.read_text()[-3000:]
    _, expected = tiny_experiment
    got = json.loads((out / "results.json").read_text())
    for name, arm in expected["arms"].items():
        for key in ("demonstrations", "exploration", "frames", "curves", "final_scores", "final_episode_successes"):
            assert got["arms"][name][key] == json.loads(json.dumps(arm[key])), (name, key)
    assert got["baselines"] == json.loads(json.dumps(expected["baselines"]))
    # maze-tiny's scores measure nothing, and the console and the table say so.
    assert "note: maze-tiny is a pipeline check" in log.read_text().strip().splitlines()[-1]
    assert "maze-tiny is a pipeline check" in (out / "results.md").read_text().split("\n| arm |")[0]
