"""Procgen maze and heist as LeRobot ``Robot``s, so ``lerobot-record`` and ``lerobot-teleoperate`` can drive them.

The robot has one camera, ``pixels`` (the 64x64x3 observation; recorded as ``observation.images.pixels``), and
one float action feature, ``action`` (a Procgen action index). ``send_action`` steps the game; when an
episode ends (goal, timeout or ``max_steps``) it starts the next level of ``levels`` at once, since
LeRobot has no per-episode robot reset. Episode k plays level ``lo + k % (hi - lo)``: a run is reproducible
from its config and its actions.

Operators: ``get_observation`` also publishes the operator view (``teleop.link``) unless a blindfolded
wrapper does that instead: the frame, the agent's position (``agent_center``, for the local-view blindfold)
and, when a teleoperator shows a person the game, the 512 px render.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lerobot_blindfold.procgen.core import NUM_ACTIONS
from lerobot_blindfold.procgen.gym_env import HeistEnv, MazeEnv, ProcgenEnv
from lerobot_blindfold.ui.game_input import NOOP
from lerobot_blindfold.teleop.link import LINK

from .config_sim import BlindfoldSimHeistRobotConfig, BlindfoldSimMazeRobotConfig, _SimGameConfig
from .sim_base import SimRobot

OBS_SIZE = 64


class EnvCamera:
    """The game's frame seen as a camera (LeRobot sizes its image writers by ``len(robot.cameras)``)."""

    def __init__(self, robot: _SimGameRobot) -> None:
        self.robot = robot
        self.width = self.height = OBS_SIZE

    def read(self) -> np.ndarray:
        return self.robot.get_observation()["pixels"]


class _SimGameRobot(SimRobot):
    config_class: type[_SimGameConfig]
    env_cls: type[ProcgenEnv]

    def __init__(self, config: _SimGameConfig) -> None:
        super().__init__(config)
        self.game = config.game
        self.env: ProcgenEnv | None = None  # opened by connect()
        self.cameras = {"pixels": EnvCamera(self)}
        self.level: int | None = None
        self._obs: np.ndarray | None = None

    @property
    def observation_features(self) -> dict:
        return {"pixels": (OBS_SIZE, OBS_SIZE, 3)}

    @property
    def action_features(self) -> dict:
        return {"action": float}

    def connect(self, calibrate: bool = True) -> None:
        if self.env is not None:
            return
        levels = self.config.level_range
        self.env = self.env_cls(
            num_levels=levels.num_levels, start_level=levels.start, seed_to_level="index",
            render_mode="rgb_array", **self.env_options,
        )
        obs, info = self.env.reset(seed=0)  # index mode: level lo first
        self._start(obs, info)
        self.episode = 0

    def _start(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> None:
        self._obs = obs["pixels"]
        self.level = int(info["level_seed"])
        self.steps = 0

    def operator_view(self, with_render: bool = False) -> dict[str, Any]:
        """What an operator may be shown: copies of the frame, the agent's (row, col) fractions, the render."""
        env = self._require()
        assert self._obs is not None
        row, col = env.agent_pixel(OBS_SIZE)
        view: dict[str, Any] = {
            "pixels": self._obs.copy(),
            "agent_center": np.array([row / OBS_SIZE, col / OBS_SIZE]),
        }
        if with_render:
            view["render"] = env.render()
        return view

    def episode_info(self) -> dict[str, Any]:
        return {"episode": self.episode, "level": self.level, "step": self.steps}

    def get_observation(self) -> dict[str, Any]:
        self._require()
        assert self._obs is not None
        if self.publish_views:
            LINK.publish(
                self.operator_view(LINK.wants_render), game=self.game, env=self.env,
                env_options=self.env_options, **self.episode_info(),
            )
        return {"pixels": self._obs}

    def send_action(self, action: dict[str, Any]) -> dict[str, Any]:
        env = self._require()
        if "action" not in action:
            raise KeyError(f"{self.name} expects an action dict with key 'action'; got keys {sorted(action)}")
        value = float(np.asarray(action["action"]).reshape(-1)[0])
        index = int(round(value))
        if index != value or not 0 <= index < NUM_ACTIONS:
            raise ValueError(f"action {value!r} is not a Procgen action index; valid: integers 0..{NUM_ACTIONS - 1}")
        if index == NOOP and not self.config.step_noop:
            return {"action": float(index)}
        obs, _, terminated, truncated, info = env.step(index)
        self.steps += 1
        self._obs = obs["pixels"]
        limit = self.config.max_steps
        if terminated or truncated or (limit is not None and self.steps >= limit):
            obs, info = env.reset()  # the next level of the range
            self._start(obs, info)
            self.episode += 1
        return {"action": float(index)}



class BlindfoldSimMazeRobot(_SimGameRobot):
    config_class = BlindfoldSimMazeRobotConfig
    name = "blindfold_sim_maze"
    env_cls = MazeEnv


class BlindfoldSimHeistRobot(_SimGameRobot):
    config_class = BlindfoldSimHeistRobotConfig
    name = "blindfold_sim_heist"
    env_cls = HeistEnv
