"""The human-like experts' calibration table: steps, success and variety of each rationality (beta).

For maze and heist, informed and blindfolded: the optimal player and the human-like one at a sweep of betas
(the calibrated one, the experts' ``HUMANLIKE_BETA``, marked), each recorded with the real recorder into a fresh
LeRobotDataset v3 (4 demonstrations on each of the training levels 0:100, seed 0: an experiment's data) and read
back with ``lerobot-blindfold-metrics``' own functions: mean +- std steps, success, distinct trajectories per level,
levels with more than one, map coverage and visitation entropy. The target is the paper's people's steps (maze)
or the optimal player's x the maze people's overhead (heist; ``record/calibration.py`` says why). Training
levels only: the unseen levels play no part in choosing beta.

    .venv/bin/python benchmarks/expert_calibration.py                 # the whole table (~30 min on 2 cores)
    .venv/bin/python benchmarks/expert_calibration.py --games maze --levels 0:20
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from tqdm import tqdm

from lerobot_blindfold.envs.procgen_configs import BlindfoldHeistEnv, BlindfoldMazeEnv
from lerobot_blindfold.experts.config import BlindfoldedExpertConfig, InformedExpertConfig, humanlike_beta
from lerobot_blindfold.metrics import dataset_metrics, distinct_trajectories
from lerobot_blindfold.record.calibration import recording, target_steps
from lerobot_blindfold.record.recorder import Recorder

ENVS = {"maze": BlindfoldMazeEnv, "heist": BlindfoldHeistEnv}
KINDS = {"informed": InformedExpertConfig, "blindfolded": BlindfoldedExpertConfig}
SWEEP = {  # betas beside the calibrated one: one on each side of the target and a far end
    ("maze", "informed"): [0.5, 1.0, 1.5],
    ("maze", "blindfolded"): [1.0, 2.0, 3.0],
    ("heist", "informed"): [0.5, 1.0],
    ("heist", "blindfolded"): [0.7, 1.5],
}


def measure(env, expert, episodes_per_level: int, seed: int, root: Path) -> dict:
    t0 = time.perf_counter()
    Recorder(recording(env, expert, episodes_per_level=episodes_per_level, seed=seed, root=str(root))).run()
    wall = time.perf_counter() - t0
    m = dataset_metrics(root)
    per_level = distinct_trajectories(root)
    s = m["summary"]
    return {"steps": s["steps"], "success": m["success"], "distinct": m["distinct_per_level"],
            "varied": sum(n > 1 for n in per_level.values()), "levels": len(per_level),
            "coverage": s["coverage"][0], "entropy": s["entropy"][0], "wall": wall}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--games", nargs="+", default=list(ENVS), choices=list(ENVS))
    ap.add_argument("--levels", default="0:100", help="training levels (default: the experiments' 0:100)")
    ap.add_argument("--episodes-per-level", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    import datasets

    datasets.disable_progress_bars()
    jobs = []
    for game in args.games:
        for kind in KINDS:
            beta = humanlike_beta(kind, game)
            jobs += [(game, kind, None)] + [(game, kind, b) for b in sorted({beta, *SWEEP[(game, kind)]})]
    rows, optimal = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        for i, (game, kind, beta) in enumerate(tqdm(jobs, desc="calibration", unit="dataset")):
            env = ENVS[game](train_levels=args.levels, unseen_levels="1000:max")
            expert = KINDS[kind]() if beta is None else KINDS[kind](player="humanlike", beta=beta)
            r = measure(env, expert, args.episodes_per_level, args.seed, Path(tmp) / f"d{i}")
            if beta is None:
                optimal[(game, kind)] = r["steps"][0]
            target = target_steps(env.facts, kind, optimal[(game, kind)])
            rows.append((game, kind, beta, beta is not None and beta == humanlike_beta(kind, game), target, r))
    print(f"\nlevels {args.levels}, {args.episodes_per_level} demonstrations each, seed {args.seed}\n")
    print("| game | expert | player (beta) | steps | target | off target | success | distinct per level | "
          "levels > 1 | coverage | entropy (bits) | record s |")
    print("| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for game, kind, beta, calibrated, target, r in rows:
        player = "optimal" if beta is None else f"humanlike ({beta:g}){' **calibrated**' if calibrated else ''}"
        off = (r["steps"][0] - target) / target
        print(f"| {game} | {kind} | {player} | {r['steps'][0]:.1f} ± {r['steps'][1]:.1f} | {target:.1f} | "
              f"{off:+.0%} | {r['success']:.0%} | {r['distinct']:.2f} | {r['varied']}/{r['levels']} | "
              f"{r['coverage']:.3f} | {r['entropy']:.2f} | {r['wall']:.0f} |")


if __name__ == "__main__":
    main()
