"""The recorder's source for peg insertion (``lerobot-blindfold-record --env.type=blindfold_peg``).

One episode per (training shape, repeat); the operator is shown ``mask.operator_view`` (images plus the hole
masks that a ``hole_mask`` blindfold paints); the dataset keeps the raw, unmasked observation.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lerobot_blindfold.peg.env import STATE_DIM, PegInsertionEnv
from lerobot_blindfold.peg.mask import operator_view
from lerobot_blindfold.peg.scene import WRIST_CAMERAS

from .sources import EpisodeSpec, Plan


class PegSource:
    """Peg insertion for the recorder: frames hold both wrist images, the 19-D state and the 6-D action."""

    def __init__(self, env_cfg: Any) -> None:
        self.cfg = env_cfg
        self.game = env_cfg.facts.name
        self.task_text = env_cfg.facts.task
        self.fps = int(env_cfg.fps)
        self.shapes = tuple(env_cfg.train_shape_list)
        self.tasks = self.shapes
        self.tasks_flag = f"--env.train_shapes={','.join(self.shapes)}"
        if env_cfg.obs_type != "pixels_agent_pos":
            raise ValueError("recording needs the wrist images: use --env.obs_type=pixels_agent_pos")

    def features(self, video: bool) -> dict[str, dict]:
        size = int(self.cfg.image_size)
        image = {"dtype": "video" if video else "image", "shape": (size, size, 3),
                 "names": ["height", "width", "channels"]}
        return {
            **{f"observation.images.{cam}": dict(image) for cam in WRIST_CAMERAS},
            "observation.state": {"dtype": "float32", "shape": (STATE_DIM,), "names": None},
            "action": {"dtype": "float32", "shape": (6,), "names": ["x", "y", "z", "roll", "pitch", "yaw"]},
            "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
            "next.done": {"dtype": "bool", "shape": (1,), "names": None},
        }

    def plan(self, repeats: int, base_seed: int) -> Plan:
        return Plan(self.tasks, repeats, base_seed)

    def make_env(self) -> PegInsertionEnv:
        return PegInsertionEnv(shapes=list(self.shapes), render_mode="rgb_array", **self.cfg.gym_kwargs)

    def reset(self, env: PegInsertionEnv, spec: EpisodeSpec) -> dict[str, Any]:
        obs, _ = env.reset(seed=spec.seed, options={"shape": str(spec.task)})
        return obs

    def view(self, env: PegInsertionEnv, obs: dict[str, Any], with_render: bool) -> dict[str, Any]:
        return operator_view(env, obs, with_render=with_render)  # copies: the dataset keeps `obs` untouched

    def to_env_action(self, action: Any) -> np.ndarray:
        a = np.asarray(action, dtype=np.float32).reshape(-1)
        if a.shape != (6,):
            raise ValueError(f"peg action must have 6 values (x, y, z, roll, pitch, yaw), got shape {a.shape}")
        return np.clip(a, -1.0, 1.0)

    def frame(self, obs: dict[str, Any], action: np.ndarray, reward: float, done: bool, spec: EpisodeSpec) -> dict:
        return {
            **{f"observation.images.{cam}": obs["pixels"][cam] for cam in WRIST_CAMERAS},
            "observation.state": np.asarray(obs["agent_pos"], dtype=np.float32),
            "action": np.asarray(action, dtype=np.float32),
            "next.reward": np.array([reward], dtype=np.float32),
            "next.done": np.array([done], dtype=bool),
        }

    def describe(self) -> dict[str, Any]:
        return {"type": self.cfg.type, "game": self.game, "shapes": list(self.shapes), **self.cfg.gym_kwargs}
