"""A fourth game added from outside the package, in this file only: a gymnasium env (a corridor to walk to its
end), its LeRobot env config with its facts (which name its recorder source and its scripted informed and
blindfolded experts), and those; then ``lerobot-blindfold-experiment`` records, trains, evaluates and reports on
it end to end with the standard arms (``--arms=[informed, blindfolded]``), the package unedited.

The evaluation runs in a child process, which imports this module (``--env-module``, from ``PYTHONPATH``) to
register the env config there too, as a user's plugin module would be imported.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.envs.utils import FreezeAfterEpisodeEnd

from lerobot_blindfold.blindfolds.config import LocalViewConfig
from lerobot_blindfold.envs.facts import RETURN_SCORE, GameFacts
from lerobot_blindfold.experts.base import Expert
from lerobot_blindfold.levels import LevelRange
from lerobot_blindfold.record.sources import EpisodeSpec, Plan

CELLS, SIDE, MAX_STEPS = 6, 64, 12
LEFT, RIGHT = 1, 7  # Procgen's indices of the moves, so blindfolded_bc's 15-way head fits


class Corridor(gym.Env):
    """Walk right to the corridor's last cell (reward 10, success); a level is the start cell."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self) -> None:
        self.observation_space = spaces.Dict({"pixels": spaces.Box(0, 255, (SIDE, SIDE, 3), np.uint8)})
        self.action_space = spaces.Discrete(15)
        self.pos = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        level = (options or {}).get("level", seed or 0)
        self.pos = int(level) % (CELLS - 1)
        return self._obs(), {"is_success": False}

    def step(self, action: Any) -> tuple[dict, float, bool, bool, dict]:
        a = int(np.asarray(action).reshape(-1)[0])
        self.pos = min(CELLS - 1, self.pos + 1) if a == RIGHT else max(0, self.pos - 1) if a == LEFT else self.pos
        done = self.pos == CELLS - 1
        return self._obs(), 10.0 if done else 0.0, done, False, {"is_success": done}

    def _obs(self) -> dict[str, np.ndarray]:
        frame = np.zeros((SIDE, SIDE, 3), np.uint8)
        w = SIDE // CELLS
        frame[24:40, (CELLS - 1) * w:CELLS * w, 1] = 255  # the goal
        frame[24:40, self.pos * w:(self.pos + 1) * w] = 255  # the walker
        return {"pixels": frame}


class CorridorSource:
    """The recorder's view of the corridor: one episode per (training level, repeat)."""

    def __init__(self, env_cfg: CorridorEnv) -> None:
        self.cfg, self.game, self.task_text, self.fps = env_cfg, env_cfg.facts.name, env_cfg.facts.task, env_cfg.fps
        levels = LevelRange.parse(env_cfg.train_levels)
        self.tasks = range(levels.start, levels.stop)
        self.tasks_flag = f"--env.train_levels={levels}"

    def features(self, video: bool) -> dict[str, dict]:
        return {"observation.image": {"dtype": "image", "shape": (SIDE, SIDE, 3), "names": ["height", "width", "channels"]},
                "action": {"dtype": "int64", "shape": (1,), "names": ["action"]},
                "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
                "next.done": {"dtype": "bool", "shape": (1,), "names": None}}

    def plan(self, repeats: int, base_seed: int) -> Plan:
        return Plan(self.tasks, repeats, base_seed)

    def make_env(self) -> Corridor:
        return Corridor()

    def reset(self, env: Corridor, spec: EpisodeSpec) -> dict[str, np.ndarray]:
        return env.reset(options={"level": int(spec.task)})[0]

    def view(self, env: Corridor, obs: dict, with_render: bool) -> dict[str, np.ndarray]:
        return {"pixels": obs["pixels"].copy(), "agent_center": np.array([0.5, (env.pos + 0.5) / CELLS])}

    def to_env_action(self, action: int) -> int:
        return int(action)

    def frame(self, obs: dict, action: int, reward: float, done: bool, spec: EpisodeSpec) -> dict:
        return {"observation.image": obs["pixels"], "action": np.array([action], np.int64),
                "next.reward": np.array([reward], np.float32), "next.done": np.array([done], bool)}

    def describe(self) -> dict[str, Any]:
        return {"type": self.cfg.type, "game": self.game, "levels": self.cfg.train_levels, "fps": self.fps}


def corridor_rows(root: Path, env_meta: dict[str, Any]) -> list[dict[str, Any]]:
    """Exploration rows: steps per episode; coverage and entropy of the cells are not tracked here."""
    from lerobot_blindfold.metrics import _frames

    table = _frames(root, ["episode_index"])
    return [{"episode_index": int(ep), "steps": len(f), "coverage": 0.0, "entropy": 0.0}
            for ep, f in table.groupby("episode_index", sort=True)]


@EnvConfig.register_subclass("toy_corridor")
@dataclass
class CorridorEnv(EnvConfig):
    """The corridor as a LeRobot env config: suites ``train_levels`` and ``unseen_levels`` of start cells."""

    recorder_source: ClassVar[str] = f"{__name__}:CorridorSource"
    facts: ClassVar[GameFacts] = GameFacts(
        name="corridor", task="Walk to the end of the corridor.", suites=("train_levels", "unseen_levels"),
        score=RETURN_SCORE, blindfold=LocalViewConfig(radius=0.2), moves=(LEFT, RIGHT),
        experts={"informed": f"{__name__}:WalkRight", "blindfolded": f"{__name__}:FeelTheWay"},
        exploration=f"{__name__}:corridor_rows")

    task: str | None = "Corridor-v0"
    fps: int = 10
    train_levels: str = "0:3"
    unseen_levels: str = "3:5"
    features: dict[str, PolicyFeature] = field(default_factory=lambda: {
        "pixels": PolicyFeature(type=FeatureType.VISUAL, shape=(SIDE, SIDE, 3)),
        "action": PolicyFeature(type=FeatureType.ACTION, shape=(1,))})
    features_map: dict[str, str] = field(default_factory=lambda: {"pixels": "observation.image", "action": "action"})

    def suites_text(self) -> str:
        return f"corridor, train levels {self.train_levels}, unseen levels {self.unseen_levels}"

    @property
    def gym_kwargs(self) -> dict:
        return {}

    def create_envs(self, n_envs: int, use_async_envs: bool = False) -> dict[str, dict[int, gym.vector.VectorEnv]]:
        def suite(levels: str) -> gym.vector.VectorEnv:
            lo, hi = LevelRange.parse(levels).start, LevelRange.parse(levels).stop

            class Suite(Corridor):  # episode k under reset seed s plays level lo + s % (hi - lo)
                def reset(self, *, seed=None, options=None):
                    return super().reset(seed=seed, options={"level": lo + (seed or 0) % (hi - lo)})

            make = lambda: FreezeAfterEpisodeEnd(gym.wrappers.TimeLimit(Suite(), MAX_STEPS))  # noqa: E731
            return gym.vector.SyncVectorEnv([make] * n_envs, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)

        return {name: {0: suite(levels)} for name, levels in zip(self.facts.suites, (self.train_levels,
                                                                                   self.unseen_levels), strict=True)}


class WalkRight(Expert):
    privileged = True

    def act(self, view: dict, env: Any | None = None) -> int:
        return RIGHT


class FeelTheWay(Expert):
    """Sees only the disc around it: steps left once, then right to the end (a longer demonstration)."""

    def reset(self, seed: int) -> None:
        self.t = 0

    def act(self, view: dict, env: Any | None = None) -> int:
        self.t += 1
        return LEFT if self.t == 1 else RIGHT


def test_the_standard_experts_and_the_local_views_radius_come_from_the_games_facts() -> None:
    from lerobot_blindfold.envs.configs import game_blindfold
    from lerobot_blindfold.experts.config import BlindfoldedExpertConfig, InformedExpertConfig, RandomExpertConfig

    assert type(InformedExpertConfig().build("corridor")) is WalkRight
    assert type(BlindfoldedExpertConfig().build("corridor")) is FeelTheWay
    assert RandomExpertConfig().build("corridor").actions.tolist() == [LEFT, RIGHT]
    assert game_blindfold(LocalViewConfig(), "corridor") == LocalViewConfig(radius=0.2)
    with pytest.raises(ValueError, match=r"no blindfolded scripted expert for 'nowhere'; available for: \[.*'corridor'"):
        BlindfoldedExpertConfig().build("nowhere")


@pytest.mark.slow
def test_a_game_from_outside_the_package_runs_the_experiment_end_to_end(tmp_path, monkeypatch) -> None:
    from lerobot_blindfold.experiments.run import run_experiment

    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")]))
    out = tmp_path / "corridor"
    results = run_experiment([
        "--preset=maze-tiny", "--env.type=toy_corridor", "--env.train_levels=0:3", "--env.unseen_levels=3:5",
        f"--output_dir={out}",
        "--arms=[informed, blindfolded]",  # the standard arms: --expert.type informed / blindfolded, from the facts
        "--episodes_per_level=1", "--seeds=[0]", "--steps=4", "--eval_points=1", "--eval_episodes=2",
        "--eval_batch_size=2",
    ])
    assert results["suites"] == ["train_levels", "unseen_levels"]
    assert set(results["baselines"]) == {"random", "random-moves"}  # the game's facts: both fit
    informed, blind = results["arms"]["informed"], results["arms"]["blindfolded"]
    assert informed["demonstrations"] == blind["demonstrations"] == 3 and informed["demo_success"] == 1.0
    assert blind["exploration"]["steps"][0] > informed["exploration"]["steps"][0]  # it steps left first
    for arm in (informed, blind):
        assert arm["final_step"] == 4 and all(0 <= s <= 10 for s in arm["final_scores"]["unseen_levels"])
    meta = json.loads((out / "data" / "blindfolded" / "meta" / "blindfold.json").read_text())
    assert meta["blindfold"] == {"type": "local_view", "radius": 0.2}  # the game's own blindfold, from its facts
    assert "## maze-tiny: corridor, train levels 0:3, unseen levels 3:5" in (out / "results.md").read_text()
    import pandas as pd

    tasks = pd.read_parquet(out / "data" / "informed" / "meta" / "tasks.parquet")
    assert list(tasks.index) == ["Walk to the end of the corridor."]  # the source's task text, not a table's
