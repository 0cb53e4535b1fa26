"""``BlindfoldScriptedTeleop``: a LeRobot ``Teleoperator`` whose actions come from one of our scripted experts.

It acts on the operator view the robot published for this tick (``teleop.link``): under
``--robot.type=blindfolded`` that view is masked, so the blindfolded expert sees exactly what a person
would. The informed expert is handed the sim env (it reads the level); on a real robot there is none and
it refuses. The expert is built on the first tick, once the robot has said which game and env options it
runs, and reset (with a seed from ``--teleop.seed``, the level and the episode) whenever the sim starts a
new episode.
"""

from __future__ import annotations

from typing import Any

from lerobot.teleoperators.teleoperator import Teleoperator

from lerobot_blindfold.experts.base import Expert
from lerobot_blindfold.experts.config import ExpertConfig, ScriptedExpertConfig
from lerobot_blindfold.record.sources import episode_seed

from .config_scripted import BlindfoldScriptedTeleopConfig
from .link import LINK, OperatorFrame


class BlindfoldScriptedTeleop(Teleoperator):
    config_class = BlindfoldScriptedTeleopConfig
    name = "blindfold_scripted"

    def __init__(self, config: BlindfoldScriptedTeleopConfig) -> None:
        super().__init__(config)
        self.config = config
        self.expert: Expert | None = None
        self._connected = False
        self._episode: tuple[int, int | None] | None = None

    @property
    def action_features(self) -> dict:
        return {"action": float}

    @property
    def feedback_features(self) -> dict:
        return {}

    @property
    def is_connected(self) -> bool:
        return self._connected

    @property
    def is_calibrated(self) -> bool:
        return True

    def connect(self, calibrate: bool = True) -> None:
        self._connected = True

    def calibrate(self) -> None:
        pass

    def configure(self) -> None:
        pass

    def _build(self, frame: OperatorFrame) -> Expert:
        kind = ExpertConfig.get_choice_class(self.config.expert)
        cfg = kind(player=self.config.player) if issubclass(kind, ScriptedExpertConfig) else kind()
        expert = cfg.build(frame.game, frame.env_options)
        if expert.needs_render:
            LINK.request_render()
        return expert

    def get_action(self) -> dict[str, Any]:
        if not self._connected:
            raise RuntimeError("blindfold_scripted teleoperator is not connected; call connect() first")
        frame = LINK.current()
        if frame is None:
            raise RuntimeError(
                "no operator view was published: blindfold_scripted needs one of our robots "
                "(--robot.type=blindfolded or blindfold_sim_maze)"
            )
        if self.expert is None:
            self.expert = self._build(frame)
        if self._episode != (frame.episode, frame.level):
            self._episode = (frame.episode, frame.level)
            self.expert.reset(episode_seed(self.config.seed, -1 if frame.level is None else frame.level, frame.episode))
        env = frame.env if self.expert.privileged else None
        if self.expert.privileged and env is None:
            raise RuntimeError(
                f"the {self.config.expert} expert reads the sim env, but this robot ({frame.game}) has none"
            )
        action = self.expert.act(frame.view, env)
        if action is None:
            raise RuntimeError(f"the {self.config.expert} expert returned no action")
        return {"action": float(action)}

    def send_feedback(self, feedback: dict[str, Any]) -> None:
        pass

    def disconnect(self) -> None:
        if self.expert is not None:
            if self.expert.needs_render:
                LINK.release_render()
            self.expert.close()
            self.expert = None
        self._connected = False
