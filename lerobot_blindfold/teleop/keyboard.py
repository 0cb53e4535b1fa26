"""``BlindfoldKeyboardTeleop``: a person plays a game robot in the operator window (a LeRobot ``Teleoperator``).

Each ``get_action`` shows the view the robot published for this tick (masked under
``--robot.type=blindfolded``), reads the window's keys and returns ``{"action": Procgen index}``: the next
press (presses are queued, none is lost between ticks), or the no-op 4 when there was none (or, with
``wait_for_key``, waits for one).

Recording controls. ``lerobot-record`` starts a global key listener (pynput) where Right/Left end and
re-record episodes and Esc stops: the very keys the game uses. When ``recording_keys`` is on, ``connect``
replaces ``init_keyboard_listener`` in ``lerobot.scripts.lerobot_record`` (the record loop looks the name up
at call time, after the teleoperator has connected) by one that keeps LeRobot's events dict and any
terminal listener but drops a global pynput listener; the window then sets those events itself: Enter =
end the episode, Backspace = re-record, Esc or closing the window = stop. ``disconnect`` restores it.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from lerobot.teleoperators.teleoperator import Teleoperator

from lerobot_blindfold.lerobot_patches import rebind
from lerobot_blindfold.ui.game_input import NOOP, Command, GameInput, check_game
from lerobot_blindfold.ui.window import GameWindow, acquire_window, import_pygame, release_window

from .config_keyboard import BlindfoldKeyboardTeleopConfig
from .link import LINK

RECORD_MODULE = "lerobot.scripts.lerobot_record"


class _Listener:
    """What our ``init_keyboard_listener`` returns: stops LeRobot's terminal listener if one was kept."""

    def __init__(self, inner: Any, on_stop: Any) -> None:
        self.inner, self.on_stop = inner, on_stop

    def stop(self) -> None:
        if self.inner is not None:
            self.inner.stop()
        self.on_stop()


class BlindfoldKeyboardTeleop(Teleoperator):
    config_class = BlindfoldKeyboardTeleopConfig
    name = "blindfold_keyboard"

    def __init__(self, config: BlindfoldKeyboardTeleopConfig) -> None:
        super().__init__(config)
        self.config = config
        if config.game is not None:
            check_game(config.game)
        self.window: GameWindow | None = None
        self.input: GameInput | None = None
        self.events: dict[str, bool] | None = None  # LeRobot's recording events, when we own them
        self._patched: Callable[[], None] | None = None  # undoes the rebinding
        self.stopped = False

    @property
    def action_features(self) -> dict:
        return {"action": float}

    @property
    def feedback_features(self) -> dict:
        return {}

    @property
    def is_connected(self) -> bool:
        return self.window is not None

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        pass

    def configure(self) -> None:
        pass

    def connect(self, calibrate: bool = True) -> None:
        if self.window is not None:
            return
        self.window = acquire_window(self.config.window_size, "blindfold keyboard")
        self.window.input_consumers += 1
        self.window.open()
        LINK.request_render()  # a person looks at the 512 px render, as in the authors' GUI
        if self.config.recording_keys:
            self._take_recording_keys()

    # -- LeRobot's recording controls -------------------------------------------------------------------
    def _take_recording_keys(self) -> None:
        def make(original: Any) -> Any:
            def init_keyboard_listener() -> tuple[Any, dict[str, bool]]:
                listener, events = original()
                if listener is not None and type(listener).__name__ != "TerminalKeyListener":
                    listener.stop()  # a global listener: it would see the arrow keys
                    logging.warning("LeRobot's global key listener is off while the game window has the keyboard: "
                                    "Enter = next episode, Backspace = re-record, Esc = stop")
                    listener = None
                self.events = events
                return _Listener(listener, self._restore_recording_keys), events

            return init_keyboard_listener

        self._patched = rebind(RECORD_MODULE, "init_keyboard_listener", make)  # None: not inside lerobot-record

    def _restore_recording_keys(self) -> None:
        if self._patched is not None:
            self._patched()
            self._patched = None

    def _command(self, command: Command) -> None:
        if command is Command.STOP:
            self.stopped = True
        if self.events is None:
            if command is Command.STOP:
                logging.warning("stop pressed, but no recorder listens to this window; press Ctrl+C to quit")
            return
        self.events["exit_early"] = True
        if command is Command.STOP:
            self.events["stop_recording"] = True
        elif command is Command.RERECORD:
            self.events["rerecord_episode"] = True

    # -- acting -------------------------------------------------------------------------------------
    def _decoder(self, game: str) -> GameInput:
        if self.input is None:
            self.input = GameInput(check_game(self.config.game or game), import_pygame(), self.config.chord_ms)
        return self.input

    def get_action(self) -> dict[str, Any]:
        if self.window is None:
            raise RuntimeError("blindfold_keyboard teleoperator is not connected; call connect() first")
        frame = LINK.current()
        game = self.config.game or (frame.game if frame is not None else None)
        if game is None:
            raise RuntimeError("blindfold_keyboard needs --teleop.game=maze|heist or a game robot publishing its view")
        decoder = self._decoder(game)
        if frame is not None and (image := frame.display_image()) is not None:
            self.window.show(image, frame.status, frame_id=frame.frame_id)
        wait_s = 0.0
        while True:
            for event in self.window.take_events(wait_s=wait_s):
                decoder.feed(event)
            decoder.poll()
            while (out := decoder.pop()) is not None:
                if isinstance(out, Command):
                    self._command(out)
                else:
                    return {"action": float(out)}
            pending = decoder.pending_s()
            if pending is not None:
                wait_s = max(pending, 0.001)  # a chord is open: it closes within chord_ms
            elif self.config.wait_for_key and not self.stopped and not (self.events or {}).get("exit_early"):
                wait_s = 0.1
            else:
                return {"action": float(NOOP)}

    def send_feedback(self, feedback: dict[str, Any]) -> None:
        pass

    def disconnect(self) -> None:
        self._restore_recording_keys()
        if self.window is not None:
            LINK.release_render()
            self.window.input_consumers = max(0, self.window.input_consumers - 1)
            release_window(self.window)
            self.window = None
        self.input = None

