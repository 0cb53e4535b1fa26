"""The experiment's outputs: ``results.json``, a Markdown table like the paper's, and PNG plots."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from lerobot_blindfold.experiments.config import ExperimentConfig
from lerobot_blindfold.metrics import dataset_metrics

def score_kind(game: str) -> dict[str, Any]:
    """What a suite's score is: Procgen's mean return for the games (10 per success), success in % for peg.
    ``key`` and ``factor`` read it off an evaluation; ``per_success`` is what one success is worth."""
    if game == "peg":
        return {"key": "success", "factor": 100.0, "per_success": 100.0, "max": 100.0,
                "label": "success rate (%)", "unit": "percentage points"}
    return {"key": "score", "factor": 1.0, "per_success": 10.0, "max": 10.0,
            "label": "score (10 x success rate)", "unit": "points"}


def _score(suite_result: dict[str, Any], kind: dict[str, Any]) -> float:
    return kind["factor"] * float(suite_result[kind["key"]])


def _mean_per_shape(results: list[dict[str, Any]]) -> dict[str, float]:
    shapes = results[0]["per_shape"] if results else {}
    return {shape: float(np.mean([r["per_shape"][shape] for r in results])) for shape in shapes}


def _mean_std(xs: list[float]) -> tuple[float, float]:
    return (float(np.mean(xs)), float(np.std(xs))) if xs else (float("nan"), float("nan"))


def compare(a: list[bool], b: list[bool], scale: float = 10.0) -> dict[str, float]:
    """Score difference b - a (score = scale x success) pooled over every evaluated episode, with a 95% interval
    and a two-sided p-value of the two-proportion z-test."""
    n1, n2 = len(a), len(b)
    p1, p2 = float(np.mean(a)), float(np.mean(b))
    se = math.sqrt(p1 * (1 - p1) / n1 + p2 * (1 - p2) / n2) if n1 and n2 else float("nan")
    pooled = (sum(a) + sum(b)) / (n1 + n2)
    se0 = math.sqrt(pooled * (1 - pooled) * (1 / n1 + 1 / n2))
    z = (p2 - p1) / se0 if se0 > 0 else 0.0
    return {
        "diff": scale * (p2 - p1),
        "ci95": (scale * (p2 - p1 - 1.96 * se), scale * (p2 - p1 + 1.96 * se)),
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
    suites, kind = cfg.suites, score_kind(cfg.game)
    arms: dict[str, Any] = {}
    for arm in cfg.arm_specs:
        runs = evals.get(arm.name, {})
        steps = sorted({s for per_seed in runs.values() for s in per_seed})
        curves = {
            suite: {
                "steps": steps,
                "mean": [_mean_std([_score(runs[sd][s][suite], kind) for sd in runs if s in runs[sd]])[0]
                         for s in steps],
                "std": [_mean_std([_score(runs[sd][s][suite], kind) for sd in runs if s in runs[sd]])[1]
                        for s in steps],
            }
            for suite in suites
        }
        final = {
            suite: [_score(runs[sd][max(runs[sd])][suite], kind) for sd in sorted(runs)] for suite in suites
        }
        final_episodes = {
            suite: [x for sd in sorted(runs) for x in runs[sd][max(runs[sd])][suite]["successes"]] for suite in suites
        }
        per_shape = {  # peg: final success per shape, mean over seeds
            suite: _mean_per_shape([runs[sd][max(runs[sd])][suite] for sd in sorted(runs)]) for suite in suites
        } if cfg.game == "peg" else {}
        demos = dataset_metrics(roots[arm.name])
        arms[arm.name] = {
            "expert": arm.expert,
            "radius": arm.radius,
            "noise": arm.noise,
            "dataset": str(roots[arm.name]),
            "demonstrations": demos["episodes"],
            "demo_success": demos["success"],
            "exploration": demos["summary"],
            "final_step": max(steps) if steps else None,
            "final_scores": final,
            "final": {suite: _mean_std(final[suite]) for suite in suites},
            "final_episode_successes": final_episodes,
            "final_per_shape": per_shape,
            "curves": curves,
        }
    comparisons = {}
    if "informed" in arms:
        for name, data in arms.items():
            if name != "informed":
                comparisons[f"{name} - informed"] = compare(
                    arms["informed"]["final_episode_successes"][suites[1]],
                    data["final_episode_successes"][suites[1]], kind["per_success"],
                )
    results = {
        "preset": cfg.preset,
        "output_dir": str(out),
        "config": {k: v for k, v in vars(cfg).items() if k != "arm_specs"},
        "suites": list(suites),
        "score": kind,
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
        plot_sweep(results, out / "sweep_radius.png", "radius")
    if sum(1 for a in cfg.arm_specs if a.noise is not None) >= 2:
        plot_sweep(results, out / "sweep_noise.png", "noise")
    print(table)
    return results


def markdown(results: dict[str, Any]) -> str:
    cfg, (train, unseen), kind = results["config"], results["suites"], results["score"]
    if cfg["game"] == "peg":
        from lerobot_blindfold.envs.peg_config import BlindfoldPegEnv

        env = BlindfoldPegEnv(train_shapes=cfg["train_shapes"], unseen_shapes=cfg["unseen_shapes"])
        title = (f"## {results['preset']}: peg insertion, train shapes {', '.join(env.train_shape_list)}; "
                 f"unseen shapes {', '.join(env.unseen_shape_list)}")
        what = (f"Score = insertion success rate (%) after {cfg['steps']} training steps, mean ± std over "
                f"{len(cfg['seeds'])} seeds, {cfg['eval_episodes']} attempts per shape and seed. Coverage = yaw "
                f"travelled / 2 pi; entropy of the yaw histogram (20 bins).")
    else:
        title = (f"## {results['preset']}: {cfg['game']} ({cfg['distribution_mode']}), train levels "
                 f"{cfg['train_levels']}, unseen levels {cfg['unseen_levels']}")
        what = (f"Score = mean episode return (10 x success rate) after {cfg['steps']} training steps, mean ± std "
                f"over {len(cfg['seeds'])} seeds, {cfg['eval_episodes']} episodes per suite and seed.")
    lines = [
        title, "", what, "",
        "| arm | demos | expert success | demo steps | coverage | entropy (bits) | train score | unseen score |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name, a in results["arms"].items():
        ex = a["exploration"]
        tr, un = a["final"][train], a["final"][unseen]
        lines.append(
            f"| {name} | {a['demonstrations']} | {a['demo_success']:.1%} | {ex['steps'][0]:.1f} ± {ex['steps'][1]:.1f} | "
            f"{ex['coverage'][0]:.3f} | {ex['entropy'][0]:.2f} | {tr[0]:.2f} ± {tr[1]:.2f} | {un[0]:.2f} ± {un[1]:.2f} |"
        )
    lines += _per_shape_table(results)
    where = unseen.replace("_", " ")
    for name, c in results["unseen_comparisons"].items():
        lines += [
            "",
            f"{where.capitalize()}, {name}: {c['diff']:+.2f} {kind['unit']} (95% CI {c['ci95'][0]:+.2f} to "
            f"{c['ci95'][1]:+.2f}, two-proportion z-test p = {c['p_value']:.3g}, {c['n'][0]} vs {c['n'][1]} episodes).",
        ]
    return "\n".join(lines)


def _per_shape_table(results: dict[str, Any]) -> list[str]:
    """Peg: final success per shape and arm (the paper's per-shape bars, Figs. 6 and 8); nothing for the games."""
    train, unseen = results["suites"]
    first = next(iter(results["arms"].values()))["final_per_shape"]
    if not first:
        return []
    columns = [(suite, shape) for suite in (train, unseen) for shape in first.get(suite, {})]
    lines = ["", "Success per shape (%, mean over seeds; * = unseen shape):", "",
             "| arm | " + " | ".join(shape + ("*" if suite == unseen else "") for suite, shape in columns) + " |",
             "| --- |" + " ---: |" * len(columns)]
    for name, a in results["arms"].items():
        lines.append(f"| {name} | " + " | ".join(f"{100 * a['final_per_shape'][suite][shape]:.0f}"
                                                 for suite, shape in columns) + " |")
    return lines


def plot_scores(results: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kind = results["score"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, suite in zip(axes, results["suites"], strict=True):
        for name, a in results["arms"].items():
            c = a["curves"][suite]
            mean, std = np.array(c["mean"]), np.array(c["std"])
            ax.plot(c["steps"], mean, marker="o", label=name)
            ax.fill_between(c["steps"], mean - std, mean + std, alpha=0.2)
        ax.set_title(suite.replace("_", " "))
        ax.set_xlabel("training step")
        ax.set_ylim(0, kind["max"])
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(kind["label"])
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
    peg = results["config"]["game"] == "peg"
    keys = [("steps", "steps per demonstration"),
            ("coverage", "yaw travelled / 2 pi" if peg else "map coverage"),
            ("entropy", "yaw-histogram entropy (bits)" if peg else "visitation entropy (bits)")]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for ax, (key, title) in zip(axes, keys, strict=True):
        mean = [results["arms"][n]["exploration"][key][0] for n in names]
        std = [results["arms"][n]["exploration"][key][1] for n in names]
        below = [min(m, sd) for m, sd in zip(mean, std, strict=True)]  # no bar reaches below zero
        ax.bar(names, mean, yerr=[below, std], capsize=4, color=[f"C{i}" for i in range(len(names))])
        ax.set_title(title)
        ax.tick_params(axis="x", rotation=20)
    fig.suptitle("what the demonstrations explored")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_sweep(results: dict[str, Any], path: Path, key: str) -> None:
    """Blindfold strength (``key``: "radius" of the local view, or "noise" P) against the clone's unseen score,
    with the expert's steps and success rate."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    unseen, kind = results["suites"][1], results["score"]
    pts = sorted((a[key], name) for name, a in results["arms"].items() if a[key] is not None)
    xs = [x for x, _ in pts]
    arms = [results["arms"][n] for _, n in pts]
    fig, ax1 = plt.subplots(figsize=(7, 4))
    ax1.errorbar(xs, [a["final"][unseen][0] for a in arms], yerr=[a["final"][unseen][1] for a in arms],
                 marker="o", color="C0", label="unseen score")
    if "informed" in results["arms"]:
        ax1.axhline(results["arms"]["informed"]["final"][unseen][0], color="C0", ls="--",
                    label="informed expert's clone")
    if key == "radius":
        ax1.set_xscale("log")
        ax1.set_xlabel("blindfold radius (fraction of the frame width; larger = weaker blindfold)")
    else:
        ax1.set_xlabel("noise blindfold P (per-pixel noise U[0, P] over the hole mask; larger = stronger)")
    ax1.set_ylabel(f"cloned policy's unseen {kind['label']}")
    ax2 = ax1.twinx()
    ax2.plot(xs, [a["exploration"]["steps"][0] for a in arms], marker="s", color="C1", label="expert steps")
    ax2.set_ylabel("expert steps per demonstration", color="C1")
    ax2.margins(y=0.15)  # room for the success labels above the points
    for x, a in zip(xs, arms, strict=True):
        ax2.annotate(f"{a['demo_success']:.0%}", (x, a["exploration"]["steps"][0]), textcoords="offset points",
                     xytext=(0, 6), ha="center", fontsize=8, color="C1")
    ax1.legend(loc="lower left" if key == "radius" else "upper left")
    fig.suptitle("blindfold strength (labels: expert success rate)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
