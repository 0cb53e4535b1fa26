"""Game controls decoded to Procgen action indices: arrows, heist diagonals, a gamepad's hat or stick.

One press is one action (the authors' GUI steps the env once per key click). Maze knows the four arrows
(LEFT 1, DOWN 3, UP 5, RIGHT 7). Heist adds the diagonals: two arrows pressed together (within
``chord_ms``, or one pressed while another is held), or Q/E/Z/C = up-left 2 / up-right 8 / down-left 0 /
down-right 6. A gamepad's hat or left stick moves the same way (a stick step fires when it leaves the centre
or changes direction). Esc or closing the window is STOP; Enter is NEXT (end the episode), Backspace is
RERECORD: LeRobot's recording controls, moved off the arrow keys the game needs.

The decoder works on pygame events but never imports pygame itself: the caller passes the event constants.
"""

from __future__ import annotations

import enum
import time
from collections import deque
from typing import Any

from lerobot_blindfold.procgen.gym_env import REDUCED_ACTIONS

NOOP = 4
GAMES = tuple(REDUCED_ACTIONS)  # the Procgen games: one move per key press
ARROWS: dict[str, tuple[int, int]] = {"left": (-1, 0), "right": (1, 0), "up": (0, 1), "down": (0, -1)}
HEIST_DIAGONAL_KEYS: dict[str, tuple[int, int]] = {"q": (-1, 1), "e": (1, 1), "z": (-1, -1), "c": (1, -1)}


class Command(enum.Enum):
    STOP = "stop"
    NEXT = "next"
    RERECORD = "rerecord"


def direction_action(dx: int, dy: int) -> int:
    """Procgen's index of a move (y up): (-1,-1) 0, (-1,0) 1, (-1,1) 2, (0,-1) 3, (0,0) 4 ... (1,1) 8."""
    if dx not in (-1, 0, 1) or dy not in (-1, 0, 1):
        raise ValueError(f"direction ({dx}, {dy}) must have components in -1, 0, 1")
    return (dx + 1) * 3 + (dy + 1)


def check_game(game: str) -> str:
    if game not in GAMES:
        raise ValueError(f"game={game!r} has no keyboard controls; choose one of {list(GAMES)}")
    return game


def _sign(v: float, threshold: float) -> int:
    return 0 if abs(v) < threshold else (1 if v > 0 else -1)


class GameInput:
    """Feed it pygame events; pop actions (ints) and commands in the order they were made."""

    def __init__(self, game: str, pg: Any, chord_ms: float = 50.0, stick_threshold: float = 0.5) -> None:
        self.game = check_game(game)
        self.diagonals = direction_action(-1, 1) in REDUCED_ACTIONS[game]  # heist's reduced set has them
        self.chord_s = max(0.0, chord_ms) / 1000.0
        self.threshold = stick_threshold
        self.pg = pg
        self.keys = {
            pg.K_LEFT: "left", pg.K_RIGHT: "right", pg.K_UP: "up", pg.K_DOWN: "down",
            pg.K_q: "q", pg.K_e: "e", pg.K_z: "z", pg.K_c: "c",
        }
        self.out: deque[int | Command] = deque()
        self.held: set[str] = set()
        self.chord: set[str] = set()
        self.chord_deadline: float | None = None
        self.axes: dict[int, list[float]] = {}
        self.stick: dict[int, tuple[int, int]] = {}

    # -- decoding -----------------------------------------------------------------------------------
    def _emit_move(self, dx: int, dy: int) -> None:
        if (dx, dy) == (0, 0):
            return  # an empty key state is not a step (as in the GUI)
        if not self.diagonals and dx and dy:
            return  # maze has no diagonals: ignore rather than guess
        self.out.append(direction_action(dx, dy))

    def _flush_chord(self) -> None:
        keys = self.chord | self.held
        self.chord, self.chord_deadline = set(), None
        dx = ("right" in keys) - ("left" in keys)
        dy = ("up" in keys) - ("down" in keys)
        self._emit_move(dx, dy)

    def feed(self, event: Any, now: float | None = None) -> None:
        pg = self.pg
        now = time.monotonic() if now is None else now
        if event.type == pg.QUIT:
            self.out.append(Command.STOP)
        elif event.type == pg.KEYDOWN:
            if event.key == pg.K_ESCAPE:
                self.out.append(Command.STOP)
            elif event.key in (pg.K_RETURN, pg.K_KP_ENTER):
                self.out.append(Command.NEXT)
            elif event.key == pg.K_BACKSPACE:
                self.out.append(Command.RERECORD)
            name = self.keys.get(event.key)
            if name in ARROWS:
                self.held.add(name)
                if not self.diagonals:
                    self._emit_move(*ARROWS[name])
                else:
                    self.chord.add(name)
                    if self.chord_deadline is None:
                        self.chord_deadline = now + self.chord_s
            elif name in HEIST_DIAGONAL_KEYS and self.diagonals:
                if self.chord_deadline is not None:
                    self._flush_chord()
                self._emit_move(*HEIST_DIAGONAL_KEYS[name])
        elif event.type == pg.KEYUP:
            self.held.discard(self.keys.get(event.key, ""))
        elif event.type == pg.JOYHATMOTION:
            dx, dy = (int(v) for v in event.value)
            self._emit_move(dx, dy)
        elif event.type == pg.JOYAXISMOTION and event.axis in (0, 1):
            joy = int(getattr(event, "instance_id", getattr(event, "joy", 0)))
            axes = self.axes.setdefault(joy, [0.0, 0.0])
            axes[event.axis] = float(event.value)
            dx, dy = _sign(axes[0], self.threshold), -_sign(axes[1], self.threshold)  # stick y is down
            if not self.diagonals and dx and dy:  # maze: the stronger axis wins
                if abs(axes[0]) >= abs(axes[1]):
                    dy = 0
                else:
                    dx = 0
            if (dx, dy) != self.stick.get(joy, (0, 0)):
                self.stick[joy] = (dx, dy)
                self._emit_move(dx, dy)
        self.poll(now)

    def poll(self, now: float | None = None) -> None:
        """Close a heist chord whose window has passed."""
        now = time.monotonic() if now is None else now
        if self.chord_deadline is not None and now >= self.chord_deadline:
            self._flush_chord()

    def pending_s(self, now: float | None = None) -> float | None:
        """Seconds until an open chord closes (None when none is open)."""
        if self.chord_deadline is None:
            return None
        return max(0.0, self.chord_deadline - (time.monotonic() if now is None else now))

    def pop(self) -> int | Command | None:
        return self.out.popleft() if self.out else None
