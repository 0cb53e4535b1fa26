"""``lerobot-blindfold-experiment``: the paper's BC vs blindfolded-BC comparison from one command.

    lerobot-blindfold-experiment --preset=maze-quick [--steps=1000 --seeds=[0,1,2,3] ...]

1. record demonstrations per arm with the project's recorder (informed / blindfolded scripted experts);
2. train ``blindfolded_bc`` on each arm with identical settings through the real ``lerobot-train``, per seed;
3. evaluate every saved checkpoint on the training and unseen suites (levels; shapes for peg) with lerobot-eval's
   own code path (``make_env``, ``make_policy``, ``eval_policy_all``);
4. write ``results.json``, ``results.md`` (mean +- std over seeds) and PNG plots, and print the table.

Every stage leaves its result on disk and is skipped when it is already there, so re-running resumes.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shlex
import shutil
import signal
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import draccus

from lerobot_blindfold.blindfolds.config import BlindfoldConfig
from lerobot_blindfold.envs.facts import ScoreKind
from lerobot_blindfold.experiments.config import (
    ArmConfig,
    ExperimentConfig,
    dataset_frames,
    encode_config,
    encode_env,
    epochs_to_steps,
    parse_arm,
    samples_per_epoch,
)
from lerobot_blindfold.experiments.forecast import JobCosts, forecast
from lerobot_blindfold.experiments.launch import (
    Interrupted,
    Job,
    JobProgress,
    exit_past_lingering_threads,
    run_child,
    run_jobs,
    stop_on_signals,
)
from lerobot_blindfold.experiments.presets import DEVICE_ORDER, parse_args, pipeline_check_note
from lerobot_blindfold.experiments.pretrain import WEIGHTS, stage_key
from lerobot_blindfold.experiments.results_page import commit_text, provenance
from lerobot_blindfold.experiments.resume import (
    DRIVER_LOCK,
    AccumulatedTimings,
    check_output_dir,
    check_resume,
    earlier_timings,
)
from lerobot_blindfold.folders import mark_experiment, on_path
from lerobot_blindfold.policies.blindfolded_bc.configuration_blindfolded_bc import BlindfoldedBCConfig
from lerobot_blindfold.record.journal import DatasetBusyError, DatasetLock, os_error_line
from lerobot_blindfold.record.recorder import RecordConfig, RecordDatasetConfig, Recorder

log = logging.getLogger("lerobot_blindfold.experiment")


class Experiment:
    def __init__(self, cfg: ExperimentConfig) -> None:
        self.cfg = cfg
        self.out = Path(cfg.output_dir or f"outputs/experiments/{cfg.preset}")
        check_output_dir(self.out)  # new, empty or an experiment's; writable: before anything is written
        self.out.mkdir(parents=True, exist_ok=True)
        mark_experiment(self.out)  # the marker first: the folder is an experiment's from its first file on
        self.timings: dict[str, float] = {}

    # -- 1. demonstrations --------------------------------------------------------------------------
    def dataset_dir(self, arm: ArmConfig) -> Path:
        return self.out / "data" / arm.name.replace("@", "_n" if arm.noise is not None else "_r")

    def blindfold(self, arm: ArmConfig) -> BlindfoldConfig:
        """What the arm's expert is shown: its blindfold, or by default nothing (informed) or the game's own."""
        return arm.blindfold_for(self.cfg.facts)

    def record_config(self, arm: ArmConfig, episodes_per_level: int, root: Path | None = None) -> RecordConfig:
        """How an arm records: its expert behind its blindfold, into ``root`` (default: the arm's dataset)."""
        root = root or self.dataset_dir(arm)
        return RecordConfig(
            env=self.cfg.env, expert=self.cfg.expert_for(arm), blindfold=self.blindfold(arm),
            dataset=RecordDatasetConfig(repo_id=f"local/{root.name}", root=str(root),
                                        episodes_per_level=episodes_per_level, video=self.cfg.video),
            keep_failed=self.cfg.keep_failed, resume=root.exists(), seed=0,
        )

    def record(self, arm: ArmConfig, episodes_per_level: int) -> Path:
        Recorder(self.record_config(arm, episodes_per_level)).run()  # a finished one: "nothing left to do"
        return self.dataset_dir(arm)

    def planned_episodes(self, arm: ArmConfig) -> int:
        """Demonstrations an arm records (informed-ext's follow from the others' lengths: see ``forecast``)."""
        return len(Recorder(self.record_config(arm, self.cfg.episodes_per_level)).plan)

    def _extended_episodes(self, blindfolded: Path, informed: Path) -> int:
        """Demonstrations per level for informed-ext: enough to reach the blindfolded arm's total steps."""
        blind, inf = dataset_frames(blindfolded), dataset_frames(informed)
        return max(1, math.ceil(self.cfg.episodes_per_level * blind / max(1, inf)))

    # -- 2. the encoder (--pretrain.enabled) and training -------------------------------------------
    def encoder_weights(self) -> Path:
        """Where the pretraining stage puts the frozen encoder every run starts from (keyed by its settings)."""
        key = stage_key(self.cfg.pretrain, encode_env(self.cfg.env), self.cfg.policy.image_downsample)
        return self.out / "encoder" / key / WEIGHTS

    def pretrain(self) -> Path:
        """The encoder-pretraining stage, in a single-threaded process of its own (``experiments.pretrain``)."""
        weights = self.encoder_weights()
        if not (weights.exists() and weights.with_name("encoder.json").exists()):
            c = self.cfg
            cmd = [sys.executable, "-m", "lerobot_blindfold.experiments.pretrain", f"--out={weights.parent.parent}",
                   f"--env-json={json.dumps(encode_env(c.env))}", f"--env-module={type(c.env).__module__}",
                   f"--pretrain-json={json.dumps(draccus.encode(c.pretrain))}",
                   f"--downsample={c.policy.image_downsample}"]
            weights.parent.mkdir(parents=True, exist_ok=True)
            log_path = weights.parent.parent / "pretrain.log"
            with open(log_path, "a") as fh:
                code = run_child(cmd, fh, _child_env())
            if code != 0:
                raise RuntimeError(f"encoder pretraining failed; see {log_path}")
        return weights

    def _encoder_flags(self) -> list[str]:
        return [f"--policy.resnet_pretrained_path={self.encoder_weights()}"] if self.cfg.pretrain.enabled else []

    def run_dir(self, arm: ArmConfig, seed: int) -> Path:
        return self.out / "runs" / self.dataset_dir(arm).name / f"seed{seed}"

    def steps(self, dataset: Path) -> int:
        """Training steps of an arm: `steps`, or `epochs` passes over its own dataset (windows: one per frame;
        episode chunks: one slot per chunk), so each arm gets the passes it is told whatever its size."""
        if self.cfg.epochs is None:
            return self.cfg.steps
        return epochs_to_steps(self.cfg.epochs, samples_per_epoch(dataset, self.cfg.policy), self.cfg.batch_size)

    def save_freq(self, steps: int) -> int:
        """Checkpoint interval: `eval_points` checkpoints, the last one at the final step (rounding down would
        add a checkpoint one interval short of the end, evaluated beside the final one for nothing)."""
        return max(1, math.ceil(steps / self.cfg.eval_points))

    def train(self, arm: ArmConfig, seed: int, dataset: Path, until: int | None = None) -> Path:
        """Train one run to step `until` (default: all its steps), continuing from its last checkpoint."""
        run = self.run_dir(arm, seed)
        final = run / "checkpoints" / "last" / "pretrained_model"
        total = self.steps(dataset)
        steps = total if until is None else min(until, total)
        if self.checkpoints(run) and max(self.checkpoints(run)) >= steps:
            return run
        c = self.cfg
        launch = [str(Path(sys.executable).with_name("lerobot-train"))]
        if c.train_launcher == "accelerate":  # one run over processes_per_run processes (DDP)
            # --multi_gpu is accelerate's torchrun launcher; with --policy.device=cpu each process's Accelerator
            # joins a gloo group (MULTI_CPU). accelerate's own --cpu flag would start ONE process without MPI.
            launch = [str(Path(sys.executable).with_name("accelerate")), "launch", "--multi_gpu",
                      f"--num_processes={c.processes_per_run}", "--num_machines=1", "--mixed_precision=no",
                      "--dynamo_backend=no", f"--main_process_port={_free_port()}", *launch]
        cmd = [
            *launch,
            f"--dataset.repo_id=local/{dataset.name}", f"--dataset.root={dataset}",
            "--policy.type=blindfolded_bc", *policy_flags(c.policy),
            *([f"--policy.lr_cosine_steps={total}"] if c.lr_schedule == "cosine" else []), *self._encoder_flags(),
            f"--batch_size={c.batch_size // c.processes_per_run}", f"--steps={steps}", f"--save_freq={self.save_freq(total)}",
            f"--log_freq={max(1, self.save_freq(total) // 2)}", f"--seed={seed}", f"--num_workers={c.num_workers}",
            "--wandb.enable=false", "--env_eval_freq=0", f"--output_dir={run}",
        ]
        last = run / "checkpoints" / "last"
        if last.is_dir() and not last.is_symlink() and self.checkpoints(run):
            # A copy that followed links (cp -r) made LeRobot's `last` link a directory, which lerobot-train
            # cannot move on; it copied the newest checkpoint, so the link is made again pointing at that.
            shutil.rmtree(last)
            last.symlink_to(self.checkpoints(run)[max(self.checkpoints(run))].parent.name)
        if final.exists():  # an interrupted or extended run: continue from its last checkpoint to `steps`
            # train_config.json holds the absolute output_dir and dataset.root the run was started with; both
            # are given again here, so a copied or moved experiment folder trains into itself, not its origin.
            cmd = [*launch, f"--config_path={final / 'train_config.json'}", "--resume=true", f"--steps={steps}",
                   f"--save_freq={self.save_freq(total)}", f"--output_dir={run}",
                   f"--dataset.repo_id=local/{dataset.name}", f"--dataset.root={dataset}", *self._encoder_flags()]
        elif run.exists():
            shutil.rmtree(run)  # died before its first checkpoint: start over
        run.parent.mkdir(parents=True, exist_ok=True)
        log_path = run.parent / f"{run.name}.train.log"
        with open(log_path, "a") as fh:
            code = run_child(cmd, fh, _child_env())
        if code != 0:
            raise RuntimeError(f"lerobot-train failed for {arm.name} seed {seed}; see {log_path}")
        return run

    @staticmethod
    def checkpoints(run: Path) -> dict[int, Path]:
        """Saved checkpoints of a run by training step. lerobot-train points its ``last`` link at a checkpoint once
        the checkpoint is whole, so one past the link (a training stopped while saving it) is not counted; a
        ``last`` that is a folder (a copy that followed links) leaves every checkpoint counted."""
        ckpts = run / "checkpoints"
        last = ckpts / "last"
        if last.is_symlink():
            target = last.resolve()
            newest = int(target.name) if target.name.isdigit() and target.is_dir() else -1
        else:
            newest = math.inf if last.is_dir() else -1
        out = {}
        for d in ckpts.glob("[0-9]*"):
            if int(d.name) <= newest and (d / "pretrained_model" / "model.safetensors").exists():
                out[int(d.name)] = d / "pretrained_model"
        return out

    # -- 3. evaluation ------------------------------------------------------------------------------
    def evaluate(self, items: list[tuple[str, Path]]) -> list[dict[str, Any]]:
        """Scores on both suites of each (checkpoint or ``baseline:KIND:RNG_SEED``, cache file), cached; the
        missing ones in one single-threaded process (lerobot-eval's pieces; see ``experiments.evaluate``)."""
        todo = [(what, cache) for what, cache in items if not cache.exists()]
        if todo:
            c, env = self.cfg, self.cfg.env
            cmd = [
                sys.executable, "-m", "lerobot_blindfold.experiments.evaluate",
                *[str(x) for pair in todo for x in pair],
                f"--env-json={json.dumps(encode_env(env))}",
                f"--env-module={type(env).__module__}",  # registers a user's env config there too
                f"--episodes={c.eval_episodes}", f"--batch-size={c.eval_batch_size}", f"--seed={c.eval_seed}",
                f"--device={c.policy.device}", f"--loop={c.eval_loop}",
            ]
            log_path = todo[0][1].with_suffix(".log")
            log_path.parent.mkdir(parents=True, exist_ok=True)
            with open(log_path, "w") as fh:
                code = run_child(cmd, fh, _child_env())
            if code != 0:
                raise RuntimeError(f"evaluation of {todo[0][0]} ... failed; see {log_path}")
        return [json.loads(cache.read_text()) for _, cache in items]

    def job(self, arm: ArmConfig, seed: int, dataset: Path) -> dict[int, Any]:
        """Train one (arm, seed) and evaluate each of its checkpoints: one worker's share of the experiment."""
        run = self.run_dir(arm, seed)
        if self.cfg.stop_patience is not None:
            self.train_until_plateau(arm, seed, dataset)
        else:
            self.train(arm, seed, dataset)
        return self.evaluate_run(arm, seed, run)

    def evaluate_run(self, arm: ArmConfig, seed: int, run: Path) -> dict[int, Any]:
        """Scores of every saved checkpoint of a run (cached per checkpoint)."""
        ckpts = sorted(self.checkpoints(run).items())
        evals = self.out / "evals" / self.dataset_dir(arm).name / f"seed{seed}"
        results = self.evaluate([(str(ckpt), evals / f"{step:08d}.json") for step, ckpt in ckpts])
        return {step: r for (step, _), r in zip(ckpts, results, strict=True)}

    def train_until_plateau(self, arm: ArmConfig, seed: int, dataset: Path) -> None:
        """Train one checkpoint interval at a time, evaluating each checkpoint, until the run's training-suite
        score has plateaued (`plateaued`) or its steps are done. The stop is written to the run's folder
        (`early_stop.json`), so a rerun keeps it; only the training suite decides."""
        run = self.run_dir(arm, seed)
        stop_file = run / "early_stop.json"
        total = self.steps(dataset)
        freq = self.save_freq(total)
        for point in sorted({*range(freq, total, freq), total}):
            if stop_file.exists():
                return
            self.train(arm, seed, dataset, until=point)
            why = plateaued(self.evaluate_run(arm, seed, run), self.cfg.suites[0], self.cfg.facts.score,
                            self.cfg.stop_patience or 1)
            if why and point < total:  # atomically: a stop between open and write would leave an empty file
                tmp = stop_file.with_name(stop_file.name + ".tmp")
                tmp.write_text(json.dumps({"step": point, "of": total, "why": why}))
                tmp.replace(stop_file)

    def baseline_job(self, kind: str) -> dict[int, Any]:
        """A random baseline, once per training seed (its random stream), on the clones' episodes."""
        evals = self.out / "evals" / kind
        results = self.evaluate([(f"baseline:{kind}:{seed}", evals / f"seed{seed}.json") for seed in self.cfg.seeds])
        return dict(zip(self.cfg.seeds, results, strict=True))

    # -- all ----------------------------------------------------------------------------------------
    def jobs(self) -> list[Job]:
        """The experiment as jobs, each after the jobs it needs: record each arm (informed-ext after the arms
        whose lengths it matches), train + evaluate each (arm, seed) after its arm's recording, the baselines."""
        names = {a.name for a in self.cfg.arm_specs}
        jobs = [Job(("record", a.name), record_job, (a.name,)) for a in self.cfg.arm_specs if not a.extended]
        if "informed" not in names and any(a.extended for a in self.cfg.arm_specs):
            jobs.append(Job(("record", "informed"), record_job, ("informed",)))
        jobs += [Job(("record", a.name), record_job, (a.name,), after=(("record", "blindfolded"), ("record", "informed")))
                 for a in self.cfg.arm_specs if a.extended]
        encoder = (("pretrain",),) if self.cfg.pretrain.enabled else ()
        jobs += [Job(("pretrain",), pretrain_job, ())] if encoder else []
        jobs += [Job(("run", a.name, seed), train_eval_job, (a.name, seed), after=(("record", a.name), *encoder),
                     training=True, cost=training_cost) for a in self.cfg.arm_specs for seed in self.cfg.seeds]
        jobs += [Job(("baseline", kind), baseline_job, (kind,)) for kind in self.cfg.baselines]
        return jobs

    def run(self) -> dict[str, Any]:
        # One driver per output folder (its stages would race otherwise). The lock file is inside the folder and
        # deleted on release: nothing is written beside the folder, and a copy of it carries no lock along.
        with DatasetLock(self.out, path=self.out / DRIVER_LOCK, holder="another lerobot-blindfold-experiment",
                         flag="--output_dir"):
            self.check_resume()
            self.timings = AccumulatedTimings(earlier_timings(self.out / "results.json"))
            (self.out / "config.json").write_text(json.dumps(encode_config(self.cfg), indent=1))
            return self._run()

    def check_resume(self) -> None:
        check_resume(self.out, encode_config(self.cfg))

    def _run(self) -> dict[str, Any]:
        from tqdm import tqdm

        from lerobot_blindfold.experiments.report import write_report

        cfg = replace(self.cfg, output_dir=str(self.out.resolve()))  # what every job (maybe on another host) reads
        jobs = self.jobs()
        note = pipeline_check_note(cfg.preset)
        if note:  # said before the work starts, and again below the table
            log.warning(f"note: {note}")
        desc = f"record, train, evaluate ({cfg.launcher})"
        fc = None
        if cfg.forecast:  # said before the first job; the bar then counts forecast seconds
            t0 = time.perf_counter()
            try:
                fc = forecast(self, jobs)
            except Exception as err:  # noqa: BLE001 (a forecast must never stop the work: say so, go on)
                log.warning(f"no forecast ({type(err).__name__}: {err}); the progress bar counts jobs")
            else:
                print(fc.line(), flush=True)
            self.timings["forecast_s"] = time.perf_counter() - t0
        if fc is not None:
            names = {f"{self.dataset_dir(a).name}/seed{seed}": ("run", a.name, seed)
                     for a in cfg.arm_specs for seed in cfg.seeds}
            bar = tqdm(total=max(1.0, sum(fc.costs.values())), desc=desc, smoothing=0,  # pace over the whole run
                       bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed} elapsed, {remaining} left{postfix}")
            make_progress = lambda b: JobCosts(b, fc, names)  # noqa: E731
        else:
            bar, make_progress = tqdm(total=len(jobs), desc=desc, unit="job"), JobProgress
        # Single-threaded workers side by side: on a few cores this beats one multi-threaded run at a time.
        t0 = time.perf_counter()
        with bar:
            results = run_jobs(cfg, self.out, jobs, make_progress(bar))
        self.timings["jobs_s"] = time.perf_counter() - t0
        roots = {a.name: results[("record", a.name)] for a in cfg.arm_specs}
        evals: dict[str, dict[int, dict[int, Any]]] = {}
        for a in cfg.arm_specs:
            evals[a.name] = {seed: results[("run", a.name, seed)] for seed in cfg.seeds}
        baselines = {kind: results[("baseline", kind)] for kind in cfg.baselines}
        steps = {arm.name: self.steps(roots[arm.name]) for arm in cfg.arm_specs}
        return write_report(self.cfg, self.out, roots, evals, self.timings, baselines, steps).to_json()


def _cli_value(value: Any) -> str:
    """A draccus-encoded value as a LeRobot CLI value (YAML: lists in brackets, booleans lower case)."""
    if isinstance(value, bool):
        return str(value).lower()
    if value is None:
        return "null"
    if isinstance(value, (list, dict)):
        return json.dumps(value, separators=(",", ":"))
    return str(value)


def policy_flags(policy: BlindfoldedBCConfig) -> list[str]:
    """``--policy.<field>=<value>`` for every field set differently from blindfolded_bc's own defaults, plus the
    device and push_to_hub: any policy option reaches lerobot-train without the experiment naming it."""
    ours, default = draccus.encode(policy), draccus.encode(BlindfoldedBCConfig(device=policy.device))
    keep = {"device", "push_to_hub"}
    return [f"--policy.{key}={_cli_value(value)}" for key, value in ours.items()
            if key != "type" and (key in keep or value != default.get(key))]


def _free_port() -> int:
    """A free TCP port for one run's DDP rendezvous (several runs may start side by side)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _arm(cfg: ExperimentConfig, name: str) -> ArmConfig:
    return next((a for a in cfg.arm_specs if a.name == name), None) or parse_arm(name, cfg.facts)


def plateaued(per_step: dict[int, Any], train_suite: str, kind: ScoreKind, patience: int) -> str | None:
    """Why a run should stop, from its training-suite scores so far (never the unseen suite): the latest
    checkpoint is at the score's ceiling, or the last `patience` checkpoints did not beat the best before them."""
    steps = sorted(per_step)
    scores = [kind.read(per_step[s][train_suite]) for s in steps]
    if scores and scores[-1] >= kind.max:
        return f"training-suite score {scores[-1]:g} is the maximum"
    if len(scores) > patience and max(scores[-patience:]) <= max(scores[:-patience]):
        return (f"training-suite score not above {max(scores[:-patience]):g} for the last {patience} "
                f"checkpoint(s)")
    return None


def record_job(cfg: ExperimentConfig, arm: str, *matched: Path) -> Path:
    """Record one arm's dataset (informed-ext: as many demonstrations as the `matched` datasets' lengths need)."""
    exp = Experiment(cfg)
    per_level = exp._extended_episodes(*matched) if matched else cfg.episodes_per_level
    return exp.record(_arm(cfg, arm), per_level)


def pretrain_job(cfg: ExperimentConfig) -> Path:
    """Learn the frozen encoder every run trains on (``--pretrain.enabled``)."""
    return Experiment(cfg).pretrain()


def train_eval_job(cfg: ExperimentConfig, arm: str, seed: int, dataset: Path, *_: Any) -> dict[int, Any]:
    """Train one (arm, seed) and evaluate each of its checkpoints."""
    return Experiment(cfg).job(_arm(cfg, arm), seed, dataset)


def training_cost(cfg: ExperimentConfig, arm: str, seed: int, dataset: Path, *_: Any) -> float:
    """A training job's expected work for the local launcher's longest-first order: its steps."""
    return Experiment(cfg).steps(dataset)


def baseline_job(cfg: ExperimentConfig, kind: str) -> dict[int, Any]:
    return Experiment(cfg).baseline_job(kind)


def _child_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("HF_HUB_OFFLINE", "1")
    env.setdefault("WANDB_MODE", "disabled")
    env["OMP_NUM_THREADS"] = env["MKL_NUM_THREADS"] = "1"  # one core per worker (see Experiment.run)
    return env


def run_experiment(argv: list[str] | None = None) -> dict[str, Any]:
    """Parse ``argv`` (default: the command line), run the experiment, return its results."""
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    import datasets

    datasets.disable_progress_bars()
    args = sys.argv[1:] if argv is None else list(argv)
    cfg = parse_args(args)
    out = cfg.output_dir or f"outputs/experiments/{cfg.preset}"
    note = pipeline_check_note(cfg.preset)
    how = (f"the first of {DEVICE_ORDER} this machine has; --policy.device=... to choose"
           if getattr(cfg, "device_chosen_here", False) else "as --policy.device says")
    print(f"device: {cfg.policy.device} ({how})")
    commit = commit_text()  # the code that runs: a commit made while it runs is not its
    t0 = time.perf_counter()
    try:
        with stop_on_signals():  # SIGINT, SIGTERM: every job stops now (launch.run_local), not when it is done
            results = Experiment(cfg).run()
    except (ValueError, DatasetBusyError) as err:  # a refused resume or a busy folder: one line, nothing run
        raise SystemExit(f"error: {err}") from None
    except OSError as err:  # on the user's paths (a read-only folder, a full disk): one line naming the flag
        where = f"--output_dir={out}: " if on_path(err, Path(out)) else ""
        raise SystemExit(f"error: {where}{os_error_line(err)}") from None
    except KeyboardInterrupt as err:  # every job has stopped; every stage it finished is on disk
        signum = err.signum if isinstance(err, Interrupted) else signal.SIGINT
        how = "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name
        print(f"error: interrupted ({how}); what was finished is saved in {out}; to continue from it, run: "
              f"{shlex.join(['lerobot-blindfold-experiment', *args])}", file=sys.stderr)
        raise SystemExit(128 + signum) from None  # a job thread still unwinding does not hold the exit: main()
    wall = time.perf_counter() - t0
    results["timings_s"]["wall_s"] = results["timings_s"].get("wall_s", 0.0) + wall  # over resumes, as jobs_s
    # where these numbers came from, for the results page (lerobot-blindfold-results add)
    results["provenance"] = provenance(args, results["timings_s"]["wall_s"], cfg.policy.device, commit)
    (Path(results["output_dir"]) / "results.json").write_text(json.dumps(results, indent=1))
    print(f"\nwall time {wall:.0f} s; outputs in {results['output_dir']}")
    if note:
        print(f"note: {note}")
    return results


def main() -> None:
    with exit_past_lingering_threads():
        run_experiment()


if __name__ == "__main__":
    main()
