"""Force-bounded Cartesian impedance control of the Panda's TCP, with SERL's action semantics.

The peg task's real robot (SERL on a Franka) tracks a 10 Hz pose target with a 1 kHz Cartesian impedance
whose error is clipped: F = K clip(x* - x) - D xdot, K = 2000 N/m / 150 N m/rad, D = 89 / 7, clip 3/3/10 mm
and 0.02 rad. Here the spring-damper runs inside MuJoCo: six ``position`` actuators on the TCP site measure
its pose against a mocap ``target`` site (``refsite``), so ``mj_step`` applies J^T F itself, implicitly damped,
and each actuator's ``forcerange`` bounds the force (6 N in x/y, 20 N in z, 3 N m in rotation). It is not a
weld: a misaligned peg pressed on the board meets at most these forces and is stopped by the contact.

Python moves the target every ``refresh_every`` substeps (10 ms) to the clipped set point x + clip(x* - x), and
every 50 ms sets a posture torque k (q0 - q) projected on the task's nullspace, so it cannot push on the TCP.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

ACTION_SCALE_POS = 0.02  # m per unit action and control step (SERL)
ACTION_SCALE_ROT = 0.1  # rad per unit action and control step (SERL)


@dataclass(frozen=True)
class ImpedanceGains:
    kp_pos: float = 2000.0  # N/m
    kv_pos: float = 89.0  # N s/m
    kp_rot: float = 150.0  # N m/rad
    kv_rot: float = 7.0  # N m s/rad
    clip_pos: tuple[float, float, float] = (0.003, 0.003, 0.01)  # m, world x/y/z
    clip_rot: float = 0.02  # rad per world axis
    null_kp: float = 10.0  # N m/rad toward the home posture (in the task's nullspace)

    @property
    def force_limit(self) -> np.ndarray:
        """The actuators' force range: the clipped spring's peak (6, 6, 20 N, 3 N m)."""
        rot = self.kp_rot * self.clip_rot
        return np.array([self.kp_pos * c for c in self.clip_pos] + [rot, rot, rot])


GAINS = ImpedanceGains()


def add_impedance_actuators(spec: mujoco.MjSpec, site: str, refsite: str, gains: ImpedanceGains = GAINS) -> None:
    """Six position actuators (x, y, z, rx, ry, rz of ``site`` in ``refsite``'s frame) with force bounds."""
    limit = gains.force_limit
    for k, axis in enumerate(("x", "y", "z", "rx", "ry", "rz")):
        gear = [0.0] * 6
        gear[k] = 1.0
        kp, kv = (gains.kp_pos, gains.kv_pos) if k < 3 else (gains.kp_rot, gains.kv_rot)
        act = spec.add_actuator(name=f"imp_{axis}", trntype=mujoco.mjtTrn.mjTRN_SITE, target=site, refsite=refsite,
                                gear=gear, forcelimited=1, forcerange=[-limit[k], limit[k]])
        act.set_to_position(kp=kp, kv=kv)


def euler_xyz(angles: np.ndarray) -> np.ndarray:
    """Extrinsic x-y-z rotation (about the world axes): Rz(c) Ry(b) Rx(a), as SERL composes its twist."""
    a, b, c = angles
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rz = np.array([[cc, -sc, 0], [sc, cc, 0], [0, 0, 1]])
    return rz @ ry @ rx


def mat_to_quat(mat: np.ndarray) -> np.ndarray:
    """The unit quaternion (w, x, y, z) of a 3x3 rotation matrix."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(mat, dtype=np.float64).reshape(9))
    return q


def rotvec_between(q_from: np.ndarray, q_to: np.ndarray) -> np.ndarray:
    """World-frame rotation vector w with exp(w) q_from = q_to."""
    inv, dq, w = np.empty(4), np.empty(4), np.empty(3)
    mujoco.mju_negQuat(inv, q_from)
    mujoco.mju_mulQuat(dq, q_to, inv)
    mujoco.mju_quat2Vel(w, dq, 1.0)
    return w


def rotate_quat(q: np.ndarray, w: np.ndarray) -> np.ndarray:
    """exp(w) q for a world-frame rotation vector w."""
    angle = float(np.linalg.norm(w))
    if angle < 1e-12:
        return q.copy()
    dq, out = np.empty(4), np.empty(4)
    mujoco.mju_axisAngle2Quat(dq, w / angle, angle)
    mujoco.mju_mulQuat(out, dq, q)
    return out


class CartesianImpedance:
    """Tracks a TCP goal pose with the clipped impedance; ``run`` steps physics and averages the F/T."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, tcp_site: int, target_mocap: int,
                 arm_dofs: np.ndarray, arm_qpos: np.ndarray, q_null: np.ndarray, gains: ImpedanceGains = GAINS):
        self.model, self.data = model, data
        self.site, self.mocap = tcp_site, target_mocap
        self.dofs, self.qadr = np.asarray(arm_dofs), np.asarray(arm_qpos)
        self.q_null = np.asarray(q_null, dtype=np.float64)
        self.gains = gains
        self.clip_pos = np.asarray(gains.clip_pos)
        self.goal_pos = np.zeros(3)
        self.goal_quat = np.array([1.0, 0.0, 0.0, 0.0])
        self._jp = np.zeros((3, model.nv))
        self._jr = np.zeros((3, model.nv))

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """TCP position and rotation matrix (world)."""
        d = self.data
        return d.site_xpos[self.site].copy(), d.site_xmat[self.site].reshape(3, 3).copy()

    def hold(self) -> None:
        """Goal = where the TCP is now (after a reset)."""
        p, r = self.tcp_pose()
        self.set_goal(p, r)
        self.refresh()

    def set_goal(self, pos: np.ndarray, mat: np.ndarray) -> None:
        self.goal_pos = np.asarray(pos, dtype=np.float64).copy()
        self.goal_quat = mat_to_quat(mat)

    def refresh(self, posture: bool = True) -> None:
        """Move the target to the clipped set point; with ``posture``, also update the nullspace torque."""
        d, g = self.data, self.gains
        p = d.site_xpos[self.site]
        q = mat_to_quat(d.site_xmat[self.site])
        d.mocap_pos[self.mocap] = p + np.clip(self.goal_pos - p, -self.clip_pos, self.clip_pos)
        w = np.clip(rotvec_between(q, self.goal_quat), -g.clip_rot, g.clip_rot)
        d.mocap_quat[self.mocap] = rotate_quat(q, w)
        if posture:
            # A posture spring projected on the nullspace of the TCP task, N = I - J^T (J J^T)^-1 J, so it
            # exerts no force at the TCP; joint damping (gym-hil's 1 N m s/rad) damps it.
            mujoco.mj_jacSite(self.model, d, self._jp, self._jr, self.site)
            jac = np.concatenate([self._jp[:, self.dofs], self._jr[:, self.dofs]])
            tau0 = g.null_kp * (self.q_null - d.qpos[self.qadr])
            d.qfrc_applied[self.dofs] = tau0 - jac.T @ np.linalg.solve(jac @ jac.T, jac @ tau0)

    def run(self, n_substeps: int, refresh_every: int, ft: slice, posture_every: int = 25) -> np.ndarray:
        """Step physics ``n_substeps`` times; return the sensor values in ``ft`` averaged over the substeps."""
        m, d = self.model, self.data
        acc = np.zeros(ft.stop - ft.start)
        for k in range(n_substeps):
            if k % refresh_every == 0:
                self.refresh(posture=k % posture_every == 0)
            mujoco.mj_step(m, d)
            acc += d.sensordata[ft]
        return acc / n_substeps


def solve_ik(model: mujoco.MjModel, data: mujoco.MjData, site: int, arm_qpos: np.ndarray, arm_dofs: np.ndarray,
             pos: np.ndarray, mat: np.ndarray, q_start: np.ndarray, iters: int = 200, tol: float = 1e-6) -> np.ndarray:
    """Joint angles that put ``site`` at (pos, mat): damped least squares from ``q_start`` (nullspace pulled
    toward it). Leaves ``data`` at the solution's kinematics."""
    q = np.asarray(q_start, dtype=np.float64).copy()
    lo, hi = model.jnt_range[model.dof_jntid[arm_dofs]].T
    jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    goal_q = mat_to_quat(mat)
    for _ in range(iters):
        data.qpos[arm_qpos] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        err = np.concatenate([pos - data.site_xpos[site], rotvec_between(mat_to_quat(data.site_xmat[site]), goal_q)])
        if np.linalg.norm(err) < tol:
            break
        mujoco.mj_jacSite(model, data, jp, jr, site)
        jac = np.concatenate([jp[:, arm_dofs], jr[:, arm_dofs]])
        dq = jac.T @ np.linalg.solve(jac @ jac.T + 1e-6 * np.eye(6), err)
        null = np.eye(len(q)) - np.linalg.pinv(jac) @ jac
        dq += 0.1 * null @ (q_start - q)
        q = np.clip(q + dq, lo, hi)
    else:
        raise RuntimeError(f"IK did not converge: residual {np.linalg.norm(err):.2e}")
    return q
