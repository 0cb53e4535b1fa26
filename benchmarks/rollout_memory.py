"""Which rollout memory of `blindfolded_bc` generalises better on unseen maze levels: "episode" or "window"?

Training is identical for both (whatever `train_memory` the checkpoint was trained with: `history`-step windows
from a zero state, or chunks of whole episodes with the state carried), so each trained checkpoint is evaluated
twice, differing only in `rollout_memory`:
  * "episode": the GRU state is carried through the whole episode (up to 500 steps, beyond the training horizon);
  * "window": each step re-runs the GRU from zero over the last `history` steps (exactly the training condition).

1. record blindfolded-expert maze demonstrations with the project's recorder (once, reused);
2. train per seed with the real `lerobot-train --policy.type=blindfolded_bc`;
3. evaluate each final checkpoint on `train_levels` and `unseen_levels` by lerobot-eval's code path
   (`lerobot_blindfold.experiments.evaluate.evaluate_checkpoint`), once per rollout memory.

    .venv/bin/python benchmarks/rollout_memory.py                  # ~1.5 h on 2 shared CPU cores
    .venv/bin/python benchmarks/rollout_memory.py --seeds 0 --steps 300 --eval-episodes 20

or, with ``--from-experiment DIR``, skip 1-2 and take the final checkpoint of every run of a finished
``lerobot-blindfold-experiment`` (every arm and seed) with that experiment's own suites and settings: the rows of
the memory it trained with are its own cached evaluations (its table), the other memory is evaluated here.

    .venv/bin/python benchmarks/rollout_memory.py --from-experiment outputs/experiments/maze-quick
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
MEMORIES = ("episode", "window")


def record(root: Path, levels: str, per_level: int) -> None:
    from lerobot_blindfold.blindfolds.config import LocalViewConfig
    from lerobot_blindfold.envs.procgen_configs import BlindfoldMazeEnv
    from lerobot_blindfold.experts.config import BlindfoldedExpertConfig
    from lerobot_blindfold.record.recorder import RecordConfig, RecordDatasetConfig, Recorder

    cfg = RecordConfig(
        env=BlindfoldMazeEnv(train_levels=levels), expert=BlindfoldedExpertConfig(), blindfold=LocalViewConfig(),
        dataset=RecordDatasetConfig(repo_id="local/maze_bf", root=str(root), episodes_per_level=per_level),
        keep_failed=False, resume=root.exists(), progress=False,
    )
    Recorder(cfg).run()


def train(data: Path, run: Path, seed: int, args: argparse.Namespace) -> Path:
    ckpt = run / "checkpoints" / "last" / "pretrained_model"
    if ckpt.exists():
        return ckpt
    shutil.rmtree(run, ignore_errors=True)
    cmd = [
        str(Path(sys.executable).with_name("lerobot-train")), "--dataset.repo_id=local/maze_bf",
        f"--dataset.root={data}", "--policy.type=blindfolded_bc", "--policy.device=cpu", "--policy.push_to_hub=false",
        f"--policy.history={args.history}", f"--policy.hidden_dim={args.hidden}", f"--policy.optimizer_lr={args.lr}",
        f"--policy.impala_channels=[{','.join(map(str, args.impala))}]",
        f"--batch_size={args.batch}", f"--steps={args.steps}", f"--save_freq={args.steps}",
        f"--log_freq={max(1, args.steps // 10)}", f"--seed={seed}", "--num_workers=0", "--wandb.enable=false",
        f"--output_dir={run}",
    ]
    run.parent.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, HF_HUB_OFFLINE="1", WANDB_MODE="disabled")
    with open(run.parent / f"{run.name}.train.log", "w") as log:
        subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, check=True)
    return ckpt


def experiment_checkpoints(exp: Path) -> tuple[dict[str, Any], list[tuple[str, int, Path, Path]]]:
    """A finished experiment's settings and its final checkpoints as (arm, seed, checkpoint, cached evaluation)."""
    config = json.loads((exp / "config.json").read_text())
    found = []
    for run in sorted((exp / "runs").glob("*/seed*")):
        steps = {int(d.name): d / "pretrained_model" for d in (run / "checkpoints").glob("[0-9]*")
                 if (d / "pretrained_model").is_dir()}
        finished = config.get("epochs") is not None or (run / "early_stop.json").exists()  # ends before `steps`
        if steps and (finished or max(steps) >= config["steps"]):
            cached = exp / "evals" / run.parent.name / run.name / f"{max(steps):08d}.json"
            found.append((run.parent.name, int(run.name[4:]), steps[max(steps)], cached))
    if not found:
        raise SystemExit(f"error: {exp} holds no finished training runs (runs/<arm>/seed<N> with step {config['steps']})")
    return config, found


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=REPO / "outputs" / "benchmarks" / "rollout_memory")
    p.add_argument("--levels", default="0:100", help="training levels demonstrated")
    p.add_argument("--unseen", default="1000:max", help="unseen levels evaluated")
    p.add_argument("--per-level", type=int, default=4, help="demonstrations per level")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--steps", type=int, default=1500)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--history", type=int, default=16)
    p.add_argument("--hidden", type=int, default=128)
    p.add_argument("--impala", type=int, nargs="+", default=[8, 16, 16], help="IMPALA stage channels")
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--eval-episodes", type=int, default=100)
    p.add_argument("--eval-seed", type=int, default=1000)
    p.add_argument("--from-experiment", type=Path, default=None,
                   help="evaluate the final checkpoints of this experiment output folder instead of training")
    args = p.parse_args(argv)

    import torch

    from lerobot_blindfold.envs.procgen_configs import BlindfoldMazeEnv
    from lerobot_blindfold.experiments.config import env_from_config
    from lerobot_blindfold.experiments.evaluate import evaluate_checkpoint

    t0 = time.perf_counter()
    if args.from_experiment:
        config, checkpoints = experiment_checkpoints(args.from_experiment)
        env_cfg = env_from_config(config)
        if not isinstance(env_cfg, BlindfoldMazeEnv):
            raise SystemExit(f"error: {args.from_experiment} is a {env_cfg.type!r} experiment; this benchmark is for "
                             "blindfold_maze")
        args.unseen, args.eval_episodes, args.eval_seed = env_cfg.unseen_levels, config["eval_episodes"], config["eval_seed"]
        dataset = {"from_experiment": str(args.from_experiment)}
        args.out = args.out / args.from_experiment.name
    else:
        data = args.out / "data" / "maze_bf"
        record(data, args.levels, args.per_level)
        info = json.loads((data / "meta" / "info.json").read_text())
        env_cfg = BlindfoldMazeEnv(train_levels=args.levels, unseen_levels=args.unseen)
        checkpoints = [("blindfolded", seed, train(data, args.out / "runs" / f"seed{seed}", seed, args), None)
                       for seed in args.seeds]
        dataset = {"episodes": info["total_episodes"], "frames": info["total_frames"]}
    trained_with = config["policy"]["rollout_memory"] if args.from_experiment else None
    rows: list[dict[str, Any]] = []
    for arm, seed, ckpt, cached in checkpoints:
        for memory in MEMORIES:
            if memory == trained_with and cached is not None and cached.exists():
                suites = json.loads(cached.read_text())  # the experiment's own evaluation of this checkpoint
            else:
                torch.manual_seed(seed)
                suites = evaluate_checkpoint(ckpt, env_cfg, args.eval_episodes, min(60, args.eval_episodes),
                                             args.eval_seed, policy_overrides={"rollout_memory": memory})
            row = {"arm": arm, "seed": seed, "memory": memory} | {s: suites[s]["success"] for s in suites}
            rows.append(row)
            print(json.dumps(row), flush=True)
    summary: dict[str, Any] = {}
    for arm in dict.fromkeys(r["arm"] for r in rows):
        for memory in MEMORIES:
            picked = [r for r in rows if r["arm"] == arm and r["memory"] == memory]
            summary[f"{arm}/{memory}"] = {
                suite: {"mean": statistics.mean(r[suite] for r in picked),
                        "std": statistics.pstdev(r[suite] for r in picked)}  # population std, as the report
                for suite in ("train_levels", "unseen_levels")
            }
    result = {"dataset": dataset, "args": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
              "rows": rows, "summary": summary, "wall_s": round(time.perf_counter() - t0)}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(result, indent=2))
    print("\n| demonstrations | rollout_memory | train_levels success | unseen_levels success |\n|---|---|---|---|")
    for key, s in summary.items():
        arm, memory = key.split("/")
        print(f"| {arm} | {memory} | {s['train_levels']['mean']:.3f} ± {s['train_levels']['std']:.3f} "
              f"| {s['unseen_levels']['mean']:.3f} ± {s['unseen_levels']['std']:.3f} |")
    seeds = len({(r["arm"], r["seed"]) for r in rows}) // max(1, len({r["arm"] for r in rows}))
    print(f"\n{seeds} seeds x {args.eval_episodes} episodes per suite; wall {result['wall_s']} s")
    return result


if __name__ == "__main__":
    main()
