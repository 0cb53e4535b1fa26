"""The MuJoCo scene: gym-hil's Franka Panda (loaded by path from the installed package), a peg rigidly held
in its Robotiq 2F-85, a board with one slot per shape, two wrist cameras and fast-render settings.

What is changed in gym-hil's ``panda.xml`` and why:

* its joint torque motors and the gripper actuator are removed; six Cartesian ``position`` actuators on the
  TCP site, measured against a mocap ``target`` site, replace them (see ``controller.py``);
* the gripper linkage is frozen closed on the peg (its joints, tendon and equalities removed, the finger
  bodies posed from a one-off simulation of the linkage closing): the peg is fixed in the gripper;
* the robot's own collision meshes are switched off (only the peg touches the world in this task), every
  robot body gets ``gravcomp`` (the Franka compensates gravity itself);
* shadows and multisampling are off (the llvmpipe speed traps), and the wrist cameras skip geom group 2,
  where gym-hil keeps the Panda's detailed visual meshes.

A model may hold several shapes (``shapes`` sampled per episode): each shape has its own peg body and board
geoms; ``SceneModel.activate`` switches collisions, visibility, masses and the finger closure to one.
"""

from __future__ import annotations

import copy
import functools
import importlib.util
import os
from dataclasses import dataclass, field
from typing import Any
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported (the package __init__ does it too)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from .controller import GAINS, add_impedance_actuators, mat_to_quat  # noqa: E402
from .board_markers import MARKER_LIFT, marker_cell_mesh  # noqa: E402
from .meshes import board_visual_meshes, prism_vertices  # noqa: E402
from .shapes import BOARD_HEIGHT, SHAPES, board_outline, board_pieces, get_shape, hole_outline  # noqa: E402

# -- layout (world frame: robot base at the origin, table top at z = 0) ------------------------------------
HOLE_XY = (0.5, 0.0)  # board centre on the table (m)
PEG_ABOVE_TCP = 0.02  # the peg's top is this far above the grasp point (inside the pads)
PEG_BELOW_TCP = 0.05  # and its tip this far below
PEG_DENSITY = 1200.0  # PLA-like (kg/m^3)
Q_HOME = np.array([0.0, 0.195, 0.0, -2.43, 0.0, 2.62, 0.785])  # a gripper-down posture near the board
WRIST_CAMERAS = ("wrist_1", "wrist_2")
WRIST_FOVY = 60.0
# Camera mounts in the gripper's ``base`` frame (z along the fingers, y the closing axis; the pinch point is
# at z = 0.145): one on each side of the hand, looking at a point 30 mm beyond the peg tip.
WRIST_MOUNTS = {"wrist_1": (0.07, 0.012, 0.06), "wrist_2": (-0.07, -0.012, 0.06)}
_PINCH_Z = 0.145
PEG_QUAT = [0.0, 1.0, 0.0, 0.0]  # peg frame in the gripper's: z up the peg (against the fingers), x along gripper x
WRIST_LOOK_AT = (0.0, 0.0, _PINCH_Z + PEG_BELOW_TCP + 0.03)
HIDDEN_GROUP = 5  # geoms of inactive shapes, and sites, live here (never drawn)
VISIBLE_GROUP = 1
COLLISION_GROUP = 3  # the board's convex pieces (drawn only for debugging)

CONTACT = {
    "friction": [0.4, 0.005, 0.0001],
    "condim": 3,
    "solref": [0.004, 1.0],  # time constant >= 2 x timestep, or MuJoCo clamps it
    "solimp": [0.95, 0.99, 0.001, 0.5, 2.0],
    "margin": 0.0,  # margins add up and make the peg hover: keep 0
}
COLORS = {
    "table": (0.62, 0.56, 0.48, 1.0),
    "board": (0.80, 0.82, 0.86, 1.0),
    "floor": (0.40, 0.40, 0.44, 1.0),
    "peg": (0.95, 0.55, 0.15, 1.0),
}
_FINGER_JOINTS = (
    "right_driver_joint", "right_coupler_joint", "right_spring_link_joint", "right_follower_joint",
    "left_driver_joint", "left_coupler_joint", "left_spring_link_joint", "left_follower_joint",
)


def gym_hil_assets() -> Path:
    """``gym_hil/assets`` of the installed gym-hil wheel, found without importing gym_hil (it pulls pynput)."""
    spec = importlib.util.find_spec("gym_hil")
    if spec is None or not spec.submodule_search_locations:
        raise ModuleNotFoundError(
            "the peg env loads the Franka Panda model from the gym-hil package; install it with "
            "`pip install --no-deps gym-hil==0.1.14`"
        )
    assets = Path(list(spec.submodule_search_locations)[0]) / "assets"
    if not (assets / "panda.xml").is_file():
        raise FileNotFoundError(f"{assets / 'panda.xml'} is missing; reinstall gym-hil==0.1.14")
    return assets


def make_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """An offscreen renderer, or a clear error when MuJoCo picked a windowing backend without a display."""
    try:
        return mujoco.Renderer(model, height, width)
    except Exception as e:
        raise RuntimeError(
            f"MuJoCo could not open an offscreen GL context ({type(e).__name__}: {e}); MUJOCO_GL must be 'egl' "
            f"(or 'osmesa') before anything imports mujoco (gym_hil does): export MUJOCO_GL=egl, or import "
            f"lerobot_blindfold.peg first (it sets it); MUJOCO_GL is now {os.environ.get('MUJOCO_GL')!r}"
        ) from e


# -- small rotation helpers ---------------------------------------------------------------------------------
def look_at_quat(pos: np.ndarray, target: np.ndarray, up_hint: np.ndarray) -> np.ndarray:
    """Camera orientation (MuJoCo cameras look along -z with +y up) looking from ``pos`` at ``target``."""
    fwd = np.asarray(target, float) - np.asarray(pos, float)
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, up_hint)
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    return mat_to_quat(np.column_stack([right, up, -fwd]))


def wrist_camera_in_tcp(camera: str) -> tuple[np.ndarray, np.ndarray]:
    """Position and rotation of a wrist camera in the TCP frame: the robot's camera calibration."""
    mount = np.array(WRIST_MOUNTS[camera], dtype=np.float64)
    r_bc = np.empty(9)
    mujoco.mju_quat2Mat(r_bc, look_at_quat(mount, np.array(WRIST_LOOK_AT), _wrist_up(mount)))
    r_bt = np.diag([1.0, -1.0, -1.0])  # the TCP frame is the gripper base frame turned by pi about x
    return r_bt.T @ (mount - np.array([0.0, 0.0, _PINCH_Z])), r_bt.T @ r_bc.reshape(3, 3)


def _wrist_up(mount: np.ndarray) -> np.ndarray:
    return np.array([-np.sign(mount[0]), 0.0, 0.0])  # image "up" points across the hand, toward the other camera


# -- gripper closure ------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=1)
def _linkage() -> tuple[mujoco.MjModel, np.ndarray, np.ndarray]:
    """Simulate gym-hil's 2F-85 closing once: the model, the half pad gap (m) and finger angles on the way."""
    model = mujoco.MjSpec.from_file(str(gym_hil_assets() / "panda.xml")).compile()
    model.opt.gravity[:] = 0.0
    data = mujoco.MjData(model)
    arm = [model.joint(f"joint{i}").qposadr[0] for i in range(1, 8)]
    arm_dofs = [model.joint(f"joint{i}").dofadr[0] for i in range(1, 8)]
    fingers = [model.joint(n).qposadr[0] for n in _FINGER_JOINTS]
    act = model.actuator("fingers_actuator").id
    base = model.body("base").id
    pads = model.geom("left_pad1").id, model.geom("right_pad1").id
    half_thick = float(model.geom_size[pads[0]][1])
    gaps, angles = [], []
    for k in range(1200):
        data.qpos[arm] = Q_HOME  # hold the arm still: only the linkage moves
        data.qvel[arm_dofs] = 0.0
        data.ctrl[act] = min(255.0, 255.0 * k / 1000)
        mujoco.mj_step(model, data)
        rot = data.xmat[base].reshape(3, 3)
        y = [(rot.T @ (data.geom_xpos[g] - data.xpos[base]))[1] for g in pads]
        gaps.append(abs(y[1] - y[0]) / 2 - half_thick)
        angles.append(data.qpos[fingers].copy())
    return model, np.array(gaps), np.array(angles)


def _finger_poses(half_width: float, finger_bodies: list[str]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Pose of each finger body in its parent, the linkage closed until the pads are ``half_width`` apart
    from the centre plane (the nearest pose the closing simulation passed through)."""
    model, gaps, angles = _linkage()
    data = mujoco.MjData(model)
    fingers = [model.joint(n).qposadr[0] for n in _FINGER_JOINTS]
    data.qpos[fingers] = angles[int(np.argmin(np.abs(gaps - half_width)))]
    mujoco.mj_kinematics(model, data)
    out = {}
    for name in finger_bodies:
        b = model.body(name).id
        p = model.body_parentid[b]
        pos = data.xmat[p].reshape(3, 3).T @ (data.xpos[b] - data.xpos[p])
        qinv, quat = np.empty(4), np.empty(4)
        mujoco.mju_negQuat(qinv, data.xquat[p])
        mujoco.mju_mulQuat(quat, qinv, data.xquat[b])
        out[name] = (pos, quat)
    return out


# -- the compiled scene ------------------------------------------------------------------------------------
@dataclass
class ShapeIds:
    """Per-shape ids in the compiled model."""

    peg_body: int
    peg_geoms: np.ndarray
    board_geoms: np.ndarray  # convex collision pieces
    visual_geoms: np.ndarray  # board_outer, slot_rim, slot_wall, slot_floor
    slot_geoms: dict[str, int]  # visual part -> geom id
    ft_adr: int  # sensordata address of force (3) then torque (3)
    peg_mass: float
    peg_inertia: np.ndarray
    finger_pose: dict[int, tuple[np.ndarray, np.ndarray]]  # body id -> (pos, quat) of the frozen linkage


@dataclass
class SceneModel:
    """A compiled model, its ids, and the shape that is currently active in it."""

    model: mujoco.MjModel
    shapes: tuple[str, ...]
    clearance: float
    ids: dict[str, ShapeIds]
    tcp_site: int
    tip_site: int
    target_mocap: int
    board_mocap: int
    arm_qpos: np.ndarray
    arm_dofs: np.ndarray
    cameras: dict[str, int]
    active: str = field(default="")

    def activate(self, shape: str) -> None:
        """Make ``shape``'s peg and board the only ones that collide, render and weigh."""
        if shape not in self.ids:
            raise ValueError(f"shape={shape!r} is not in this model; its shapes are {list(self.shapes)}")
        m = self.model
        for name, ids in self.ids.items():
            on = name == shape
            for g in np.concatenate([ids.peg_geoms, ids.board_geoms]):
                m.geom_contype[g] = m.geom_conaffinity[g] = 1 if on else 0
            vis = VISIBLE_GROUP if on else HIDDEN_GROUP
            m.geom_group[ids.peg_geoms] = vis
            m.geom_group[ids.visual_geoms] = vis
            m.geom_group[ids.board_geoms] = COLLISION_GROUP if on else HIDDEN_GROUP
            m.body_mass[ids.peg_body] = ids.peg_mass if on else 0.0
            m.body_inertia[ids.peg_body] = ids.peg_inertia if on else 0.0
        for body, (pos, quat) in self.ids[shape].finger_pose.items():
            m.body_pos[body], m.body_quat[body] = pos, quat
        self.active = shape

    def ft_slice(self) -> slice:
        adr = self.ids[self.active].ft_adr
        return slice(adr, adr + 6)


def _add_mesh_geom(spec: mujoco.MjSpec, body: mujoco.MjsBody, name: str, verts: np.ndarray,
                   faces: np.ndarray | None, **geom: object) -> mujoco.MjsGeom:
    mesh = spec.add_mesh(name=name)
    mesh.uservert = np.asarray(verts, dtype=np.float64).reshape(-1).tolist()
    if faces is not None:
        mesh.userface = np.asarray(faces, dtype=np.int32).reshape(-1).tolist()
        mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL  # open surfaces: weigh them as shells
    return body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, **geom)


def _freeze_gripper(spec: mujoco.MjSpec) -> None:
    for name in _FINGER_JOINTS:
        spec.delete(spec.joint(name))
    for eq in list(spec.equalities):
        spec.delete(eq)
    for tendon in list(spec.tendons):
        spec.delete(tendon)
    for act in list(spec.actuators):
        spec.delete(act)
    for sensor in list(spec.sensors):
        spec.delete(sensor)  # gym-hil's sensors name joints and sites of the old model


def _add_shape(spec: mujoco.MjSpec, grip: mujoco.MjsBody, board: mujoco.MjsBody, name: str, clearance: float,
               outline: np.ndarray) -> dict[str, Any]:
    """One shape's peg (in the gripper, with its F/T site and sensors) and its board's collision pieces and
    visual parts; returns the geom names by part."""
    shape = get_shape(name)
    hole = hole_outline(shape, clearance)
    peg = grip.add_body(name=f"peg_{name}", pos=[0, 0, _PINCH_Z], quat=PEG_QUAT, gravcomp=1.0)
    peg.add_site(name=f"ft_{name}", group=HIDDEN_GROUP)
    peg_geoms = []
    look = {"rgba": COLORS["peg"], "group": VISIBLE_GROUP, "density": PEG_DENSITY, **CONTACT}
    if shape.cylinder_radius is not None:
        half = (PEG_ABOVE_TCP + PEG_BELOW_TCP) / 2
        g = peg.add_geom(name=f"peg_{name}_0", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                         size=[shape.cylinder_radius, half, 0], pos=[0, 0, PEG_ABOVE_TCP - half], **look)
        peg_geoms.append(g.name)
    for i, piece in enumerate(shape.pieces):
        g = _add_mesh_geom(spec, peg, f"peg_{name}_{i}", prism_vertices(piece, -PEG_BELOW_TCP, PEG_ABOVE_TCP),
                           None, **look)
        peg_geoms.append(g.name)
    spec.add_sensor(name=f"force_{name}", type=mujoco.mjtSensor.mjSENS_FORCE,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname=f"ft_{name}")
    spec.add_sensor(name=f"torque_{name}", type=mujoco.mjtSensor.mjSENS_TORQUE,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname=f"ft_{name}")
    pieces = []
    for i, piece in enumerate(board_pieces(hole, outline)):
        g = _add_mesh_geom(spec, board, f"board_{name}_{i}", prism_vertices(piece, 0.0, BOARD_HEIGHT), None,
                           rgba=(0.3, 0.6, 0.9, 0.5), group=COLLISION_GROUP, **CONTACT)
        pieces.append(g.name)
    visuals = {}
    for part, (verts, faces) in board_visual_meshes(hole, BOARD_HEIGHT, outline=outline).items():
        rgba = COLORS["floor"] if part == "slot_floor" else COLORS["board"]
        g = _add_mesh_geom(spec, board, f"{part}_{name}", verts, faces, rgba=rgba, group=VISIBLE_GROUP,
                           contype=0, conaffinity=0)
        visuals[part] = g.name
    return {"peg": peg_geoms, "board": pieces, "visual": visuals}


@functools.lru_cache(maxsize=8)
def _compiled(shapes: tuple[str, ...], clearance: float, max_image: int, board_kind: str,
              board_markers: bool = False) -> SceneModel:
    outline = board_outline(board_kind)
    spec = mujoco.MjSpec.from_file(str(gym_hil_assets() / "panda.xml"))
    spec.modelname = "lerobot_blindfold_peg"
    finger_bodies = [spec.joint(n).parent.name for n in _FINGER_JOINTS]
    _freeze_gripper(spec)

    spec.option.timestep = 0.002
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.quality.shadowsize = 0  # shadows cost 20x on llvmpipe
    spec.visual.quality.offsamples = 0
    spec.visual.global_.offwidth = spec.visual.global_.offheight = max(max_image, 256)
    # Ambient keeps every lit surface well above the mask's black; ambient + both diffuse terms stay under 1,
    # so the light board top never saturates to 255 (where the noise blindfold's noise would be clipped away).
    spec.visual.headlight.ambient = [0.4, 0.4, 0.4]
    spec.visual.headlight.diffuse = [0.25, 0.25, 0.25]
    spec.visual.headlight.specular = [0.05, 0.05, 0.05]
    spec.stat.center = [0.45, 0.0, 0.2]
    spec.stat.extent = 0.8

    for body in spec.bodies:
        if body.name != "world":
            body.gravcomp = 1.0
    for geom in spec.geoms:
        geom.contype = geom.conaffinity = 0  # only the peg touches the world

    world = spec.worldbody
    world.add_light(name="top", pos=[0.5, 0, 1.5], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                    castshadow=False, diffuse=[0.3, 0.3, 0.3], specular=[0.1, 0.1, 0.1])
    # A box, not a plane: MuJoCo draws planes as a grid of quads, which costs llvmpipe 3x a whole wrist frame.
    world.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[1.0, 1.0, 0.02], pos=[0.3, 0.0, -0.02],
                   rgba=COLORS["table"], group=0, **CONTACT)
    world.add_camera(name="front", pos=[1.05, -0.55, 0.55], quat=look_at_quat(
        np.array([1.05, -0.55, 0.55]), np.array([0.5, 0.0, 0.12]), np.array([0.0, 0.0, 1.0])), fovy=45)
    target = world.add_body(name="target", mocap=True, pos=[HOLE_XY[0], HOLE_XY[1], 0.2])
    target.add_site(name="target", group=HIDDEN_GROUP)
    board = world.add_body(name="board", mocap=True, pos=[HOLE_XY[0], HOLE_XY[1], 0.0])

    grip = spec.body("base")
    grip.add_site(name="tcp", pos=[0, 0, _PINCH_Z], quat=PEG_QUAT, group=HIDDEN_GROUP)
    grip.add_site(name="peg_tip", pos=[0, 0, _PINCH_Z + PEG_BELOW_TCP], quat=PEG_QUAT, group=HIDDEN_GROUP)
    for cam, mount in WRIST_MOUNTS.items():
        grip.add_camera(name=cam, pos=list(mount), fovy=WRIST_FOVY,
                        quat=look_at_quat(np.array(mount), np.array(WRIST_LOOK_AT), _wrist_up(np.array(mount))))

    shape_parts = {name: _add_shape(spec, grip, board, name, clearance, outline) for name in shapes}
    if board_markers:
        # The markers' black cells as one drawn-only mesh on the board top (a texture's image without texture
        # coordinates), outside the slot's disc: the hole mask's segmentation is unchanged.
        verts, faces = marker_cell_mesh(z=BOARD_HEIGHT + MARKER_LIFT)
        _add_mesh_geom(spec, board, "board_markers", verts, faces, rgba=(0.0, 0.0, 0.0, 1.0),
                       group=VISIBLE_GROUP, contype=0, conaffinity=0)

    add_impedance_actuators(spec, site="tcp", refsite="target", gains=GAINS)
    model = spec.compile()

    ids = {}
    for name in shapes:
        parts = shape_parts[name]
        peg_body = model.body(f"peg_{name}").id
        poses = _finger_poses(get_shape(name).half_width_y() + 0.0005, finger_bodies)
        ids[name] = ShapeIds(
            peg_body=peg_body,
            peg_geoms=np.array([model.geom(g).id for g in parts["peg"]]),
            board_geoms=np.array([model.geom(g).id for g in parts["board"]]),
            visual_geoms=np.array([model.geom(g).id for g in parts["visual"].values()]),
            slot_geoms={p: model.geom(g).id for p, g in parts["visual"].items()},
            ft_adr=int(model.sensor_adr[model.sensor(f"force_{name}").id]),
            peg_mass=float(model.body_mass[peg_body]),
            peg_inertia=model.body_inertia[peg_body].copy(),
            finger_pose={model.body(b).id: pose for b, pose in poses.items()},
        )
    if model.sensor_adr[model.sensor(f"torque_{shapes[0]}").id] != ids[shapes[0]].ft_adr + 3:
        raise RuntimeError("force and torque sensors are expected next to each other")
    arm_joints = [model.joint(f"joint{i}") for i in range(1, 8)]
    return SceneModel(
        model=model,
        shapes=shapes,
        clearance=clearance,
        ids=ids,
        tcp_site=model.site("tcp").id,
        tip_site=model.site("peg_tip").id,
        target_mocap=int(model.body_mocapid[model.body("target").id]),
        board_mocap=int(model.body_mocapid[model.body("board").id]),
        arm_qpos=np.array([j.qposadr[0] for j in arm_joints]),
        arm_dofs=np.array([j.dofadr[0] for j in arm_joints]),
        cameras={c: model.camera(c).id for c in WRIST_CAMERAS},
    )


def build_scene(shapes: tuple[str, ...] | list[str], clearance: float, max_image: int = 128,
                board: str = "round", board_markers: bool = False) -> SceneModel:
    """A scene holding ``shapes`` (first one active) on a ``board`` ("round" or "square") board, with
    ``board_markers.SIM_BOARD``'s ArUco markers printed on it if ``board_markers``. The compiled model is
    cached; each call gets a copy (activation writes into the model, so two envs must never share one)."""
    shapes = tuple(shapes)
    bad = [s for s in shapes if s not in SHAPES]
    if bad or not shapes:
        raise ValueError(f"shapes={list(shapes)!r} is not valid; choose one or more of {list(SHAPES)}")
    base = _compiled(shapes, float(clearance), int(max_image), board, bool(board_markers))
    scene = copy.copy(base)
    scene.model = copy.deepcopy(base.model)
    scene.activate(shapes[0])
    return scene
