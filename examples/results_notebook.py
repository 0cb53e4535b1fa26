"""Read an experiment's results.json and draw the comparison with the baselines: the report's data format.

    .venv/bin/python examples/results_notebook.py [outputs/experiments/maze-quick/results.json]

results.json (written by `lerobot-blindfold-experiment`) holds, per arm, `final_scores[suite]`: one score per
training seed at the checkpoint chosen on the training suite; per baseline, `scores[suite]` on the same episodes;
`unseen_comparisons` and `unseen_vs_best_baseline`: differences with a 95% CI and a p-value. Without a
results.json this script first runs a tiny experiment (about a minute) to have one.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

TINY = ["--preset=maze-tiny", "--env.train_levels=0:4", "--episodes_per_level=1", "--seeds=[0]", "--steps=4",
        "--eval_points=1", "--eval_episodes=4", "--eval_batch_size=4"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="?", default="outputs/experiments/maze-quick/results.json")
    ap.add_argument("--out", default="outputs/examples/results_notebook.png")
    args = ap.parse_args()
    path = Path(args.results)
    if not path.exists():
        from lerobot_blindfold.experiments.run import run_experiment

        print(f"{path} not found: running a tiny experiment into outputs/examples/tiny")
        run_experiment([*TINY, "--output_dir=outputs/examples/tiny"])
        path = Path("outputs/examples/tiny/results.json")
    res = json.loads(path.read_text())
    suites = res["suites"]  # [training suite, unseen suite]

    rows = {name: arm["final_scores"] for name, arm in res["arms"].items()}
    rows |= {f"{kind} (baseline)": base["scores"] for kind, base in res["baselines"].items()}
    print(f"{res['preset']}: {res['score']['label']} per suite, mean ± std over seeds")
    for name, scores in rows.items():
        print(f"  {name:28s} " + "  ".join(f"{s}: {np.mean(scores[s]):5.2f} ± {np.std(scores[s]):4.2f}" for s in suites))
    for label, c in {**res["unseen_comparisons"], **res["unseen_vs_best_baseline"]}.items():
        verdict = "" if c.get("above", True) else "  (not above the best baseline)"
        print(f"  {label:28s} {c['diff']:+.2f}  CI {c['ci95'][0]:+.2f}..{c['ci95'][1]:+.2f}  p {c['p_value']:.3g}{verdict}")

    fig, ax = plt.subplots(figsize=(6, 3.5))
    x = np.arange(len(suites))
    arms = list(res["arms"])
    for i, name in enumerate(arms):
        means = [np.mean(rows[name][s]) for s in suites]
        errs = [np.std(rows[name][s]) for s in suites]
        ax.bar(x + (i - (len(arms) - 1) / 2) * 0.8 / len(arms), means, 0.8 / len(arms), yerr=errs, label=name)
    for (kind, base), style in zip(res["baselines"].items(), ("dashed", "dotted", "dashdot"), strict=False):
        for j, s in enumerate(suites):
            ax.hlines(np.mean(base["scores"][s]), j - 0.45, j + 0.45, linestyles=style, colors="k", alpha=0.7,
                      label=f"{kind} (baseline)" if j == 0 else None)
    ax.set_xticks(x, suites)
    ax.set_ylabel(res["score"]["label"])
    ax.set_title(f"{res['preset']}: clones vs untrained baselines")
    ax.legend(fontsize=7)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120, bbox_inches="tight")
    print(f"plot -> {args.out}")


if __name__ == "__main__":
    main()
