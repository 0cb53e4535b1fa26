"""The experiment's outputs: ``results.json``, a Markdown table like the paper's, and PNG plots."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from lerobot_blindfold.experiments.config import ExperimentConfig
from lerobot_blindfold.metrics import dataset_metrics

SUITES = ("train_levels", "unseen_levels")


def _mean_std(xs: list[float]) -> tuple[float, float]:
    return (float(np.mean(xs)), float(np.std(xs))) if xs else (float("nan"), float("nan"))


def compare(a: list[bool], b: list[bool]) -> dict[str, float]:
    """Score difference b - a (score = 10 x success) pooled over every evaluated episode, with a 95% interval
    and a two-sided p-value of the two-proportion z-test."""
    n1, n2 = len(a), len(b)
    p1, p2 = float(np.mean(a)), float(np.mean(b))
    se = math.sqrt(p1 * (1 - p1) / n1 + p2 * (1 - p2) / n2) if n1 and n2 else float("nan")
    pooled = (sum(a) + sum(b)) / (n1 + n2)
    se0 = math.sqrt(pooled * (1 - pooled) * (1 / n1 + 1 / n2))
    z = (p2 - p1) / se0 if se0 > 0 else 0.0
    return {
        "diff": 10 * (p2 - p1),
        "ci95": (10 * (p2 - p1 - 1.96 * se), 10 * (p2 - p1 + 1.96 * se)),
        "p_value": math.erfc(abs(z) / math.sqrt(2)),
        "n": (n1, n2),
    }


def write_report(
    cfg: ExperimentConfig,
    out: Path,
    roots: dict[str, Path],
    evals: dict[str, dict[int, dict[int, Any]]],
    timings: dict[str, float],
) -> dict[str, Any]:
    arms: dict[str, Any] = {}
    for arm in cfg.arm_specs:
        runs = evals.get(arm.name, {})
        steps = sorted({s for per_seed in runs.values() for s in per_seed})
        curves = {
            suite: {
                "steps": steps,
                "mean": [_mean_std([runs[sd][s][suite]["score"] for sd in runs if s in runs[sd]])[0] for s in steps],
                "std": [_mean_std([runs[sd][s][suite]["score"] for sd in runs if s in runs[sd]])[1] for s in steps],
            }
            for suite in SUITES
        }
        final = {
            suite: [runs[sd][max(runs[sd])][suite]["score"] for sd in sorted(runs)] for suite in SUITES
        }
        final_episodes = {
            suite: [x for sd in sorted(runs) for x in runs[sd][max(runs[sd])][suite]["successes"]] for suite in SUITES
        }
        demos = dataset_metrics(roots[arm.name])
        arms[arm.name] = {
            "expert": arm.expert,
            "radius": arm.radius,
            "dataset": str(roots[arm.name]),
            "demonstrations": demos["episodes"],
            "demo_success": demos["success"],
            "exploration": demos["summary"],
            "final_step": max(steps) if steps else None,
            "final_scores": final,
            "final": {suite: _mean_std(final[suite]) for suite in SUITES},
            "final_episode_successes": final_episodes,
            "curves": curves,
        }
    comparisons = {}
    if "informed" in arms:
        for name, data in arms.items():
            if name != "informed":
                comparisons[f"{name} - informed"] = compare(
                    arms["informed"]["final_episode_successes"]["unseen_levels"],
                    data["final_episode_successes"]["unseen_levels"],
                )
    results = {
        "preset": cfg.preset,
        "output_dir": str(out),
        "config": {k: v for k, v in vars(cfg).items() if k != "arm_specs"},
        "arms": arms,
        "unseen_comparisons": comparisons,
        "timings_s": timings,
    }
    (out / "results.json").write_text(json.dumps(results, indent=1))
    table = markdown(results)
    (out / "results.md").write_text(table + "\n")
    plot_scores(results, out / "scores.png")
    plot_exploration(results, out / "exploration.png")
    if sum(1 for a in cfg.arm_specs if a.radius is not None) >= 2:
        plot_sweep(results, out / "sweep_radius.png")
    print(table)
    return results


def markdown(results: dict[str, Any]) -> str:
    cfg = results["config"]
    lines = [
        f"## {results['preset']}: {cfg['game']} ({cfg['distribution_mode']}), train levels {cfg['train_levels']}, "
        f"unseen levels {cfg['unseen_levels']}",
        "",
        f"Score = mean episode return (10 x success rate) after {cfg['steps']} training steps, mean ± std over "
        f"{len(cfg['seeds'])} seeds, {cfg['eval_episodes']} episodes per suite and seed.",
        "",
        "| arm | demos | demo steps | coverage | entropy (bits) | train score | unseen score |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name, a in results["arms"].items():
        ex = a["exploration"]
        tr, un = a["final"]["train_levels"], a["final"]["unseen_levels"]
        lines.append(
            f"| {name} | {a['demonstrations']} | {ex['steps'][0]:.1f} ± {ex['steps'][1]:.1f} | "
            f"{ex['coverage'][0]:.3f} | {ex['entropy'][0]:.2f} | {tr[0]:.2f} ± {tr[1]:.2f} | {un[0]:.2f} ± {un[1]:.2f} |"
        )
    for name, c in results["unseen_comparisons"].items():
        lines += [
            "",
            f"Unseen levels, {name}: {c['diff']:+.2f} points (95% CI {c['ci95'][0]:+.2f} to {c['ci95'][1]:+.2f}, "
            f"two-proportion z-test p = {c['p_value']:.3g}, {c['n'][0]} vs {c['n'][1]} episodes).",
        ]
    return "\n".join(lines)


def plot_scores(results: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, suite in zip(axes, SUITES, strict=True):
        for name, a in results["arms"].items():
            c = a["curves"][suite]
            mean, std = np.array(c["mean"]), np.array(c["std"])
            ax.plot(c["steps"], mean, marker="o", label=name)
            ax.fill_between(c["steps"], mean - std, mean + std, alpha=0.2)
        ax.set_title(suite.replace("_", " "))
        ax.set_xlabel("training step")
        ax.set_ylim(0, 10)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("score (10 x success rate)")
    axes[1].legend()
    fig.suptitle(f"{results['preset']}: behavioural cloning of informed vs blindfolded experts")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_exploration(results: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(results["arms"])
    keys = [("steps", "steps per demonstration"), ("coverage", "map coverage"), ("entropy", "visitation entropy (bits)")]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for ax, (key, title) in zip(axes, keys, strict=True):
        mean = [results["arms"][n]["exploration"][key][0] for n in names]
        std = [results["arms"][n]["exploration"][key][1] for n in names]
        ax.bar(names, mean, yerr=std, capsize=4, color=[f"C{i}" for i in range(len(names))])
        ax.set_title(title)
        ax.tick_params(axis="x", rotation=20)
    fig.suptitle("what the demonstrations explored")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_sweep(results: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = sorted((a["radius"], name) for name, a in results["arms"].items() if a["radius"] is not None)
    radii = [r for r, _ in pts]
    arms = [results["arms"][n] for _, n in pts]
    fig, ax1 = plt.subplots(figsize=(7, 4))
    ax1.errorbar(radii, [a["final"]["unseen_levels"][0] for a in arms],
                 yerr=[a["final"]["unseen_levels"][1] for a in arms], marker="o", color="C0", label="unseen score")
    if "informed" in results["arms"]:
        ax1.axhline(results["arms"]["informed"]["final"]["unseen_levels"][0], color="C0", ls="--",
                    label="informed expert's clone")
    ax1.set_xscale("log")
    ax1.set_xlabel("blindfold radius (fraction of the frame width; larger = weaker blindfold)")
    ax1.set_ylabel("cloned policy's unseen score")
    ax2 = ax1.twinx()
    ax2.plot(radii, [a["exploration"]["steps"][0] for a in arms], marker="s", color="C1", label="expert steps")
    ax2.set_ylabel("expert steps per demonstration", color="C1")
    for r, a in zip(radii, arms, strict=True):
        ax2.annotate(f"{a['demo_success']:.0%}", (r, a["exploration"]["steps"][0]), textcoords="offset points",
                     xytext=(0, 6), ha="center", fontsize=8, color="C1")
    ax1.legend(loc="upper left")
    fig.suptitle("blindfold strength (labels: expert success rate)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
