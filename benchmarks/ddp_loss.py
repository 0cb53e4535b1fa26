"""One lerobot-train run on 1 process vs N processes (accelerate DDP; gloo on a CPU) with the same global batch.

Records a preset's informed dataset once, then trains on it: 1 process at seed 0 and seed 1 (the seed-to-seed
spread is the noise to compare against) and N processes at seed 0 with batch_size / N per process. Prints the
loss and accuracy LeRobot logs at each log step, and the mean |difference| of each run to the 1-process seed-0 run.

    .venv/bin/python benchmarks/ddp_loss.py --preset=maze-quick --steps=300 --processes=2
"""

from __future__ import annotations

import argparse
import re
import time
from dataclasses import replace
from pathlib import Path

from lerobot_blindfold.experiments.config import Arm
from lerobot_blindfold.experiments.run import Experiment, parse_args

_LOG = re.compile(r"step:(\d+) .*?loss:([\d.]+) .*?accuracy:([\d.]+)")


def curve(log: Path) -> dict[int, tuple[float, float]]:
    """{step: (loss, accuracy)} from a lerobot-train log."""
    return {int(m[1]): (float(m[2]), float(m[3])) for m in _LOG.finditer(log.read_text())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="maze-quick")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--output_dir", default="outputs/benchmarks/ddp_loss")
    args = ap.parse_args()

    base = parse_args([f"--preset={args.preset}", f"--steps={args.steps}", "--eval_points=10",
                       f"--output_dir={args.output_dir}"])
    arm = Arm("informed", "informed")
    dataset = Experiment(base).record(arm, base.episodes_per_level)
    variants = {  # name: (config, seed)
        "1 process, seed 0": (base, 0),
        "1 process, seed 1": (base, 1),
        f"{args.processes} processes, seed 0": (
            replace(base, train_launcher="accelerate", processes_per_run=args.processes), 0),
    }
    curves, walls = {}, {}
    for i, (name, (cfg, seed)) in enumerate(variants.items()):
        exp = Experiment(replace(cfg, output_dir=str(Path(args.output_dir) / f"v{i}")))
        t0 = time.perf_counter()
        run = exp.train(arm, seed, dataset)
        walls[name] = time.perf_counter() - t0
        curves[name] = curve(run.parent / f"{run.name}.train.log")

    ref = curves["1 process, seed 0"]
    steps = sorted(set.intersection(*(set(c) for c in curves.values())))
    print(f"\n{args.preset}: global batch {base.batch_size}, {args.steps} steps, {dataset.name} dataset")
    print("| step | " + " | ".join(f"{n}: loss / acc" for n in curves) + " |")
    print("|---:|" + "---|" * len(curves))
    for s in steps:
        print(f"| {s} | " + " | ".join(f"{c[s][0]:.3f} / {c[s][1]:.3f}" for c in curves.values()) + " |")
    print("| mean abs diff to 1 process seed 0 | " + " | ".join(
        f"{sum(abs(c[s][0] - ref[s][0]) for s in steps) / len(steps):.3f} / "
        f"{sum(abs(c[s][1] - ref[s][1]) for s in steps) / len(steps):.3f}" for c in curves.values()) + " |")
    print("| wall (s) | " + " | ".join(f"{walls[n]:.0f}" for n in curves) + " |")


if __name__ == "__main__":
    main()
