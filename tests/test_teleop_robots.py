"""LeRobot robots and teleoperators in-process: the sim game robot, the blindfolded wrapper (raw data, masked
operator view, window and display), the keyboard and scripted teleoperators."""

from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from lerobot.robots.config import RobotConfig
from lerobot.robots.robot import Robot
from lerobot.robots.utils import make_robot_from_config
from lerobot.teleoperators.utils import make_teleoperator_from_config

import lerobot_robot_blindfold  # noqa: F401  (what LeRobot's plugin discovery imports)
import lerobot_teleoperator_blindfold  # noqa: F401
from lerobot_blindfold.blindfolds.config import LocalViewConfig, NoiseConfig
from lerobot_blindfold.blindfolds.masks import local_view
from lerobot_blindfold.procgen.gym_env import MazeEnv
from lerobot_blindfold.robots.config_blindfolded import BlindfoldedRobotConfig, InnerRobotConfig
from lerobot_blindfold.robots.config_sim import BlindfoldSimMazeRobotConfig
from lerobot_blindfold.teleop.config_keyboard import BlindfoldKeyboardTeleopConfig
from lerobot_blindfold.teleop.config_scripted import BlindfoldScriptedTeleopConfig
from lerobot_blindfold.teleop.link import LINK
from lerobot_blindfold.ui.window import import_pygame

pg = import_pygame()


@pytest.fixture(autouse=True)
def _fresh_link():
    LINK.clear()
    yield
    LINK.clear()


def _sim(tmp_path, **kw) -> BlindfoldSimMazeRobotConfig:
    return BlindfoldSimMazeRobotConfig(calibration_dir=tmp_path / "calib", **kw)


def _wrapped(tmp_path, blindfold=None, window: bool = False, **kw) -> BlindfoldedRobotConfig:
    return BlindfoldedRobotConfig(inner=_sim(tmp_path, **kw), blindfold=blindfold or LocalViewConfig(),
                                  window=window, calibration_dir=tmp_path / "calib")


def _reference(levels: str = "0:200") -> MazeEnv:
    lo, hi = (int(x) for x in levels.split(":"))
    env = MazeEnv(num_levels=hi - lo, start_level=lo, seed_to_level="index", render_mode="rgb_array")
    env.reset(seed=0)
    return env


def test_sim_robot_is_the_env(tmp_path) -> None:
    robot = make_robot_from_config(_sim(tmp_path, levels="5:10"))
    assert robot.observation_features == {"pixels": (64, 64, 3)} and robot.action_features == {"action": float}
    ref = _reference("5:10")
    robot.connect()
    try:
        assert robot.level == 5
        rng = np.random.default_rng(0)
        for _ in range(60):
            assert np.array_equal(robot.get_observation()["pixels"], ref.core.observe()[0])
            a = int(rng.choice([1, 3, 5, 7]))
            robot.send_action({"action": float(a)})
            _, _, term, trunc, _ = ref.step(a)
            if term or trunc:
                ref.reset()
        before = robot.get_observation()["pixels"].copy()
        steps = robot.steps
        robot.send_action({"action": 4.0})  # the no-op leaves the game as it is
        assert robot.steps == steps and np.array_equal(robot.get_observation()["pixels"], before)
        for bad in (15.0, 2.5, -1.0):
            with pytest.raises(ValueError, match="not a Procgen action index"):
                robot.send_action({"action": bad})
        with pytest.raises(KeyError, match="'action'"):
            robot.send_action({"move": 1.0})
    finally:
        robot.disconnect()


def test_sim_robot_starts_the_next_level_at_the_goal(tmp_path) -> None:
    robot = make_robot_from_config(_sim(tmp_path, levels="0:3"))
    robot.connect()
    robot.send_action({"action": 5.0})  # level 0: the cheese is right above
    assert (robot.episode, robot.level, robot.steps) == (1, 1, 0)
    robot.disconnect()


def test_wrapper_returns_raw_and_shows_the_mask(tmp_path) -> None:
    robot = make_robot_from_config(_wrapped(tmp_path, window=True))
    assert robot.name == "blindfold_sim_maze" and robot.observation_features == {"pixels": (64, 64, 3)}
    robot.connect()
    try:
        ref = _reference()
        for a in (5, 7, 7, 3, 1, 5):  # level 0 ends at once, then level 1
            obs = robot.get_observation()
            raw = ref.core.observe()[0]
            assert np.array_equal(obs["pixels"], raw)  # the dataset gets the raw frame
            row, col = ref.agent_pixel(64)
            masked = local_view(raw, (row / 64, col / 64), 1 / 8)
            assert not np.array_equal(masked, raw)
            frame = LINK.current()
            assert np.array_equal(frame.view["pixels"], masked)  # the operator gets the mask
            assert frame.view["pixels"] is not obs["pixels"]
            assert np.array_equal(robot.window.shown(), frame.view["render"])  # the window: the masked render
            assert robot.window.shown()[0, 0].tolist() == [0, 0, 0]
            robot.send_action({"action": float(a)})
            _, _, term, trunc, _ = ref.step(a)
            if term or trunc:
                ref.reset()
    finally:
        robot.disconnect()
    assert robot.window is None and not robot.is_connected


def test_display_function_gets_masked_images_and_is_restored(tmp_path, monkeypatch) -> None:
    import lerobot.scripts.lerobot_record as lerobot_record

    seen: list[dict[str, Any]] = []

    def capture(display_mode, observation=None, action=None, compress_images=False):
        seen.append({"mode": display_mode, "observation": observation, "action": action})

    monkeypatch.setattr(lerobot_record, "log_visualization_data", capture)
    robot = make_robot_from_config(_wrapped(tmp_path))
    robot.connect()
    assert lerobot_record.log_visualization_data is not capture
    obs = robot.get_observation()
    raw = obs["pixels"].copy()
    lerobot_record.log_visualization_data("rerun", observation=obs, action={"action": 5.0})
    assert np.array_equal(seen[-1]["observation"]["pixels"], LINK.current().view["pixels"])
    assert not np.array_equal(seen[-1]["observation"]["pixels"], raw)
    assert np.array_equal(obs["pixels"], raw)  # the recorded dict is untouched
    # an image a processor changed is blindfolded afresh
    flipped = {"pixels": raw[::-1].copy()}
    lerobot_record.log_visualization_data("rerun", flipped, {"action": 5.0})
    center = LINK.current().view["agent_center"]
    assert np.array_equal(seen[-1]["observation"]["pixels"], local_view(raw[::-1], tuple(center), 1 / 8))
    robot.disconnect()
    assert lerobot_record.log_visualization_data is capture


# A camera robot with no game: what a real robot looks like to the wrapper.
@RobotConfig.register_subclass("test_camera_robot")
@dataclass(kw_only=True)
class CameraRobotConfig(RobotConfig):
    pass


class CameraRobot(Robot):
    config_class = CameraRobotConfig
    name = "test_camera_robot"

    def __init__(self, config: CameraRobotConfig) -> None:
        super().__init__(config)
        self.connected = False
        self.frame = np.full((48, 40, 3), 200, np.uint8)
        self.sent: list[dict] = []

    observation_features = property(lambda self: {"wrist": (48, 40, 3), "joint": float})
    action_features = property(lambda self: {"joint": float})
    is_connected = property(lambda self: self.connected)
    is_calibrated = property(lambda self: True)

    def connect(self, calibrate: bool = True) -> None:
        self.connected = True

    def calibrate(self) -> None: ...
    def configure(self) -> None: ...

    def get_observation(self) -> dict:
        return {"wrist": self.frame, "joint": 0.25}

    def send_action(self, action: dict) -> dict:
        self.sent.append(action)
        return action

    def disconnect(self) -> None:
        self.connected = False

    def extra_method(self) -> str:
        return "forwarded"


def test_wrapper_on_a_camera_robot(tmp_path) -> None:
    inner = CameraRobotConfig(calibration_dir=tmp_path)
    with pytest.raises(ValueError, match="no default radius for 'robot'"):
        make_robot_from_config(BlindfoldedRobotConfig(inner=inner, window=False, calibration_dir=tmp_path))
    robot = make_robot_from_config(BlindfoldedRobotConfig(
        inner=inner, blindfold=NoiseConfig(max_noise=50), window=False, calibration_dir=tmp_path))
    robot.connect()
    obs = robot.get_observation()
    assert obs["wrist"] is robot.inner.frame and obs["joint"] == 0.25  # raw, untouched
    noisy = LINK.current().view["wrist"]
    assert noisy.shape == (48, 40, 3) and not np.array_equal(noisy, obs["wrist"])
    assert noisy.min() >= 200 and noisy.max() <= 250
    assert robot.send_action({"joint": 1.0}) == {"joint": 1.0} and robot.inner.sent == [{"joint": 1.0}]
    assert robot.extra_method() == "forwarded"  # anything else goes to the inner robot
    robot.disconnect()
    centred = make_robot_from_config(BlindfoldedRobotConfig(
        inner=inner, blindfold=LocalViewConfig(radius=0.25), center=(0.5, 0.5), window=False,
        calibration_dir=tmp_path))
    centred.connect()
    centred.get_observation()
    view = LINK.current().view["wrist"]
    assert view[24, 20].tolist() == [200, 200, 200] and view[0, 0].tolist() == [0, 0, 0]
    centred.disconnect()
    assert "blindfolded" not in InnerRobotConfig.get_known_choices()
    with pytest.raises(KeyError, match="cannot be blindfolded|not a robot"):
        InnerRobotConfig.get_choice_class("blindfolded")


def _post_key(key: int) -> None:
    pg.event.post(pg.event.Event(pg.KEYDOWN, key=key, mod=0, unicode="", scancode=0))


def test_keyboard_teleop_drives_the_sim_and_owns_the_recording_keys(tmp_path) -> None:
    import lerobot.scripts.lerobot_record as lerobot_record

    original = lerobot_record.init_keyboard_listener
    teleop = make_teleoperator_from_config(BlindfoldKeyboardTeleopConfig(calibration_dir=tmp_path))
    robot = make_robot_from_config(_wrapped(tmp_path, window=True))
    teleop.connect()
    robot.connect()
    try:
        assert lerobot_record.init_keyboard_listener is not original
        listener, events = lerobot_record.init_keyboard_listener()
        pg.event.clear()
        robot.get_observation()
        assert "render" in LINK.current().view  # a person looks at the 512 px render
        assert teleop.get_action() == {"action": 4.0}  # no key this tick: the no-op
        _post_key(pg.K_UP)
        assert teleop.get_action() == {"action": 5.0}
        robot.send_action({"action": 5.0})
        assert robot.inner.episode == 1  # level 0 solved
        assert np.array_equal(teleop.window.shown(), LINK.current().view["render"])
        _post_key(pg.K_RETURN)
        teleop.get_action()
        assert events == {"exit_early": True, "rerecord_episode": False, "stop_recording": False}
        _post_key(pg.K_BACKSPACE)
        teleop.get_action()
        assert events["rerecord_episode"]
        _post_key(pg.K_ESCAPE)
        teleop.get_action()
        assert events["stop_recording"]
        listener.stop()
        assert lerobot_record.init_keyboard_listener is original
    finally:
        robot.disconnect()
        teleop.disconnect()
    assert lerobot_record.init_keyboard_listener is original
    assert not LINK.wants_render


@pytest.mark.parametrize("expert", ["informed", "blindfolded", "random"])
def test_scripted_teleop_acts_on_the_published_view(tmp_path, expert: str) -> None:
    teleop = make_teleoperator_from_config(BlindfoldScriptedTeleopConfig(expert=expert, calibration_dir=tmp_path))
    robot = make_robot_from_config(_wrapped(tmp_path, levels="1:3"))
    teleop.connect()
    with pytest.raises(RuntimeError, match="no operator view"):
        teleop.get_action()
    robot.connect()
    moves = []
    for _ in range(120):
        robot.get_observation()
        action = teleop.get_action()
        moves.append(action["action"])
        robot.send_action(action)
        if robot.inner.episode:
            break
    robot.disconnect()
    teleop.disconnect()
    assert set(moves) <= {1.0, 3.0, 5.0, 7.0}
    if expert != "random":
        assert robot.inner.episode == 1  # level 1 solved (a small maze)
    if expert == "informed":  # the shortest path, as the expert finds it on the env itself
        from lerobot_blindfold.experts.maze import InformedMazeExpert

        ref, informed, path = _reference("1:3"), InformedMazeExpert(), []
        while True:
            path.append(float(informed.act({}, ref)))
            if ref.step(int(path[-1]))[2]:
                break
        assert moves == path


def test_bad_teleop_expert_is_refused() -> None:
    with pytest.raises(ValueError, match="choose one of"):
        BlindfoldScriptedTeleopConfig(expert="human")
