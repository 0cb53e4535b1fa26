"""Who plays which level, in which condition, in which order.

Participants are numbered 0, 1, ... in the order they join. For a game with levels ``l_0 .. l_{L-1}`` and
``repeats`` R, demonstration ``r`` of level ``l_i`` goes to participant ``(i + r) mod P``: the R demonstrations
of a level come from R different people (R <= P is checked by the study), and every person gets ``L * R / P``
levels (within one when P does not divide L * R). The study is within-subject, as the paper's: a person plays
their levels once in every condition. ``order: counterbalanced`` rotates the conditions by the participant's
number, so with two conditions half the people play the first one first. Inside a block the levels come in a
per-person shuffled order (seeded: the same person always gets the same plan, which is what makes resuming after
a closed tab or a restarted server exact).
"""

from __future__ import annotations

import zlib
from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from lerobot_blindfold.record.sources import EpisodeSpec, episode_seed

from .study import Condition, GameBlock, StudyConfig, dataset_key


@dataclass(frozen=True)
class PlannedEpisode:
    """One demonstration a participant owes: game, condition, level seed and which repeat of that level it is."""

    game: str
    condition: str
    level: int
    repeat: int
    seed: int

    @property
    def spec(self) -> EpisodeSpec:
        return EpisodeSpec(self.level, self.repeat, self.seed)

    @property
    def name(self) -> str:
        """Unique within its dataset: a level's repeat belongs to exactly one person."""
        return self.spec.name

    @property
    def dataset(self) -> str:
        return dataset_key(self.game, self.condition)


def condition_order(study: StudyConfig, index: int) -> list[Condition]:
    conds = list(study.conditions)
    if study.order == "counterbalanced":
        k = index % len(conds)
        conds = conds[k:] + conds[:k]
    return conds


def levels_for(study: StudyConfig, block: GameBlock, index: int) -> list[tuple[int, int]]:
    """(level, repeat) pairs of ``block`` that participant ``index`` plays (in each condition)."""
    p = study.participants
    return [(level, r) for i, level in enumerate(block.level_range) for r in range(block.repeats) if (i + r) % p == index]


def plan_for(study: StudyConfig, index: int) -> list[PlannedEpisode]:
    """Participant ``index``'s episodes in playing order: game by game, condition blocks in their order."""
    if not 0 <= index < study.participants:
        raise ValueError(f"participant index {index} is outside the study's 0..{study.participants - 1}")
    plan = []
    for block in study.games:
        pairs = levels_for(study, block, index)
        for cond in condition_order(study, index):
            rng = np.random.default_rng([study.seed, index, zlib.crc32(f"{block.game}/{cond.name}".encode())])
            for j in rng.permutation(len(pairs)):
                level, r = pairs[int(j)]
                plan.append(PlannedEpisode(block.game, cond.name, level, r, episode_seed(study.seed, level, r)))
    return plan


def who_plays(study: StudyConfig) -> dict[tuple[str, int], list[int]]:
    """(dataset, level) -> the participants who demonstrate it (for checks and the organiser)."""
    out: dict[tuple[str, int], list[int]] = defaultdict(list)
    for index in range(study.participants):
        for ep in plan_for(study, index):
            out[(ep.dataset, ep.level)].append(index)
    return dict(out)
