"""How the finding grows with data: the kept maze runs on the same 100 training levels, by demonstrations per level.

Every summary in ``docs/results/`` of a maze experiment with ``informed`` and ``blindfolded`` arms on
``train_levels=0:100`` is a row, grouped by its experts' player (optimal, human-like): its blindfolded -
informed and blindfolded - best-baseline differences on unseen levels (with their CIs and p), and whether the
blindfolded clone's unseen score rose over its checkpoints. ``lerobot-blindfold-results render`` fills the
``<!-- results:scaling -->`` blocks with the table and draws ``docs/results/scaling.png`` from the same rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

SCALING_BLOCK = "scaling"
FIGURE = Path("docs/results/scaling.png")


@dataclass
class Row:
    name: str
    player: str
    per_level: int
    seeds: int
    versus_informed: Any  # Comparison: blindfolded - informed, unseen levels
    versus_baseline: Any  # Comparison: blindfolded - the best baseline, unseen levels
    baseline: str
    blindfolded_unseen: tuple[list[float], list[float]]  # (epochs, mean unseen score per checkpoint)


def scaling_rows(summaries: dict[str, dict[str, Any]]) -> list[Row]:
    """The rows, by player then demonstrations per level (then name)."""
    from lerobot_blindfold.experiments.results import Results

    rows = []
    for name, summary in summaries.items():
        r = Results.from_json(summary["results"])
        cfg = r.config
        env = cfg.get("env", {})
        if env.get("type") != "blindfold_maze" or env.get("train_levels") != "0:100":
            continue
        if not {"informed", "blindfolded"} <= r.arms.keys() or not r.best_baseline:
            continue
        blind = r.arms["blindfolded"]
        rows.append(Row(name, cfg.get("expert_player", "optimal"), int(cfg["episodes_per_level"]), len(cfg["seeds"]),
                        r.unseen_comparisons["blindfolded - informed"],
                        r.unseen_vs_best_baseline[f"blindfolded - {r.best_baseline}"], r.best_baseline,
                        (blind.curve_epochs, blind.curves[r.unseen_suite].mean)))
    return sorted(rows, key=lambda row: (row.player != "optimal", row.player, row.per_level, row.name))


def _rose(scores: list[float]) -> str:
    """The unseen scores over checkpoints, and whether the last is above the first."""
    trend = "rose" if scores[-1] > scores[0] else "fell" if scores[-1] < scores[0] else "flat"
    return f"{' -> '.join(f'{s:.2f}' for s in scores)} ({trend})"


def render_scaling_block(summaries: dict[str, dict[str, Any]]) -> str:
    rows = scaling_rows(summaries)
    lines = ["| experts | per level | seeds | blindfolded - informed, unseen | blindfolded - best baseline, unseen | "
             "blindfolded unseen over checkpoints | run |", "| --- | ---: | ---: | --- | --- | --- | --- |"]
    for row in rows:
        lines.append(f"| {row.player} | {row.per_level} | {row.seeds} | {row.versus_informed.short('points')} | "
                     f"{row.baseline}: {row.versus_baseline.short('points')} | "
                     f"{_rose(row.blindfolded_unseen[1])} | [{row.name}](docs/results/{row.name}.json) |")
    lines += ["", "Maze, 100 training levels, unseen levels 1000 on; written by `lerobot-blindfold-results render` from "
              "the kept summaries ([figure](docs/results/scaling.png))."]
    return "\n".join(lines) + "\n"


def draw_scaling(summaries: dict[str, dict[str, Any]], path: Path) -> Path | None:
    """The figure: each difference against demonstrations per level (95% CI bars), one line per player; and the
    blindfolded clone's unseen score per epoch, one line per row. None when there are no rows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = scaling_rows(summaries)
    if not rows:
        return None
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    players = sorted({r.player for r in rows}, key=lambda p: (p != "optimal", p))
    for ax, what, title in ((axes[0], "versus_informed", "blindfolded - informed"),
                            (axes[1], "versus_baseline", "blindfolded - best baseline")):
        for k, player in enumerate(players):
            mine = [r for r in rows if r.player == player]
            x = [r.per_level * (1 + 0.03 * k) for r in mine]  # side by side where sizes coincide
            c = [getattr(r, what) for r in mine]
            ax.errorbar(x, [v.diff for v in c], yerr=[[v.diff - v.ci95[0] for v in c], [v.ci95[1] - v.diff for v in c]],
                        marker="o", capsize=4, label=f"{player} experts")
        ax.axhline(0, color="grey", lw=1)
        ax.set(xscale="log", xlabel="demonstrations per level", ylabel="difference on unseen levels (points)",
               title=title)
        ax.minorticks_off()
        ax.set_xticks(sorted({r.per_level for r in rows}), [str(n) for n in sorted({r.per_level for r in rows})])
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    for r in rows:
        epochs, scores = r.blindfolded_unseen
        axes[2].plot(epochs, scores, marker="o", label=f"{r.player}, {r.per_level} per level")
    axes[2].set(xlabel="epoch", ylabel="score on unseen levels", title="the blindfolded clone over its checkpoints")
    axes[2].legend(fontsize=8)
    axes[2].grid(alpha=0.3)
    fig.suptitle("How the finding grows with data (maze, 100 training levels; bars: 95% CI)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)
    return path
