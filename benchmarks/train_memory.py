"""Windows or whole episodes: what should `blindfolded_bc`'s GRU train on? (`--policy.train_memory`)

Runs the same `lerobot-blindfold-experiment` twice, differing only in `--policy.train_memory`: "window" (independent
`history`-step windows from a zero state) and "episode" (lanes walking whole demonstrations in `history`-step
chunks, the state carried). Both encode batch x history frames per step, so equal steps are equal compute; but
an epoch differs: a window epoch ends one window at each frame (each frame encoded `history` times), an episode
epoch encodes each frame once. So `--epochs=E` here trains the windows E epochs and the episodes E x history
epochs: the same steps, the same frames encoded. Each final checkpoint is then rolled out under both
`--policy.rollout_memory` modes (`benchmarks/rollout_memory.py --from-experiment`), and one table prints
training- and unseen-level success per arm, training memory and rollout memory. Each experiment also reports its
checkpoint chosen on training levels.

    .venv/bin/python benchmarks/train_memory.py --out outputs/benchmarks/train_memory --epochs=4 -- \\
        --preset=maze-quick --seeds=[0,1,2] --eval_points=4 --parallel=1

Flags after `--` go to both experiments; an existing `--out` resumes (each experiment and evaluation is cached).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
MEMORIES = ("window", "episode")


def experiment(out: Path, memory: str, flags: list[str], epochs: float | None, history: int) -> float:
    if epochs is not None:  # compute-matched: see the module docstring
        flags = [*flags, f"--epochs={epochs * (history if memory == 'episode' else 1):g}"]
    cmd = [str(Path(sys.executable).with_name("lerobot-blindfold-experiment")), *flags,
           f"--policy.train_memory={memory}", f"--output_dir={out / memory}"]
    start = time.perf_counter()
    with open(out / f"{memory}.log", "a") as log:
        subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, check=True, env={**os.environ, "HF_HUB_OFFLINE": "1"})
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    ours, flags = (argv[: argv.index("--")], argv[argv.index("--") + 1 :]) if "--" in argv else (argv, [])
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=REPO / "outputs" / "benchmarks" / "train_memory")
    p.add_argument("--parallel", type=int, default=2, help="experiments side by side")
    p.add_argument("--epochs", type=float, default=None, help="window epochs per arm (episodes get x history)")
    p.add_argument("--history", type=int, default=8, help="the --policy.history the flags give (CPU presets: 8)")
    args = p.parse_args(ours)
    if any(f.startswith("--epochs") for f in flags):
        p.error("give --epochs before the `--` (it is scaled per training memory), not after it")
    args.out.mkdir(parents=True, exist_ok=True)
    with ThreadPoolExecutor(args.parallel) as pool:
        runs = pool.map(lambda m: experiment(args.out, m, flags, args.epochs, args.history), MEMORIES)
        walls = dict(zip(MEMORIES, runs, strict=True))
    rows = []
    for memory in MEMORIES:
        bench = args.out / "rollout" / memory
        if not (bench / memory / "results.json").exists():
            subprocess.run([sys.executable, str(REPO / "benchmarks" / "rollout_memory.py"), "--from-experiment",
                            str(args.out / memory), "--out", str(bench)], check=True, stdout=subprocess.DEVNULL)
        summary = json.loads((bench / memory / "results.json").read_text())["summary"]
        report = json.loads((args.out / memory / "results.json").read_text())
        for key, s in summary.items():
            arm, rollout = key.split("/")
            chosen = report["arms"][arm]["final"]
            rows.append({"arm": arm, "train_memory": memory, "rollout_memory": rollout, **s,
                         "selected_train": chosen["train_levels"], "selected_unseen": chosen["unseen_levels"],
                         "experiment_wall_s": round(report["timings_s"].get("jobs_s", walls[memory]))})
    print("\n| arm | train_memory | rollout_memory | train levels (final ckpt) | unseen levels (final ckpt) "
          "| train score (selected ckpt) | unseen score (selected ckpt) |\n|---|---|---|---:|---:|---:|---:|")
    for r in sorted(rows, key=lambda r: (r["arm"], r["train_memory"], r["rollout_memory"])):
        sel = "- | -" if r["rollout_memory"] != "episode" else (
            f"{r['selected_train'][0]:.2f} ± {r['selected_train'][1]:.2f} | "
            f"{r['selected_unseen'][0]:.2f} ± {r['selected_unseen'][1]:.2f}")
        print(f"| {r['arm']} | {r['train_memory']} | {r['rollout_memory']} | "
              f"{10 * r['train_levels']['mean']:.2f} ± {10 * r['train_levels']['std']:.2f} | "
              f"{10 * r['unseen_levels']['mean']:.2f} ± {10 * r['unseen_levels']['std']:.2f} | {sel} |")
    print("\nscores = 10 x success; final checkpoint per seed, mean ± std over seeds; the selected checkpoint is each "
          "run's best on training levels under the experiment's rollout memory (episode)")
    result = {"rows": rows, "flags": flags}
    (args.out / "results.json").write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
