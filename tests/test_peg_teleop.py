"""Peg teleop headless (SDL dummy driver): injected keys become 6-D actions, the window shows the masked view,
uncommanded axes are held as the experts hold them, and the clock starts at the first input."""

from __future__ import annotations

import importlib.util
import os
import threading
import time

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # before pygame opens a display
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

if importlib.util.find_spec("gym_hil") is None:
    pytest.skip("the peg env loads the Panda from gym-hil (pip install --no-deps gym-hil)", allow_module_level=True)

from lerobot_blindfold.experts.base import EpisodeControl  # noqa: E402
from lerobot_blindfold.peg.env import PegInsertionEnv  # noqa: E402
from lerobot_blindfold.peg.mask import apply_hole_mask, operator_view  # noqa: E402
from lerobot_blindfold.peg.shapes import quat_yaw  # noqa: E402
from lerobot_blindfold.experts.peg_human import PegKeyboardExpert, view_frame  # noqa: E402
from lerobot_blindfold.ui.window import import_pygame  # noqa: E402

pg = import_pygame()


def _key(key: int, up: bool = False) -> None:
    pg.event.post(pg.event.Event(pg.KEYUP if up else pg.KEYDOWN, key=key, mod=0, unicode="", scancode=0))


@pytest.fixture
def expert():
    e = PegKeyboardExpert(realtime=False, gain=1.0, assist=False, start_on_input=False)
    e.open()
    pg.event.clear()
    yield e
    e.close()


@pytest.fixture(scope="module")
def view() -> dict:
    env = PegInsertionEnv(shape="star")
    obs, _ = env.reset(seed=0)
    return apply_hole_mask(operator_view(env, obs))


def test_held_keys_drive_all_six_axes(expert: PegKeyboardExpert, view: dict) -> None:
    assert np.all(expert.act(view) == 0)
    for key in (pg.K_w, pg.K_a, pg.K_f, pg.K_q, pg.K_i, pg.K_l):
        _key(key)
    np.testing.assert_array_equal(expert.act(view), [1, 1, -1, -1, 1, 1])
    np.testing.assert_array_equal(expert.act(view), [1, 1, -1, -1, 1, 1])  # still held at the next tick
    for key in (pg.K_w, pg.K_a, pg.K_i, pg.K_l):
        _key(key, up=True)
    _key(pg.K_LSHIFT)
    np.testing.assert_allclose(expert.act(view), [0, 0, -0.25, 0, 0, 0.25])  # F and Q held, shift: fine
    _key(pg.K_s)
    _key(pg.K_UP)  # opposite keys cancel
    np.testing.assert_allclose(expert.act(view)[0], 0.0)


def test_window_shows_the_blindfolded_wrist_views(expert: PegKeyboardExpert, view: dict) -> None:
    expert.act(view)
    shown = expert.window.shown()
    frame = view_frame(view)
    assert frame.shape == (128, 256, 3) and shown.shape == (512, 1024, 3)
    # the window is twice as wide as high: the two views fill it, scaled 4x
    np.testing.assert_array_equal(shown[::4, ::4], frame)


def test_escape_stops_the_recording(expert: PegKeyboardExpert, view: dict) -> None:
    _key(pg.K_ESCAPE)
    assert expert.act(view) is None


def _drive(assist: bool, keys: list[int], steps: int, release_after: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Hold ``keys`` for ``steps`` control steps of a real env (released after ``release_after``, then idle);
    returns the start and end ``agent_pos``."""
    env = PegInsertionEnv(shape="square", image_size=32, reset_xy_box_mm=0.0)
    obs, _ = env.reset(seed=2)
    start = obs["agent_pos"].copy()
    e = PegKeyboardExpert(realtime=False, assist=assist, start_on_input=False)
    e.open()
    pg.event.clear()
    for k in keys:
        _key(k)
    for i in range(steps):
        if i == release_after:
            for k in keys:
                _key(k, up=True)
        obs, *_ = env.step(e.act(operator_view(env, obs)))
    e.close()
    env.close()
    return start, obs["agent_pos"]


def test_assist_holds_xy_during_a_fast_descent() -> None:
    drift = {}
    for assist in (False, True):
        start, end = _drive(assist, [pg.K_f], steps=6)
        assert end[2] < start[2] - 0.03  # it went down by several cm
        drift[assist] = np.linalg.norm(end[:2] - start[:2])
    assert drift[False] > 0.001 and drift[True] < 0.0002, drift  # measured: 1.7 mm vs 0.06 mm over 6.5 cm


def test_assist_levels_and_holds_yaw_after_a_twist() -> None:
    tilt, yaw_after = {}, {}  # the peg frame's z is vertical when level: its tilt is 2 asin |(x, y)|
    for assist in (False, True):
        start, end = _drive(assist, [pg.K_q], steps=10, release_after=4)
        w, x, y, _ = end[3:7]
        tilt[assist] = np.rad2deg(2 * np.arcsin(min(1.0, np.hypot(x, y))))
        yaw_after[assist] = np.rad2deg(quat_yaw(end[3:7]) - quat_yaw(start[3:7]))
    assert tilt[False] > 0.3 and tilt[True] < 0.05, tilt  # measured: 0.54 deg vs 0.003 deg
    assert 5.0 < yaw_after[True] < 12.0, yaw_after  # the 4 commanded steps turn it, then it stays


def test_clock_starts_at_the_first_input() -> None:
    env = PegInsertionEnv(shape="star")
    obs, _ = env.reset(seed=0)
    view = apply_hole_mask(operator_view(env, obs))
    e = PegKeyboardExpert(realtime=False, gain=1.0)
    e.open()
    pg.event.clear()
    timer = threading.Timer(0.3, _key, args=(pg.K_w,))
    start = time.monotonic()
    timer.start()
    action = e.act(view)
    assert time.monotonic() - start >= 0.25  # it waited for the key instead of recording idle frames
    assert action[0] == 1.0 and e.steps == 1
    assert "press a key to start" not in pg.display.get_caption()[0]
    e.close()


def test_backspace_and_enter_rerecord_and_skip(expert: PegKeyboardExpert, view: dict) -> None:
    _key(pg.K_BACKSPACE)
    assert expert.act(view) is EpisodeControl.RERECORD
    _key(pg.K_RETURN)
    assert expert.act(view) is EpisodeControl.SKIP
    assert expert.act(view) is not None and expert.act(view).shape == (6,)  # back to actions
