"""The experiment's results as small typed records; ``results.json`` is ``Results.to_json()``.

Scores are per suite (``train_levels``/``unseen_levels``, or ``train_shapes``/``unseen_shapes`` for peg), so the
per-suite fields are ``{suite: value}`` maps; ``(mean, std)`` pairs are over training seeds.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any

from lerobot_blindfold.envs.facts import ScoreKind

__all__ = ["ArmResult", "BaselineResult", "Comparison", "Curve", "MeanStd", "Results", "ScoreKind", "TrainingCurve"]

MeanStd = tuple[float, float]  # a score's (mean, std) over seeds; ScoreKind (what a score is) is a game fact


@dataclass
class Curve:
    """Score against training step, mean and std over seeds."""

    steps: list[int]
    mean: list[float]
    std: list[float]


@dataclass
class TrainingCurve:
    """lerobot-train's logged loss and accuracy (or action MSE), mean over seeds."""

    steps: list[int] = field(default_factory=list)
    loss: list[float] = field(default_factory=list)
    metric: str = "accuracy"
    value: list[float] = field(default_factory=list)


@dataclass
class Comparison:
    """Unseen score difference b - a pooled over every episode: 95% CI and the two-proportion z-test's p."""

    diff: float
    ci95: tuple[float, float]
    p_value: float
    n: tuple[int, int]
    above: bool | None = None  # against the best baseline: significantly above it (p < 0.05)?

    def short(self, unit: str) -> str:
        """One table cell: ``+1.94 points (CI +0.95..+2.94, p 0.00018)``, with the verdict against a baseline."""
        verdict = "" if self.above is None else " (above)" if self.above else " (**not above**)"
        return f"{self.diff:+.2f} {unit} (CI {self.ci95[0]:+.2f}..{self.ci95[1]:+.2f}, p {self.p_value:.2g}){verdict}"


@dataclass
class ArmResult:
    """One arm: its demonstrations and its clones over seeds, at the checkpoints chosen on the training suite."""

    expert: str
    radius: float | None
    noise: int | None
    dataset: str
    demonstrations: int
    demo_success: float
    exploration: dict[str, MeanStd]  # steps, coverage, entropy of the demonstrations
    train_steps: int | None
    final_step: int | None
    selected_steps: list[int]  # per seed: the checkpoint reported (best on the training suite)
    final_scores: dict[str, list[float]]  # per suite: each seed's score at its selected checkpoint
    final: dict[str, MeanStd]
    last: dict[str, MeanStd]  # at the last checkpoint, for comparison
    final_episode_successes: dict[str, list[bool]]
    final_per_shape: dict[str, dict[str, float]]  # peg only
    curves: dict[str, Curve]
    training: TrainingCurve
    frames: int
    curve_epochs: list[float]
    stopped_at: list[int | None] = field(default_factory=list)  # per seed: the step a plateau stopped it at
    distinct_per_level: float | None = None  # distinct demonstrations per level (None: results before it was kept)


@dataclass
class BaselineResult:
    """An untrained arm (random actions) on the clones' suites, levels and episodes, one stream per seed."""

    scores: dict[str, list[float]]
    final: dict[str, MeanStd]
    episode_successes: dict[str, list[bool]]


@dataclass
class Results:
    preset: str
    output_dir: str
    config: dict[str, Any]  # the experiment's config, draccus-encoded
    suites: list[str]  # (training suite, unseen suite)
    score: ScoreKind
    arms: dict[str, ArmResult]
    baselines: dict[str, BaselineResult]
    best_baseline: str | None  # chosen on the training suite
    unseen_comparisons: dict[str, Comparison]  # "<arm> - informed"
    unseen_vs_best_baseline: dict[str, Comparison]  # "<arm> - <best baseline>"
    timings_s: dict[str, float]
    provenance: dict[str, Any] = field(default_factory=dict)
    """The run's commit, machine, device, command and wall (``results_page.provenance``); {}: not recorded."""

    @property
    def train_suite(self) -> str:
        return self.suites[0]

    @property
    def unseen_suite(self) -> str:
        return self.suites[1]

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        for group in ("unseen_comparisons", "unseen_vs_best_baseline"):
            for c in out[group].values():
                if c["above"] is None:
                    del c["above"]
        for arm in out["arms"].values():
            if not arm["training"]["steps"]:
                arm["training"] = {}
        if not out["provenance"]:  # written with the report, added once the run's wall is known
            del out["provenance"]
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Results:
        """Read back ``results.json``."""
        def arm(a: dict[str, Any]) -> ArmResult:
            a = {**a, "curves": {s: Curve(**c) for s, c in a["curves"].items()},
                 "training": TrainingCurve(**(a.get("training") or {}))}
            return ArmResult(**{f.name: a[f.name] for f in fields(ArmResult) if f.name in a})

        return cls(
            preset=data["preset"], output_dir=data["output_dir"], config=data["config"], suites=list(data["suites"]),
            score=ScoreKind(**data["score"]), arms={n: arm(a) for n, a in data["arms"].items()},
            baselines={n: BaselineResult(**b) for n, b in data.get("baselines", {}).items()},
            best_baseline=data.get("best_baseline"),
            unseen_comparisons={n: Comparison(**c) for n, c in data["unseen_comparisons"].items()},
            unseen_vs_best_baseline={n: Comparison(**c) for n, c in data.get("unseen_vs_best_baseline", {}).items()},
            timings_s=data.get("timings_s", {}), provenance=data.get("provenance", {}),
        )
