"""``--teleop.type=blindfold_keyboard``: a person plays a game robot at the operator window (config only)."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.teleoperators.config import TeleoperatorConfig


@TeleoperatorConfig.register_subclass("blindfold_keyboard")
@dataclass(kw_only=True)
class BlindfoldKeyboardTeleopConfig(TeleoperatorConfig):
    """Arrow keys (heist: + diagonals, Q/E/Z/C) or a gamepad in the pygame window that shows the operator's
    (blindfolded) view. In ``lerobot-record``, Enter ends the episode, Backspace re-records it, Esc stops."""

    game: str | None = None
    """"maze" or "heist"; None: the game the robot reports."""
    window_size: int = 512
    """Side of the view area of the window in pixels."""
    chord_ms: float = 50.0
    """Heist: two arrows pressed within this many milliseconds make a diagonal."""
    wait_for_key: bool = False
    """True: ``get_action`` waits for a key press (one env step per press, the authors' GUI); False: a tick
    without a press sends the no-op (4), which the sim robot does not step."""
    recording_keys: bool = True
    """In ``lerobot-record``, take the recording controls from the game window and switch off LeRobot's global
    key listener, whose arrow keys would end and re-record episodes while the person plays."""
