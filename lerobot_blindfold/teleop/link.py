"""What the operator is shown right now: the hand-off from a robot's observation to a teleoperator.

LeRobot's loops call ``robot.get_observation()`` and then ``teleop.get_action()`` with no argument, so a
teleoperator that must *see* (a scripted expert, a person at a game window) cannot be handed the frame.
Our robots publish the operator's view here on every ``get_observation()`` — the blindfolded wrapper
publishes the *masked* view, a bare sim robot its unmasked one — and our teleoperators read it back. The
view holds copies; nothing here can reach the arrays a robot returns for the dataset.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class OperatorFrame:
    """One published view and what an operator may know about the episode it belongs to."""

    view: dict[str, Any]
    """The operator's observation: images (masked if blindfolded), ``agent_center``, ``view_radius``, ..."""
    game: str
    """"maze", "heist", "peg" or "robot" (a real robot: no game rules)."""
    frame_id: int
    episode: int = 0
    """Index of the env episode (a sim robot resets by itself; LeRobot's episodes are wall-clock slices)."""
    level: int | None = None
    step: int = 0
    env: Any | None = None
    """The sim env, for privileged (informed) experts only; None for a real robot."""
    env_options: dict[str, Any] = field(default_factory=dict)
    """The env's kwargs (difficulty, asset style): scripted experts need them to recognise what they see."""

    @property
    def status(self) -> str:
        level = "" if self.level is None else f"  level {self.level}"
        return f"episode {self.episode}{level}  step {self.step}"

    def display_image(self) -> np.ndarray | None:
        """The frame a person should look at: the 512 px render if present, else the first camera image."""
        if isinstance(self.view.get("render"), np.ndarray):
            return self.view["render"]
        images = [v for v in self.view.values() if isinstance(v, np.ndarray) and v.ndim == 3 and v.shape[-1] == 3]
        return images[0] if images else None


class OperatorLink:
    """A one-slot mailbox (single process, single control loop: no locking needed)."""

    def __init__(self) -> None:
        self._frame: OperatorFrame | None = None
        self._ids = itertools.count(1)
        self._render_requests = 0

    def publish(self, view: dict[str, Any], *, game: str, **info: Any) -> OperatorFrame:
        self._frame = OperatorFrame(view=view, game=game, frame_id=next(self._ids), **info)
        return self._frame

    def current(self) -> OperatorFrame | None:
        return self._frame

    def request_render(self) -> None:
        """A teleoperator that shows a person the 512 px render asks robots to include it in the view."""
        self._render_requests += 1

    def release_render(self) -> None:
        self._render_requests = max(0, self._render_requests - 1)

    @property
    def wants_render(self) -> bool:
        return self._render_requests > 0

    def clear(self) -> None:
        self._frame = None
        self._render_requests = 0


LINK = OperatorLink()
"""The process's link (LeRobot runs one robot and one teleoperator per process)."""
