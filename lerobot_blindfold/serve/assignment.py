"""Who plays which level, in which condition, in which order.

Participants are numbered 0, 1, ... in the order they join. For a game with levels ``l_0 .. l_{L-1}``,
``repeats`` R and conditions ``c_0 .. c_{C-1}``, the study's ``levels`` rule says who demonstrates what, and
either way nobody plays a level masked after having seen its map unmasked:

- ``disjoint`` (the default): demonstration ``r`` of level ``l_i`` in condition ``c_j`` goes to participant
  ``(i + j * R + r) mod P``. A level's C * R demonstrations come from C * R different people (C * R <= P is
  checked by the study), so each person plays a level in one condition only; every person gets ``L * R / P``
  levels per condition (within one).
- ``masked_first``: demonstration ``r`` of level ``l_i`` goes to participant ``(i + r) mod P`` in every
  condition (within-subject, as the paper's: a person plays their levels once in each condition), and every
  masked condition's block comes before any unmasked one.

``order: counterbalanced`` rotates the conditions by the participant's number (under ``masked_first``, within
the masked conditions and within the unmasked ones), so with a masked and an unmasked condition under
``disjoint`` half the people play masked first. Inside a block the levels come in a per-person shuffled order
(seeded: the same person always gets the same plan, which is what makes resuming after a closed tab or a
restarted server exact).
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
    """The conditions in the order participant ``index`` plays them (each game's blocks in this order)."""
    groups = [list(study.conditions)]
    if study.levels == "masked_first":  # no unmasked block before a masked one: it would show the map
        groups = [[c for c in study.conditions if c.masked], [c for c in study.conditions if not c.masked]]
    order = []
    for conds in groups:
        if study.order == "counterbalanced" and conds:
            k = index % len(conds)
            conds = conds[k:] + conds[:k]
        order += conds
    return order


def levels_for(study: StudyConfig, block: GameBlock, index: int, condition: str) -> list[tuple[int, int]]:
    """(level, repeat) pairs of ``block`` that participant ``index`` plays in ``condition``."""
    p, j = study.participants, [c.name for c in study.conditions].index(condition)
    shift = j * block.repeats if study.levels == "disjoint" else 0  # disjoint: the next R people along
    return [(level, r) for i, level in enumerate(block.level_range) for r in range(block.repeats)
            if (i + shift + r) % p == index]


def plan_for(study: StudyConfig, index: int) -> list[PlannedEpisode]:
    """Participant ``index``'s episodes in playing order: game by game, condition blocks in their order."""
    if not 0 <= index < study.participants:
        raise ValueError(f"participant index {index} is outside the study's 0..{study.participants - 1}")
    plan = []
    for block in study.games:
        for cond in condition_order(study, index):
            pairs = levels_for(study, block, index, cond.name)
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
