"""Human 6-DoF teleoperation of the peg env: keyboard (and a gamepad if one is plugged in), pygame window.

The window (``window_size`` high, twice as wide) shows what the operator may see: the two wrist images of
``view`` side by side, after the blindfold (painted hole, noise), with the step, the felt force and the keys
under them. ``act`` returns the 6-D action of the keys and sticks held at the next control tick (``fps``,
10 Hz), so the person drives the robot in real time as with SERL's SpaceMouse. The episode's clock starts at
the operator's first input (nothing is recorded while they look). Axes are the robot base frame:

    W/S or Up/Down      +x / -x (away from / toward the robot)     R/F   up / down
    A/D or Left/Right   +y / -y                                    Q/E   yaw left / right
    I/K                 pitch + / -                                J/L   roll + / -
    Shift               fine (x0.25)                               Esc   stop recording
    Backspace           start this episode again                   Enter skip it (nothing kept)

With ``assist`` (default), axes the operator does not command are held as the scripted experts hold them: the
peg is levelled (roll/pitch back to vertical) and x, y and yaw stay where the operator left them. Without it a
full-speed descent drifts ~3 mm sideways over 7 cm and a few yaw steps tilt the peg, enough to jam it.

Gamepad: left stick x/y, right stick vertical = z, right stick horizontal = yaw, shoulder buttons = roll.
Held keys are tracked from key events (not ``pygame.key.get_pressed``), so tests can drive the expert with
posted events under ``SDL_VIDEODRIVER=dummy``.
"""

from __future__ import annotations

import time
from typing import Any, ClassVar

import numpy as np

from lerobot_blindfold.peg.controller import ACTION_SCALE_POS, ACTION_SCALE_ROT
from lerobot_blindfold.peg.scene import WRIST_CAMERAS
from lerobot_blindfold.peg.shapes import quat_yaw
from lerobot_blindfold.ui.window import GameWindow, acquire_window, import_pygame, release_window

from .base import EpisodeControl, Expert
from .peg import level_action

DEADZONE = 0.15
# key name -> (action index, sign)
KEYMAP: dict[str, tuple[int, float]] = {
    "w": (0, 1.0), "up": (0, 1.0), "s": (0, -1.0), "down": (0, -1.0),
    "a": (1, 1.0), "left": (1, 1.0), "d": (1, -1.0), "right": (1, -1.0),
    "r": (2, 1.0), "f": (2, -1.0),
    "j": (3, 1.0), "l": (3, -1.0),
    "i": (4, 1.0), "k": (4, -1.0),
    "q": (5, 1.0), "e": (5, -1.0),
}
CONTROLS = {"backspace": EpisodeControl.RERECORD, "return": EpisodeControl.SKIP, "enter": EpisodeControl.SKIP}
KEY_HELP = "WASD: x y  R/F: z  Q/E: yaw  I/K J/L: tilt  Shift: fine | Bksp: redo  Enter: skip  Esc: stop"


def view_frame(view: dict[str, Any]) -> np.ndarray:
    """The wrist images of ``view`` side by side (H x 2W x 3 uint8)."""
    missing = [c for c in WRIST_CAMERAS if c not in view]
    if missing:
        raise KeyError(f"the peg teleop needs {missing} in the view; present: {sorted(view)}")
    return np.concatenate([np.asarray(view[c], dtype=np.uint8) for c in WRIST_CAMERAS], axis=1)


class PegKeyboardExpert(Expert):
    """A person driving the Panda from the blindfolded wrist views."""

    needs_render: ClassVar[bool] = False

    def __init__(self, window_size: int = 512, fps: float = 10.0, realtime: bool = True, gain: float = 0.6,
                 fine: float = 0.25, assist: bool = True, start_on_input: bool = True) -> None:
        if fps <= 0 or not 0 < gain <= 1 or not 0 < fine <= 1:
            raise ValueError(f"fps={fps!r} must be > 0, gain={gain!r} and fine={fine!r} in (0, 1]")
        self.window_size, self.fps, self.realtime = window_size, float(fps), realtime
        self.gain, self.fine, self.assist, self.start_on_input = gain, fine, assist, start_on_input
        self.window: GameWindow | None = None
        self.pg: Any = None
        self.held: set[str] = set()
        self.stop = False
        self.control: EpisodeControl | None = None
        self.steps = 0
        self._next_tick = 0.0
        self._hold_xy: np.ndarray | None = None  # where x, y are held while not commanded
        self._hold_yaw: float | None = None  # and yaw

    def reset(self, seed: int) -> None:
        self.held.clear()
        self.steps = 0
        self._next_tick = 0.0
        self.control = None
        self._hold_xy = self._hold_yaw = None

    def open(self) -> GameWindow:
        if self.window is None:
            self.window = acquire_window(self.window_size, "blindfolded peg insertion", width=2 * self.window_size)
            self.window.input_consumers += 1
        self.window.open()
        self.pg = import_pygame()
        return self.window

    def feed(self, event: Any) -> None:
        """Update the held keys from one pygame event."""
        pg = self.pg
        if event.type == pg.QUIT:
            self.stop = True
        elif event.type in (pg.KEYDOWN, pg.KEYUP):
            name = pg.key.name(event.key)
            if event.type == pg.KEYDOWN and name == "escape":
                self.stop = True
            elif event.type == pg.KEYDOWN and name in CONTROLS:
                self.control = CONTROLS[name]
            elif event.type == pg.KEYDOWN:
                self.held.add(name)
            else:
                self.held.discard(name)

    def action(self, state: np.ndarray | None = None) -> np.ndarray:
        """The 6-D action of what is held now (keys, then gamepad sticks added); with ``assist`` and the robot
        ``state`` (``agent_pos``), the uncommanded axes are held (see the module docstring)."""
        a = self._commanded()
        if self.assist and state is not None:
            a = self._hold(a, np.asarray(state, dtype=np.float64))
        return np.clip(a, -1, 1).astype(np.float32)

    def _hold(self, a: np.ndarray, state: np.ndarray) -> np.ndarray:
        pos, quat = state[:3], state[3:7]
        if a[0] == 0 and a[1] == 0:
            if self._hold_xy is None:
                self._hold_xy = pos[:2].copy()
            a[:2] = (self._hold_xy - pos[:2]) / ACTION_SCALE_POS
        else:
            self._hold_xy = None
        if a[3] == 0 and a[4] == 0:
            a[3:5] = level_action(quat)
        yaw = float(quat_yaw(quat))
        if a[5] == 0:
            if self._hold_yaw is None:
                self._hold_yaw = yaw
            a[5] = float(np.angle(np.exp(1j * (self._hold_yaw - yaw)))) / ACTION_SCALE_ROT
        else:
            self._hold_yaw = None
        return a

    def _commanded(self) -> np.ndarray:
        a = np.zeros(6)
        for name in self.held:
            if name in KEYMAP:
                idx, sign = KEYMAP[name]
                a[idx] += sign
        a = np.clip(a, -1, 1) * self.gain
        if self.window is not None:
            for joy in self.window.joysticks.values():
                a += self._stick(joy)
        if "left shift" in self.held or "right shift" in self.held:
            a *= self.fine
        return np.clip(a, -1, 1)

    @staticmethod
    def _stick(joy: Any) -> np.ndarray:
        def axis(i: int) -> float:
            v = float(joy.get_axis(i)) if i < joy.get_numaxes() else 0.0
            return 0.0 if abs(v) < DEADZONE else v

        a = np.zeros(6)
        a[0], a[1] = -axis(1), -axis(0)  # left stick: forward = +x, left = +y
        a[2], a[5] = -axis(4 if joy.get_numaxes() > 4 else 3), -axis(3 if joy.get_numaxes() > 4 else 2)
        if joy.get_numbuttons() > 5:
            a[3] = float(joy.get_button(5)) - float(joy.get_button(4))
        return a

    def act(self, view: dict[str, Any], env: Any | None = None) -> np.ndarray | EpisodeControl | None:
        window = self.open()
        state = view.get("agent_pos")
        force = np.asarray(state if state is not None else np.zeros(19))[13:16]
        frame = view_frame(view)
        if self.steps == 0 and self.start_on_input:
            window.show(frame, f"press a key to start  |F| {np.linalg.norm(force):4.1f} N\n{KEY_HELP}")
            while not (self.stop or self.control or np.any(self._commanded())):
                for event in window.take_events(wait_s=0.05):
                    self.feed(event)
            self._next_tick = 0.0  # the clock starts now
        window.show(frame, f"step {self.steps}  |F| {np.linalg.norm(force):4.1f} N\n{KEY_HELP}")
        now = time.monotonic()
        if self._next_tick == 0.0:
            self._next_tick = now
        wait = max(0.0, self._next_tick - now) if self.realtime else 0.0
        for event in window.take_events(wait_s=wait):
            self.feed(event)
        if self.realtime:  # sleep out the rest of the tick, still reading keys
            while time.monotonic() < self._next_tick:
                for event in window.take_events(wait_s=self._next_tick - time.monotonic()):
                    self.feed(event)
            self._next_tick = max(self._next_tick + 1.0 / self.fps, time.monotonic())
        if self.stop:
            return None
        if self.control is not None:
            control, self.control = self.control, None
            self.held.clear()
            return control
        self.steps += 1
        return self.action(state)

    def close(self) -> None:
        if self.window is not None:
            self.window.input_consumers = max(0, self.window.input_consumers - 1)
            release_window(self.window)
            self.window = None
