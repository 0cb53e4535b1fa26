"""The human expert: a person plays the blindfolded view in a pygame window, one env step per key press.

As in the authors' GUI, the window shows the 512 px render *after* the blindfold (``view["render"]``,
which the recorder adds because ``needs_render`` is True) and ``act`` waits for a key: arrows for maze; heist
also takes diagonals (two arrows together, or Q/E/Z/C); a gamepad's hat or stick works too. Backspace starts
the episode again (``EpisodeControl.RERECORD``), Enter skips it (``SKIP``: nothing of it is kept), Esc or
closing the window returns None, which stops the recording. A status bar under the view shows the episode,
the level (from ``set_status``), the step and the keys.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from lerobot_blindfold.ui.game_input import Command, GameInput, check_game
from lerobot_blindfold.ui.window import GameWindow, acquire_window, import_pygame, release_window

from .base import EpisodeControl, Expert

KEY_HELP = {"maze": "arrows: move", "heist": "arrows/QEZC: move"}
CONTROL_HELP = "Bksp: redo  Enter: skip  Esc: stop"


class HumanGameExpert(Expert):
    """A person at the keyboard or gamepad, shown the operator's (blindfolded) view."""

    needs_render = True

    def __init__(
        self, game: str, window_size: int = 512, chord_ms: float = 50.0, max_wait_s: float | None = None
    ) -> None:
        self.game = check_game(game)
        self.window_size = window_size
        self.chord_ms = chord_ms
        self.max_wait_s = max_wait_s
        """Raise TimeoutError when no key comes within this many seconds (None: wait for ever)."""
        self.window: GameWindow | None = None
        self.input: GameInput | None = None
        self.episode = 0
        self.steps = 0
        self.status = ""

    # -- recorder hooks -----------------------------------------------------------------------------
    def reset(self, seed: int) -> None:
        self.episode += 1
        self.steps = 0
        if self.input is not None:
            self.input.held.clear()  # keys held across the level change are not a new press

    def set_status(self, text: str) -> None:
        """What the recorder wants the person to know about the episode (the level seed, ...)."""
        self.status = str(text)

    def status_line(self) -> str:
        middle = f"  {self.status}" if self.status else ""
        return f"episode {self.episode}{middle}  step {self.steps}"

    # -- window -------------------------------------------------------------------------------------
    def open(self) -> GameWindow:
        """Open the window now (``act`` does it on first use); returns it."""
        if self.window is None:
            self.window = acquire_window(self.window_size, f"blindfolded {self.game}")
            self.window.input_consumers += 1
        self.window.open()
        if self.input is None:
            self.input = GameInput(self.game, import_pygame(), chord_ms=self.chord_ms)
        return self.window

    def act(self, view: dict[str, np.ndarray], env: Any | None = None) -> int | None:
        window = self.open()
        assert self.input is not None
        frame = view.get("render", view.get("pixels"))
        if frame is None:
            raise KeyError(f"the human expert needs view['render'] or view['pixels']; present: {sorted(view)}")
        window.show(frame, f"{self.status_line()}\n{KEY_HELP[self.game]}  {CONTROL_HELP}")
        deadline = None if self.max_wait_s is None else time.monotonic() + self.max_wait_s
        wait_s = 0.0
        while True:
            for event in window.take_events(wait_s=wait_s):
                self.input.feed(event)
            self.input.poll()
            while (out := self.input.pop()) is not None:
                if out is Command.STOP:
                    return None
                if isinstance(out, int):
                    self.steps += 1
                    return out
                if out is Command.RERECORD:
                    return EpisodeControl.RERECORD
                if out is Command.NEXT:
                    return EpisodeControl.SKIP
            if deadline is not None and time.monotonic() >= deadline:
                raise TimeoutError(f"no key press within max_wait_s={self.max_wait_s} s")
            pending = self.input.pending_s()
            wait_s = 0.1 if pending is None else max(pending, 0.001)  # sleep until a key or a chord closes

    def close(self) -> None:
        if self.window is not None:
            self.window.input_consumers = max(0, self.window.input_consumers - 1)
            release_window(self.window)
            self.window = None
