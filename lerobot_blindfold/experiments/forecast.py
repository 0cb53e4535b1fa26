"""How long an experiment should take on this machine, measured in a few seconds before its first job.

Measured on one thread, as each worker runs:

- the scripted experts' pace and their demonstrations' length: a few planned episodes per arm, played as the
  recorder plays them (``Recorder.demonstrations``: nothing written);
- a training step of the experiment's policy on a batch shaped as lerobot-train's (forward, backward, Adam);
- an evaluation step: the policy's ``select_action`` on a batch of the env's observations, and the env's step;
- the length of an evaluation episode, as random moves play it on the unseen suite (a clone that fits its
  levels ends sooner; one that wanders is about this); episodes still running after a few seconds count as
  reaching the env's limit.

The forecast is their product with the experiment's counts (episodes, steps, checkpoints, suites, seeds),
spread over its workers, with what a resumed folder already holds left out. It is an upper bound where runs
stop on a plateau (``--stop_patience``); lerobot-train's start-up and checkpoint saves are not in it. The
progress bar then counts in forecast seconds (``JobCosts``), so its remaining time is the forecast left at the
pace the jobs really went.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lerobot_blindfold.experiments.launch import JobProgress

SAMPLE_EPISODES = 48  # per arm at most, spread over its plan; a mean length within ~15% on the games
SAMPLE_S = 1.5  # seconds per arm at most (MuJoCo's peg plays a few episodes in that)
ROLLOUT_CAP_S = 3.0  # seconds of random moves for the evaluation episodes' length


@dataclass
class Pace:
    """Seconds per unit of work on one core of this machine, and the lengths they multiply."""

    record_frame_s: float
    """The expert and env, per demonstration step (writing not counted: it is a small share)."""
    demo_steps: dict[str, float]
    """Mean steps per demonstration of each arm that records (informed-ext: the informed expert's)."""
    train_step_s: float
    """One optimiser step at the experiment's batch size."""
    eval_frame_s: float
    """One env step of one evaluation episode, the policy's action included."""
    env_frame_s: float
    """One env step without a policy (the random baselines)."""
    episode_frames: float
    """Env steps per evaluation episode (random moves on the unseen suite)."""
    encode_frame_s: float = 0.0
    """A frozen, cached trunk (``--pretrain.enabled``, ``--policy.freeze_image_encoder``): one dataset frame's
    encoding by every camera, paid once per run (its first epoch fills the cache); 0 otherwise."""
    pretrain_s: float = 0.0
    """The encoder-pretraining stage's exploration and optimiser steps (0: none, or already on disk)."""


def _median_time(fn: Any, reps: int = 3) -> float:
    fn()  # warm-up: first-call allocations and lazy imports
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def measure(exp: Any) -> Pace:
    """``exp``'s pace here (an ``Experiment``); a few seconds, on one thread."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # each worker's child runs single-threaded (run._child_env)
    try:
        record_frame_s, demo_steps = _record_pace(exp)
        policy, env_cfg = _policy(exp)
        train_step_s, encode_frame_s = _train_step_s(exp, policy)
        eval_frame_s, env_frame_s, episode_frames = _eval_pace(exp, policy, env_cfg)
        pretrain_s = _pretrain_s(exp, record_frame_s)
    finally:
        torch.set_num_threads(threads)
    return Pace(record_frame_s, demo_steps, train_step_s, eval_frame_s, env_frame_s, episode_frames,
                encode_frame_s, pretrain_s)


def _record_pace(exp: Any) -> tuple[float, dict[str, float]]:
    from lerobot_blindfold.record.recorder import Recorder

    steps, seconds, frames = {}, 0.0, 0
    for arm in exp.cfg.arm_specs:
        if arm.extended:
            continue
        recorder = Recorder(exp.record_config(arm, 1, root=exp.out / ".forecast" / arm.name))
        plan = recorder.plan
        picks = np.unique(np.linspace(0, len(plan) - 1, min(SAMPLE_EPISODES, len(plan))).astype(int))
        order = np.random.default_rng(0).permutation(picks)  # any prefix spreads over the levels
        t0, lengths = time.perf_counter(), []
        for _, _, info in recorder.demonstrations([plan[int(i)] for i in order]):
            lengths.append(info["length"])
            if time.perf_counter() - t0 > SAMPLE_S and len(lengths) >= 2:
                break
        seconds += time.perf_counter() - t0
        frames += sum(lengths)
        steps[arm.name] = float(np.mean(lengths)) if lengths else 0.0
    if any(a.extended for a in exp.cfg.arm_specs) and "informed" not in steps:
        informed = next(a for a in exp.cfg.arm_specs if a.extended)
        recorder = Recorder(exp.record_config(informed, 1, root=exp.out / ".forecast" / "informed"))
        lengths = [info["length"] for _, _, info in recorder.demonstrations([recorder.plan[0]])]
        steps["informed"] = float(np.mean(lengths))
    return seconds / max(1, frames), steps


def _policy(exp: Any) -> tuple[Any, Any]:
    from dataclasses import replace

    from lerobot.policies.factory import make_policy

    env_cfg = exp.cfg.env
    policy_cfg = replace(exp.cfg.policy, device="cpu")
    if policy_cfg.action_head == "auto":  # what the dataset's action dtype will resolve it to
        policy_cfg.action_head = "categorical" if exp.cfg.facts.moves is not None else "gaussian"
    return make_policy(cfg=policy_cfg, env_cfg=env_cfg), env_cfg


def _batch(policy: Any, b: int, t: int | None) -> dict[str, Any]:
    """A batch of random observations shaped as the policy's inputs: ``(b, t, ...)``, or ``(b, ...)``."""
    import torch
    from lerobot.utils.constants import ACTION

    lead = (b,) if t is None else (b, t)
    batch = {key: torch.rand(*lead, *ft.shape) for key, ft in policy.config.input_features.items()}
    if t is not None:  # the demonstrated actions: (b, t) class indices, or (b, t, A)
        if policy.model.action_head.discrete:
            batch[ACTION] = torch.zeros(lead, dtype=torch.long)
        else:
            batch[ACTION] = torch.rand(*lead, policy.model.action_dim)
    return batch


def _train_step_s(exp: Any, policy: Any) -> tuple[float, float]:
    """(seconds per optimiser step, seconds to encode one frame by every camera once: a cached frozen trunk)."""
    import torch

    t = len(policy.config.observation_delta_indices)
    batch = _batch(policy, exp.cfg.batch_size, t)
    cache = policy.model.feature_cache
    if cache is not None:  # steady state: the batch's frames are in the cache after the warm-up step
        batch["index"] = torch.arange(exp.cfg.batch_size) * t + t - 1
    policy.train()
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-4)

    def step() -> None:
        loss, _ = policy.forward(batch)
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()

    step_s = _median_time(step)
    if cache is None:
        return step_s, 0.0
    encoder = policy.model.image_encoder
    frames = next(v for k, v in batch.items() if k in policy.model.image_keys).flatten(0, 1)
    with torch.no_grad():
        encode_s = _median_time(lambda: encoder.trunk(policy.model._frames_in(frames)))
    return step_s, encode_s / frames.shape[0] * len(policy.model.image_keys)


def _pretrain_s(exp: Any, record_frame_s: float) -> float:
    """The encoder-pretraining stage: its exploration at the recorder's pace per frame and its optimiser steps,
    one timed on random frames of the env's size."""
    c = exp.cfg
    if not c.pretrain.enabled or exp.encoder_weights().exists():
        return 0.0
    import torch

    from lerobot_blindfold.experiments.pretrain import EncoderPretrainConfig, train_encoder

    p = c.pretrain
    side = c.env.image_size
    n = 4 * p.batch_size  # a few batches' worth of random frames of two shapes
    data = {"frames": np.random.default_rng(0).integers(0, 255, (n, 2, side, side, 3), dtype=np.uint8),
            "labels": np.zeros((n, 6), np.float32), "shape": np.arange(n, dtype=np.int16) % 2,
            "episode": np.arange(n, dtype=np.int32) // 4}
    steps = 3
    one = EncoderPretrainConfig(enabled=True, steps=steps, batch_size=p.batch_size, holdout=0.2)
    t0 = time.perf_counter()
    torch.manual_seed(0)
    train_encoder(data, ["a", "b"], [90.0, 90.0], one, c.policy.image_downsample)
    step_s = (time.perf_counter() - t0) / (steps + 1)  # the held-out pass counted as about one step
    explore_frames = p.episodes_per_shape * (p.episode_steps + 1) * len(c.env.suite_tasks()[c.suites[0]])
    return p.steps * step_s + explore_frames * record_frame_s


def _eval_pace(exp: Any, policy: Any, env_cfg: Any) -> tuple[float, float, float]:
    import torch
    from lerobot.envs.utils import close_envs

    from lerobot_blindfold.experiments.evaluate import _make_envs

    c = exp.cfg
    envs = _make_envs(env_cfg, c.eval_episodes, c.eval_batch_size)
    try:
        env = next(iter(envs[c.suites[1]].values()))
        b = env.num_envs
        policy.eval()
        obs = _batch(policy, b, None)

        def act() -> None:
            with torch.inference_mode():
                policy.reset()
                policy.select_action(obs)

        policy_frame_s = _median_time(act) / b
        env_frame_s, frames = _random_episode_frames(env, env_cfg, c.eval_seed)
    finally:
        close_envs(envs)
    return policy_frame_s + env_frame_s, env_frame_s, frames


def _random_episode_frames(env: Any, env_cfg: Any, seed: int) -> tuple[float, float]:
    """(seconds per env step, mean env steps per episode) of the random-moves baseline's own draws (random ones
    where the game has no expert moves) on ``env``'s batch, for at most ``ROLLOUT_CAP_S``; an episode still
    running then counts as reaching the env's step limit."""
    import torch

    from lerobot_blindfold.experiments.evaluate import RandomPolicy

    b = env.num_envs
    limit = int(env.call("_max_episode_steps")[0])
    kind = "random-moves" if "random-moves" in env_cfg.facts.baselines else "random"
    mover = RandomPolicy(kind, env_cfg, env.single_action_space, seed)
    env.reset(seed=list(range(seed, seed + b)))
    ended_at = np.full(b, -1)
    t0, steps = time.perf_counter(), 0
    while steps < limit and (ended_at < 0).any() and time.perf_counter() - t0 < ROLLOUT_CAP_S:
        actions = mover.select_action({"batch": torch.zeros(b)}).numpy()
        _, _, terminated, truncated, _ = env.step(actions.reshape(b, *env.single_action_space.shape))
        steps += 1
        done = (np.asarray(terminated) | np.asarray(truncated)) & (ended_at < 0)
        ended_at[done] = steps
    elapsed = time.perf_counter() - t0
    lengths = np.where(ended_at < 0, limit, ended_at)
    return elapsed / max(1, steps * b), float(lengths.mean())


# -- the forecast --------------------------------------------------------------------------------------------
@dataclass
class Forecast:
    """Forecast seconds of each job (by its key, one core's work) and the wall they make over the workers."""

    costs: dict[tuple, float]
    wall_s: float
    workers: int
    pace: Pace

    def line(self) -> str:
        p = self.pace
        return (f"forecast: about {_minutes(self.wall_s)} on this machine ({self.workers} workers; measured here: "
                f"{p.train_step_s * 1e3:.0f} ms per training step, {p.eval_frame_s * 1e3:.2f} ms per evaluation "
                f"env step, {p.episode_frames:.0f} steps per evaluation episode)")


def _minutes(seconds: float) -> str:
    return f"{seconds / 60:.0f} min" if seconds >= 90 else f"{seconds:.0f} s"


def forecast(exp: Any, jobs: list[Any], pace: Pace | None = None) -> Forecast:
    """The forecast for ``exp``'s ``jobs`` (``Experiment.jobs()``), leaving out what its folder already holds."""
    from lerobot_blindfold.experiments.evaluate import _episodes

    pace = pace or measure(exp)
    c = exp.cfg
    per_eval = sum(_episodes(c.env, c.eval_episodes).values()) * pace.episode_frames  # env steps per checkpoint
    frames, episodes, steps, costs = {}, {}, {}, {}
    blind = next((a.name for a in c.arm_specs if a.name == "blindfolded"), None)
    for arm in sorted(c.arm_specs, key=lambda a: a.extended):  # informed-ext after the arm it matches
        root = exp.dataset_dir(arm)
        if _finished(root, None if arm.extended else exp.planned_episodes(arm)):
            costs[("record", arm.name)] = 0.0
            steps[arm.name] = exp.steps(root)
            continue
        if arm.extended:  # as many informed demonstrations as give the blindfolded arm's frames
            length = pace.demo_steps.get("informed", 1.0) or 1.0
            frames[arm.name] = frames.get(blind, 0.0) if blind else 0.0
            episodes[arm.name] = frames[arm.name] / length
        else:
            episodes[arm.name] = exp.planned_episodes(arm)
            frames[arm.name] = episodes[arm.name] * pace.demo_steps.get(arm.name, 0.0)
        costs[("record", arm.name)] = frames[arm.name] * pace.record_frame_s
        steps[arm.name] = _train_steps(c, frames[arm.name], episodes[arm.name])
    def run_frames(name: str) -> float:  # an arm's frames, each encoded once by a cached frozen trunk
        from lerobot_blindfold.experiments.config import dataset_frames

        if name in frames:
            return frames[name]
        arm = next(a for a in c.arm_specs if a.name == name)
        return float(dataset_frames(exp.dataset_dir(arm)))

    for job in jobs:
        if job.key[0] == "run":
            _, name, seed = job.key
            arm = next(a for a in c.arm_specs if a.name == name)
            run = exp.run_dir(arm, seed)
            trained = max(exp.checkpoints(run), default=0) if run.exists() else 0
            evals = exp.out / "evals" / exp.dataset_dir(arm).name / f"seed{seed}"
            cached = len(list(evals.glob("*.json"))) if evals.is_dir() else 0
            costs[job.key] = (max(0, steps[name] - trained) * pace.train_step_s
                              + max(0, c.eval_points - cached) * per_eval * pace.eval_frame_s
                              + (run_frames(name) * pace.encode_frame_s if trained == 0 else 0.0))
        elif job.key[0] == "pretrain":
            costs[job.key] = pace.pretrain_s
        elif job.key[0] == "baseline":
            evals = exp.out / "evals" / job.key[1]
            todo = [s for s in c.seeds if not (evals / f"seed{s}.json").exists()]
            costs[job.key] = len(todo) * per_eval * pace.env_frame_s
        costs.setdefault(job.key, 0.0)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    workers = max(1, min(c.parallel, cores))
    # The recordings first, side by side; then trainings and baselines share the workers, and the longest
    # training (alone at the end when it outlasts the others' share) bounds the wall from below.
    recording = [v for k, v in costs.items() if k[0] == "record"]
    rest = sum(v for k, v in costs.items() if k[0] != "record")
    longest = max((v for k, v in costs.items() if k[0] == "run"), default=0.0)
    first = max(recording, default=0.0) if len(recording) <= workers else sum(recording) / workers
    return Forecast(costs, first + max(rest / workers, longest), workers, pace)


def _train_steps(c: Any, frames: float, episodes: float) -> int:
    """An arm's training steps from its expected frames and episodes (``Experiment.steps`` for a dataset)."""
    from lerobot_blindfold.experiments.config import epochs_to_steps

    if c.epochs is None:
        return c.steps
    if c.policy.train_memory == "episode":  # one chunk per `history` frames of each episode
        samples = episodes * math.ceil(frames / max(1.0, episodes) / c.policy.history)
    else:  # one window per frame
        samples = frames
    return epochs_to_steps(c.epochs, int(samples), c.batch_size)


def _finished(root: Path, planned: int | None) -> bool:
    """Whether a recording is done: every planned episode is in its dataset or was discarded (informed-ext, whose
    plan follows from the others: any dataset at all, as a recording stopped part-way is rare and short)."""
    from lerobot_blindfold.record.journal import discarded_attempts

    try:
        kept = len(json.loads((root / "meta" / "blindfold.json").read_text())["episodes"])
    except (OSError, ValueError, KeyError):
        return False
    return planned is None or kept + len(discarded_attempts(root)) >= planned


class JobCosts(JobProgress):
    """The experiment's progress bar in forecast seconds: a job counts its forecast when it ends, a running
    training its share of steps done, so tqdm's remaining time is the forecast left at the jobs' real pace."""

    def __init__(self, bar: Any, fc: Forecast, run_names: dict[str, tuple]) -> None:
        super().__init__(bar)
        self.fc, self.run_names = fc, run_names  # a run's folder as training_steps names it -> its job's key
        self.done = 0.0

    def finished(self, key: tuple) -> None:
        self.done += self.fc.costs.get(key, 0.0)
        self._advance(self.done)

    def running(self, out: Path) -> dict[str, tuple[int, int]]:
        steps = super().running(out)
        partial = 0.0
        for name, (step, total) in steps.items():
            key = self.run_names.get(name)
            if key is not None and total:  # the training's share of its job, pro rata of its steps
                partial += min(self.fc.costs.get(key, 0.0), self.fc.pace.train_step_s * total) * step / total
        self._advance(self.done + partial)
        return steps

    def _advance(self, to: float) -> None:
        to = min(float(self.bar.total), to)
        if to > self.bar.n:
            self.bar.update(to - self.bar.n)
