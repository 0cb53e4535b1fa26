"""What each compute lever of the main command buys, on its training levels only.

Each variant is the maze-quick preset with a few flags changed. For each (variant, arm, seed) the experiment's own
training runs (``Experiment.train``: its steps from the epochs, its lerobot-train command) on the demonstrations an
earlier maze-quick run recorded, and the final checkpoint plays the preset's 60 episodes on the *training* levels:
the unseen suite is never played here (its envs are closed before any episode), so nothing chosen from this table has seen a test level. The table gives the
frames each run's encoder processed (steps x batch x history), its training wall and the training-level score.

    .venv/bin/python benchmarks/compute_levers.py --experiment outputs/experiments/maze-quick \\
        --variants "2 epochs, cosine" "batch 8, 2 epochs" --seeds 0 1
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

PRESET = "maze-quick"
# name: flags on top of the preset's (the experiment's own flags and policy fields).
VARIANTS: dict[str, list[str]] = {
    "maze-quick (4 epochs, batch 16, history 8, lr 1e-3)": [],
    "2 epochs": ["--epochs=2"],
    "2 epochs, cosine": ["--epochs=2", "--lr_schedule=cosine"],
    "2 epochs, cosine, lr 2e-3": ["--epochs=2", "--lr_schedule=cosine", "--policy.optimizer_lr=2e-3"],
    "batch 8, 2 epochs": ["--batch_size=8", "--epochs=2"],
    "batch 8, 2 epochs, cosine": ["--batch_size=8", "--epochs=2", "--lr_schedule=cosine"],
    "history 4": ["--policy.history=4"],
    "history 4, cosine": ["--policy.history=4", "--lr_schedule=cosine"],
    "2 epochs, lr 2e-3": ["--epochs=2", "--policy.optimizer_lr=2e-3"],
    "encoder [4,8,8]": ["--policy.impala_channels=[4,8,8]"],
    "runs of 8 windows": ["--policy.window_run=8"],
    "runs of 4 windows": ["--policy.window_run=4"],
    "runs of 4, batch 32": ["--policy.window_run=4", "--batch_size=32"],
    "runs of 8, batch 64, lr 2e-3": ["--policy.window_run=8", "--batch_size=64", "--policy.optimizer_lr=2e-3"],
    "runs of 4, batch 32, lr 2e-3": ["--policy.window_run=4", "--batch_size=32", "--policy.optimizer_lr=2e-3"],
    "encoder [4,8,8], 2 epochs, lr 2e-3": ["--policy.impala_channels=[4,8,8]", "--epochs=2", "--policy.optimizer_lr=2e-3"],
}


def _job(variant: str, arm: str, seed: int, experiment: str, out: str) -> dict:
    os.environ.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", HF_HUB_OFFLINE="1")
    import torch

    torch.set_num_threads(1)
    from lerobot.envs.factory import make_env
    from lerobot.envs.utils import close_envs

    from lerobot_blindfold.experiments.evaluate import evaluate_checkpoint
    from lerobot_blindfold.experiments.presets import parse_args
    from lerobot_blindfold.experiments.run import Experiment, _arm

    folder = Path(out) / "".join(c if c.isalnum() else "-" for c in variant)
    cfg = parse_args([f"--preset={PRESET}", *VARIANTS[variant], f"--output_dir={folder}", "--policy.device=cpu"])
    exp = Experiment(cfg)
    spec = _arm(cfg, arm)
    dataset = Path(experiment) / "data" / arm
    timing = folder / f"{arm}-seed{seed}.train_s"  # a rerun reuses the run and reports its first wall
    start = time.perf_counter()
    run = exp.train(spec, seed, dataset)
    if not timing.exists():
        timing.write_text(f"{time.perf_counter() - start:.1f}")
    train_s = float(timing.read_text())
    steps = exp.steps(dataset)
    ckpt = exp.checkpoints(run)[steps]
    envs = make_env(cfg.env, n_envs=cfg.eval_batch_size, use_async_envs=False)
    train_suite = cfg.suites[0]
    for suite in [s for s in envs if s != train_suite]:  # never play a test level here
        close_envs({suite: envs.pop(suite)})
    start = time.perf_counter()
    scores = evaluate_checkpoint(ckpt, cfg.env, cfg.eval_episodes, cfg.eval_batch_size, cfg.eval_seed, envs=envs)
    eval_s = time.perf_counter() - start
    close_envs(envs)
    return {"variant": variant, "arm": arm, "seed": seed, "steps": steps,
            "frames": steps * _frames_per_step(cfg.batch_size, cfg.policy.history, cfg.policy.window_run),
            "train_s": round(train_s, 1),
            "eval_s": round(eval_s, 1), "train_score": scores[train_suite]["score"]}


def _frames_per_step(batch: int, history: int, run: int) -> int:
    """Frames the encoder processes per step: every window's, or each run's once (``window_run``; at most, since
    padded steps before an episode's start are not encoded)."""
    return batch * history if run == 1 else -(-batch // run) * (run + history - 1)


def _table(rows: list[dict]) -> str:
    lines = ["| variant | arm | seeds | steps | frames encoded per run | train s per run | train-level score |",
             "| --- | --- | --- | ---: | ---: | ---: | --- |"]
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["variant"], r["arm"]), []).append(r)
    for (variant, arm), rs in groups.items():
        scores = [r["train_score"] for r in rs]
        spread = f" ± {statistics.stdev(scores):.2f}" if len(scores) > 1 else ""
        each = ", ".join(f"{s:.2f}" for s in scores)
        lines.append(f"| {variant} | {arm} | {len(rs)} | {rs[0]['steps']} | {rs[0]['frames']:,} | "
                     f"{statistics.mean(r['train_s'] for r in rs):.0f} | "
                     f"{statistics.mean(scores):.2f}{spread} ({each}) |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--experiment", type=Path, required=True, help="a maze-quick output folder (its data/ is read)")
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    p.add_argument("--arms", nargs="+", default=["informed", "blindfolded"])
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    p.add_argument("--parallel", type=int, default=2, help="runs side by side, one core each")
    p.add_argument("--out", type=Path, default=Path("outputs/compute_levers"))
    args = p.parse_args(argv)
    for arm in args.arms:
        if not (args.experiment / "data" / arm / "meta" / "info.json").exists():
            p.error(f"--experiment={args.experiment} has no recorded dataset data/{arm}; give a maze-quick folder")
    from tqdm import tqdm

    jobs = [(v, a, s) for v in args.variants for a in args.arms for s in args.seeds]
    jobs.sort(key=lambda j: j[1] != "blindfolded")  # the long runs first: no core idles at the end
    rows: list[dict] = []
    with ProcessPoolExecutor(args.parallel) as pool:
        futures = [pool.submit(_job, *j, str(args.experiment), str(args.out)) for j in jobs]
        for f in tqdm(futures, desc="levers", unit="run"):
            rows.append(f.result())
            (args.out / "levers.json").write_text(json.dumps(rows, indent=1))
    rows.sort(key=lambda r: (args.variants.index(r["variant"]), r["arm"], r["seed"]))
    print(_table(rows))
    return rows


if __name__ == "__main__":
    main()
