"""The marker hole mask in the peg sim (issue 24): the board carries the ArUco markers, the step sees only the
wrist frames, and MuJoCo's segmentation says where the slot really is. Also ``lerobot-record`` with the
blindfolded wrapper around the sim robot, and ``lerobot-blindfold-record``, both on the marker path.
"""

from __future__ import annotations

import importlib.util
from collections import Counter

import cv2
import numpy as np
import pytest

from lerobot_blindfold.blindfolds.config import MarkerHoleMaskConfig
from lerobot_blindfold.blindfolds.markers import SIM_WRIST_CAMERAS, SIM_WRIST_FOVY, Intrinsics
from lerobot_blindfold.peg.board_markers import SIM_BOARD

pytestmark = pytest.mark.skipif(importlib.util.find_spec("gym_hil") is None,
                                reason="the peg env loads the Panda from gym-hil")
SIZE = 480
K60 = Intrinsics.from_fovy(60.0, SIZE, SIZE)


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def test_the_masks_sim_constants_are_the_scenes() -> None:
    """markers.py copies two constants of peg.scene (importing it would load MuJoCo for a real robot)."""
    from lerobot_blindfold.peg.scene import WRIST_CAMERAS, WRIST_FOVY

    assert SIM_WRIST_CAMERAS == WRIST_CAMERAS and SIM_WRIST_FOVY == WRIST_FOVY


# -- the sim: markers on the board, checked against the segmentation ------------------------------------------
def _board_pose(env, cam: str) -> tuple[np.ndarray, np.ndarray]:
    """The true board pose in one wrist camera (OpenCV axes, mm), from the sim's state."""
    from lerobot_blindfold.peg.shapes import BOARD_HEIGHT

    cid = env.scene.cameras[cam]
    world_to_cv = np.diag([1.0, -1.0, -1.0]) @ env.data.cam_xmat[cid].reshape(3, 3).T
    c, s = np.cos(env.hole_yaw), np.sin(env.hole_yaw)
    rot = world_to_cv @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    origin = np.array([env.hole_xy[0], env.hole_xy[1], BOARD_HEIGHT])
    rvec, _ = cv2.Rodrigues(rot)
    return rvec, (world_to_cv @ (origin - env.data.cam_xpos[cid]) * 1e3).reshape(3, 1)


def _occluded_markers(env, cam: str, pose: tuple[np.ndarray, np.ndarray], seg: np.ndarray) -> tuple[int, int]:
    """(markers wholly in the image, how many of those something off the board covers): the segmentation
    render says which body each pixel of the marker's square shows (the peg, the gripper's fingers)."""
    board = env.model.body("board").id
    off_board = env.model.geom_bodyid[np.maximum(seg, 0)] != board
    in_view = covered = 0
    for pts in SIM_BOARD.object_points().values():
        img, _ = cv2.projectPoints(pts, *pose, K60.k, K60.d)
        if not np.all((img > 0) & (img < SIZE - 1)):
            continue
        # 5 % inside the square: its outer corners are 1.6 mm from the board's edge, a rounded pixel off it
        # would show the floor and count as covered.
        inner, _ = cv2.projectPoints(pts.mean(0) + 0.9 * (pts - pts.mean(0)), *pose, K60.k, K60.d)
        square = np.zeros(seg.shape, np.uint8)
        cv2.fillConvexPoly(square, np.round(inner.reshape(4, 2)).astype(np.int32), 1)
        in_view += 1
        covered += bool((off_board & (square > 0)).any())
    return in_view, covered


def test_sim_marker_mask_matches_the_segmentation_mask() -> None:
    """Informed-expert episodes (three shapes, hole yaw up to 30 deg, from the start pose down into the hole)
    with markers on the board; the step sees only the wrist frames. Truth: the slot's segmentation ("disc":
    rim, walls, floor) rendered with the peg hidden, i.e. the whole disc, since a geometric mask paints
    whatever stands in front of it (the IoU with the disc as rendered, peg in front, is printed too). In
    episode 1 the markers vanish for 6 frames during the descent (glare: painted board-grey), so the hold and
    the fallback run while the camera moves.

    How often the peg and gripper hide markers (printed; measured on the 108 clear frames): all 8 markers are
    in the image in every frame, and in every frame the peg or the fingers cover part of 2 to 3 of them (mean
    2.4); 5.5 are detected on average, never fewer than 5, so every clear frame had a pose (IoU with the whole
    disc min 0.918, mean 0.937; with the disc as rendered, peg in front, 0.61). The test requires covered
    markers in most frames (else it would not exercise occlusion) and a pose in 95 % of the clear frames.
    """
    from lerobot_blindfold.experts.peg import InformedPegExpert
    from lerobot_blindfold.peg.env import PegInsertionEnv
    from lerobot_blindfold.peg.mask import slot_geom_ids
    from lerobot_blindfold.peg.scene import HIDDEN_GROUP, VISIBLE_GROUP, WRIST_CAMERAS

    cv2.setNumThreads(1)
    env = PegInsertionEnv(shapes=["square", "star", "hexagon"], image_size=SIZE, board_markers=True,
                          hole_yaw_deg=30.0, max_steps=25)
    step = MarkerHoleMaskConfig(cover="disc").steps("peg")[0]
    expert = InformedPegExpert()
    glare = {(1, t) for t in range(2, 8)}
    rows = []  # (episode, t, cam, status, detected, in view, IoU whole disc, IoU as rendered, leaks, pose err mm,
    #            markers covered)
    for episode in range(3):
        obs, _ = env.reset(seed=episode)
        expert.reset(episode)
        step.reset()
        for t in range(25):
            slot = slot_geom_ids(env, "disc")
            segs = {cam: env.render_wrist_segmentation(cam) for cam in WRIST_CAMERAS}
            seen = {cam: np.isin(segs[cam], slot) for cam in WRIST_CAMERAS}
            peg = env.scene.ids[env.shape].peg_geoms
            env.model.geom_group[peg] = HIDDEN_GROUP
            whole = {cam: np.isin(env.render_wrist_segmentation(cam), slot) for cam in WRIST_CAMERAS}
            env.model.geom_group[peg] = VISIBLE_GROUP
            view = {cam: obs["pixels"][cam].copy() for cam in WRIST_CAMERAS}
            poses = {cam: _board_pose(env, cam) for cam in WRIST_CAMERAS}
            if (episode, t) in glare:
                for cam in WRIST_CAMERAS:
                    for m in SIM_BOARD.markers:
                        sq = SIM_BOARD.marker_corners(m)
                        grown = np.column_stack([sq.mean(0) + 1.3 * (sq - sq.mean(0)), np.zeros(4)])
                        img, _ = cv2.projectPoints(grown, *poses[cam], K60.k, K60.d)
                        cv2.fillConvexPoly(view[cam], np.round(img.reshape(4, 2)).astype(np.int32), (205, 208, 214))
            out = step.observation(view)
            for cam in WRIST_CAMERAS:
                r = step.last[cam]
                painted = r.mask
                assert (out[cam][painted] == 0).all()
                err = np.nan if r.pose is None or r.status != "detected" else float(
                    np.linalg.norm(r.pose[1] - poses[cam][1]))
                in_view, covered = _occluded_markers(env, cam, poses[cam], segs[cam])
                rows.append((episode, t, cam, r.status, r.markers, in_view,
                             _iou(painted, whole[cam]), _iou(painted, seen[cam]),
                             int((seen[cam] & ~painted).sum() + (whole[cam] & ~painted).sum()), err, covered))
            obs, _, terminated, truncated, _ = env.step(expert.act({"agent_pos": obs["agent_pos"]}, env))
            if terminated or truncated:
                break
    env.close()

    leaks = [r for r in rows if r[8]]
    assert not leaks, f"slot pixels left unpainted: {leaks[:3]}"
    detected = [r for r in rows if r[3] == "detected"]
    assert min(r[6] for r in detected) >= 0.9, min(detected, key=lambda r: r[6])
    in_glare = [r[3] for r in rows if (r[0], r[1]) in glare]
    assert in_glare == ["held"] * 6 + ["fallback_frame"] * 6  # 3 held frames per camera, then everything
    clear = [r for r in rows if (r[0], r[1]) not in glare]
    assert len(clear) >= 60  # the episodes ran (not one frame each)
    assert sum(r[3] == "detected" for r in clear) >= 0.95 * len(clear)
    assert max(r[9] for r in detected) < 3.0  # board position error (mm) of the estimated pose
    occluded = np.mean([r[10] > 0 for r in clear])
    assert occluded > 0.5, f"markers covered in only {occluded:.0%} of the frames: the occlusion is not tested"
    print(f"\nmarker hole mask on {len(rows)} wrist frames ({len(clear)} without glare): detected "
          f"{len(detected)}; IoU with the whole disc min {min(r[6] for r in detected):.3f} mean "
          f"{np.mean([r[6] for r in detected]):.3f}; IoU with the disc as rendered (peg in front) mean "
          f"{np.mean([r[7] for r in detected]):.3f}; pose error mean {np.nanmean([r[9] for r in detected]):.2f} mm; "
          f"markers in the image per frame {np.mean([r[5] for r in clear]):.2f} of 8, covered by the peg or "
          f"gripper {np.mean([r[10] for r in clear]):.2f} (frames with one covered: {occluded:.0%}), detected "
          f"{np.mean([r[4] for r in clear]):.2f} (fewest {min(r[4] for r in clear)}); statuses "
          f"{dict(Counter(r[3] for r in rows))}")


# -- lerobot-record: the blindfolded wrapper on the sim robot, marker path ------------------------------------
def test_lerobot_record_with_the_marker_hole_mask(tmp_path, monkeypatch) -> None:
    """LeRobot's own record(): the dataset gets the sim robot's raw wrist frames, the display (what the
    operator watches) the marker-masked ones, and in no displayed frame is a pixel of the slot unpainted.
    A replay of the recorded actions gives each tick's raw frames and segmentation."""
    import lerobot.scripts.lerobot_record as lerobot_record
    from lerobot.configs.dataset import DatasetRecordConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.teleoperators.teleoperator import Teleoperator

    import lerobot_robot_blindfold  # noqa: F401  (record() from Python does no plugin discovery)
    from lerobot_blindfold.peg.env import PegInsertionEnv
    from lerobot_blindfold.peg.mask import hole_masks
    from lerobot_blindfold.robots.config_blindfolded import BlindfoldedRobotConfig
    from lerobot_blindfold.robots.config_sim_peg import BlindfoldSimPegRobotConfig
    from lerobot_blindfold.robots.sim_peg import ACTION_NAMES
    from lerobot_blindfold.teleop.config_scripted import BlindfoldScriptedTeleopConfig
    from lerobot_blindfold.teleop.link import LINK

    class Descend(Teleoperator):
        """A fixed stream of actions (down, swaying, turning): no peg teleoperator is needed for this test."""

        name = "descend"
        config_class = BlindfoldScriptedTeleopConfig

        def __init__(self) -> None:
            self.k = 0

        action_features = {n: float for n in ACTION_NAMES}
        feedback_features: dict = {}
        is_connected = is_calibrated = True

        def connect(self, calibrate: bool = True) -> None: ...
        def calibrate(self) -> None: ...
        def configure(self) -> None: ...
        def send_feedback(self, feedback) -> None: ...
        def disconnect(self) -> None: ...

        def get_action(self) -> dict[str, float]:
            self.k += 1
            a = np.array([0.3 * np.sin(self.k), 0.3 * np.cos(self.k), -0.8, 0.0, 0.0, 0.4], dtype=np.float32)
            return dict(zip(ACTION_NAMES, a.tolist(), strict=True))  # float32 values: the replay is exact

    cv2.setNumThreads(1)
    shown: list[dict] = []
    monkeypatch.setattr(lerobot_record, "init_visualization", lambda *a, **k: None)
    monkeypatch.setattr(lerobot_record, "shutdown_visualization", lambda *a, **k: None)
    monkeypatch.setattr(lerobot_record, "log_visualization_data",
                        lambda mode, observation=None, action=None, compress_images=False: shown.append(observation))
    monkeypatch.setattr(lerobot_record, "make_teleoperator_from_config", lambda cfg: Descend())
    inner = BlindfoldSimPegRobotConfig(calibration_dir=tmp_path, max_steps=6, hole_yaw_deg=20.0)
    cfg = lerobot_record.RecordConfig(
        robot=BlindfoldedRobotConfig(inner=inner, blindfold=MarkerHoleMaskConfig(), window=False,
                                     calibration_dir=tmp_path),
        teleop=BlindfoldScriptedTeleopConfig(calibration_dir=tmp_path),
        dataset=DatasetRecordConfig(repo_id="local/peg_markers", root=str(tmp_path / "ds"), single_task="peg",
                                    fps=10, num_episodes=1, episode_time_s=1.5, reset_time_s=0, video=False,
                                    push_to_hub=False, no_stamp=True),
        display_data=True, play_sounds=False,
    )
    try:
        lerobot_record.record(cfg)
    finally:
        LINK.clear()
    ds = LeRobotDataset("local/peg_markers", root=tmp_path / "ds")
    assert ds.num_frames == len(shown) >= 3

    env = PegInsertionEnv(**inner.env_options)
    offline = MarkerHoleMaskConfig().steps("peg")[0]  # the same step, run here on the raw frames
    episode = 0
    obs, _ = env.reset(seed=inner.seed)
    for t in range(ds.num_frames):
        item = ds[t]
        masks = hole_masks(env, "disc")
        for cam in ("wrist_1", "wrist_2"):
            stored = np.round(item[f"observation.images.{cam}"].numpy().transpose(1, 2, 0) * 255).astype(np.uint8)
            assert np.array_equal(stored, obs["pixels"][cam]), f"tick {t} {cam}: the dataset must hold the raw frame"
            display = np.asarray(shown[t][cam])
            assert masks[cam].any() and (display[masks[cam]] == 0).all(), f"tick {t} {cam}: slot pixels shown"
            assert (display != stored).any(axis=2).mean() < 0.5  # the disc and markers, not the whole frame
            assert np.array_equal(display, offline.observation({cam: stored})[cam])
        obs, _, terminated, truncated, _ = env.step(item["action"].numpy())
        if terminated or truncated:
            episode += 1
            obs, _ = env.reset(seed=inner.seed + episode)
    env.close()


# -- lerobot-blindfold-record: the peg env with markers, the blindfolded expert behind the marker mask --------
def test_recorder_with_the_marker_hole_mask(tmp_path, monkeypatch) -> None:
    """The scripted blindfolded expert finds the hole from the marker-placed disc and inserts the peg; every
    view it was given has the slot (MuJoCo's segmentation at that tick) painted, and the dataset keeps the raw
    frames and says which blindfold and board were used."""
    import json

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_blindfold.envs.peg_config import BlindfoldPegEnv
    from lerobot_blindfold.experts.config import BlindfoldedExpertConfig
    from lerobot_blindfold.experts.peg import BlindfoldedPegExpert
    from lerobot_blindfold.peg.mask import hole_masks
    from lerobot_blindfold.peg.scene import WRIST_CAMERAS
    from lerobot_blindfold.record.peg_source import PegSource
    from lerobot_blindfold.record.recorder import RecordConfig, RecordDatasetConfig, Recorder

    cv2.setNumThreads(1)
    truth, shown, raw = [], [], []
    source_view, expert_act = PegSource.view, BlindfoldedPegExpert.act

    def view(self, env, obs, with_render):  # the slot as the segmentation has it, at the tick the view is made
        truth.append(hole_masks(env, "disc"))
        raw.append({cam: obs["pixels"][cam].copy() for cam in WRIST_CAMERAS})
        return source_view(self, env, obs, with_render)

    def act(self, view, env=None):
        shown.append({cam: np.asarray(view[cam]).copy() for cam in WRIST_CAMERAS})
        return expert_act(self, view, env)

    monkeypatch.setattr(PegSource, "view", view)
    monkeypatch.setattr(BlindfoldedPegExpert, "act", act)
    root = tmp_path / "ds"
    cfg = RecordConfig(env=BlindfoldPegEnv(train_shapes="hexagon", max_steps=60, image_size=SIZE, board_markers=True),
                       expert=BlindfoldedExpertConfig(), blindfold=MarkerHoleMaskConfig(),
                       dataset=RecordDatasetConfig(repo_id="local/peg_marker_bf", root=str(root)), progress=False)
    summary = Recorder(cfg).run()
    assert summary["episodes"] == 1
    meta = json.loads((root / "meta" / "blindfold.json").read_text())
    assert meta["episodes"][0]["success"], meta["episodes"][0]  # inserted behind the marker mask
    assert meta["blindfold"]["type"] == "marker_hole_mask" and meta["env"]["board_markers"] is True
    ds = LeRobotDataset("local/peg_marker_bf", root=root)
    assert ds.num_frames == len(shown) == len(truth) >= 5
    for t in range(ds.num_frames):
        for cam in WRIST_CAMERAS:
            assert truth[t][cam].any() and (shown[t][cam][truth[t][cam]] == 0).all(), f"tick {t} {cam}: slot shown"
            stored = np.round(ds[t][f"observation.images.{cam}"].numpy().transpose(1, 2, 0) * 255).astype(np.uint8)
            assert np.array_equal(stored, raw[t][cam]), f"tick {t} {cam}: the dataset must hold the raw frame"
