"""What would `--stop_patience` have saved on a finished experiment that trained every run to the end?

The stop rule (`experiments.run.plateaued`) reads only each run's training-suite scores at its checkpoints, so it
can be replayed on an experiment's cached evaluations: for each patience, each run stops at the first checkpoint
where the rule fires. The table gives, per arm, the training steps that stopping would have saved and the
training-suite score of the checkpoint each run would have selected then, beside the full run's. Unseen scores
are not read.

    .venv/bin/python benchmarks/stop_savings.py outputs/experiments/maze-quick --patience 1 2
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

from lerobot_blindfold.envs.facts import ScoreKind
from lerobot_blindfold.experiments.config import env_from_config
from lerobot_blindfold.experiments.run import plateaued


def replay(per_step: dict[int, dict], suite: str, kind: ScoreKind, patience: int) -> int:
    """The step at which a run with this patience stops (its last step if the rule never fires)."""
    steps = sorted(per_step)
    for i, step in enumerate(steps[:-1]):
        if plateaued({s: per_step[s] for s in steps[: i + 1]}, suite, kind, patience):
            return step
    return steps[-1]


def main(argv: list[str] | None = None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("experiment", type=Path)
    p.add_argument("--patience", type=int, nargs="+", default=[1, 2])
    args = p.parse_args(argv)
    config = json.loads((args.experiment / "config.json").read_text())
    facts = env_from_config(config).facts  # the game's score and suites
    kind, suite = facts.score, facts.suites[0]
    rows = []
    for arm_dir in sorted((args.experiment / "evals").iterdir()):
        runs = [d for d in sorted(arm_dir.glob("seed*")) if d.is_dir()]
        if not runs:
            continue  # a baseline: seed<k>.json files, nothing trained
        curves = [{int(f.stem): json.loads(f.read_text()) for f in run.glob("[0-9]*.json")} for run in runs]
        full_steps = sum(max(c) for c in curves)
        full_best = statistics.mean(max(kind.read(c[s][suite]) for s in c) for c in curves)
        for patience in args.patience:
            stops = [replay(c, suite, kind, patience) for c in curves]
            best = statistics.mean(max(kind.read(c[s][suite]) for s in c if s <= stop) for c, stop in zip(curves, stops))
            rows.append({"arm": arm_dir.name, "patience": patience, "runs": len(curves), "steps_full": full_steps,
                         "steps_saved": full_steps - sum(stops), "selected_train_full": full_best,
                         "selected_train_stopped": best})
    print("| arm | patience | runs | training steps (all runs) | saved by stopping | selected training score: "
          "full / stopped |\n|---|---:|---:|---:|---:|---|")
    for r in rows:
        print(f"| {r['arm']} | {r['patience']} | {r['runs']} | {r['steps_full']} | {r['steps_saved']} "
              f"({100 * r['steps_saved'] / r['steps_full']:.0f}%) | {r['selected_train_full']:.2f} / "
              f"{r['selected_train_stopped']:.2f} |")
    return rows


if __name__ == "__main__":
    main()
