"""The hole mask: exact (checked against the cameras' geometry), it hides the slot, and the data stay raw."""

from __future__ import annotations

import importlib.util

import mujoco
import numpy as np
import pytest

if importlib.util.find_spec("gym_hil") is None:
    pytest.skip("the peg env loads the Panda from gym-hil (pip install --no-deps gym-hil)", allow_module_level=True)

from lerobot_blindfold.blindfolds.config import HoleMaskConfig  # noqa: E402
from lerobot_blindfold.envs.peg_config import BlindfoldPegEnv  # noqa: E402
from lerobot_blindfold.peg.env import PegInsertionEnv  # noqa: E402
from lerobot_blindfold.peg.mask import apply_hole_mask, hole_masks, masked_images, operator_view  # noqa: E402
from lerobot_blindfold.peg.meshes import SLOT_DISC_RADIUS  # noqa: E402
from lerobot_blindfold.record.peg_source import PegSource  # noqa: E402
from lerobot_blindfold.peg.scene import HIDDEN_GROUP, WRIST_CAMERAS, WRIST_FOVY  # noqa: E402
from lerobot_blindfold.peg.shapes import BOARD_HEIGHT, get_shape, hole_outline  # noqa: E402

from polygons import inside  # noqa: E402


def _board_hits(env: PegInsertionEnv, cam: str) -> tuple[np.ndarray, float]:
    """Where each pixel centre's ray crosses the board-top plane, in the hole's frame; and the pixel footprint."""
    d, cid, size = env.data, env.scene.cameras[cam], env.image_size
    f = (size / 2) / np.tan(np.deg2rad(WRIST_FOVY) / 2)
    rows, cols = np.mgrid[0:size, 0:size]
    rays = np.stack([(cols + 0.5 - size / 2) / f, (size / 2 - rows - 0.5) / f, -np.ones_like(rows, float)], -1)
    rays = rays @ d.cam_xmat[cid].reshape(3, 3).T
    origin = d.cam_xpos[cid]
    t = (BOARD_HEIGHT - origin[2]) / rays[..., 2]
    hit = origin[:2] + t[..., None] * rays[..., :2] - env.hole_xy
    c, s = np.cos(-env.hole_yaw), np.sin(-env.hole_yaw)
    hit = hit @ np.array([[c, -s], [s, c]]).T
    return hit, float((origin[2] - BOARD_HEIGHT) / f)


@pytest.mark.parametrize("shape", ["star", "plus", "cutout_rectangle", "circle", "trapezoid"])
def test_mask_is_exactly_the_slot_seen_through_its_top(shape: str) -> None:
    env = PegInsertionEnv(shape=shape, hole_yaw_deg=30.0)
    env.reset(seed=3)
    for _ in range(4):
        env.step(np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.3]))  # closer, turned: a new view of the board
    ids = env.scene.ids[shape]
    env.model.geom_group[ids.peg_geoms] = HIDDEN_GROUP  # nothing in front of the slot
    hole = hole_outline(get_shape(shape), env.clearance)
    for region, inside_fn in (("disc", lambda p: np.linalg.norm(p, axis=-1) < SLOT_DISC_RADIUS),
                              ("slot", lambda p: inside(hole, p.reshape(-1, 2)).reshape(p.shape[:-1]))):
        masks = hole_masks(env, region)
        for cam in WRIST_CAMERAS:
            hit, footprint = _board_hits(env, cam)
            want = inside_fn(hit)
            assert want.sum() > 200, "the slot should be well in view"
            wrong = masks[cam] != want
            # disagreement only where the boundary crosses the pixel (within ~1.5 footprints of it)
            for yx in np.argwhere(wrong):
                p = hit[tuple(yx)]
                near = [inside_fn(p + footprint * 1.5 * np.array(o)) != want[tuple(yx)]
                        for o in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1), (1, -1), (-1, 1))]
                assert any(near), f"{region} mask of {cam} is wrong far from the slot's boundary at {yx}"
            assert wrong.sum() <= 0.1 * want.sum()


def test_disc_mask_covers_the_slot_and_hides_its_outline() -> None:
    env = PegInsertionEnv(shapes=["star", "square"])
    obs, _ = env.reset(seed=0)
    disc, slot = hole_masks(env, "disc"), hole_masks(env, "slot")
    painted, _ = masked_images(env, obs)
    for cam in WRIST_CAMERAS:
        assert slot[cam].any() and np.all(disc[cam][slot[cam]]), "the disc must cover every slot pixel"
        assert disc[cam].sum() > 2 * slot[cam].sum()
        assert np.all(painted[cam][disc[cam]] == 0)
        np.testing.assert_array_equal(painted[cam][~disc[cam]], obs["pixels"][cam][~disc[cam]])
    # Same place, another shape: the painted region is identical where the peg does not cover it, so the
    # operator cannot tell the slot's shape from the mask.
    obs2, _ = env.reset(seed=0, options={"shape": "square"})
    disc2 = hole_masks(env, "disc")
    for cam in WRIST_CAMERAS:
        rows = np.nonzero(disc[cam].any(axis=1) | disc2[cam].any(axis=1))[0]
        lower = slice(rows.max() - 3, rows.max() + 1)  # the near rim, where no peg is in front
        np.testing.assert_array_equal(disc[cam][lower], disc2[cam][lower])


def _masked_at_board_yaw(env: PegInsertionEnv, deg: float) -> dict[str, np.ndarray]:
    """The operator's masked wrist images with the board (and its hole) turned to ``deg``, the peg unmoved."""
    half = np.deg2rad(deg) / 2
    env.data.mocap_quat[env.scene.board_mocap] = [np.cos(half), 0.0, 0.0, np.sin(half)]
    mujoco.mj_forward(env.model, env.data)
    return masked_images(env, {"pixels": {cam: env.render_wrist(cam) for cam in WRIST_CAMERAS}})[0]


@pytest.mark.parametrize("shape", ["square", "rectangle", "plus"])
def test_round_board_leaves_no_yaw_in_the_masked_view(shape: str) -> None:
    """Two hole yaws 30 deg apart, the peg right above the hole: the masked views are identical on the round
    (default) board; on the square board its edges show the turn, i.e. the yaw error the operator must find."""
    differing = {}
    for board in ("round", "square"):
        env = PegInsertionEnv(shape=shape, reset_xy_box_mm=0.0, board=board)
        env.reset(seed=3)
        a, b = _masked_at_board_yaw(env, 0.0), _masked_at_board_yaw(env, 30.0)
        differing[board] = max(float((np.abs(a[c].astype(int) - b[c].astype(int)).max(-1) > 8).mean())
                               for c in WRIST_CAMERAS)
        env.close()
    assert differing["round"] == 0.0
    assert differing["square"] > 0.02


def test_wrist_frames_do_not_saturate() -> None:
    """No large area is clipped at 255 (the noise blindfold's noise would be clipped away there)."""
    env = PegInsertionEnv(shape="square", board="square")
    obs, _ = env.reset(seed=0)
    for cam in WRIST_CAMERAS:
        assert (obs["pixels"][cam].max(-1) == 255).mean() < 0.01
    env.close()


def test_operator_view_layout_and_hole_mask_blindfold() -> None:
    env = PegInsertionEnv(shape="hexagon")
    obs, _ = env.reset(seed=2)
    raw = {cam: obs["pixels"][cam].copy() for cam in WRIST_CAMERAS}
    view = operator_view(env, obs)
    assert set(view) == {"wrist_1", "wrist_2", "wrist_1.hole_mask", "wrist_2.hole_mask", "agent_pos", "shape"}
    shown = HoleMaskConfig().pipeline("peg")(view)
    assert "wrist_1.hole_mask" not in shown
    ours = apply_hole_mask(operator_view(env, obs))
    for cam in WRIST_CAMERAS:
        np.testing.assert_array_equal(shown[cam], ours[cam])
        assert (shown[cam] != raw[cam]).any(axis=-1).sum() > 100
        np.testing.assert_array_equal(obs["pixels"][cam], raw[cam])  # the observation itself is untouched
    noisy = HoleMaskConfig(max_noise=100).pipeline("peg")(operator_view(env, obs))
    hole = operator_view(env, obs)["wrist_1.hole_mask"]
    assert noisy["wrist_1"][hole].max() > 0 and noisy["wrist_1"][hole].max() <= 100  # black plus U[0, 100]


def test_recorded_frames_are_raw_while_the_operator_sees_the_mask() -> None:
    cfg = BlindfoldPegEnv(train_shapes="plus,star")
    source = PegSource(cfg)
    env = source.make_env()
    blindfold = HoleMaskConfig().pipeline("peg")
    spec = source.plan(1, base_seed=0)[1]
    obs = source.reset(env, spec)
    assert env.shape == spec.task == "star"
    for _ in range(3):
        view = blindfold(source.view(env, obs, with_render=False))
        action = source.to_env_action(np.array([0, 0, -1, 0, 0, 0.5]))
        frame = source.frame(obs, action, 0.0, False, spec)
        for cam in WRIST_CAMERAS:
            stored = frame[f"observation.images.{cam}"]
            np.testing.assert_array_equal(stored, env.render_wrist(cam))  # what the camera sees, unmasked
            assert not np.array_equal(stored, view[cam])
        assert set(source.features(video=False)) >= set(frame)
        obs, *_ = env.step(action)
