"""The experiment on a real local Ray (2 CPUs): the same scores as the local launcher, a killed worker retried,
a killed driver resumed, and no lerobot-train outliving the process that started it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lerobot_blindfold.experiments.launch import training_steps
from lerobot_blindfold.experiments.run import run_experiment

pytest.importorskip("ray")

from conftest import TINY_EXPERIMENT as TINY
# One long-ish training (a few seconds of steps after lerobot-train's start-up) to kill things in.
KILLABLE = [*TINY, "--arms=[informed]", "--seeds=[0]", "--baselines=[]", "--steps=600"]


def _processes_with(*texts: str) -> dict[int, int]:
    """``{pid: parent pid}`` of the live processes whose command line contains every one of ``texts``."""
    found = {}
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            if all(t in cmdline for t in texts) and "Z" not in (proc / "stat").read_text().split(")")[-1].split()[0]:
                found[int(proc.name)] = int((proc / "stat").read_text().split(")")[-1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
    return found


def _wait_for(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.5)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


def _scores(results: dict) -> dict:
    return {
        "arms": {name: (arm["final"], arm["curves"]) for name, arm in results["arms"].items()},
        "baselines": {name: b["final"] for name, b in results["baselines"].items()},
    }


@pytest.mark.slow
def test_ray_launcher_gives_the_local_launchers_scores(tmp_path, tiny_experiment) -> None:
    _, local = tiny_experiment
    on_ray = run_experiment([*TINY, "--launcher=ray", f"--output_dir={tmp_path / 'ray'}"])
    assert json.loads(json.dumps(_scores(on_ray))) == json.loads(json.dumps(_scores(local)))
    assert json.loads((tmp_path / "ray" / "results.json").read_text())["config"]["launcher"] == "ray"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc; children die by PR_SET_PDEATHSIG")
@pytest.mark.slow
def test_killed_ray_worker_is_retried_and_killed_driver_resumes(tmp_path) -> None:
    out = tmp_path / "exp"
    cmd = [str(Path(sys.executable).with_name("lerobot-blindfold-experiment")), *KILLABLE, "--launcher=ray",
           f"--output_dir={out}"]
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    driver = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    try:
        marker = ("lerobot-train", f"{out}/runs/informed/seed0")
        trainer = _wait_for(lambda: _processes_with(*marker), 240, "lerobot-train to start")
        (pid, worker), = trainer.items()
        _wait_for(lambda: training_steps(out).get("informed/seed0", (0, 0))[0] > 0, 240, "training steps")
        os.kill(worker, signal.SIGKILL)  # the Ray worker running the job dies mid-training
        _wait_for(lambda: pid not in _processes_with(*marker), 30, "the orphaned lerobot-train to die with its worker")
        retried = _wait_for(lambda: _processes_with(*marker), 240, "Ray to retry the job")
        assert pid not in retried
        os.kill(driver.pid, signal.SIGKILL)  # now the driver dies
        driver.wait(30)
        _wait_for(lambda: not _processes_with(str(out)), 60, "every process of the killed experiment to exit")
    finally:
        if driver.poll() is None:
            driver.kill()

    results = run_experiment([*KILLABLE, "--launcher=ray", f"--output_dir={out}"])  # resumes from the folder
    informed = results["arms"]["informed"]
    assert informed["final_step"] == 600 and informed["curves"]["train_levels"]["steps"] == [300, 600]
    for step in (300, 600):
        assert (out / "evals" / "informed" / "seed0" / f"{step:08d}.json").exists()


def test_a_free_local_worker_takes_the_costliest_ready_job(tmp_path) -> None:
    from types import SimpleNamespace

    from lerobot_blindfold.experiments.launch import Job, run_local

    started: list[str] = []

    def work(cfg, name, *deps):
        started.append(name)
        return name

    def steps(cfg, name, *deps):
        return {"short": 1, "long": 3, "mid": 2}[name.split("-")[0]]

    jobs = [Job(("record",), work, ("record",)), Job(("baseline",), work, ("baseline",))]
    jobs += [Job((n,), work, (n,), after=(("record",),), cost=steps) for n in ("short-0", "short-1", "long-0", "mid-0")]
    progress = SimpleNamespace(finished=lambda key: None, running=lambda out: {})
    results = run_local(SimpleNamespace(parallel=1), tmp_path, jobs, progress)
    assert started == ["record", "long-0", "mid-0", "short-0", "short-1", "baseline"]  # ties: the listed order
    assert set(results) == {j.key for j in jobs}
    # A ready job that others wait on (informed-ext's recording, after the first two) goes before any training.
    started.clear()
    jobs = [Job(("record",), work, ("record",)), Job(("record-ext",), work, ("record-ext",), after=(("record",),))]
    jobs += [Job((n,), work, (n,), after=(("record",),), cost=steps) for n in ("long-0", "mid-0")]
    jobs += [Job(("short-ext",), work, ("short-ext",), after=(("record-ext",),), cost=steps)]
    run_local(SimpleNamespace(parallel=1), tmp_path, jobs, progress)
    assert started == ["record", "record-ext", "long-0", "mid-0", "short-ext"]
