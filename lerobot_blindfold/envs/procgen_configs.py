"""LeRobot env configs ``blindfold_maze`` and ``blindfold_heist`` (``--env.type=...``).

``create_envs`` returns two suites, ``train_levels`` and ``unseen_levels``, each one batched vector env whose
episode ``k`` under ``lerobot-eval --seed=S`` plays level ``lo + (S + k) % (hi - lo)`` of its range: the same
seed gives the same levels, and the two ranges are checked to be disjoint.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import gymnasium as gym
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_IMAGE

from lerobot_blindfold import lerobot_patches
from lerobot_blindfold.blindfolds.config import LocalViewConfig
from lerobot_blindfold.levels import LevelRange, check_disjoint
from lerobot_blindfold.procgen.core import DISTRIBUTION_MODES
from lerobot_blindfold.procgen.gym_env import (
    ACTION_SETS,
    REDUCED_ACTIONS,
    HeistEnv,
    HeistVectorEnv,
    MazeEnv,
    MazeVectorEnv,
    ProcgenEnv,
    ProcgenVectorEnv,
)

from .facts import RETURN_SCORE, GameFacts

lerobot_patches.apply()  # keeps "--env.train_levels=10:20" a string on every CLI (see lerobot_patches)


def _features() -> dict[str, PolicyFeature]:
    return {
        "pixels": PolicyFeature(type=FeatureType.VISUAL, shape=(64, 64, 3)),
        ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(1,)),
    }


def _features_map() -> dict[str, str]:
    return {"pixels": OBS_IMAGE, ACTION: ACTION}


SUITES = ("train_levels", "unseen_levels")


@dataclass
class _ProcgenEnvConfig(EnvConfig):
    """Shared fields of the Procgen game configs."""

    recorder_source: ClassVar[str] = "lerobot_blindfold.record.procgen_source:ProcgenSource"  # what records it

    fps: int = 15
    distribution_mode: str = "easy"
    """Procgen difficulty: "easy" (the paper's) or "hard"."""
    train_levels: str = "0:200"
    """Level seeds of the `train_levels` suite, 'lo:hi' (hi exclusive). The paper trains on 0:200."""
    unseen_levels: str = "250:max"
    """Level seeds of the `unseen_levels` suite, 'lo:hi' or 'lo:max' (up to 2^31-1); must not overlap training."""
    use_backgrounds: bool = True
    """Draw Procgen's background images (as the paper did)."""
    use_monochrome_assets: bool = False
    """Flat-colour sprites instead of Procgen's images."""
    action_set: str = "procgen"
    """"procgen": Discrete(15) with Procgen's indices; "reduced": the paper's 4 (maze) / 8 (heist) moves."""
    render_size: int = 96
    """Side (px) of the views lerobot-eval renders into its videos (the observation is 64 px; Procgen's human view
    is 512). lerobot-eval holds every video frame of its first batch in memory, twice: 10 videos of 500 steps are
    7.9 GB at 512 px, 0.28 GB at 96 px."""
    features: dict[str, PolicyFeature] = field(default_factory=_features)
    features_map: dict[str, str] = field(default_factory=_features_map)

    vector_cls = ProcgenVectorEnv  # overridden per game
    env_cls: ClassVar[type[ProcgenEnv]] = ProcgenEnv  # one env, for the recorder and the metrics' replay
    facts: ClassVar[GameFacts]

    def __post_init__(self) -> None:
        if self.distribution_mode not in DISTRIBUTION_MODES:
            raise ValueError(
                f"distribution_mode={self.distribution_mode!r} is not valid; choose one of {list(DISTRIBUTION_MODES)}"
            )
        if self.action_set not in ACTION_SETS:
            raise ValueError(f"action_set={self.action_set!r} is not valid; choose one of {list(ACTION_SETS)}")
        check_disjoint(self.train_range, self.unseen_range)

    @property
    def train_range(self) -> LevelRange:
        return LevelRange.parse(self.train_levels)

    @property
    def unseen_range(self) -> LevelRange:
        return LevelRange.parse(self.unseen_levels)

    @property
    def package_name(self) -> str:
        return "lerobot_blindfold"

    @property
    def gym_kwargs(self) -> dict:
        return {
            "distribution_mode": self.distribution_mode,
            "use_backgrounds": self.use_backgrounds,
            "use_monochrome_assets": self.use_monochrome_assets,
            "action_set": self.action_set,
        }

    def suites_text(self) -> str:
        """The suites as the report's title names them."""
        return (f"{self.facts.name} ({self.distribution_mode}), train levels {self.train_levels}, unseen levels "
                f"{self.unseen_levels}")

    def make_suite(self, levels: LevelRange, n_envs: int) -> gym.vector.VectorEnv:
        """One batched env over ``levels`` whose reset seed picks the level (``seed_to_level="index"``).

        Finished envs freeze until the next reset (``freeze_finished``): LeRobot's rollout sums rewards one step past
        each episode's end, which with same-step auto-reset would credit the next episode's reward too."""
        return self.vector_cls(
            num_envs=n_envs,
            num_levels=levels.num_levels,
            start_level=levels.start,
            seed_to_level="index",
            render_mode="rgb_array",
            render_size=self.render_size,
            freeze_finished=True,
            **self.gym_kwargs,
        )

    def create_envs(self, n_envs: int, use_async_envs: bool = False) -> dict[str, dict[int, gym.vector.VectorEnv]]:
        # The games are batched in one process already; worker processes would only add overhead.
        train, unseen = self.facts.suites
        return {
            train: {0: self.make_suite(self.train_range, n_envs)},
            unseen: {0: self.make_suite(self.unseen_range, n_envs)},
        }


@EnvConfig.register_subclass("blindfold_maze")
@dataclass
class BlindfoldMazeEnv(_ProcgenEnvConfig):
    """Procgen maze (NumPy port of 0.10.7): find the cheese; 64x64 observations, 500-step timeout."""

    task: str | None = "Maze-v0"
    vector_cls = MazeVectorEnv
    env_cls = MazeEnv
    # The authors' GUI shows the maze through a disc of radius min(h, w) // 8 of its 512 px render.
    facts = GameFacts(name="maze", task="Find the cheese in the maze.", suites=SUITES, score=RETURN_SCORE,
                      blindfold=LocalViewConfig(radius=1 / 8), moves=REDUCED_ACTIONS["maze"],
                      experts={"informed": "lerobot_blindfold.experts.maze:InformedMazeExpert",
                               "blindfolded": "lerobot_blindfold.experts.maze:BlindfoldedMazeExpert"},
                      people_steps={"informed": 28.6, "blindfolded": 51.6})  # the paper's appendix


@EnvConfig.register_subclass("blindfold_heist")
@dataclass
class BlindfoldHeistEnv(_ProcgenEnvConfig):
    """Procgen heist (NumPy port of 0.10.7): keys in order, then the gem; 1000-step timeout."""

    task: str | None = "Heist-v0"
    vector_cls = HeistVectorEnv
    env_cls = HeistEnv
    # The authors' GUI: a disc of radius min(h, w) // 6.
    facts = GameFacts(name="heist", task="Collect the keys in order, open the locks, take the gem.", suites=SUITES,
                      score=RETURN_SCORE, blindfold=LocalViewConfig(radius=1 / 6), moves=REDUCED_ACTIONS["heist"],
                      experts={"informed": "lerobot_blindfold.experts.heist:InformedHeistExpert",
                               "blindfolded": "lerobot_blindfold.experts.heist:BlindfoldedHeistExpert"})
