"""Env steps/s of our NumPy Maze and Heist against real Procgen 0.10.7 (procgen-mirror), same run, one core.

Both sides run N games with uniformly random actions, easy mode, 200 training levels, auto-reset included:
ours through the gymnasium vector env (``MazeVectorEnv.step``), Procgen through ``ProcgenGym3Env.act`` +
``observe`` with ``num_threads=0``. Each measurement is the best of ``--repeats`` timed windows, pinned to
one CPU core. Procgen runs in its own venv (built by ``tests/oracle/build.py`` if missing).

    .venv/bin/python benchmarks/procgen_speed.py            # the table of the closing note
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]

PROCGEN_SNIPPET = r"""
import json, os, sys, time, warnings
warnings.filterwarnings("ignore")
import numpy as np
from procgen import ProcgenGym3Env
game, n, seconds, repeats, mode = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
os.sched_setaffinity(0, {int(sys.argv[6])})
env = ProcgenGym3Env(num=n, env_name=game, distribution_mode=mode, num_levels=200, start_level=0,
                     rand_seed=0, num_threads=0)
rng = np.random.default_rng(0)
actions = rng.integers(0, 15, size=(4096, n)).astype(np.int32)
best = 0.0
for _ in range(repeats):
    steps, k, t0 = 0, 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(32):
            env.act(actions[k % 4096]); env.observe(); k += 1
        steps += 32 * n
    best = max(best, steps / (time.perf_counter() - t0))
print(json.dumps(best))
"""


def ours(game: str, n: int, seconds: float, repeats: int, mode: str) -> float:
    from lerobot_blindfold.procgen.gym_env import HeistVectorEnv, MazeVectorEnv

    cls = MazeVectorEnv if game == "maze" else HeistVectorEnv
    env = cls(num_envs=n, num_levels=200, start_level=0, distribution_mode=mode, rand_seed=0)
    env.reset()
    actions = np.random.default_rng(0).integers(0, 15, size=(4096, n))
    for k in range(64):  # warm the level cache and footprints, as Procgen's are warm after its first resets
        env.step(actions[k])
    best = 0.0
    for _ in range(repeats):
        steps, k, t0 = 0, 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            for _ in range(32):
                env.step(actions[k % 4096])
                k += 1
            steps += 32 * n
        best = max(best, steps / (time.perf_counter() - t0))
    return best


def procgen(python: Path, game: str, n: int, seconds: float, repeats: int, mode: str, core: int) -> float:
    out = subprocess.run(
        [str(python), "-c", PROCGEN_SNIPPET, game, str(n), str(seconds), str(repeats), mode, str(core)],
        check=True, capture_output=True, text=True,
    )
    return float(json.loads(out.stdout.strip().splitlines()[-1]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--games", nargs="+", default=["maze", "heist"])
    ap.add_argument("--num-envs", nargs="+", type=int, default=[1, 16, 64])
    ap.add_argument("--mode", default="easy", choices=["easy", "hard"])
    ap.add_argument("--seconds", type=float, default=1.5, help="length of one timed window")
    ap.add_argument("--repeats", type=int, default=3, help="timed windows per measurement (best is kept)")
    ap.add_argument("--core", type=int, default=0, help="the CPU core both sides are pinned to")
    ap.add_argument("--procgen-python", type=Path, default=None, help="a Python that imports procgen 0.10.7")
    args = ap.parse_args()
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    os.sched_setaffinity(0, {args.core})
    python = args.procgen_python
    if python is None:
        sys.path.insert(0, str(REPO / "tests" / "oracle"))
        from build import oracle_python

        python = oracle_python()
    print(f"# Procgen {args.mode} mode, 200 levels, random actions, one core (#{args.core}), best of {args.repeats}")
    print("| game | N | ours (steps/s) | procgen (steps/s) | ours / procgen |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for game in args.games:
        for n in args.num_envs:
            a = ours(game, n, args.seconds, args.repeats, args.mode)
            b = procgen(python, game, n, args.seconds, args.repeats, args.mode, args.core)
            print(f"| {game} | {n} | {a:,.0f} | {b:,.0f} | {a / b:.2f}x |", flush=True)


if __name__ == "__main__":
    main()
