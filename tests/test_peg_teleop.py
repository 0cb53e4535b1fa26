"""Peg teleop headless (SDL dummy driver): injected keys become 6-D actions, the window shows the masked view."""

from __future__ import annotations

import importlib.util
import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # before pygame opens a display
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

if importlib.util.find_spec("gym_hil") is None:
    pytest.skip("the peg env loads the Panda from gym-hil (pip install --no-deps gym-hil)", allow_module_level=True)

from lerobot_blindfold.peg.env import PegInsertionEnv  # noqa: E402
from lerobot_blindfold.peg.mask import apply_hole_mask, operator_view  # noqa: E402
from lerobot_blindfold.peg.teleop import PegKeyboardExpert, view_frame  # noqa: E402
from lerobot_blindfold.teleop.window import import_pygame  # noqa: E402

pg = import_pygame()


def _key(key: int, up: bool = False) -> None:
    pg.event.post(pg.event.Event(pg.KEYUP if up else pg.KEYDOWN, key=key, mod=0, unicode="", scancode=0))


@pytest.fixture
def expert():
    e = PegKeyboardExpert(realtime=False, gain=1.0)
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
    assert frame.shape == (128, 256, 3)
    # the frame is scaled 2x into the 512 px window, centred vertically
    top = (512 - 256) // 2
    np.testing.assert_array_equal(shown[top:top + 256:2, ::2], frame)


def test_escape_stops_the_recording(expert: PegKeyboardExpert, view: dict) -> None:
    _key(pg.K_ESCAPE)
    assert expert.act(view) is None
