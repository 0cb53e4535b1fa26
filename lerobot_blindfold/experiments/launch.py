"""Where the experiment's jobs run: side by side on this machine (``--launcher=local``, the default) or as Ray
tasks on a Ray cluster (``--launcher=ray``).

A job is one of: record one arm's demonstrations, train one (arm, seed) and evaluate its checkpoints, evaluate one
random baseline. Each job is a plain function of the experiment's config; every stage it runs writes its result
into the output folder atomically and is skipped when that result is already there, so the folder is the single
source of truth: a killed driver or a lost worker resumes from it (Ray re-runs a job whose worker died).
Children (lerobot-train, the evaluation process) die with the worker that started them (``child_preexec``).

SIGINT or SIGTERM to the driver (``stop_on_signals``; a Ctrl-C, ``kill PID``, ``timeout``, a process manager) stops
the local launcher's jobs at once rather than waiting for them: every child is terminated (each runs in its own
process group, ``run_child``, so its own children go too) and every job thread gets a KeyboardInterrupt
(``interrupts``: a recording puts the episodes it finished into its dataset). What the jobs finished is on disk;
a rerun resumes from it.
"""

from __future__ import annotations

import ctypes
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Protocol

from lerobot_blindfold.interrupts import interrupt_threads, interruptible

LAUNCHERS = ("local", "ray")
POLL_S = 2.0  # how often the driver refreshes the running trainings' steps
STOP_GRACE_S = 5.0  # after SIGTERM, how long a stopped child (and a job thread) may take before SIGKILL


@dataclass
class RayConfig:
    """``--launcher=ray`` settings."""

    address: str | None = None
    """None: start a Ray on this machine with `parallel` CPUs; "auto": join the running cluster (``ray start
    --head`` on one machine, ``ray start --address=HEAD:6379`` on the others); or "HOST:PORT"."""
    cpus_per_job: float = 1.0
    """CPUs Ray reserves for each job (each job's processes are single-threaded)."""
    gpus_per_run: float = 0.0
    """GPUs Ray reserves for each training job; a fraction lets several runs share one device (0.25: four)."""
    max_retries: int = 3
    """Times Ray re-runs a job whose worker died or that failed; it resumes from what is on disk."""

    def __post_init__(self) -> None:
        if self.cpus_per_job <= 0:
            raise ValueError(f"ray.cpus_per_job={self.cpus_per_job} must be > 0")
        if self.gpus_per_run < 0:
            raise ValueError(f"ray.gpus_per_run={self.gpus_per_run} must be >= 0")
        if self.max_retries < 0:
            raise ValueError(f"ray.max_retries={self.max_retries} must be >= 0")


class LaunchSettings(Protocol):
    """What the launchers read of an experiment's config (`experiments.config.ExperimentConfig`, which imports
    this module: naming the fields here keeps the import one way). Jobs get the whole config, untouched."""

    launcher: str
    parallel: int
    processes_per_run: int
    ray: RayConfig


# -- children that die with their parent --------------------------------------------------------------------------
_PR_SET_PDEATHSIG = 1
_libc = ctypes.CDLL(None, use_errno=True) if sys.platform.startswith("linux") else None


def child_preexec() -> Callable[[], None] | None:
    """A ``preexec_fn`` that makes a child get SIGTERM when the process that started it dies (even by SIGKILL),
    so a killed driver or Ray worker leaves no lerobot-train writing into the output folder (Linux only)."""
    if _libc is None:
        return None
    parent = os.getpid()
    prctl = _libc.prctl

    def preexec() -> None:
        prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
        if os.getppid() != parent:  # the parent died before prctl took effect
            os._exit(1)

    return preexec


_children: dict[int, subprocess.Popen] = {}  # the live children of this process's jobs, by pid (= process group)
_children_lock = threading.Lock()
_stopping = threading.Event()


def run_child(cmd: list[str], log: IO, env: dict[str, str]) -> int:
    """Run one child (lerobot-train, an evaluation) to its end, its output into ``log``; its exit status. It runs
    in a process group of its own, which ``stop_children`` ends whole, and dies with the thread that started it
    (``child_preexec``). Once the driver is stopping, no child starts and a finished wait raises KeyboardInterrupt."""
    with _children_lock:
        if _stopping.is_set():
            raise KeyboardInterrupt
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, env=env,
                                preexec_fn=child_preexec(), process_group=0)
        _children[proc.pid] = proc
    try:
        code = proc.wait()
    finally:
        with _children_lock:
            _children.pop(proc.pid, None)
        if proc.poll() is None:  # this thread was interrupted while its child runs: the child goes with it
            _signal_group(proc.pid, signal.SIGKILL)
            proc.wait()
    if _stopping.is_set():
        raise KeyboardInterrupt
    return code


def stop_children(grace_s: float = STOP_GRACE_S) -> None:
    """End every child of this process's jobs and its process group: SIGTERM, then SIGKILL after ``grace_s``."""
    with _children_lock:
        _stopping.set()
        groups = list(_children)
    for pid in groups:
        _signal_group(pid, signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    while groups and time.monotonic() < deadline:
        groups = [pid for pid in groups if _group_alive(pid)]
        time.sleep(0.05)
    for pid in groups:
        _signal_group(pid, signal.SIGKILL)


def _signal_group(pgid: int, signum: int) -> None:
    try:
        os.killpg(pgid, signum)
    except (ProcessLookupError, PermissionError):
        pass


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM reached the driver (``stop_on_signals``)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@contextmanager
def stop_on_signals() -> Iterator[None]:
    """For the block, SIGINT and SIGTERM (unless they were ignored when the process started, as ``nohup`` and a
    shell's background jobs have it) raise ``Interrupted`` in the main thread; a second one during the stop that
    follows is ignored, so the stop finishes. Elsewhere than the main thread the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    fired: list[int] = []

    def handler(signum: int, frame: Any) -> None:
        if not fired:
            fired.append(signum)
            raise Interrupted(signum)

    previous = {}
    for signum in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(signum) is not signal.SIG_IGN:
            previous[signum] = signal.signal(signum, handler)
    try:
        yield
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


@contextmanager
def exit_past_lingering_threads() -> Iterator[None]:
    """A SystemExit from the block ends the process even while a job thread has not unwound within the stop's
    grace (the interpreter would wait for it at exit): its message printed, then ``os._exit``."""
    try:
        yield
    except SystemExit as stop:
        if any(t.is_alive() and not t.daemon for t in threading.enumerate() if t is not threading.main_thread()):
            if isinstance(stop.code, str):
                print(stop.code, file=sys.stderr)
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(stop.code if isinstance(stop.code, int) else 1)
        raise


# -- progress of the running trainings ----------------------------------------------------------------------------
_STEP = re.compile(rb"(\d+)/(\d+) \[")


def training_steps(out: Path, fresh_s: float = 120.0) -> dict[str, tuple[int, int]]:
    """``{"arm/seedN": (step, steps)}`` of the trainings whose lerobot-train log moved in the last ``fresh_s``
    seconds and has not finished, read from the tail of the logs (the output folder is shared on a cluster)."""
    running = {}
    now = time.time()
    for log in sorted((out / "runs").glob("*/*.train.log")):
        try:
            if now - log.stat().st_mtime > fresh_s:
                continue
            with open(log, "rb") as fh:
                fh.seek(max(0, log.stat().st_size - 4096))
                matches = _STEP.findall(fh.read())
        except OSError:
            continue
        if matches:
            step, total = map(int, matches[-1])
            if step < total:
                running[f"{log.parent.name}/{log.name.split('.')[0]}"] = (step, total)
    return running


def _describe(running: dict[str, tuple[int, int]]) -> str:
    return ", ".join(f"{name} {step}/{total}" for name, (step, total) in running.items())


class JobProgress:
    """The experiment's progress bar: a tick per finished job, the running trainings' steps beside it.
    (``forecast.JobCosts`` ticks in forecast seconds instead, so the bar's remaining time means something.)"""

    def __init__(self, bar: Any) -> None:
        self.bar = bar

    def finished(self, key: tuple) -> None:
        self.bar.update()

    def running(self, out: Path) -> dict[str, tuple[int, int]]:
        steps = training_steps(out)
        self.bar.set_postfix_str(_describe(steps), refresh=True)
        return steps


# -- the jobs ------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Job:
    """One unit of work: ``fn(cfg, *args, *results of the jobs named in after)`` (a training job comes after the
    record job of its arm and gets its dataset path); ``training``: a training run (it reserves `ray.gpus_per_run`, a CPU per process)."""

    key: tuple
    fn: Callable[..., Any]
    args: tuple = ()
    after: tuple = ()
    training: bool = False
    cost: Callable[..., float] | None = None
    """Its expected work, called like ``fn`` once it is ready (a training job: its steps); None: 0."""

    def expected_cost(self, cfg: LaunchSettings, results: dict[tuple, Any]) -> float:
        return self.cost(cfg, *self.args, *(results[k] for k in self.after)) if self.cost else 0.0


def run_local(cfg: LaunchSettings, out: Path, jobs: list[Job], progress: JobProgress) -> dict[tuple, Any]:
    """Run ``jobs`` in dependency order on ``cfg.parallel`` threads, each driving single-threaded children. A
    free worker takes a ready job that others wait on first (informed-ext's recording: behind the trainings it
    left its 5 runs to the end of maze-table8), then the costliest (longest first: with --epochs a blindfolded run
    has ~3x the steps of an informed one, and started last it would run alone while the other workers idle). A KeyboardInterrupt (the
    driver's SIGINT or SIGTERM) stops the running jobs (``stop_jobs``) instead of waiting for them."""
    results: dict[tuple, Any] = {}
    waiting = list(jobs)
    running: dict[Future, Job] = {}
    _stopping.clear()
    pool = ThreadPoolExecutor(max_workers=cfg.parallel)
    try:
        while waiting or running:
            ready = [j for j in waiting if all(k in results for k in j.after)]
            needed = {k for j in waiting for k in j.after}  # a job others wait on (a recording) goes first
            ready.sort(key=lambda j: (j.key not in needed, -j.expected_cost(cfg, results)))  # stable: ties listed
            for job in ready[: max(0, cfg.parallel - len(running))]:
                waiting.remove(job)
                running[pool.submit(_interruptible, job.fn, cfg, *job.args, *(results[k] for k in job.after))] = job
            done, _ = wait(running, timeout=POLL_S, return_when=FIRST_COMPLETED)
            for fut in done:
                key = running.pop(fut).key
                results[key] = fut.result()
                progress.finished(key)
            progress.running(out)
    except KeyboardInterrupt:
        stop_jobs(list(running))
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    except BaseException:
        try:  # an error in one job: the others running finish first (what they make is kept on disk)
            pool.shutdown(wait=True, cancel_futures=True)
        except KeyboardInterrupt:
            stop_jobs(list(running))
        raise
    pool.shutdown(wait=True)
    return results


def _interruptible(fn: Callable[..., Any], *args: Any) -> Any:
    with interruptible():
        return fn(*args)


def stop_jobs(running: list[Future], grace_s: float = STOP_GRACE_S) -> None:
    """Stop the running jobs of ``run_local``: their children end (``stop_children``) and their threads get a
    KeyboardInterrupt; wait up to ``grace_s`` for the threads to unwind (a recording appends what it finished)."""
    stop_children(grace_s)
    interrupt_threads()
    wait(running, timeout=grace_s)


def run_ray(cfg: LaunchSettings, out: Path, jobs: list[Job], progress: JobProgress) -> dict[tuple, Any]:
    """Run ``jobs`` as Ray tasks: a job's inputs are the object refs of the jobs it comes after, so Ray starts it
    when they are done; resources per `cfg.ray`; Ray re-runs a job whose worker died (it resumes from disk)."""
    try:
        import ray
    except ImportError:
        raise SystemExit("error: --launcher=ray needs Ray: pip install 'lerobot-blindfold[ray]'") from None
    started_here = not ray.is_initialized()
    if started_here:
        local = cfg.ray.address is None
        if local:  # Ray nices its workers (15) to favour its own daemons; here the workers are the experiment
            os.environ.setdefault("RAY_worker_niceness", "0")
        on_sigterm = signal.getsignal(signal.SIGTERM)
        ray.init(address=cfg.ray.address, num_cpus=cfg.parallel if local else None,
                 num_gpus=None, include_dashboard=False, log_to_driver=False,
                 object_store_memory=200 * 2**20 if local else None)
        # ray.init sets a SIGTERM handler of its own (a bare sys.exit, which skips the stop's resume line)
        if on_sigterm is not None and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, on_sigterm)
    try:
        refs: dict[tuple, Any] = {}
        for job in jobs:  # jobs are listed after the jobs they depend on
            cpus = cfg.ray.cpus_per_job * (cfg.processes_per_run if job.training else 1)  # training: each process
            task = ray.remote(num_cpus=cpus, num_gpus=cfg.ray.gpus_per_run if job.training else 0,
                              max_retries=cfg.ray.max_retries, retry_exceptions=True)(job.fn)
            refs[job.key] = task.remote(cfg, *job.args, *(refs[k] for k in job.after))
        keys = {ref: key for key, ref in refs.items()}
        pending, results = list(refs.values()), {}
        while pending:
            done, pending = ray.wait(pending, num_returns=1, timeout=POLL_S)
            for ref in done:
                results[keys[ref]] = ray.get(ref)
                progress.finished(keys[ref])
            progress.running(out)
        return results
    finally:
        if started_here:
            ray.shutdown()


def run_jobs(cfg: LaunchSettings, out: Path, jobs: list[Job], progress: JobProgress) -> dict[tuple, Any]:
    return (run_ray if cfg.launcher == "ray" else run_local)(cfg, out, jobs, progress)
