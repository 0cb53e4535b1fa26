"""PegInsertionEnv: per-shape insertion and blocking, the gymnasium contract, determinism, F/T, validation."""

from __future__ import annotations

import importlib.util
import warnings

import gymnasium as gym
import numpy as np
import pytest

if importlib.util.find_spec("gym_hil") is None:  # find_spec, not import: gym_hil would import mujoco too early
    pytest.skip("the peg env loads the Panda from gym-hil (pip install --no-deps gym-hil)", allow_module_level=True)

from lerobot_blindfold.envs.peg_config import GYM_ID, register_gym_id  # noqa: E402
from lerobot_blindfold.peg.controller import GAINS  # noqa: E402
from lerobot_blindfold.peg.env import PegInsertionEnv, yaw_of  # noqa: E402
from lerobot_blindfold.experts.peg import InformedPegExpert  # noqa: E402
from lerobot_blindfold.peg.shapes import SHAPES  # noqa: E402

Z_FORCE_LIMIT = float(GAINS.force_limit[2])  # 20 N


def _aligned_env(shape: str) -> PegInsertionEnv:
    """Starts exactly over the hole, yaw aligned (no reset randomisation), state only."""
    return PegInsertionEnv(shape=shape, obs_type="agent_pos", reset_xy_box_mm=0.0, reset_yaw_deg=0.0)


def _hold(env: PegInsertionEnv, goal_xy: np.ndarray, goal_yaw: float, z: float) -> np.ndarray:
    """Action holding the TCP at ``goal_xy``, the peg vertical at ``goal_yaw``, with vertical action ``z``."""
    pos, mat = env.controller.tcp_pose()
    a = np.zeros(6)
    a[:2] = (goal_xy - pos[:2]) / 0.02
    a[2] = z
    a[3:5] = np.array([mat[1, 2], -mat[0, 2]]) / 0.1  # level: rotate the peg axis back to vertical
    a[5] = (goal_yaw - yaw_of(mat)) / 0.1
    return np.clip(a, -1, 1)


def _press_misaligned(env: PegInsertionEnv, yaw_off: float, xy_off: np.ndarray, steps: int = 20) -> dict:
    """Turn/shift in the air, lower the peg 2 mm per step until it touches, then push as hard as the
    controller allows (a goal 2 cm down: the clipped spring's 20 N) for ``steps`` steps."""
    env.reset(seed=0)
    hx, hy, hyaw = env.hole_pose()
    goal_xy, goal_yaw = np.array([hx, hy]) + xy_off, hyaw + yaw_off
    for _ in range(30):
        env.step(_hold(env, goal_xy, goal_yaw, float(np.clip((env.tip_depth() + 0.003) / 0.02, -1, 1))))
    for _ in range(10):
        obs, *_ = env.step(_hold(env, goal_xy, goal_yaw, -0.1))
        if obs["agent_pos"][15] > 3.0:
            break
    max_tip, max_pen, fz, success = -np.inf, 0.0, 0.0, False
    for _ in range(steps):
        obs, _, terminated, _, info = env.step(_hold(env, goal_xy, goal_yaw, -1.0))
        d = env.data
        max_pen = max([max_pen] + [-d.contact[i].dist for i in range(d.ncon)])
        max_tip = max(max_tip, info["tip_depth_mm"])
        fz, success = float(obs["agent_pos"][15]), success or terminated
    return {"tip_mm": max_tip, "penetration_mm": max_pen * 1e3, "fz": fz, "success": success}


@pytest.mark.parametrize("shape", SHAPES)
def test_aligned_peg_inserts_and_misaligned_peg_is_blocked(shape: str) -> None:
    env = _aligned_env(shape)
    obs, _ = env.reset(seed=0)
    expert = InformedPegExpert()
    expert.reset(0)
    for _ in range(60):
        obs, reward, terminated, truncated, info = env.step(expert.act(obs, env))
        if terminated:
            break
    assert terminated and info["is_success"] and reward == 1.0, f"aligned {shape} did not insert: {info}"
    assert info["tip_depth_mm"] >= 15.0

    # Misaligned by 15 deg (the circle has no yaw to get wrong: shift it 2 mm instead).
    if shape == "circle":
        out = _press_misaligned(env, 0.0, np.array([0.002, 0.0]))
    else:
        out = _press_misaligned(env, np.deg2rad(15.0), np.zeros(2))
    assert not out["success"], f"misaligned {shape} went in: {out}"
    assert out["tip_mm"] <= 0.5 and out["penetration_mm"] <= 0.5, out
    assert out["fz"] >= 0.95 * Z_FORCE_LIMIT, f"the push was not at the controller's force limit: {out}"
    assert out["fz"] <= 1.05 * Z_FORCE_LIMIT, f"the contact force exceeds the controller's bound: {out}"


def test_check_env_passes() -> None:
    from gymnasium.utils.env_checker import check_env

    register_gym_id()
    env = gym.make(GYM_ID, shape="star", disable_env_checker=True)  # made by id: check_env also tries render_mode=None
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # check_env's warnings are failures too
        check_env(env.unwrapped)  # the raw env, which keeps the spec gym.make gave it
    env.close()


def test_gym_make_by_id_with_time_limit() -> None:
    register_gym_id()
    env = gym.make(GYM_ID, shape="plus", obs_type="agent_pos", max_episode_steps=3)
    env.reset(seed=1)
    for _ in range(3):
        _, _, terminated, truncated, info = env.step(np.zeros(6, dtype=np.float32))
    assert truncated and not terminated and info["is_success"] is False
    assert env.unwrapped.shape == "plus"


def test_same_seed_same_episode() -> None:
    actions = np.random.default_rng(3).uniform(-1, 1, size=(12, 6))
    actions[:, 2] = -1.0  # reach the board: contacts included
    runs = []
    for _ in range(2):
        env = PegInsertionEnv(shapes=["square", "star", "plus"])
        obs, info = env.reset(seed=7)
        trace = [obs]
        for a in actions:
            trace.append(env.step(a)[0])
        runs.append((info["shape"], trace))
        env.close()
    assert runs[0][0] == runs[1][0] == "star"  # seed 7 -> shapes[7 % 3]
    for a, b in zip(runs[0][1], runs[1][1], strict=True):
        np.testing.assert_array_equal(a["agent_pos"], b["agent_pos"])
        for cam in ("wrist_1", "wrist_2"):
            np.testing.assert_array_equal(a["pixels"][cam], b["pixels"][cam])
    other = PegInsertionEnv(shapes=["square", "star", "plus"], obs_type="agent_pos")
    first = other.reset(seed=8)[0]["agent_pos"]
    assert not np.array_equal(first, runs[0][1][0]["agent_pos"])  # another seed, another start


def test_reset_follows_the_paper() -> None:
    env = PegInsertionEnv(shape="square", obs_type="agent_pos")
    xy, yaw, tip = [], [], []
    for seed in range(40):
        env.reset(seed=seed)
        tip.append(-env.tip_depth())
        xy.append(env.data.site_xpos[env.scene.tip_site][:2] - env.hole_xy)
        yaw.append(yaw_of(env.controller.tcp_pose()[1]) - env.hole_yaw)
    np.testing.assert_allclose(tip, 0.10, atol=1e-5)  # 10 cm above the board top
    assert np.abs(np.array(xy)).max() <= 0.0025 + 1e-6  # a 5 mm box
    assert np.abs(yaw).max() <= np.deg2rad(60) + 1e-6 and np.ptp(yaw) > np.deg2rad(60)


def test_shape_choice_by_seed_option_and_errors() -> None:
    env = PegInsertionEnv(shapes="hexagon, circle", obs_type="agent_pos")
    assert [env.reset(seed=s)[1]["shape"] for s in range(4)] == ["hexagon", "circle"] * 2
    assert env.reset(seed=0, options={"shape": "circle"})[1]["shape"] == "circle"
    with pytest.raises(ValueError, match="square.*hexagon"):
        env.reset(options={"shape": "square"})
    with pytest.raises(ValueError, match="blob"):
        PegInsertionEnv(shape="blob")
    with pytest.raises(ValueError, match="either shape"):
        PegInsertionEnv(shape="star", shapes=["plus"])
    with pytest.raises(ValueError, match="control_hz=7"):
        PegInsertionEnv(control_hz=7)
    with pytest.raises(ValueError, match="clearance_mm"):
        PegInsertionEnv(clearance_mm=0.0)
    with pytest.raises(ValueError, match="obs_type"):
        PegInsertionEnv(obs_type="depth")
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        env.step(np.zeros(3))


def test_force_torque_is_tared_averaged_and_bounded() -> None:
    env = _aligned_env("square")
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs["agent_pos"][13:19], 0.0, atol=1e-6)
    obs, *_ = env.step(np.zeros(6))
    assert np.abs(obs["agent_pos"][13:19]).max() < 0.05  # hanging still: only the tared weight
    hx, hy, hyaw = env.hole_pose()
    for _ in range(15):
        obs, *_ = env.step(_hold(env, np.array([hx, hy]), hyaw + np.deg2rad(20), 0.0))
    z_contact = None
    for _ in range(20):  # down onto the board, then 2 mm below the contact height
        pos = env.controller.tcp_pose()[0]
        if z_contact is None and obs["agent_pos"][15] > 3.0:
            z_contact = pos[2]
        z = -1.0 if z_contact is None else (z_contact - 0.002 - pos[2]) / 0.02
        obs, *_ = env.step(_hold(env, np.array([hx, hy]), hyaw + np.deg2rad(20), z))
    fz = float(obs["agent_pos"][15])
    # the world pushes the peg up with the impedance spring's force: K * 2 mm = 4 N
    assert fz == pytest.approx(GAINS.kp_pos * 0.002, rel=0.15)
    assert abs(obs["agent_pos"][13]) < 1.0 and abs(obs["agent_pos"][14]) < 1.0


def test_action_is_clipped_and_render_works() -> None:
    a, b = PegInsertionEnv(shape="triangle", obs_type="agent_pos"), PegInsertionEnv(shape="triangle",
                                                                                     obs_type="agent_pos")
    a.reset(seed=4)
    b.reset(seed=4)
    big = np.array([5.0, -3.0, -2.0, 0.0, 0.0, 9.0])
    np.testing.assert_array_equal(a.step(big)[0]["agent_pos"], b.step(np.clip(big, -1, 1))[0]["agent_pos"])
    frame = a.render()
    assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8 and frame.std() > 5
    a.close()


def test_a_shape_behaves_the_same_alone_or_among_others() -> None:
    alone = PegInsertionEnv(shape="star", obs_type="agent_pos")
    among = PegInsertionEnv(shapes=["square", "star", "plus"], obs_type="agent_pos")
    a, _ = alone.reset(seed=3)
    b, _ = among.reset(seed=3, options={"shape": "star"})
    np.testing.assert_array_equal(a["agent_pos"], b["agent_pos"])
    actions = np.random.default_rng(0).uniform(-1, 1, size=(25, 6))
    actions[:, 2] = -0.7  # down onto the board and twisting there
    for act in actions:
        a, b = alone.step(act)[0], among.step(act)[0]
        np.testing.assert_array_equal(a["agent_pos"], b["agent_pos"])  # the other pegs weigh nothing, touch nothing
    assert np.abs(a["agent_pos"][13:16]).max() > 1.0  # there was contact


def test_tracked_rates_match_the_documented_ones() -> None:
    """The docstring's rates (the impedance bounds them below the nominal 0.1 rad / 20 mm per step)."""
    from lerobot_blindfold.peg.shapes import quat_yaw

    env = PegInsertionEnv(shape="square", obs_type="agent_pos", reset_xy_box_mm=0.0, reset_yaw_deg=0.0)
    rates = {}
    for axis, cmd in ((5, 0.25), (5, 0.5), (5, 1.0), (2, -1.0)):
        obs, _ = env.reset(seed=0)
        before = []
        for _ in range(5):
            a = np.zeros(6, np.float32)
            a[axis] = cmd
            before.append(obs["agent_pos"].copy())
            obs, *_ = env.step(a)
        s0, s1 = before[-1], obs["agent_pos"]  # the last step, past the start-up transient
        rates[(axis, cmd)] = (np.rad2deg(quat_yaw(s1[3:7]) - quat_yaw(s0[3:7])) if axis == 5
                              else (s1[2] - s0[2]) * 1e3)
    assert 1.0 < rates[(5, 0.25)] < 1.5 and 1.7 < rates[(5, 0.5)] < 2.2 and 1.7 < rates[(5, 1.0)] < 2.2, rates
    assert -18.0 < rates[(2, -1.0)] < -14.0, rates
