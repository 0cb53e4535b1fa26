"""``BlindfoldedRobot``: a wrapper that records what a robot sees and shows its operator only the blindfold.

It forwards everything to the inner robot (features, connect, calibration, ``send_action``, any other
attribute) and ``get_observation`` returns the inner robot's RAW observation, so ``lerobot-record`` stores
raw frames. On the side, on every ``get_observation`` it builds the operator's view (copies of the camera
images; for a sim game also the agent position and the 512 px render), runs the blindfold pipeline on it,
and shows the result: (a) in its own pygame window, (b) to our teleoperators through ``teleop.link``,
(c) in LeRobot's Rerun/Foxglove display (see ``install_display_mask``).

Why the display needs a trick: ``lerobot-record`` logs to the display the *same* processed observation it
writes to the dataset, so no observation processor can mask one without the other. But ``record_loop``
calls ``log_visualization_data`` through the module global of ``lerobot.scripts.lerobot_record`` (imported
with ``from ... import``), looked up at call time. On ``connect`` the wrapper rebinds that global (and the
one in ``lerobot.scripts.lerobot_teleoperate``, if loaded) to a function that swaps the camera images for
their masked copies and then calls the original; the dataset frame was built before, from the raw arrays.
``disconnect`` restores the original function.
"""

from __future__ import annotations

import functools
import inspect
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from lerobot.robots.robot import Robot
from lerobot.robots.utils import make_robot_from_config

from lerobot_blindfold.envs.configs import game_blindfold
from lerobot_blindfold.lerobot_patches import rebind
from lerobot_blindfold.teleop.link import LINK
from lerobot_blindfold.ui.window import GameWindow, acquire_window, release_window

from .config_blindfolded import BlindfoldedRobotConfig

DISPLAY_MODULES = ("lerobot.scripts.lerobot_record", "lerobot.scripts.lerobot_teleoperate")
DISPLAY_FUNCTION = "log_visualization_data"


def _is_image(value: Any) -> bool:
    return isinstance(value, np.ndarray) and value.ndim == 3 and value.shape[-1] == 3 and value.dtype == np.uint8


def tile(images: list[np.ndarray]) -> np.ndarray:
    """Camera images side by side (padded to the tallest), for the window."""
    h = max(im.shape[0] for im in images)
    padded = [np.pad(im, ((0, h - im.shape[0]), (0, 0), (0, 0))) for im in images]
    return np.concatenate(padded, axis=1)


class BlindfoldedRobot(Robot):
    config_class = BlindfoldedRobotConfig
    name = "blindfolded"

    def __init__(self, config: BlindfoldedRobotConfig) -> None:
        super().__init__(config)
        self.config = config
        self.inner = make_robot_from_config(config.inner)
        # LeRobot branches on robot.name (unitree_g1 feedback, lekiwi keyboard) and stores it as the dataset's
        # robot_type: it is the inner robot that acts and whose raw data are recorded.
        self.name = self.inner.name
        self.game = str(getattr(self.inner, "game", None) or "robot")
        self.pipeline = game_blindfold(config.blindfold, self.game).pipeline(self.game)  # a game's own radius
        features = self.inner.observation_features
        self.image_keys = [k for k, v in features.items() if isinstance(v, tuple) and len(v) == 3]
        if hasattr(self.inner, "publish_views"):
            self.inner.publish_views = False  # we publish the masked view instead
        self.window: GameWindow | None = None
        self.last_raw: dict[str, np.ndarray] = {}
        self.last_view: dict[str, Any] = {}
        self.views_shown = 0
        self.display_calls = 0
        self._patches: list[Callable[[], None]] = []  # undo the display rebinding

    def __getattr__(self, name: str) -> Any:
        # Only called for attributes the wrapper lacks: forward them (a robot's extra methods, ``cameras``).
        inner = self.__dict__.get("inner")
        if inner is None:
            raise AttributeError(name)
        return getattr(inner, name)

    # -- forwarded ----------------------------------------------------------------------------------
    @property
    def observation_features(self) -> dict:
        return self.inner.observation_features

    @property
    def action_features(self) -> dict:
        return self.inner.action_features

    @property
    def cameras(self) -> dict:
        return getattr(self.inner, "cameras", {})

    @property
    def is_connected(self) -> bool:
        return self.__dict__.get("inner") is not None and self.inner.is_connected

    @property
    def is_calibrated(self) -> bool:
        return self.inner.is_calibrated

    def calibrate(self) -> None:
        self.inner.calibrate()

    def configure(self) -> None:
        self.inner.configure()

    def send_action(self, action: dict[str, Any]) -> dict[str, Any]:
        return self.inner.send_action(action)

    # -- lifecycle ----------------------------------------------------------------------------------
    def connect(self, calibrate: bool = True) -> None:
        self.inner.connect(calibrate)
        self.pipeline.reset()
        if self.config.window:
            self.window = acquire_window(self.config.window_size, f"blindfolded {self.inner.name}")
            self.window.open()
        if self.config.mask_display:
            self.install_display_mask()

    def disconnect(self) -> None:
        try:
            if self.config.dump_view:
                self.dump(self.config.dump_view)
        finally:
            self.remove_display_mask()
            if self.window is not None:
                release_window(self.window)
                self.window = None
            self.inner.disconnect()

    # -- the operator's view ------------------------------------------------------------------------
    def operator_view(self, raw: dict[str, Any]) -> dict[str, Any]:
        """The blindfolded view of ``raw`` (new arrays; ``raw`` is not touched)."""
        if hasattr(self.inner, "operator_view"):
            view = self.inner.operator_view(with_render=LINK.wants_render or self.window is not None)
        else:
            view = {k: np.array(raw[k], copy=True) for k in self.image_keys if k in raw}
            view["agent_center"] = np.asarray(self.config.center, dtype=np.float64)
        return self.pipeline(view)

    def get_observation(self) -> dict[str, Any]:
        raw = self.inner.get_observation()
        view = self.operator_view(raw)
        self.last_raw = {k: raw[k] for k in self.image_keys if k in raw}
        self.last_view = view
        info = self.inner.episode_info() if hasattr(self.inner, "episode_info") else {}
        frame = LINK.publish(
            view, game=self.game, env=getattr(self.inner, "privileged_env", None),
            env_options=dict(getattr(self.inner, "env_options", {})), **info,
        )
        if self.window is not None and (image := self._window_image(view)) is not None:
            self.window.show(image, frame.status, frame_id=frame.frame_id)
        self.views_shown += 1
        return raw

    def _window_image(self, view: dict[str, Any]) -> np.ndarray | None:
        if _is_image(view.get("render")):
            return view["render"]
        images = [view[k] for k in self.image_keys if _is_image(view.get(k))]
        return tile(images) if images else None

    def display_observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        """``observation`` with its camera images blindfolded, for a display (the dict is copied)."""
        out = dict(observation)
        fresh: list[str] = []
        for key in self.image_keys:
            if key not in out:
                continue
            raw = self.last_raw.get(key)
            if raw is not None and key in self.last_view and np.array_equal(np.asarray(out[key]), raw):
                out[key] = self.last_view[key]  # the frame the operator was shown this tick (same noise)
            else:
                fresh.append(key)
        if fresh:  # a processor changed the images: blindfold what the display got
            view = {k: np.array(out[k], copy=True) for k in fresh}
            view["agent_center"] = self.last_view.get("agent_center", np.asarray(self.config.center))
            masked = self.pipeline(view)
            out.update({k: masked[k] for k in fresh})
        return out

    # -- the display trick --------------------------------------------------------------------------
    def install_display_mask(self) -> None:
        """Rebind ``log_visualization_data`` in LeRobot's loaded control scripts (see the module docstring)."""
        for module_name in DISPLAY_MODULES:
            undo = rebind(module_name, DISPLAY_FUNCTION, self._masked)
            if undo is not None:
                self._patches.append(undo)

    def remove_display_mask(self) -> None:
        while self._patches:
            self._patches.pop()()

    def _masked(self, original: Any) -> Any:
        try:
            signature = inspect.signature(original)
        except (TypeError, ValueError):
            signature = None

        @functools.wraps(original)
        def log_visualization_data(*args: Any, **kwargs: Any) -> Any:
            if signature is not None:
                bound = signature.bind_partial(*args, **kwargs)
                observation = bound.arguments.get("observation")
                if isinstance(observation, dict):
                    bound.arguments["observation"] = self.display_observation(observation)
                    self.display_calls += 1
                args, kwargs = bound.args, bound.kwargs
            else:
                logging.warning("cannot mask the display: %r has no inspectable signature", original)
            return original(*args, **kwargs)

        return log_visualization_data

    def dump(self, path: str | Path) -> None:
        """Write the last operator view's images (``masked.<key>``) and their raw images (``raw.<key>``)."""
        arrays = {f"masked.{k}": v for k, v in self.last_view.items() if _is_image(v)}
        arrays |= {f"raw.{k}": np.asarray(v) for k, v in self.last_raw.items()}
        if "agent_center" in self.last_view:
            arrays["agent_center"] = np.asarray(self.last_view["agent_center"])
        np.savez(Path(path), views_shown=np.int64(self.views_shown), display_calls=np.int64(self.display_calls),
                 **arrays)
