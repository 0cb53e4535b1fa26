"""The experiment's outputs: ``results.json``, a Markdown table like the paper's, and PNG plots."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import draccus
import numpy as np

from lerobot_blindfold.experiments.config import (
    ExperimentConfig,
    dataset_frames,
    encode_config,
    env_from_config,
    samples_per_epoch,
)
from lerobot_blindfold.experiments.presets import PAPER_SCORES, pipeline_check_note
from lerobot_blindfold.experiments.results import (
    ArmResult,
    BaselineResult,
    Comparison,
    Curve,
    Results,
    ScoreKind,
    TrainingCurve,
)
from lerobot_blindfold.metrics import dataset_metrics

def _mean_per_shape(results: list[dict[str, Any]]) -> dict[str, float]:
    shapes = results[0]["per_shape"] if results else {}
    return {shape: float(np.mean([r["per_shape"][shape] for r in results])) for shape in shapes}


def _mean_std(xs: list[float]) -> tuple[float, float]:
    return (float(np.mean(xs)), float(np.std(xs))) if xs else (float("nan"), float("nan"))


def compare(a: list[bool], b: list[bool], scale: float = 10.0) -> Comparison:
    """Score difference b - a (score = scale x success) pooled over every evaluated episode, with a 95% interval
    and a two-sided p-value of the two-proportion z-test."""
    n1, n2 = len(a), len(b)
    p1, p2 = float(np.mean(a)), float(np.mean(b))
    se = math.sqrt(p1 * (1 - p1) / n1 + p2 * (1 - p2) / n2) if n1 and n2 else float("nan")
    pooled = (sum(a) + sum(b)) / (n1 + n2)
    se0 = math.sqrt(pooled * (1 - pooled) * (1 / n1 + 1 / n2))
    z = (p2 - p1) / se0 if se0 > 0 else 0.0
    return Comparison(diff=scale * (p2 - p1), ci95=(scale * (p2 - p1 - 1.96 * se), scale * (p2 - p1 + 1.96 * se)),
                      p_value=math.erfc(abs(z) / math.sqrt(2)), n=(n1, n2))


def select_checkpoint(per_step: dict[int, Any], train_suite: str, kind: ScoreKind) -> int:
    """The step of a run's checkpoint reported as final: its best on the training suite (the paper's early
    stopping on training performance; ties go to the later step). Unseen scores are never read."""
    return max(per_step, key=lambda step: (kind.read(per_step[step][train_suite]), step))


def write_report(
    cfg: ExperimentConfig,
    out: Path,
    roots: dict[str, Path],
    evals: dict[str, dict[int, dict[int, Any]]],
    timings: dict[str, float],
    baselines: dict[str, dict[int, Any]] | None = None,
    steps: dict[str, int] | None = None,
) -> Results:
    """``results.json``, ``results.md`` and the plots of a finished experiment; prints the table."""
    suites, kind = cfg.suites, cfg.facts.score
    train_suite, unseen = suites
    arms = {arm.name: _arm_result(cfg, arm, out, roots[arm.name], evals.get(arm.name, {}), kind, steps)
            for arm in cfg.arm_specs}
    base = {}
    for name, per_seed in (baselines or {}).items():
        seeds = sorted(per_seed)
        scores = {suite: [kind.read(per_seed[sd][suite]) for sd in seeds] for suite in suites}
        base[name] = BaselineResult(
            scores=scores, final={suite: _mean_std(scores[suite]) for suite in suites},
            episode_successes={suite: [x for sd in seeds for x in per_seed[sd][suite]["successes"]]
                               for suite in suites},
        )
    # The best baseline is chosen on the training suite, like everything else; it is untrained, so both suites
    # estimate the same thing.
    best = max(base, key=lambda n: base[n].final[train_suite][0]) if base else None
    comparisons, versus_baseline = {}, {}
    for name, data in arms.items():
        # Every blindfolded arm against BC and, as the paper's Table 8, against BC-ext; BC-ext against BC.
        refs = {"informed": (), "informed-ext": ("informed",)}.get(name, ("informed", "informed-ext"))
        for ref in (r for r in refs if r in arms):
            comparisons[f"{name} - {ref}"] = compare(
                arms[ref].final_episode_successes[unseen], data.final_episode_successes[unseen], kind.per_success)
        if best is not None:
            c = compare(base[best].episode_successes[unseen], data.final_episode_successes[unseen], kind.per_success)
            c.above = bool(c.diff > 0 and c.p_value < 0.05)
            versus_baseline[f"{name} - {best}"] = c
    results = Results(preset=cfg.preset, output_dir=str(out), config=encode_config(cfg), suites=list(suites),
                      score=kind, arms=arms, baselines=base, best_baseline=best, unseen_comparisons=comparisons,
                      unseen_vs_best_baseline=versus_baseline, timings_s=timings)
    (out / "results.json").write_text(json.dumps(results.to_json(), indent=1))
    table = markdown(results)
    (out / "results.md").write_text(table + "\n")
    plot_scores(results, out / "scores.png")
    plot_exploration(results, out / "exploration.png")
    plot_training(results, out / "training.png")
    if sum(1 for a in cfg.arm_specs if a.radius is not None) >= 2:
        plot_sweep(results, out / "sweep_radius.png", "radius")
    if sum(1 for a in cfg.arm_specs if a.noise is not None) >= 2:
        plot_sweep(results, out / "sweep_noise.png", "noise")
    print(table)
    return results


def _arm_result(cfg: ExperimentConfig, arm: Any, out: Path, root: Path, runs: dict[int, dict[int, Any]],
                kind: ScoreKind, steps: dict[str, int] | None) -> ArmResult:
    suites, train_suite = cfg.suites, cfg.suites[0]
    all_steps = sorted({s for per_seed in runs.values() for s in per_seed})
    demos = dataset_metrics(root)
    frames = dataset_frames(root)
    curves = {}
    for suite in suites:  # mean and std over the seeds that saved each step
        stats = [_mean_std([kind.read(runs[sd][s][suite]) for sd in runs if s in runs[sd]]) for s in all_steps]
        curves[suite] = Curve(steps=all_steps, mean=[m for m, _ in stats], std=[sd for _, sd in stats])
    seeds = sorted(runs)
    selected = {sd: select_checkpoint(runs[sd], train_suite, kind) for sd in seeds}
    chosen = {sd: runs[sd][step] for sd, step in selected.items()}
    final = {suite: [kind.read(chosen[sd][suite]) for sd in seeds] for suite in suites}
    last = {suite: [kind.read(runs[sd][max(runs[sd])][suite]) for sd in seeds] for suite in suites}
    return ArmResult(
        expert=arm.expert, radius=arm.radius, noise=arm.noise, dataset=str(root),
        demonstrations=demos["episodes"], demo_success=demos["success"], exploration=demos["summary"],
        distinct_per_level=demos["distinct_per_level"],
        train_steps=(steps or {}).get(arm.name, max(all_steps) if all_steps else None),
        final_step=max(all_steps) if all_steps else None,
        selected_steps=[selected[sd] for sd in seeds],
        final_scores=final,
        final={suite: _mean_std(final[suite]) for suite in suites},
        last={suite: _mean_std(last[suite]) for suite in suites},
        final_episode_successes={suite: [x for sd in seeds for x in chosen[sd][suite]["successes"]]
                                 for suite in suites},
        # Suites of named tasks (peg's shapes) report each task; suites of levels do not.
        final_per_shape={suite: _mean_per_shape([chosen[sd][suite] for sd in seeds]) for suite in suites}
        if "per_shape" in chosen[seeds[0]][train_suite] else {},
        curves=curves,
        training=training_curves(out / "runs" / root.name, seeds),
        frames=frames,
        curve_epochs=[s * cfg.batch_size / samples_per_epoch(root, cfg.policy) for s in all_steps],
        stopped_at=[_stopped_at(out / "runs" / root.name / f"seed{sd}") for sd in seeds],
    )


def _stopped_at(run: Path) -> int | None:
    """The step a plateau stopped a run at (``Experiment.train_until_plateau``), None if it ran to the end."""
    path = run / "early_stop.json"
    return int(json.loads(path.read_text())["step"]) if path.exists() else None


_LOG_LINE = re.compile(r"\bloss:([-\d.e]+).*?\b(accuracy|action_mse):([-\d.e]+)")


def training_curves(runs_dir: Path, seeds: list[int]) -> TrainingCurve:
    """Training loss and accuracy (categorical head; action MSE for the Gaussian one) from lerobot-train's logs,
    mean over seeds, at each logged step (the experiment logs every ``save_freq // 2`` steps)."""
    per_seed = []
    for seed in seeds:
        log = runs_dir / f"seed{seed}.train.log"
        cfg = runs_dir / f"seed{seed}" / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
        if not log.exists() or not cfg.exists():
            continue
        freq = int(json.loads(cfg.read_text())["log_freq"])
        rows = [m.groups() for m in _LOG_LINE.finditer(log.read_text().replace("\r", "\n"))]
        per_seed.append([(freq * (i + 1), float(loss), metric, float(value)) for i, (loss, metric, value) in enumerate(rows)])
    if not per_seed:
        return TrainingCurve()
    n = min(len(r) for r in per_seed)
    return TrainingCurve(
        steps=[per_seed[0][i][0] for i in range(n)],
        loss=[float(np.mean([r[i][1] for r in per_seed])) for i in range(n)],
        metric=per_seed[0][0][2] if n else "accuracy",
        value=[float(np.mean([r[i][3] for r in per_seed])) for i in range(n)],
    )


def plot_training(results: Results, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for i, (name, a) in enumerate(results.arms.items()):
        t = a.training
        if not t.steps:
            continue
        axes[0].plot(t.steps, t.loss, color=f"C{i}", label=name)
        axes[1].plot(t.steps, t.value, color=f"C{i}", label=name)
        axes[1].set_ylabel(t.metric.replace("_", " ") + " (training windows)")
    axes[0].set_ylabel("training loss (NLL)")
    for ax in axes:
        ax.set_xlabel("training step")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8)
    fig.suptitle(f"{results.preset}: lerobot-train's loss and accuracy, mean over seeds")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def markdown(results: Results) -> str:
    cfg, (train, unseen), kind = results.config, results.suites, results.score
    env = env_from_config(cfg)
    facts = env.facts
    title = f"## {results.preset}: {env.suites_text()}"
    what = (f"Score = {facts.score_text} {_training(cfg)}, mean ± std over {len(cfg['seeds'])} seeds, "
            f"{cfg['eval_episodes']} {facts.episodes_text}.{facts.exploration_text}"
            f"{_players(cfg)}")
    note = pipeline_check_note(results.preset)
    if note:  # its zeros and noise would otherwise read as a measurement
        what = f"**{note}** {what}"
    lines = [
        title, "", what, "",
        "| arm | demos | expert success | demo steps | distinct per level | coverage | entropy (bits) | train score "
        "| unseen score |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name, a in results.arms.items():
        ex = a.exploration
        tr, un = a.final[train], a.final[unseen]
        lines.append(
            f"| {name} | {a.demonstrations} | {a.demo_success:.1%} | {ex['steps'][0]:.1f} ± {ex['steps'][1]:.1f} | "
            f"{'' if a.distinct_per_level is None else f'{a.distinct_per_level:.2f}'} | {ex['coverage'][0]:.3f} | {ex['entropy'][0]:.2f} | {tr[0]:.2f} ± {tr[1]:.2f} | {un[0]:.2f} ± {un[1]:.2f} |"
        )
    for name, b in results.baselines.items():
        tr, un = b.final[train], b.final[unseen]
        lines.append(f"| {name} (baseline, untrained) | | | | | | | {tr[0]:.2f} ± {tr[1]:.2f} | {un[0]:.2f} ± {un[1]:.2f} |")
    lines += _per_shape_table(results)
    if results.preset in PAPER_SCORES:
        where, scores = PAPER_SCORES[results.preset]
        lines += ["", f"Beside {where}, on its unseen levels: " + ", ".join(
            f"{arm} {m:.2f} ± {sd:.2f}" for arm, (m, sd) in scores.items()) + "."]
    lines += ["", "Selected checkpoints (best on the training suite, per seed): " + "; ".join(
        f"{name} {a.selected_steps} of {a.train_steps}" for name, a in results.arms.items()) + "."]
    stops = {name: a.stopped_at for name, a in results.arms.items() if any(x is not None for x in a.stopped_at)}
    if stops:
        lines += ["", "Stopped early on a training-suite plateau (step per seed, - ran to the end): " + "; ".join(
            f"{name} [{', '.join('-' if x is None else str(x) for x in at)}]" for name, at in stops.items()) + "."]
    where = unseen.replace("_", " ")
    for name, c in {**results.unseen_comparisons, **results.unseen_vs_best_baseline}.items():
        lines += ["", f"{where.capitalize()}, {name}: {_difference(c, kind)}"]
        if c.above is False:
            clone = name.split(" - ")[0]
            lines[-1] += (f" **The {clone} clone is not above the best baseline ({results.best_baseline}) on "
                          f"{where}.**")
    return "\n".join(lines)


def _players(cfg: dict[str, Any]) -> str:
    """The scripted experts' player where it is not the optimal one (older configs have none: optimal)."""
    player = cfg.get("expert_player", "optimal")
    return "" if player == "optimal" else f" Scripted experts: the {player} players (--expert_player={player})."


def _training(cfg: dict[str, Any]) -> str:
    if cfg.get("epochs") is not None:
        return f"after up to {cfg['epochs']:g} epochs (checkpoint chosen on the training suite)"
    return f"after up to {cfg['steps']} training steps (checkpoint chosen on the training suite)"


def _difference(c: Comparison, kind: ScoreKind) -> str:
    return (f"{c.diff:+.2f} {kind.unit} (95% CI {c.ci95[0]:+.2f} to {c.ci95[1]:+.2f}, two-proportion "
            f"z-test p = {c.p_value:.3g}, {c.n[0]} vs {c.n[1]} episodes).")


def _per_shape_table(results: Results) -> list[str]:
    """Peg: final success per shape and arm (the paper's per-shape bars, Figs. 6 and 8); nothing for the games."""
    train, unseen = results.suites
    first = next(iter(results.arms.values())).final_per_shape
    if not first:
        return []
    columns = [(suite, shape) for suite in (train, unseen) for shape in first.get(suite, {})]
    lines = ["", "Success per shape (%, mean over seeds; * = unseen shape):", "",
             "| arm | " + " | ".join(shape + ("*" if suite == unseen else "") for suite, shape in columns) + " |",
             "| --- |" + " ---: |" * len(columns)]
    for name, a in results.arms.items():
        lines.append(f"| {name} | " + " | ".join(f"{100 * a.final_per_shape[suite][shape]:.0f}"
                                                 for suite, shape in columns) + " |")
    return lines


def plot_scores(results: Results, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kind = results.score
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, suite in zip(axes, results.suites, strict=True):
        by_epoch = results.config.get("epochs") is not None
        x_end = 0.0
        for i, (name, a) in enumerate(results.arms.items()):
            c = a.curves[suite]
            mean, std = np.array(c.mean), np.array(c.std)
            x = a.curve_epochs if by_epoch else c.steps
            x_end = max(x_end, x[-1])
            ax.plot(x, mean, marker="o", label=name, color=f"C{i}")
            ax.fill_between(x, mean - std, mean + std, alpha=0.2, color=f"C{i}")
        for j, (name, b) in enumerate(results.baselines.items()):  # dashes of their own: equal ones both show
            ax.axhline(b.final[suite][0], ls=(j * 4, (4, 4)), lw=1.6, color=f"C{len(results.arms) + j}",
                       label=f"{name} (baseline, untrained): {b.final[suite][0]:.2f}")
        if suite == results.unseen_suite and results.preset in PAPER_SCORES:
            _plot_paper(ax, results, PAPER_SCORES[results.preset][1], x_end * 1.04)
        ax.set_title(suite.replace("_", " "))
        ax.set_xlabel("epoch (passes over the arm's demonstrations)" if by_epoch else "training step")
        ax.set_ylim(0, kind.max)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(kind.label)
    axes[1].legend(fontsize=8)
    seeds = len(results.config.get("seeds", []))
    fig.suptitle(f"{results.preset}: behavioural cloning of informed vs blindfolded experts\n"
                 f"each point a checkpoint: mean over {seeds} seeds, band ± 1 std over seeds; "
                 f"{results.config.get('eval_episodes')} episodes per suite and seed", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _plot_paper(ax: Any, results: Results, scores: dict[str, tuple[float, float]], x: float) -> None:
    """The paper's unseen-level scores as starred error bars at `x` (just right of the last checkpoint), in the
    arms' colours."""
    for i, name in enumerate(results.arms):
        if name in scores:
            m, sd = scores[name]
            ax.errorbar([x], [m], yerr=[sd], marker="*", ms=11, color=f"C{i}", capsize=3, ls="none",
                        label=f"{name}: the paper")


def plot_exploration(results: Results, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(results.arms)
    coverage, entropy = env_from_config(results.config).facts.exploration_labels
    keys = [("steps", "steps per demonstration"), ("coverage", coverage), ("entropy", entropy)]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for ax, (key, title) in zip(axes, keys, strict=True):
        mean = [results.arms[n].exploration[key][0] for n in names]
        std = [results.arms[n].exploration[key][1] for n in names]
        below = [min(m, sd) for m, sd in zip(mean, std, strict=True)]  # no bar reaches below zero
        ax.bar(names, mean, yerr=[below, std], capsize=4, color=[f"C{i}" for i in range(len(names))])
        ax.set_title(title)
        ax.tick_params(axis="x", rotation=20)
    fig.suptitle("what the demonstrations explored: bar = mean over the arm's demonstrations, whisker = ± 1 std "
                 "(cut at 0)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_sweep(results: Results, path: Path, key: str) -> None:
    """Blindfold strength (``key``: "radius" of the local view, or "noise" P) against the clone's unseen score,
    with the expert's steps and success rate."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    unseen, kind = results.unseen_suite, results.score
    pts = sorted((getattr(a, key), name) for name, a in results.arms.items() if getattr(a, key) is not None)
    xs = [x for x, _ in pts]
    arms = [results.arms[n] for _, n in pts]
    fig, ax1 = plt.subplots(figsize=(7, 4))
    ax1.errorbar(xs, [a.final[unseen][0] for a in arms], yerr=[a.final[unseen][1] for a in arms],
                 marker="o", color="C0", label="unseen score")
    if "informed" in results.arms:
        ax1.axhline(results.arms["informed"].final[unseen][0], color="C0", ls="--",
                    label="informed expert's clone")
    if key == "radius":
        ax1.set_xscale("log")
        ax1.set_xlabel("blindfold radius (fraction of the frame width; larger = weaker blindfold)")
    else:
        ax1.set_xlabel("noise blindfold P (per-pixel noise U[0, P] over the hole mask; larger = stronger)")
    ax1.set_ylabel(f"cloned policy's unseen {kind.label}")
    ax2 = ax1.twinx()
    ax2.plot(xs, [a.exploration["steps"][0] for a in arms], marker="s", color="C1", label="expert steps")
    ax2.set_ylabel("expert steps per demonstration", color="C1")
    ax2.margins(y=0.15)  # room for the success labels above the points
    for x, a in zip(xs, arms, strict=True):
        ax2.annotate(f"{a.demo_success:.0%}", (x, a.exploration["steps"][0]), textcoords="offset points",
                     xytext=(0, 6), ha="center", fontsize=8, color="C1")
    ax1.legend(loc="lower left" if key == "radius" else "upper left")
    fig.suptitle("blindfold strength (labels: expert success rate)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
