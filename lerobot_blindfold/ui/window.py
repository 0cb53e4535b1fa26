"""The operator's screen: one pygame window per process, shared by the robot wrapper and the teleoperators.

pygame has a single display, so the blindfolded robot (which shows the masked cameras) and a keyboard
teleoperator (which reads keys) share one ``GameWindow``, acquired and released by reference count. The
frame fills the area at the top (square, or ``width`` wide), scaled with nearest-neighbour (1:1 for a 512 px render in a 512 px
window: the shown pixels are the masked view's pixels); a status bar below it holds the counter, so no
text covers the view. pygame is imported when the window opens, never at import time.
"""

from __future__ import annotations

import logging
import os
import time
import warnings
from collections import deque
from typing import Any

import numpy as np

STATUS_HEIGHT = 44  # two lines: the status and the keys
_EVENT_BUFFER = 512


def import_pygame() -> Any:
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    # SDL would draw the window surface through its own GLX context; on a real X display that clashes with
    # MuJoCo's EGL context in the same process (X Error BadAccess in X_GLXMakeCurrent, whichever opens first).
    # A software framebuffer costs nothing at these sizes.
    os.environ.setdefault("SDL_FRAMEBUFFER_ACCELERATION", "0")
    with warnings.catch_warnings():  # pygame 2.6 imports the deprecated pkg_resources
        warnings.simplefilter("ignore", UserWarning)
        import pygame

    return pygame


class GameWindow:
    """A window of ``width`` (default ``size``) x ``size`` px for the view plus a status bar."""

    def __init__(self, size: int = 512, title: str = "lerobot-blindfold", width: int | None = None) -> None:
        if not isinstance(size, int) or size < 64:
            raise ValueError(f"window size={size!r} must be an integer >= 64 (pixels)")
        self.size, self.title = size, title
        self.width = size if width is None else int(width)
        self.pg: Any = None
        self.screen: Any = None
        self.font: Any = None
        self.joysticks: dict[int, Any] = {}
        self.events: deque[Any] = deque(maxlen=_EVENT_BUFFER)  # read by input consumers, dropped otherwise
        self.input_consumers = 0
        self.last_frame: np.ndarray | None = None
        self.last_status = ""
        self.shown_id: object = None

    @property
    def is_open(self) -> bool:
        return self.screen is not None

    def open(self) -> None:
        if self.is_open:
            return
        pg = import_pygame()
        try:
            pg.display.init()
            self.screen = pg.display.set_mode((self.width, self.size + STATUS_HEIGHT))
        except pg.error as e:
            raise RuntimeError(
                f"cannot open the operator window ({e}); on a machine without a display set SDL_VIDEODRIVER=dummy"
            ) from e
        self.pg = pg
        pg.display.set_caption(self.title)
        try:
            pg.font.init()
            self.font = pg.font.Font(None, 20)
        except Exception as e:  # a pygame built without SDL_ttf: the caption still carries the status
            logging.info("operator window without a status font: %s", e)
            self.font = None
        try:
            pg.joystick.init()
            for i in range(pg.joystick.get_count()):
                self._add_joystick(i)
        except pg.error as e:
            logging.info("no gamepad support: %s", e)
        self.screen.fill((0, 0, 0))
        pg.display.flip()

    def _add_joystick(self, index: int) -> None:
        joy = self.pg.joystick.Joystick(index)
        joy.init()
        self.joysticks[joy.get_instance_id()] = joy
        logging.info("gamepad connected: %s", joy.get_name())

    # -- drawing ------------------------------------------------------------------------------------
    def show(self, frame: np.ndarray, status: str = "", frame_id: object = None) -> None:
        """Draw ``frame`` (HxWx3 uint8) fitted into the view area and ``status`` below it."""
        self.open()
        if frame_id is not None and frame_id == self.shown_id and status == self.last_status:
            self.pump()
            return
        frame = np.asarray(frame)
        if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[-1] != 3:
            raise ValueError(f"the window shows HxWx3 uint8 frames, got {frame.dtype} {frame.shape}")
        pg = self.pg
        surface = pg.surfarray.make_surface(np.ascontiguousarray(frame.swapaxes(0, 1)))
        h, w = frame.shape[:2]
        scale = min(self.size / h, self.width / w)
        out_w, out_h = max(1, round(w * scale)), max(1, round(h * scale))
        if (out_w, out_h) != (w, h):
            surface = pg.transform.scale(surface, (out_w, out_h))
        self.screen.fill((0, 0, 0))
        self.screen.blit(surface, ((self.width - out_w) // 2, (self.size - out_h) // 2))
        self._draw_status(status)
        pg.display.flip()
        self.last_frame, self.last_status, self.shown_id = frame, status, frame_id
        self.pump()

    def _draw_status(self, status: str) -> None:
        """Up to two lines under the view: the status, then (after a newline) the keys; the caption gets line 1."""
        pg = self.pg
        bar = pg.Rect(0, self.size, self.width, STATUS_HEIGHT)
        self.screen.fill((24, 24, 24), bar)
        lines = status.split("\n")[:2] if status else []
        if self.font is not None:
            for i, line in enumerate(lines):
                text = self.font.render(line, True, (230, 230, 230) if i == 0 else (160, 200, 255))
                self.screen.blit(text, (8, self.size + 4 + i * (STATUS_HEIGHT // 2)))
        pg.display.set_caption(f"{self.title} - {lines[0]}" if lines else self.title)

    def shown(self) -> np.ndarray:
        """The view area as displayed (size x width x 3), read back from the window surface."""
        if not self.is_open:
            raise RuntimeError("the operator window is not open")
        pixels = self.pg.surfarray.array3d(self.screen)  # (W, H, 3)
        return np.ascontiguousarray(pixels.swapaxes(0, 1)[: self.size, : self.width])

    # -- events -------------------------------------------------------------------------------------
    def pump(self) -> None:
        """Move pygame's events into the buffer (and keep the window responsive)."""
        if not self.is_open:
            return
        for event in self.pg.event.get():
            self._handle(event)

    def _handle(self, event: Any) -> None:
        pg = self.pg
        if event.type == pg.JOYDEVICEADDED:
            self._add_joystick(event.device_index)
        elif event.type == pg.JOYDEVICEREMOVED:
            self.joysticks.pop(event.instance_id, None)
        elif event.type in (pg.VIDEOEXPOSE, pg.WINDOWEXPOSED):
            if self.last_frame is not None:
                self.shown_id = None
                self.show(self.last_frame, self.last_status)
        elif self.input_consumers:
            self.events.append(event)

    def take_events(self, wait_s: float = 0.0) -> list[Any]:
        """The buffered events; with ``wait_s`` > 0, wait up to that long for the first one."""
        self.pump()
        deadline = time.monotonic() + wait_s
        while not self.events and time.monotonic() < deadline:
            event = self.pg.event.wait(max(1, int((deadline - time.monotonic()) * 1000)))
            if event.type != self.pg.NOEVENT:
                self._handle(event)
            self.pump()
        out = list(self.events)
        self.events.clear()
        return out

    def close(self) -> None:
        if not self.is_open:
            return
        self.pg.display.quit()
        self.screen = None
        self.joysticks.clear()
        self.events.clear()
        self.last_frame, self.shown_id = None, None


_WINDOW: GameWindow | None = None
_USERS = 0


def acquire_window(size: int = 512, title: str = "lerobot-blindfold", width: int | None = None) -> GameWindow:
    """The process's window (created on first use; a later caller's ``size`` is ignored, with a note)."""
    global _WINDOW, _USERS
    if _WINDOW is None:
        _WINDOW = GameWindow(size, title, width)
    elif size != _WINDOW.size:
        logging.info("operator window is already %d px; ignoring a request for %d px", _WINDOW.size, size)
    _USERS += 1
    return _WINDOW


def release_window(window: GameWindow) -> None:
    """Give the window back; the last user closes it."""
    global _WINDOW, _USERS
    if window is not _WINDOW:
        return
    _USERS = max(0, _USERS - 1)
    if _USERS == 0:
        window.close()
        _WINDOW = None
