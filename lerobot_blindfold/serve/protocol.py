"""The participant's websocket protocol: small JSON messages in, one binary frame per step out.

Client -> server (text, JSON, at most ``MAX_MESSAGE_BYTES``)::

    {"type": "consent", "version": "<the study's consent_version>"}
    {"type": "next"}                                   start (or continue with) the next level
    {"type": "move", "move": "up", "seq": 7, "lat": 23.5}
    {"type": "redo", "seq": 7}   {"type": "skip", "seq": 7}      Backspace / Enter of the pygame GUI
    {"type": "ack", "seq": 9, "lat": 20.1}            the episode's last frame was drawn

``seq`` is the number of the frame the key was pressed on (a key on a stale frame is out of turn: one step per
key press, in order); ``lat`` is the client's key-to-frame time of the previous step, in ms.

Server -> client: JSON text (``hello``, ``episode_end``, ``error``) and binary frames: a 4-byte big-endian
header length, the JSON header (seq, step, limit, done, progress), then the encoded image. Nothing in any
message names a level seed or holds the map: the browser learns the level only from the blindfolded image.
"""

from __future__ import annotations

import json
import math
import time
from typing import Any

from lerobot_blindfold.procgen.gym_env import REDUCED_ACTIONS
from lerobot_blindfold.ui.game_input import ARROWS, HEIST_DIAGONAL_KEYS, direction_action

MAX_MESSAGE_BYTES = 1024  # the largest valid message is ~80 bytes; anything bigger is refused with an error
TRANSPORT_MAX_BYTES = 16 * 1024  # the websocket layer closes the connection (1009) on a frame above this
MAX_LATENCY_MS = 600_000.0
MAX_SEQ = 2**53  # frame numbers a JavaScript number holds exactly
MESSAGE_RATE, MESSAGE_BURST = 30.0, 60.0  # per participant: messages a second on average, and in a burst

# Move names -> Procgen action indices: the pygame window's keys (ui/game_input.py) under the browser's names.
_DIAGONALS = {"up_left": HEIST_DIAGONAL_KEYS["q"], "up_right": HEIST_DIAGONAL_KEYS["e"],
              "down_left": HEIST_DIAGONAL_KEYS["z"], "down_right": HEIST_DIAGONAL_KEYS["c"]}
# A game's moves are the ones of its reduced action set (maze: the arrows; heist: the diagonals too).
MOVES: dict[str, dict[str, int]] = {
    game: {name: direction_action(*d) for name, d in {**ARROWS, **_DIAGONALS}.items() if direction_action(*d) in moves}
    for game, moves in REDUCED_ACTIONS.items()
}

_NUMBER = (int, float)
SCHEMAS: dict[str, dict[str, tuple[type, ...]]] = {  # field -> accepted types (None allowed where listed)
    "consent": {"version": (str,)},
    "next": {},
    "move": {"move": (str,), "seq": (int,), "lat": (*_NUMBER, type(None))},
    "redo": {"seq": (int,), "lat": (*_NUMBER, type(None))},
    "skip": {"seq": (int,), "lat": (*_NUMBER, type(None))},
    "ack": {"seq": (int,), "lat": (*_NUMBER, type(None))},
}
OPTIONAL = {"lat"}


class ProtocolError(ValueError):
    """A message the server refuses; the client gets its text, the session goes on."""


def _shown(value: Any) -> str:
    """A client's value in an error message: its repr, cut short (a message may hold anything JSON can)."""
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def parse(text: str) -> dict[str, Any]:
    """A client message, checked field by field, each value's type before any other use of it; ProtocolError
    names what is wrong. Whatever the text, nothing else is raised."""
    if len(text.encode()) > MAX_MESSAGE_BYTES:
        raise ProtocolError(f"message of {len(text.encode())} bytes refused; the limit is {MAX_MESSAGE_BYTES}")
    try:
        msg = json.loads(text)
    except json.JSONDecodeError as err:
        raise ProtocolError(f"message is not JSON ({err.msg} at {err.pos})") from None
    except (ValueError, RecursionError) as err:  # an integer past Python's digit limit, nesting past the stack
        raise ProtocolError(f"message is not JSON this server reads ({str(err)[:60]})") from None
    if not isinstance(msg, dict):
        raise ProtocolError(f"message must be a JSON object, got {type(msg).__name__}")
    kind = msg.get("type")
    if not isinstance(kind, str) or kind not in SCHEMAS:  # a list or an object is not hashable: type first
        raise ProtocolError(f"unknown message type {_shown(kind)}; known: {sorted(SCHEMAS)}")
    schema = SCHEMAS[kind]
    unknown = sorted(set(msg) - set(schema) - {"type"})
    if unknown:
        raise ProtocolError(f"{kind!r} message has unknown field(s) {[_shown(u) for u in unknown]}")
    for name, types in schema.items():
        if name not in msg:
            if name in OPTIONAL:
                msg[name] = None
                continue
            raise ProtocolError(f"{kind!r} message needs field {name!r}")
        value = msg[name]
        if isinstance(value, bool) or not isinstance(value, types):  # JSON true is not a number here
            raise ProtocolError(f"{kind!r} field {name!r}={_shown(value)} has the wrong type")
    # Bounds by comparison only: it holds for an int of any size and refuses NaN (math.isfinite overflows on
    # a 400-digit int).
    seq = msg.get("seq")
    if seq is not None and not 0 <= seq <= MAX_SEQ:
        raise ProtocolError(f"'seq'={_shown(seq)} must be a frame number in [0, {MAX_SEQ}]")
    lat = msg.get("lat")
    if lat is not None and not 0 <= lat <= MAX_LATENCY_MS:
        raise ProtocolError(f"'lat'={_shown(lat)} must be a duration in ms in [0, {MAX_LATENCY_MS:.0f}]")
    return msg


def action_of(game: str, move: str) -> int:
    if move not in MOVES[game]:
        raise ProtocolError(f"move {move[:40]!r} is not one of {game}'s: {sorted(MOVES[game])}")
    return MOVES[game][move]


def pack_frame(header: dict[str, Any], image: bytes) -> bytes:
    head = json.dumps(header, separators=(",", ":")).encode()
    return len(head).to_bytes(4, "big") + head + image


def unpack_frame(data: bytes) -> tuple[dict[str, Any], bytes]:
    n = int.from_bytes(data[:4], "big")
    return json.loads(data[4 : 4 + n]), data[4 + n :]


class RateLimit:
    """A token bucket: ``rate`` messages a second on average, bursts of up to ``burst``."""

    def __init__(self, rate: float = MESSAGE_RATE, burst: float = MESSAGE_BURST) -> None:
        self.rate, self.burst = rate, burst
        self.tokens = burst
        self.t = time.monotonic()
        self.last_refusal = -math.inf

    def allow(self) -> bool:
        now = time.monotonic()
        self.tokens = min(self.burst, self.tokens + (now - self.t) * self.rate)
        self.t = now
        if self.tokens >= 1:
            self.tokens -= 1
            return True
        return False

    def should_say(self) -> bool:
        """At most one refusal message a second: a flood is not answered with a flood."""
        now = time.monotonic()
        if now - self.last_refusal >= 1.0:
            self.last_refusal = now
            return True
        return False

    def next_say_in(self) -> float:
        """Seconds until a refusal may be said again."""
        return max(0.0, self.last_refusal + 1.0 - time.monotonic())
