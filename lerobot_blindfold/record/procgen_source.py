"""Maze and heist as a recorder source: one episode per (training level, repeat); frames keep the raw 64x64
observation, the operator's view adds the agent's centre (for the local-view blindfold) and, for a human, the
512 px render."""

from __future__ import annotations

from typing import Any

import numpy as np

from lerobot_blindfold.procgen.gym_env import ProcgenEnv

from .sources import EpisodeSpec, Plan


class ProcgenSource:
    """Maze and heist: one episode per (training level, repeat); frames keep the raw 64x64 observation."""

    def __init__(self, env_cfg: Any) -> None:
        self.cfg = env_cfg
        self.game = env_cfg.facts.name
        self.task_text = env_cfg.facts.task
        self.fps = env_cfg.fps
        self.levels = env_cfg.train_range
        self.tasks = range(self.levels.start, self.levels.stop)  # lazy: a range of a billion levels costs nothing
        self.tasks_flag = f"--env.train_levels={self.levels}"
        if env_cfg.action_set == "reduced":
            moves = env_cfg.facts.moves
            self._to_env = {m: i for i, m in enumerate(moves)}
        else:
            self._to_env = None

    def features(self, video: bool) -> dict[str, dict]:
        return {
            "observation.image": {
                "dtype": "video" if video else "image",
                "shape": (64, 64, 3),
                "names": ["height", "width", "channels"],
            },
            "action": {"dtype": "int64", "shape": (1,), "names": ["action"]},
            "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
            "next.done": {"dtype": "bool", "shape": (1,), "names": None},
            "level_seed": {"dtype": "int64", "shape": (1,), "names": None},
        }

    def plan(self, repeats: int, base_seed: int) -> Plan:
        return Plan(self.tasks, repeats, base_seed)

    def make_env(self) -> ProcgenEnv:
        return self.cfg.env_cls(render_mode="rgb_array", **self.cfg.gym_kwargs)

    def reset(self, env: ProcgenEnv, spec: EpisodeSpec) -> dict[str, np.ndarray]:
        obs, _ = env.reset(options={"level_seed": int(spec.task)})
        return obs

    def view(self, env: ProcgenEnv, obs: dict[str, np.ndarray], with_render: bool) -> dict[str, np.ndarray]:
        # Copies: the blindfold writes into the view, and the dataset keeps `obs` untouched.
        row, col = env.agent_pixel(64)
        view = {"pixels": obs["pixels"].copy(), "agent_center": np.array([row / 64.0, col / 64.0])}
        if with_render:
            view["render"] = env.render()
        return view

    def to_env_action(self, action: int) -> int:
        """Experts speak Procgen indices; a reduced action set records the index within that set."""
        if self._to_env is None:
            return int(action)
        if int(action) not in self._to_env:
            raise ValueError(f"action {action} is not in the reduced {self.game} set {sorted(self._to_env)}")
        return self._to_env[int(action)]

    def frame(self, obs: dict[str, np.ndarray], action: int, reward: float, done: bool, spec: EpisodeSpec) -> dict:
        return {
            "observation.image": obs["pixels"],
            "action": np.array([action], dtype=np.int64),
            "next.reward": np.array([reward], dtype=np.float32),
            "next.done": np.array([done], dtype=bool),
            "level_seed": np.array([int(spec.task)], dtype=np.int64),
        }

    def describe(self) -> dict[str, Any]:
        return {
            "type": self.cfg.type,
            "game": self.game,
            "levels": str(self.levels),
            "fps": self.fps,
            **self.cfg.gym_kwargs,
        }
