"""The scripted peg experts beside the paper's people: steps per demonstration (its Table 1), yaw coverage (Table 4)
and yaw-visitation entropy (Table 5) on each of the paper's five training shapes.

Each expert records ``--episodes`` demonstrations of one shape with the real recorder into a fresh LeRobotDataset
v3 (the informed expert sees everything, the blindfolded one plays behind the hole mask, as an experiment's arms
do), read back with ``lerobot-blindfold-metrics``' own functions. The paper's "+-" is most likely the standard
error (its GUI prints mean(sq_diff) / N; ``shared/reference/paper-protocol.md``), so this table gives the standard
error beside it and the per-demonstration std after it. Training shapes only, and nothing is trained.

    .venv/bin/python benchmarks/peg_experts.py                    # 5 shapes x 2 experts x 40 (~5 min on 2 cores)
    .venv/bin/python benchmarks/peg_experts.py --shapes hexagon star --episodes 400 --max-steps 150   # peg-cpu's data
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from lerobot_blindfold.envs.peg_config import BlindfoldPegEnv
from lerobot_blindfold.experts.config import BlindfoldedExpertConfig, InformedExpertConfig
from lerobot_blindfold.metrics import dataset_metrics
from lerobot_blindfold.peg.shapes import TRAIN_SHAPES
from lerobot_blindfold.record.calibration import recording
from lerobot_blindfold.record.recorder import Recorder

EXPERTS = {"informed": InformedExpertConfig, "blindfolded": BlindfoldedExpertConfig}
# The paper's people (Experts / BF-Experts) per training shape. Table 1's columns are shape icons whose order is
# unconfirmed; Tables 4 and 5 name them in this order, and Table 1 is read in the same one.
PAPER = {
    "informed": {"steps": (61.2, 69.4, 64.8, 96.6, 68.8), "coverage": (0.078, 0.113, 0.150, 0.153, 0.191),
                 "entropy": (2.876, 3.121, 3.266, 3.228, 3.418)},
    "blindfolded": {"steps": (74.3, 165.6, 163.6, 148.6, 194.4), "coverage": (0.114, 0.259, 0.267, 0.270, 0.327),
                    "entropy": (3.100, 3.416, 3.546, 3.577, 3.631)},
}


def measure(shape: str, kind: str, episodes: int, max_steps: int, image_size: int, seed: int, root: Path) -> dict:
    env = BlindfoldPegEnv(train_shapes=shape, unseen_shapes="", max_steps=max_steps, image_size=image_size)
    t0 = time.perf_counter()
    Recorder(recording(env, EXPERTS[kind](), episodes_per_level=episodes, seed=seed, root=str(root))).run()
    wall = time.perf_counter() - t0
    m = dataset_metrics(root)
    steps = np.array([r["steps"] for r in m["per_episode"]], dtype=float)
    return {"steps": steps.mean(), "steps_se": steps.std() / np.sqrt(len(steps)), "steps_std": steps.std(),
            "success": m["success"], "coverage": m["summary"]["coverage"][0], "entropy": m["summary"]["entropy"][0],
            "wall": wall}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--shapes", nargs="+", default=list(TRAIN_SHAPES), choices=list(TRAIN_SHAPES))
    ap.add_argument("--episodes", type=int, default=40, help="demonstrations per shape and expert")
    ap.add_argument("--max-steps", type=int, default=150, help="control steps per episode (peg-cpu's 150)")
    ap.add_argument("--image-size", type=int, default=64, help="wrist-camera size (peg-cpu's 64; metrics ignore it)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    import datasets

    datasets.disable_progress_bars()
    jobs = [(shape, kind) for shape in args.shapes for kind in EXPERTS]
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i, (shape, kind) in enumerate(tqdm(jobs, desc="peg experts", unit="dataset")):
            rows[(shape, kind)] = measure(shape, kind, args.episodes, args.max_steps, args.image_size, args.seed,
                                          Path(tmp) / f"d{i}")
    print(f"\n{args.episodes} demonstrations per shape and expert, max {args.max_steps} steps, seed {args.seed}; "
          "paper = its people (Tables 1, 4, 5)\n")
    print("| shape | expert | steps (+- s.e.; std) | paper steps | success | yaw coverage | paper | "
          "entropy (bits) | paper | record s |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for shape, kind in jobs:
        r, i, paper = rows[(shape, kind)], TRAIN_SHAPES.index(shape), PAPER[kind]
        print(f"| {shape} | {kind} | {r['steps']:.1f} ± {r['steps_se']:.1f}; {r['steps_std']:.1f} | "
              f"{paper['steps'][i]:.1f} | {r['success']:.0%} | {r['coverage']:.3f} | {paper['coverage'][i]:.3f} | "
              f"{r['entropy']:.2f} | {paper['entropy'][i]:.2f} | {r['wall']:.0f} |")
    idx = [TRAIN_SHAPES.index(s) for s in args.shapes]
    keys = ("steps", "coverage", "entropy")
    ours = {kind: {k: np.mean([rows[(s, kind)][k] for s in args.shapes]) for k in keys} for kind in EXPERTS}
    paper = {kind: {k: np.mean([PAPER[kind][k][i] for i in idx]) for k in keys} for kind in EXPERTS}
    for kind in EXPERTS:
        m, p = ours[kind], paper[kind]
        print(f"| **mean** | {kind} | {m['steps']:.1f} | {p['steps']:.1f} | | {m['coverage']:.3f} | "
              f"{p['coverage']:.3f} | {m['entropy']:.2f} | {p['entropy']:.2f} | |")
    ratio = {name: t["blindfolded"]["steps"] / t["informed"]["steps"] for name, t in (("ours", ours), ("paper", paper))}
    print(f"\nblindfolded / informed steps: ours {ratio['ours']:.2f}, the paper's people {ratio['paper']:.2f}")


if __name__ == "__main__":
    main()
