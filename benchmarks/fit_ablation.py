"""Why do the clones under-fit? Training loss and accuracy of ``blindfolded_bc`` variants on one dataset.

Each variant is one real ``lerobot-train`` run (same dataset, seed and steps; single-threaded, side by side),
and the table reports what lerobot-train logged: the NLL and accuracy on its training windows at the last logged
steps (a training-set measure only: nothing here looks at unseen levels), and the wall time.

    .venv/bin/python benchmarks/fit_ablation.py --dataset outputs/experiments/maze-quick/data/informed --steps 800
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

BASE = ["--policy.history=8", "--policy.hidden_dim=128", "--policy.impala_channels=[8,16,16]",
        "--policy.optimizer_lr=1e-3", "--batch_size=16"]  # maze-quick's settings
VARIANTS = {
    "maze-quick (lr 1e-3, batch 16, history 8)": [],
    "lr 3e-3": ["--policy.optimizer_lr=3e-3"],
    "lr 3e-4": ["--policy.optimizer_lr=3e-4"],
    "batch 32": ["--batch_size=32"],
    "history 4": ["--policy.history=4"],
    "hidden 256": ["--policy.hidden_dim=256"],
}
LINE = re.compile(r"\bloss:([\d.]+).*?\baccuracy:([\d.]+)")


def run(name: str, extra: list[str], args: argparse.Namespace) -> dict:
    out = Path(tempfile.mkdtemp()) / "run"
    cmd = [str(Path(sys.executable).with_name("lerobot-train")), f"--dataset.repo_id=local/{args.dataset.name}",
           f"--dataset.root={args.dataset}", "--policy.type=blindfolded_bc", "--policy.device=cpu",
           "--policy.push_to_hub=false", *BASE, *extra, f"--steps={args.steps}", f"--save_freq={args.steps}",
           f"--log_freq={args.steps // 8}", "--seed=0", "--num_workers=0", "--wandb.enable=false",
           "--env_eval_freq=0", f"--output_dir={out}"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - start
    if proc.returncode:
        raise RuntimeError(f"{name}: lerobot-train failed:\n{proc.stdout[-2000:]}{proc.stderr[-2000:]}")
    logged = [(float(a), float(b)) for a, b in LINE.findall((proc.stdout + proc.stderr).replace("\r", "\n"))]
    return {"variant": name, "loss_first": logged[0][0], "loss_mid": logged[len(logged) // 2 - 1][0],
            "loss_last": logged[-1][0], "accuracy_mid": logged[len(logged) // 2 - 1][1],
            "accuracy_last": logged[-1][1], "wall_s": round(wall)}


def main(argv: list[str] | None = None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dataset", type=Path, required=True, help="a recorded maze dataset root")
    p.add_argument("--steps", type=int, default=800)
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    p.add_argument("--parallel", type=int, default=2)
    args = p.parse_args(argv)
    with ThreadPoolExecutor(args.parallel) as pool:
        rows = list(pool.map(lambda v: run(v, VARIANTS[v], args), args.variants))
    header = list(rows[0])
    print(f"\ndataset {args.dataset}, {args.steps} steps, seed 0 (training windows only)\n")
    print("| " + " | ".join(header) + " |\n|" + "---|" * len(header))
    for row in rows:
        print("| " + " | ".join(str(row[h]) for h in header) + " |")
    return rows


if __name__ == "__main__":
    main()
