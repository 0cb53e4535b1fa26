"""What the experiment, its report and the recorder need to know about a game, in one record per env config.

Every env config the experiment can run declares ``facts: ClassVar[GameFacts]`` (``procgen_configs.py``,
``peg_config.py``); the layers above read these instead of naming games. A new game states its facts in its own
env config, beside its suites and its recorder source, and nothing above it changes.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class ScoreKind:
    """What a suite's score is: Procgen's mean return for the games (10 per success), success in % for peg."""

    key: str  # the evaluation's field the score is read from ("score" or "success")
    factor: float  # score = factor x that field
    per_success: float  # what one success is worth
    max: float
    label: str
    unit: str

    def read(self, suite_result: dict[str, Any]) -> float:
        """The score of one suite's evaluation."""
        return self.factor * float(suite_result[self.key])


RETURN_SCORE = ScoreKind("score", 1.0, 10.0, 10.0, "score (10 x success rate)", "points")
"""The mean episode return of a game whose success pays 10 (Procgen's maze and heist)."""
SUCCESS_SCORE = ScoreKind("success", 100.0, 100.0, 100.0, "success rate (%)", "percentage points")
"""The success rate in percent (peg insertion)."""


@dataclass(frozen=True)
class GameFacts:
    """One game as the experiment, its report and the recorder see it."""

    name: str
    """The game's name, what experts and blindfolds are built for (``ExpertConfig.build(name)``)."""
    task: str
    """The task text of every recorded frame (LeRobot's ``task``)."""
    suites: tuple[str, str]
    """The names of ``create_envs``' suites: (training, unseen)."""
    score: ScoreKind
    """How a suite's evaluation becomes its score."""
    blindfold: Any
    """The ``BlindfoldConfig`` the blindfolded expert sees unless an arm says otherwise, with the game's own
    settings (a local view's radius): a ``--blindfold`` of its type that leaves one unset takes it from here
    (``envs.configs.game_blindfold``)."""
    experts: Mapping[str, str] = field(default_factory=dict)
    """The game's scripted experts, ``--expert.type`` -> ``"module:Class"`` (``{"informed": ..., "blindfolded":
    ...}``), imported only when one is built; the class is called with those of the env's ``gym_kwargs`` its
    constructor takes."""
    people_steps: Mapping[str, float] = field(default_factory=dict)
    """The paper's people's mean steps per demonstration in this game, per scripted expert (``{"informed": ...,
    "blindfolded": ...}``), which the human-like experts are calibrated to; empty where the paper gives none
    (``record/calibration.py`` says what those are calibrated to instead)."""
    baselines: tuple[str, ...] = ("random", "random-moves")
    """The untrained baselines that fit the game; the experiment evaluates all of them by default."""
    moves: tuple[int, ...] | None = None
    """The expert's moves in the env's full action indices (the ``random-moves`` baseline draws from them)."""
    pretrain_frames: str | None = None
    """``"module:function"`` giving exploration frames of the training suite with simulator-privileged labels, for
    the experiment's encoder pretraining (``experiments.pretrain``): ``fn(env_cfg, episodes_per_task,
    episode_steps, seed)`` -> the arrays ``peg.exploration.explore`` returns; None: the game has none."""
    exploration: str = "lerobot_blindfold.metrics:replay_rows"
    """``"module:function"`` giving a dataset's per-episode exploration rows (``metrics.dataset_metrics``)."""
    exploration_labels: tuple[str, str] = ("map coverage", "visitation entropy (bits)")
    """What the report's coverage and entropy plots show."""
    score_text: str = "mean episode return (10 x success rate)"
    """The score as the report's text names it."""
    episodes_text: str = "episodes per suite and seed"
    """What the report's ``eval_episodes`` counts."""
    exploration_text: str = ""
    """A sentence the report adds on what coverage and entropy mean, if the labels do not say it."""
