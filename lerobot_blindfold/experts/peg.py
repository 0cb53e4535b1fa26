"""Scripted peg-insertion experts: one that reads the hole's pose, one that must find its yaw by feel.

Both act on ``view``, the operator's observation after the blindfold (``mask.operator_view`` layout: images
``wrist_1``/``wrist_2``, ``agent_pos``, ``shape``), and return the env's 6-D action in [-1, 1].
``agent_pos`` = TCP position (0:3), quaternion wxyz (3:7), linear (7:10) and angular velocity (10:13),
world-on-peg force (13:16) and torque (16:19).

* ``InformedPegExpert`` (privileged): reads ``env.hole_pose()``, aligns xy and yaw (folded by the symmetry) in
  the air 5 mm above the board, then lowers the peg gently (3 mm per step) into the hole and pushes it in,
  backing up to re-align if it lands on the rim.
* ``BlindfoldedPegExpert``: never touches the env. It locates the hole centre from the painted disc in its
  masked images (``peg_perception.py``), descends until the F/T shows contact, then presses (~4 N) and twists
  back and forth over the yaw range the reset allows until the peg drops (a height drop below the contact
  height, the strongest cue by far); then it pushes in. A corner jamming against a wall (a twist torque
  spike) makes it back off; a full sweep without a drop nudges its xy belief along a square spiral; a drop
  that does not lead in (a tilt, not the hole) sends it back to pressing. What it knows besides the view is
  the setup: camera calibration, board height, peg length, the reset's yaw range (``reset_yaw_deg``, the
  env's kwarg) and the symmetry of the peg it holds (``view["shape"]``; without it: the widest sweep).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from .base import Expert

from lerobot_blindfold.peg.controller import ACTION_SCALE_POS, ACTION_SCALE_ROT
from lerobot_blindfold.experts.peg_perception import HoleLocator, quat_to_mat
from lerobot_blindfold.peg.scene import PEG_BELOW_TCP
from lerobot_blindfold.peg.shapes import BOARD_HEIGHT, SHAPES, fold_yaw, get_shape, quat_yaw

HOVER = 0.005  # tip height over the board top where the informed expert aligns (m)
YAW_LIMIT = np.deg2rad(105.0)  # stay inside the env's +-110 deg safety box


def level_action(quat: np.ndarray, gain: float = 1.0) -> np.ndarray:
    """Roll/pitch action bringing the peg axis back to vertical."""
    z = quat_to_mat(quat)[:, 2]
    return np.clip(gain * np.array([z[1], -z[0]]) / ACTION_SCALE_ROT, -1, 1)  # z x e_z, about world x, y


class InformedPegExpert(Expert):
    """Reads the hole's (x, y, yaw); aligns in the air, then inserts gently, re-aligning if it touches the rim."""

    privileged: ClassVar[bool] = True

    def __init__(self, xy_tol: float = 0.00025, yaw_tol_deg: float = 0.5, touch_force: float = 3.0):
        self.xy_tol, self.yaw_tol, self.touch_force = xy_tol, np.deg2rad(yaw_tol_deg), touch_force
        self.inserting = False

    def reset(self, seed: int) -> None:
        self.inserting = False

    def act(self, view: dict[str, Any], env: Any | None = None) -> np.ndarray:
        if env is None:
            raise ValueError("InformedPegExpert reads the hole pose: it must be given the env")
        inner = getattr(env, "unwrapped", env)
        hx, hy, hyaw = inner.hole_pose()
        period = get_shape(inner.shape).period_deg
        s = np.asarray(view["agent_pos"], dtype=np.float64)
        pos, quat, vel, force = s[:3], s[3:7], s[7:10], s[13:16]
        yaw_err = float(fold_yaw(quat_yaw(quat) - hyaw, period))
        xy_err = np.array([hx, hy]) - pos[:2]
        depth = BOARD_HEIGHT - (pos[2] - PEG_BELOW_TCP)  # tip below the board top
        if not self.inserting:
            settled = abs(depth + HOVER) < 0.001 and np.linalg.norm(vel) < 0.01
            self.inserting = settled and np.linalg.norm(xy_err) < self.xy_tol and abs(yaw_err) < self.yaw_tol
        elif depth < 0.001 and force[2] > self.touch_force:
            self.inserting = False  # sitting on the rim, not in the hole: back up and align again
        a = np.zeros(6)
        a[:2] = xy_err / ACTION_SCALE_POS
        a[3:5] = level_action(quat)
        a[5] = -yaw_err / ACTION_SCALE_ROT
        if self.inserting:
            # Gently (3 mm per step) until the tip is in: a hard push would jerk the TCP sideways onto the rim.
            a[2] = -0.15 if depth < 0.003 else -0.5
        else:
            a[2] = (depth + HOVER) / ACTION_SCALE_POS  # up when deeper than the hover height
        return np.clip(a, -1, 1).astype(np.float32)


class BlindfoldedPegExpert(Expert):
    """Finds the yaw by feel: contact, press, twist until the height drops. Sees only ``view``."""

    privileged: ClassVar[bool] = False

    def __init__(self, reset_yaw_deg: float = 60.0, contact_force: float = 3.0, press_depth: float = 0.002,
                 drop: float = 0.0004, twist_rate: float = 0.45, jam_torque: float = 0.5, spiral_step: float = 0.0005):
        # ``reset_yaw_deg`` is the env's kwarg of that name (the recorder passes the env's options through):
        # an aligned yaw lies within that much of the start, which bounds the sweep.
        self.reset_yaw = np.deg2rad(reset_yaw_deg)
        self.contact_force, self.press_depth, self.drop = contact_force, press_depth, drop
        self.twist_rate, self.jam_torque, self.spiral_step = twist_rate, jam_torque, spiral_step
        self.locator = HoleLocator()
        self.reset(0)

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.locator.reset()
        self.phase = "approach"
        self.z_contact = 0.0
        self.yaw_contact = 0.0
        self.direction = 1.0 if self.rng.random() < 0.5 else -1.0
        self.legs = 0  # sweep legs done at this xy
        self.spiral_k = 0
        self.offset = np.zeros(2)  # spiral offset of the xy belief
        self.backoff = 0
        self.insert_steps = 0

    def _sweep_half(self, shape: str | None) -> float:
        period = get_shape(shape).period_deg if shape in SHAPES else 360.0
        if period is None:
            return 0.0
        return min(np.deg2rad(period) / 2, self.reset_yaw) + np.deg2rad(5.0)

    def _next_spiral(self) -> None:
        """Square spiral of the xy belief: 1, 1, 2, 2, 3, 3, ... steps along +y, -x, -y, +x, ..."""
        self.spiral_k += 1
        k = self.spiral_k
        direction = [(0, 1), (-1, 0), (0, -1), (1, 0)][(k - 1) % 4]
        self.offset += self.spiral_step * ((k + 1) // 2) * np.array(direction, dtype=float)
        self.legs = 0

    def act(self, view: dict[str, Any], env: Any | None = None) -> np.ndarray:
        s = np.asarray(view["agent_pos"], dtype=np.float64)
        pos, quat, force, torque = s[:3], s[3:7], s[13:16], s[16:19]
        yaw = quat_yaw(quat)
        tip_z = pos[2] - PEG_BELOW_TCP
        if self.phase == "approach":  # the slot is still in view: refine where it is
            self.locator.update(view, pos, quat_to_mat(quat))
        est = self.locator.estimate
        target_xy = (pos[:2] if est is None else est) + self.offset
        a = np.zeros(6)
        a[3:5] = level_action(quat)

        if self.phase == "approach":
            a[:2] = (target_xy - pos[:2]) / ACTION_SCALE_POS
            if force[2] > self.contact_force:  # touched: let it settle before taking the contact height
                self.phase, self.yaw_contact = "settle", yaw
                a[2] = -self.press_depth / ACTION_SCALE_POS
            else:
                gap = tip_z - BOARD_HEIGHT
                a[2] = -1.0 if gap > 0.03 else -0.25  # fast, then feel for the board at 5 mm per step
            return np.clip(a, -1, 1).astype(np.float32)

        if self.phase == "settle":
            self.phase, self.z_contact = "press", pos[2]

        if self.phase == "press":
            if pos[2] < self.z_contact - self.drop:  # it dropped: the yaw (and xy) fit
                self.phase, self.insert_steps = "insert", 0
            else:
                return self._twist(view, pos, yaw, torque, target_xy, a)

        self.insert_steps += 1
        if self.insert_steps > 4 and pos[2] > self.z_contact - 0.003:  # a false drop: it is not going in
            self.phase = "settle"
        a[2] = -0.5  # insert: hold yaw and let the walls guide xy
        return np.clip(a, -1, 1).astype(np.float32)

    def _twist(self, view: dict[str, Any], pos: np.ndarray, yaw: float, torque: np.ndarray,
               target_xy: np.ndarray, a: np.ndarray) -> np.ndarray:
        half = self._sweep_half(view.get("shape"))
        a[:2] = (target_xy - pos[:2]) / ACTION_SCALE_POS
        a[2] = (self.z_contact - self.press_depth - pos[2]) / ACTION_SCALE_POS  # ~4 N on the board
        if half == 0.0:  # the circle: no yaw to find, only xy
            self.legs += 1
            if self.legs > 3:
                self._next_spiral()
            return np.clip(a, -1, 1).astype(np.float32)
        if self.backoff > 0:  # a corner caught a wall: turn back a little and keep pressing
            self.backoff -= 1
            a[5] = -self.direction * self.twist_rate
            return np.clip(a, -1, 1).astype(np.float32)
        if abs(torque[2]) > self.jam_torque and np.sign(-torque[2]) == self.direction:  # the wall resists the twist
            self.backoff = 2
        lo = max(self.yaw_contact - half, -YAW_LIMIT)
        hi = min(self.yaw_contact + half, YAW_LIMIT)
        if (self.direction > 0 and yaw >= hi) or (self.direction < 0 and yaw <= lo):
            self.direction = -self.direction
            self.legs += 1
            if self.legs >= 3:  # both ends reached and back: nothing here, move the xy belief
                self._next_spiral()
        a[5] = self.direction * self.twist_rate
        return np.clip(a, -1, 1).astype(np.float32)
