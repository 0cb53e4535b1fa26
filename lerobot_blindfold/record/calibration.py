"""How the human-like experts' rationality (``--expert.player=humanlike``, their ``HUMANLIKE_BETA``) is calibrated:
the steps per demonstration each should take on the training levels, and what a set of demonstrations shows
(steps, success, distinct trajectories per level), played exactly as the recorder would, writing nothing.

Targets. Maze: the paper's people (its appendix, the env config's ``facts.people_steps``): 28.6 +- 1.2 steps
sighted, 51.6 +- 1.8 blindfolded. Heist: the paper gives no figure, so the human-like heist players are as much slower than the optimal ones as the paper's
maze people were than ours (sighted x 28.6 / 14.0, blindfolded x 51.6 / 43.1): the step overhead is what the
paper measured of its people, and a rationality (beta) counted in grid cells does not carry over between games
whose steps are whole cells (maze) and fractions of one (heist's inertia).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from lerobot_blindfold.blindfolds.config import BlindfoldConfig, NoBlindfoldConfig
from lerobot_blindfold.envs.facts import GameFacts
from lerobot_blindfold.experts.config import ExpertConfig

from .config import RecordConfig, RecordDatasetConfig

OPTIMAL_MAZE_STEPS = {"informed": 14.0, "blindfolded": 43.1}
"""Our optimal maze experts' mean steps on levels 0:100, 4 demonstrations each, seed 0 (tests check them)."""
PEOPLE_OVERHEAD = {"informed": 28.6 / OPTIMAL_MAZE_STEPS["informed"],
                   "blindfolded": 51.6 / OPTIMAL_MAZE_STEPS["blindfolded"]}
"""The paper's maze people's steps over our optimal maze experts': what a game whose people the paper did not
count is calibrated to (x its optimal experts' steps)."""


@dataclass
class PlayStats:
    """What a set of demonstrations shows."""

    steps: list[int]
    success: list[bool]
    trajectories: dict[Any, set[bytes]]  # level -> its distinct action sequences

    @property
    def mean_steps(self) -> float:
        return float(np.mean(self.steps))

    @property
    def std_steps(self) -> float:
        return float(np.std(self.steps))

    @property
    def success_rate(self) -> float:
        return float(np.mean(self.success))

    @property
    def distinct_per_level(self) -> float:
        return float(np.mean([len(t) for t in self.trajectories.values()]))

    @property
    def varied_levels(self) -> int:
        """Levels with more than one distinct trajectory."""
        return sum(len(t) > 1 for t in self.trajectories.values())


def recording(env: Any, expert: ExpertConfig, blindfold: BlindfoldConfig | None = None,
              episodes_per_level: int = 4, seed: int = 0, root: str = "unused") -> RecordConfig:
    """The recorder config of one expert: by default the informed one sees everything, any other expert the game's
    own blindfold (an experiment's arms)."""
    if blindfold is None:
        blindfold = NoBlindfoldConfig() if expert.type == "informed" else replace(env.facts.blindfold)
    return RecordConfig(env=env, expert=expert, blindfold=blindfold,
                        dataset=RecordDatasetConfig(root=root, episodes_per_level=episodes_per_level),
                        seed=seed, progress=False)


def play(cfg: RecordConfig, specs: Iterable | None = None) -> PlayStats:
    """Play ``cfg``'s plan (or ``specs`` of it) as the recorder would, keeping only the statistics."""
    from .recorder import Recorder  # the recorder imports LeRobot's CLI parser: only when played

    stats = PlayStats([], [], {})
    for spec, arrays, info in Recorder(cfg).demonstrations(specs):
        stats.steps.append(info["length"])
        stats.success.append(bool(info["success"]))
        stats.trajectories.setdefault(spec.task, set()).add(arrays["action"].tobytes())
    return stats


def target_steps(facts: GameFacts, kind: str, optimal_steps: float | None = None) -> float:
    """The steps per demonstration the human-like ``kind`` expert of the game of ``facts`` is calibrated to: its
    people's (``facts.people_steps``), or where the paper counted none the optimal expert's mean steps on the same
    levels (``optimal_steps``) x ``PEOPLE_OVERHEAD`` (see the module docstring)."""
    if kind in facts.people_steps:
        return float(facts.people_steps[kind])
    if optimal_steps is None:
        raise ValueError(f"the paper counted no {facts.name} steps: its {kind} target is the optimal {kind} "
                         "expert's steps x the maze people's overhead; pass optimal_steps")
    return optimal_steps * PEOPLE_OVERHEAD[kind]
