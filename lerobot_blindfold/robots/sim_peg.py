"""The peg insertion sim as a LeRobot ``Robot`` (``--robot.type=blindfold_sim_peg``), so ``lerobot-record``
with ``--robot.type=blindfolded`` runs the real-robot path (cameras in, the marker hole mask on the
operator's view) on a sim with a known answer.

Observation: ``wrist_1``, ``wrist_2`` (S, S, 3) uint8 and the 19 state values as floats (``STATE_NAMES``);
action: ``x, y, z, roll, pitch, yaw`` floats in [-1, 1]. ``send_action`` steps the env; when an episode ends
(success or ``max_steps``) the next one starts at once with reset seed ``seed + episode`` (LeRobot has no
per-episode robot reset).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lerobot_blindfold.peg import GAME
from lerobot_blindfold.peg.env import PegInsertionEnv
from lerobot_blindfold.peg.mask import MASK_SUFFIX, hole_masks
from lerobot_blindfold.peg.scene import WRIST_CAMERAS
from lerobot_blindfold.teleop.link import LINK

from .config_sim_peg import BlindfoldSimPegRobotConfig
from .sim_base import SimRobot

ACTION_NAMES = ("x", "y", "z", "roll", "pitch", "yaw")
STATE_NAMES = tuple(
    [f"tcp_{a}" for a in "xyz"] + [f"quat_{a}" for a in "wxyz"] + [f"vel_{a}" for a in "xyz"]
    + [f"angvel_{a}" for a in "xyz"] + [f"force_{a}" for a in "xyz"] + [f"torque_{a}" for a in "xyz"])


class _Camera:
    """One wrist camera (LeRobot sizes its image writers by ``len(robot.cameras)``)."""

    def __init__(self, robot: BlindfoldSimPegRobot, name: str) -> None:
        self.robot, self.name = robot, name
        self.width = self.height = robot.config.image_size

    def read(self) -> np.ndarray:
        return self.robot.get_observation()[self.name]


class BlindfoldSimPegRobot(SimRobot):
    config_class = BlindfoldSimPegRobotConfig
    name = "blindfold_sim_peg"
    game = GAME

    def __init__(self, config: BlindfoldSimPegRobotConfig) -> None:
        super().__init__(config)
        self.env: PegInsertionEnv | None = None  # opened by connect()
        self.cameras = {cam: _Camera(self, cam) for cam in WRIST_CAMERAS}
        self._obs: dict[str, Any] | None = None

    @property
    def observation_features(self) -> dict:
        size = self.config.image_size
        return {**{cam: (size, size, 3) for cam in WRIST_CAMERAS}, **{n: float for n in STATE_NAMES}}

    @property
    def action_features(self) -> dict:
        return {n: float for n in ACTION_NAMES}

    def connect(self, calibrate: bool = True) -> None:
        if self.env is not None:
            return
        self.env = PegInsertionEnv(**self.env_options)
        self.episode = 0
        self._start()

    def _start(self) -> None:
        assert self.env is not None
        self._obs, _ = self.env.reset(seed=self.config.seed + self.episode)
        self.steps = 0

    def operator_view(self, with_render: bool = False) -> dict[str, Any]:
        """Copies of the wrist images, the state and the shape held; the sim's masks only with ``hole_masks``.
        No front render: the operator watches the wrist cameras, as on the real robot."""
        env = self._require()
        assert self._obs is not None
        view: dict[str, Any] = {cam: self._obs["pixels"][cam].copy() for cam in WRIST_CAMERAS}
        if self.config.hole_masks:
            view |= {cam + MASK_SUFFIX: m for cam, m in hole_masks(env).items()}
        view["agent_pos"] = self._obs["agent_pos"].copy()
        view["shape"] = env.shape
        return view

    def episode_info(self) -> dict[str, Any]:
        return {"episode": self.episode, "level": None, "step": self.steps}

    def get_observation(self) -> dict[str, Any]:
        self._require()
        assert self._obs is not None
        if self.publish_views:
            LINK.publish(self.operator_view(), game=self.game, env=self.env, env_options=self.env_options,
                         **self.episode_info())
        state = self._obs["agent_pos"]
        return {**{cam: self._obs["pixels"][cam] for cam in WRIST_CAMERAS},
                **{n: float(v) for n, v in zip(STATE_NAMES, state, strict=True)}}

    def send_action(self, action: dict[str, Any]) -> dict[str, Any]:
        env = self._require()
        missing = [n for n in ACTION_NAMES if n not in action]
        if missing:
            raise KeyError(f"{self.name} expects action keys {list(ACTION_NAMES)}; missing {missing}")
        a = np.clip(np.array([float(action[n]) for n in ACTION_NAMES]), -1.0, 1.0)
        self._obs, _, terminated, truncated, _ = env.step(a)
        self.steps += 1
        if terminated or truncated:
            self.episode += 1
            self._start()
        return dict(zip(ACTION_NAMES, a.tolist(), strict=True))
