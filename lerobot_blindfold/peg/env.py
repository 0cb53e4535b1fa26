"""``PegInsertionEnv``: insert a peg held by a Franka Panda into the one matching slot of a board.

Version ``lerobot_blindfold/PegInsertion-v0``.

Action: ``Box(-1, 1, (6,), float32)``, clipped; SERL's semantics at ``control_hz`` (10 Hz): the goal is built from
the measured TCP pose, p* = p + 0.02 m * a[0:3] and R* = Rz(0.1 a5) Ry(0.1 a4) Rx(0.1 a3) R (a twist about the
world axes), kept in a safety box (x, y within 15 mm of the board centre, z between the table and 20 mm over
the start height, roll/pitch within 0.05 rad, yaw within +-110 deg), then tracked for 1/control_hz s by the
force-bounded impedance of ``controller.py`` (2 ms physics steps). The impedance's clipped spring against its
damping bounds the tracked rates below the nominal ones: yaw turns ~1.25 deg per step at a5 = 0.25 and
saturates at ~1.95 deg per step for |a5| >= 0.5 (nominal 0.1 rad = 5.7 deg at 1), as SERL's gains would on the
real arm; a free full-speed descent covers ~16 mm per step once under way (nominal 20 mm).

Observation (``obs_type="pixels_agent_pos"``): ``pixels`` = {``wrist_1``, ``wrist_2``: (S, S, 3) uint8}, the two
wrist cameras (S = ``image_size``), and ``agent_pos`` (19,) float32 in the robot base frame:
TCP position (3, m), TCP orientation quaternion (4, wxyz, w >= 0), TCP linear (3, m/s) and angular (3, rad/s)
velocity, and the force (3, N) and torque (3, N m, about the grasp point) the world exerts on the peg, tared at
reset and averaged over the control step's physics steps. ``obs_type="agent_pos"`` drops the images.

Reset (``reset(seed=..., options={"shape": name})``): the shape is ``options["shape"]``, else ``shapes[seed %
len(shapes)]`` (so consecutive seeds visit every shape equally often), else a random one of ``shapes``
(unseeded resets); ``shape`` alone means ``shapes=[shape]``. The peg tip starts 10 cm above the board top, its
xy uniform in a ``reset_xy_box_mm`` (5 mm) square box over the hole, its yaw uniform in +-``reset_yaw_deg``
(60) of the hole's (the paper's reset). ``hole_yaw_deg`` > 0 also turns the board by a uniform yaw in
+-hole_yaw_deg. A model holding several shapes behaves exactly as a single-shape one for the active shape.
``board="round"`` (default) is a disc 120 mm across, so nothing around the hole mask tells the hole's yaw;
``"square"`` is a 120 mm square turned with the hole, whose edges give the yaw away to a masked operator.
``board_markers=True`` prints ``board_markers.SIM_BOARD``'s eight ArUco markers on the board (for the
marker-based hole mask, the real-robot path, tested against the segmentation mask).

Reward 1.0 on the step the tip is ``success_depth_mm`` (15 mm, half the hole depth) below the board top, which
only an aligned peg reaches; that step terminates with ``info["is_success"] = True``. Episodes are truncated
after ``max_steps`` steps. ``info`` also holds ``shape``, ``tip_depth_mm``, ``yaw_error_deg`` (folded by the
shape's symmetry) and ``xy_error_mm``: metrics for evaluation, never observations.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from .controller import ACTION_SCALE_POS, ACTION_SCALE_ROT, CartesianImpedance, euler_xyz, solve_ik
from .scene import (
    HOLE_XY,
    PEG_BELOW_TCP,
    Q_HOME,
    VISIBLE_GROUP,
    WRIST_CAMERAS,
    SceneModel,
    build_scene,
    make_renderer,
)
from .shapes import BOARD_HEIGHT, DEFAULT_CLEARANCE_MM, SHAPES, fold_yaw, get_shape

PHYSICS_DT = 0.002
REFRESH_SUBSTEPS = 5  # the impedance set point and posture torque are updated at 100 Hz
START_HEIGHT = 0.10  # tip above the board top at reset (m)
SAFETY_XY = 0.015
SAFETY_TILT = 0.05
SAFETY_YAW = np.deg2rad(110.0)  # joint 7's range allows about -210..+120 deg: keep clear of it
OBS_TYPES = ("pixels_agent_pos", "agent_pos")
STATE_DIM = 19
# Bounds of agent_pos: position (m), unit quaternion, velocities (m/s, rad/s), force (N), torque (N m).
STATE_HIGH = np.array([2.0] * 3 + [1.0] * 4 + [10.0] * 6 + [1000.0] * 3 + [100.0] * 3, dtype=np.float32)


def yaw_of(mat: np.ndarray) -> float:
    """Heading of the peg's x axis about the world z axis."""
    return float(np.arctan2(mat[1, 0], mat[0, 0]))


def _parse_shapes(shape: str | None, shapes: Sequence[str] | str | None) -> tuple[str, ...]:
    if shape is not None and shapes is not None:
        raise ValueError(f"pass either shape={shape!r} or shapes={shapes!r}, not both")
    if shapes is None:
        names: tuple[str, ...] = (shape or "square",)
    elif isinstance(shapes, str):
        names = tuple(s.strip() for s in shapes.split(",") if s.strip())
    else:
        names = tuple(shapes)
    bad = [s for s in names if s not in SHAPES]
    if bad or not names or len(set(names)) != len(names):
        raise ValueError(f"shapes {list(names)!r} are not valid; choose distinct names from {list(SHAPES)}")
    return names


class PegInsertionEnv(gym.Env):
    """Peg-in-hole with a Franka Panda in MuJoCo; see the module docstring for the interface."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        shape: str | None = None,
        shapes: Sequence[str] | str | None = None,
        clearance_mm: float = DEFAULT_CLEARANCE_MM,
        max_steps: int = 300,
        image_size: int = 128,
        control_hz: int = 10,
        obs_type: str = "pixels_agent_pos",
        render_mode: str | None = "rgb_array",
        render_size: int = 256,
        reset_xy_box_mm: float = 5.0,
        reset_yaw_deg: float = 60.0,
        hole_yaw_deg: float = 0.0,
        success_depth_mm: float = 15.0,
        board: str = "round",
        board_markers: bool = False,
    ) -> None:
        self.shapes = _parse_shapes(shape, shapes)
        if not 0.05 <= clearance_mm <= 3.0:
            raise ValueError(f"clearance_mm={clearance_mm!r} is not valid; choose a value in [0.05, 3.0]")
        if obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type={obs_type!r} is not valid; choose one of {list(OBS_TYPES)}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r} is not valid; choose 'rgb_array' or None")
        substeps = 1.0 / (control_hz * PHYSICS_DT) if control_hz > 0 else 0
        if control_hz <= 0 or abs(substeps - round(substeps)) > 1e-9 or round(substeps) < REFRESH_SUBSTEPS:
            raise ValueError(f"control_hz={control_hz!r} is not valid; choose a divisor of 100 (e.g. 5, 10, 20)")
        if max_steps < 1 or not 16 <= image_size <= 1024:
            raise ValueError(f"max_steps={max_steps!r} must be >= 1 and image_size={image_size!r} in [16, 1024]")
        if not 0 <= hole_yaw_deg <= 45 or not 0 <= reset_yaw_deg <= 60 or not 0 <= reset_xy_box_mm <= 20:
            raise ValueError(f"hole_yaw_deg={hole_yaw_deg} must be in [0, 45], reset_yaw_deg={reset_yaw_deg} in "
                             f"[0, 60] and reset_xy_box_mm={reset_xy_box_mm} in [0, 20]")
        if not 0 < success_depth_mm < BOARD_HEIGHT * 1e3:
            raise ValueError(f"success_depth_mm={success_depth_mm!r} must be in (0, {BOARD_HEIGHT * 1e3:.0f})")
        self.clearance = clearance_mm / 1000.0
        self.max_steps = int(max_steps)
        self._max_episode_steps = self.max_steps
        self.image_size = int(image_size)
        self.control_hz = int(control_hz)
        self.n_substeps = int(round(substeps))
        self.obs_type = obs_type
        self.render_mode = render_mode
        self.render_size = int(render_size)
        self.reset_xy_box = reset_xy_box_mm / 1000.0
        self.reset_yaw = np.deg2rad(reset_yaw_deg)
        self.hole_yaw_range = np.deg2rad(hole_yaw_deg)
        self.success_depth = success_depth_mm / 1000.0
        self.metadata = {**self.metadata, "render_fps": self.control_hz}

        self.board = board
        self.board_markers = bool(board_markers)
        self.scene: SceneModel = build_scene(self.shapes, self.clearance, max(self.image_size, self.render_size),
                                             board, self.board_markers)
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        self._activate(self.shapes[0])
        self.controller = CartesianImpedance(self.model, self.data, self.scene.tcp_site, self.scene.target_mocap,
                                             self.scene.arm_dofs, self.scene.arm_qpos, Q_HOME)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)
        obs_spaces: dict[str, spaces.Space] = {
            "agent_pos": spaces.Box(-STATE_HIGH, STATE_HIGH, dtype=np.float32)}
        if obs_type == "pixels_agent_pos":
            img = spaces.Box(0, 255, shape=(self.image_size, self.image_size, 3), dtype=np.uint8)
            obs_spaces = {"pixels": spaces.Dict({c: img for c in WRIST_CAMERAS}), **obs_spaces}
        self.observation_space = spaces.Dict(obs_spaces)

        self._wrist_option = mujoco.MjvOption()
        self._wrist_option.geomgroup[:] = 0
        self._wrist_option.geomgroup[0] = self._wrist_option.geomgroup[VISIBLE_GROUP] = 1  # no robot meshes
        self._wrist_renderer: mujoco.Renderer | None = None
        self._view_renderer: mujoco.Renderer | None = None
        self.task_description = "Insert the peg into the hole."
        self.task = self.task_description  # LeRobot looks for both names
        self.hole_xy = np.array(HOLE_XY, dtype=np.float64)
        self.hole_yaw = 0.0
        self._tare = np.zeros(6)
        self._ft = np.zeros(6)
        self._start_z = 0.0
        self._steps = 0

    # -- privileged state (experts, tests, metrics) -------------------------------------------------------------
    @property
    def shape(self) -> str:
        return self.scene.active

    def hole_pose(self) -> tuple[float, float, float]:
        """(x, y, yaw) of the slot: what only the informed expert may read."""
        return float(self.hole_xy[0]), float(self.hole_xy[1]), float(self.hole_yaw)

    def tip_depth(self) -> float:
        """How far the peg tip is below the board top (m); negative above it."""
        return BOARD_HEIGHT - float(self.data.site_xpos[self.scene.tip_site][2])

    def yaw_error(self) -> float:
        """Peg yaw minus hole yaw, folded by the shape's symmetry (rad)."""
        _, mat = self.controller.tcp_pose()
        return float(fold_yaw(yaw_of(mat) - self.hole_yaw, get_shape(self.shape).period_deg))

    # -- gymnasium API ----------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, Any], dict[str, Any]]:
        super().reset(seed=seed)
        rng = self.np_random
        options = options or {}
        shape = options.get("shape")
        if shape is None:
            # A seed picks the shape in turn (consecutive seeds: every shape equally often); else random.
            pick = seed % len(self.shapes) if seed is not None else int(rng.integers(len(self.shapes)))
            shape = self.shapes[pick]
        if shape not in self.shapes:
            raise ValueError(f"options['shape']={shape!r} is not valid; this env's shapes are {list(self.shapes)}")
        if shape != self.scene.active:
            self._activate(shape)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self.hole_yaw = float(rng.uniform(-self.hole_yaw_range, self.hole_yaw_range))
        d.mocap_pos[self.scene.board_mocap] = [self.hole_xy[0], self.hole_xy[1], 0.0]
        d.mocap_quat[self.scene.board_mocap] = [np.cos(self.hole_yaw / 2), 0.0, 0.0, np.sin(self.hole_yaw / 2)]
        xy = self.hole_xy + rng.uniform(-self.reset_xy_box / 2, self.reset_xy_box / 2, size=2)
        yaw = self.hole_yaw + float(rng.uniform(-self.reset_yaw, self.reset_yaw))
        self._start_z = BOARD_HEIGHT + START_HEIGHT + PEG_BELOW_TCP
        q = solve_ik(m, d, self.scene.tcp_site, self.scene.arm_qpos, self.scene.arm_dofs,
                     np.array([xy[0], xy[1], self._start_z]), euler_xyz(np.array([0.0, 0.0, yaw])), Q_HOME)
        d.qpos[self.scene.arm_qpos] = q
        d.qvel[:] = 0.0
        self.controller.q_null = q
        mujoco.mj_forward(m, d)
        self.controller.hold()
        mujoco.mj_forward(m, d)
        self._tare = self._world_ft(d.sensordata[self.scene.ft_slice()])
        self._ft = np.zeros(6)
        self._steps = 0
        return self._observation(), self._info(False)

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (6,):
            raise ValueError(f"action has shape {np.shape(action)}; expected (6,) (x, y, z, roll, pitch, yaw)")
        a = np.clip(np.nan_to_num(a), -1.0, 1.0)
        p, mat = self.controller.tcp_pose()
        goal_p = p + ACTION_SCALE_POS * a[:3]
        goal_r = euler_xyz(ACTION_SCALE_ROT * a[3:]) @ mat
        self.controller.set_goal(*self._safety(goal_p, goal_r))
        raw = self.controller.run(self.n_substeps, REFRESH_SUBSTEPS, self.scene.ft_slice())
        self._ft = self._tare - self._world_ft(raw)  # parent-on-peg -> world-on-peg, minus the weight
        self._steps += 1
        success = self.tip_depth() >= self.success_depth
        truncated = not success and self._steps >= self.max_steps
        return self._observation(), float(success), success, truncated, self._info(success)

    def render(self) -> np.ndarray:
        """The scene from the ``front`` camera, robot included (episode videos)."""
        if self._view_renderer is None:
            self._view_renderer = make_renderer(self.model, self.render_size, self.render_size)
        self._view_renderer.update_scene(self.data, camera="front")
        return self._view_renderer.render()

    def close(self) -> None:
        for r in (self._wrist_renderer, self._view_renderer):
            if r is not None:
                r.close()
        self._wrist_renderer = self._view_renderer = None

    # -- cameras -------------------------------------------------------------------------------------------------
    def _wrist(self) -> mujoco.Renderer:
        if self._wrist_renderer is None:
            self._wrist_renderer = make_renderer(self.model, self.image_size, self.image_size)
        return self._wrist_renderer

    def render_wrist(self, camera: str) -> np.ndarray:
        """One wrist camera's RGB image (robot meshes hidden, as the policy sees it)."""
        r = self._wrist()
        r.update_scene(self.data, camera=self.scene.cameras[camera], scene_option=self._wrist_option)
        return r.render()

    def render_wrist_segmentation(self, camera: str) -> np.ndarray:
        """(S, S) int32 geom id per pixel of one wrist camera (-1: nothing), from MuJoCo's segmentation render."""
        r = self._wrist()
        r.update_scene(self.data, camera=self.scene.cameras[camera], scene_option=self._wrist_option)
        r.enable_segmentation_rendering()
        try:
            seg = r.render()
        finally:
            r.disable_segmentation_rendering()
        return np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)

    # -- internals -----------------------------------------------------------------------------------------------
    def _activate(self, shape: str) -> None:
        """Switch the model to ``shape`` and recompute the constants that depend on the masses."""
        self.scene.activate(shape)
        mujoco.mj_setConst(self.model, self.data)

    def _world_ft(self, sensor: np.ndarray) -> np.ndarray:
        """The F/T site's reading (parent on peg, in the site frame, which is the TCP frame) in world axes."""
        mat = self.data.site_xmat[self.scene.tcp_site].reshape(3, 3)
        return np.concatenate([mat @ sensor[:3], mat @ sensor[3:]])

    def _safety(self, pos: np.ndarray, mat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pos = pos.copy()
        pos[:2] = np.clip(pos[:2], self.hole_xy - SAFETY_XY, self.hole_xy + SAFETY_XY)
        pos[2] = np.clip(pos[2], PEG_BELOW_TCP, self._start_z + 0.02)
        # Tilt: rotate the peg axis back to within SAFETY_TILT of vertical (about world x and y).
        z = mat[:, 2]
        tilt = np.array([-z[1], z[0], 0.0])  # e_z x z: axis * sin(angle)
        s = np.linalg.norm(tilt)
        if s > 1e-12:
            tilt *= np.arctan2(s, z[2]) / s
            clipped = np.clip(tilt, -SAFETY_TILT, SAFETY_TILT)
            if not np.allclose(clipped, tilt):
                mat = _rotvec(clipped) @ _rotvec(-tilt) @ mat
        yaw = yaw_of(mat)
        lim = np.clip(yaw, -SAFETY_YAW, SAFETY_YAW)
        if lim != yaw:
            mat = euler_xyz(np.array([0.0, 0.0, lim - yaw])) @ mat
        return pos, mat

    def _observation(self) -> dict[str, Any]:
        d = self.data
        pos, mat = self.controller.tcp_pose()
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, mat.reshape(9))
        if quat[0] < 0:
            quat = -quat
        vel = np.empty(6)
        mujoco.mj_objectVelocity(self.model, d, mujoco.mjtObj.mjOBJ_SITE, self.scene.tcp_site, vel, 0)
        state = np.clip(np.concatenate([pos, quat, vel[3:], vel[:3], self._ft]), -STATE_HIGH, STATE_HIGH)
        state = state.astype(np.float32)
        obs: dict[str, Any] = {"agent_pos": state}
        if self.obs_type == "pixels_agent_pos":
            obs = {"pixels": {c: self.render_wrist(c) for c in WRIST_CAMERAS}, **obs}
        return obs

    def _info(self, success: bool) -> dict[str, Any]:
        _, mat = self.controller.tcp_pose()
        xy = self.data.site_xpos[self.scene.tip_site][:2] - self.hole_xy
        return {
            "is_success": bool(success),
            "shape": self.shape,
            "tip_depth_mm": self.tip_depth() * 1e3,
            "yaw_error_deg": float(np.rad2deg(self.yaw_error())),
            "xy_error_mm": float(np.linalg.norm(xy) * 1e3),
        }


def _rotvec(w: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(w))
    if angle < 1e-12:
        return np.eye(3)
    k = w / angle
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx
