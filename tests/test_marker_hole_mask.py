"""The marker hole mask (issue 24) off the sim: the board description and its printed sheet, ChArUco
calibration on synthetic renders, the mask and its fail-safe on synthetic camera views of the printed sheet
(exact truth from the pose, also through a distorted lens), and the config. The sim against MuJoCo's
segmentation and the two recorders are in ``test_marker_hole_mask_sim.py``.
"""

from __future__ import annotations

import re

import cv2
import numpy as np
import pytest
import yaml

from lerobot_blindfold.blindfolds.calibrate import (
    Charuco,
    board_sheet,
    calibrate,
    main as calibrate_main,
    sheet_transform,
)
from lerobot_blindfold.blindfolds.config import MarkerHoleMaskConfig
from lerobot_blindfold.blindfolds.markers import (
    Intrinsics,
    MarkerHoleMasker,
    load_board,
    load_calibration,
    save_board,
    save_calibration,
)
from lerobot_blindfold.blindfolds.steps import MarkerHoleMaskBlindfold
from lerobot_blindfold.peg.board_markers import SIM_BOARD, Marker, MarkerBoard, dictionary

SIZE = 480
DPI = 200.0  # synthetic views are warped from the sheet at this resolution (about 5x the camera's)
K60 = Intrinsics.from_fovy(60.0, SIZE, SIZE)


# -- synthetic views of the printed board -------------------------------------------------------------------
def _look_down(tilt_deg: float, depth_mm: float, offset_mm=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """(rvec, tvec) of the board in a camera ``depth_mm`` above it, tilted about its x axis."""
    a = np.deg2rad(tilt_deg)
    flip = np.diag([1.0, -1.0, -1.0])  # board z (up) looks back at the camera
    tilt = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    rvec, _ = cv2.Rodrigues(tilt @ flip)
    return rvec, np.array([[offset_mm[0]], [offset_mm[1]], [depth_mm]])


def _view(pose: tuple[np.ndarray, np.ndarray], intr: Intrinsics = K60) -> np.ndarray:
    """The printed sheet seen by ``intr`` at ``pose`` (RGB, blurred as a lens would, a grey table around it)."""
    sheet = cv2.GaussianBlur(board_sheet(SIM_BOARD, DPI), (0, 0), 1.5)
    rot, _ = cv2.Rodrigues(pose[0])
    homography = intr.k @ np.column_stack([rot[:, 0], rot[:, 1], pose[1].ravel()])  # board mm -> pixel
    warp = homography @ np.linalg.inv(sheet_transform(SIM_BOARD, DPI))
    gray = cv2.warpPerspective(sheet, warp, (intr.width, intr.height), flags=cv2.INTER_LINEAR, borderValue=110)
    return np.repeat(gray[..., None], 3, axis=2)


def _disc_truth(pose: tuple[np.ndarray, np.ndarray], radius_mm: float = SIM_BOARD.hole_radius_mm,
                intr: Intrinsics = K60) -> np.ndarray:
    """(H, W) bool: pixel centres whose ray meets the board plane within ``radius_mm`` of the hole centre."""
    rot, _ = cv2.Rodrigues(pose[0])
    rows, cols = np.mgrid[0:intr.height, 0:intr.width]
    rays = np.stack([cols, rows, np.ones_like(cols)], -1).reshape(-1, 3) @ np.linalg.inv(intr.k).T
    rays_b = rays @ rot  # into the board frame (rot.T @ ray)
    origin_b = -rot.T @ pose[1].ravel()
    t = -origin_b[2] / rays_b[:, 2]
    hit = origin_b[:2] + t[:, None] * rays_b[:, :2]
    return (np.linalg.norm(hit, axis=1) <= radius_mm).reshape(intr.height, intr.width)


def _hits(pose: tuple[np.ndarray, np.ndarray], k: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """(H*W, 2) board-frame mm where each pixel centre's ray (through the distorted lens) meets the board."""
    grid = np.stack(np.meshgrid(np.arange(SIZE), np.arange(SIZE)), -1).reshape(-1, 1, 2).astype(np.float64)
    rays = np.column_stack([cv2.undistortPoints(grid, k, dist).reshape(-1, 2), np.ones(SIZE * SIZE)])
    rot, _ = cv2.Rodrigues(pose[0])
    rays_b, origin_b = rays @ rot, -rot.T @ pose[1].ravel()
    return origin_b[:2] + (-origin_b[2] / rays_b[:, 2])[:, None] * rays_b[:, :2]


def _distorted_view(pose: tuple[np.ndarray, np.ndarray], k: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """The printed sheet through a lens with distortion ``dist``: each pixel samples the sheet where its ray lands."""
    sheet = cv2.GaussianBlur(board_sheet(SIM_BOARD, DPI), (0, 0), 1.5)
    page = np.column_stack([_hits(pose, k, dist), np.ones(SIZE * SIZE)]) @ sheet_transform(SIM_BOARD, DPI).T
    mx, my = (page[:, i].reshape(SIZE, SIZE).astype(np.float32) for i in (0, 1))
    return np.repeat(cv2.remap(sheet, mx, my, cv2.INTER_LINEAR, borderValue=110)[..., None], 3, axis=2)


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


# -- the board description and its sheet ---------------------------------------------------------------------
def test_board_description_round_trips_and_rejects_bad_boards(tmp_path) -> None:
    path = tmp_path / "board.yaml"
    save_board(SIM_BOARD, path)
    assert load_board(path) == SIM_BOARD and load_board(None) is SIM_BOARD
    assert calibrate_main(["board", "--out", str(tmp_path / "b2.yaml")]) == 0
    assert load_board(tmp_path / "b2.yaml") == SIM_BOARD
    with pytest.raises(ValueError, match="reaches into the hole's disc"):
        MarkerBoard(markers=(Marker(0, 40.0, 0.0),))  # its inner edge at 30 mm, inside the 34 mm disc
    with pytest.raises(ValueError, match="distinct"):
        MarkerBoard(markers=(Marker(3, 47.5, 0.0), Marker(3, -47.5, 0.0)))
    with pytest.raises(ValueError, match="DICT_4X4_50"):
        MarkerBoard(markers=(Marker(0, 47.5, 0.0),), dictionary="DICT_7X7_1000")
    with pytest.raises(ValueError, match="unknown keys \\['hole_size'\\]"):
        MarkerBoard.from_dict({**SIM_BOARD.to_dict(), "hole_size": 3})
    with pytest.raises(FileNotFoundError, match="lerobot-blindfold-calibrate board"):
        load_board(tmp_path / "missing.yaml")


def test_sheet_is_at_true_scale(tmp_path) -> None:
    """Every marker is found on the page where the description puts it, at dpi / 25.4 px per mm; the PDF page is
    A4 in points, so printing at 100 % gives 20 mm markers."""
    dpi = 150.0
    sheet = board_sheet(SIM_BOARD, dpi)
    corners, ids, _ = cv2.aruco.ArucoDetector(dictionary(SIM_BOARD.dictionary)).detectMarkers(sheet)
    assert ids is not None and sorted(ids.ravel().tolist()) == [m.id for m in SIM_BOARD.markers]
    to_page = sheet_transform(SIM_BOARD, dpi)
    for c, i in zip(corners, ids.ravel(), strict=True):
        want = SIM_BOARD.marker_corners(SIM_BOARD.markers[i]) @ to_page[:2, :2].T + to_page[:2, 2]
        assert np.abs(c.reshape(4, 2) - want).max() < 1.0, f"marker {i} is off its place on the sheet"
        side = np.linalg.norm(np.diff(c.reshape(4, 2)[[0, 1]], axis=0))
        assert abs(side / (dpi / 25.4) - SIM_BOARD.marker_mm) < 0.15
    pdf = tmp_path / "board.pdf"
    assert calibrate_main(["sheet", "--out", str(pdf), "--dpi", str(dpi)]) == 0
    box = [float(v) for v in re.search(rb"/MediaBox \[ ([\d. ]+) \]", pdf.read_bytes()).group(1).split()]
    assert abs(box[2] - 210 / 25.4 * 72) < 1.0 and abs(box[3] - 297 / 25.4 * 72) < 1.0  # A4 in points
    assert calibrate_main(["sheet", "--out", str(tmp_path / "board.txt")]) == 2  # one-line refusal


# -- calibration ----------------------------------------------------------------------------------------------
def _charuco_views(k: np.ndarray, dist: np.ndarray, n: int, seed: int = 0) -> list[np.ndarray]:
    """Renders of the ChArUco target through a distorted camera: each output pixel is undistorted, cast
    onto the target plane and sampled from the target image (blur, sensor noise)."""
    target = Charuco()
    ppm = 8.0
    image = target.board().generateImage((int(target.squares * target.square_mm * ppm),
                                          int(target.rows * target.square_mm * ppm)), marginSize=0, borderBits=1)
    image = cv2.GaussianBlur(image, (0, 0), 0.4 * ppm)  # the lens blur, before sampling: no aliasing
    grid = np.stack(np.meshgrid(np.arange(SIZE), np.arange(SIZE)), -1).reshape(-1, 1, 2).astype(np.float64)
    rays = np.column_stack([cv2.undistortPoints(grid, k, dist).reshape(-1, 2), np.ones(SIZE * SIZE)])
    rng = np.random.default_rng(seed)
    centre = np.array([target.squares, target.rows, 0.0]) * target.square_mm / 2
    views = []
    for _ in range(n):
        rot, _ = cv2.Rodrigues(np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3)]))
        z = rng.uniform(300, 450)
        t = np.array([rng.uniform(-110, 110) * z / 400, rng.uniform(-110, 110) * z / 400, z]) - rot @ centre
        p = rays @ np.linalg.inv(np.column_stack([rot[:, 0], rot[:, 1], t])).T  # pixel ray -> target mm
        mx = (p[:, 0] / p[:, 2] * ppm - 0.5).reshape(SIZE, SIZE).astype(np.float32)
        my = (p[:, 1] / p[:, 2] * ppm - 0.5).reshape(SIZE, SIZE).astype(np.float32)
        frame = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderValue=200)
        views.append(np.clip(frame + rng.normal(0, 2, frame.shape), 0, 255).astype(np.uint8))
    return views


def test_calibration_from_synthetic_charuco_views(tmp_path) -> None:
    k = np.array([[420.0, 0, 241.3], [0, 418.0, 236.9], [0, 0, 1]])
    dist = np.array([-0.12, 0.05, 0.001, -0.0005, 0.0])
    views_dir = tmp_path / "wrist"
    views_dir.mkdir()
    for i, v in enumerate(_charuco_views(k, dist, 20)):
        cv2.imwrite(str(views_dir / f"{i:02d}.png"), v)
    out = tmp_path / "calibration.yaml"
    save_calibration(out, "front", K60)  # another camera in the file is kept
    assert calibrate_main(["camera", "--camera", "wrist", "--views", str(views_dir), "--out", str(out)]) == 0
    cams = load_calibration(out)
    assert set(cams) == {"front", "wrist"} and cams["front"] == K60
    got = cams["wrist"]
    assert (got.width, got.height) == (SIZE, SIZE)
    stored = yaml.safe_load(out.read_text())["cameras"]["wrist"]
    assert stored["rms_px"] < 1.0 and stored["views"] >= 18, stored  # reprojection error below a pixel
    assert np.allclose(np.diag(got.k)[:2], np.diag(k)[:2], rtol=0.01), got.k
    assert np.abs(got.k[:2, 2] - k[:2, 2]).max() < 2.0
    # The whole lens model: undistorting the central image agrees with the true lens to 2 px.
    pts = np.stack(np.meshgrid(np.linspace(80, 400, 9), np.linspace(80, 400, 9)), -1).reshape(-1, 1, 2)
    gap = np.abs(cv2.undistortPoints(pts, k, dist) - cv2.undistortPoints(pts, got.k, got.d)).max() * k[0, 0]
    assert gap < 2.0, f"undistortion differs by {gap:.2f} px"
    with pytest.raises(ValueError, match="found in 0 views"):
        calibrate([np.full((SIZE, SIZE), 128, np.uint8)] * 5)


# -- the mask and its fail-safe on synthetic views ------------------------------------------------------------
def test_mask_covers_the_disc_and_the_fail_safe_never_reveals_it() -> None:
    pose = _look_down(tilt_deg=18.0, depth_mm=240.0, offset_mm=(6.0, -4.0))
    frame, truth = _view(pose), _disc_truth(pose)
    blank = np.full_like(frame, 110)  # the camera sees no marker (a hand over the lens, glare)
    masker = MarkerHoleMasker(SIM_BOARD, K60, cover="disc", hold_frames=3)
    first = masker.mask(blank)
    assert first.status == "fallback_frame" and first.mask.all()  # no pose yet: everything is painted
    seen = masker.mask(frame)
    assert seen.status == "detected" and seen.markers == 8
    assert not (truth & ~seen.mask).any() and _iou(seen.mask, truth) >= 0.9
    areas = [seen.mask.sum()]
    for k in range(3):
        held = masker.mask(blank)
        assert held.status == "held" and not (truth & ~held.mask).any()
        areas.append(held.mask.sum())
    assert np.all(np.diff(areas) > 0), "a held pose must paint more each frame (the camera may have moved)"
    gone = masker.mask(blank)
    assert gone.status == "fallback_frame" and gone.mask.all()
    assert masker.mask(frame).status == "detected"  # markers back: the disc alone again

    board = MarkerHoleMasker(SIM_BOARD, K60, cover="disc", hold_frames=0, fallback="board")
    board.mask(frame)
    fallback = board.mask(blank)
    board_truth = _disc_truth(pose, SIM_BOARD.board_radius_mm)
    assert fallback.status == "fallback_board" and not (board_truth & ~fallback.mask).any()
    assert not fallback.mask.all()
    board.reset()
    assert board.mask(blank).mask.all()  # reset forgets the pose

    # One marker left visible: a lone marker's pose is not trusted by default (min_markers=2).
    one = frame.copy()
    for c, i in zip(*MarkerHoleMasker(SIM_BOARD, K60).detector.detectMarkers(frame[..., 0])[:2], strict=True):
        if i[0] != 0:
            cv2.fillConvexPoly(one, np.round(c.reshape(4, 2)).astype(np.int32), (255, 255, 255))
    assert MarkerHoleMasker(SIM_BOARD, K60).mask(one).markers == 1
    assert MarkerHoleMasker(SIM_BOARD, K60).mask(one).status == "fallback_frame"
    lone = MarkerHoleMasker(SIM_BOARD, K60, min_markers=1, cover="disc").mask(one)
    assert lone.status == "detected" and not (truth & ~lone.mask).any()

    with_markers = MarkerHoleMasker(SIM_BOARD, K60).mask(frame).mask  # cover="disc_and_markers" (default)
    assert with_markers.sum() > seen.mask.sum() * 1.5 and not (seen.mask & ~with_markers).any()
    with pytest.raises(ValueError, match="calibrated at 480x480"):
        masker.mask(frame[:240])
    with pytest.raises(ValueError, match="fallback='nothing' is not valid"):
        MarkerHoleMasker(SIM_BOARD, K60, fallback="nothing")


def test_config_builds_the_step_for_sim_and_real_cameras(tmp_path) -> None:
    pose = _look_down(tilt_deg=10.0, depth_mm=260.0)
    frame, truth = _view(pose), _disc_truth(pose)
    step = MarkerHoleMaskConfig().steps("peg")[0]  # the sim: its wrist cameras' 60 deg, nothing to give
    assert isinstance(step, MarkerHoleMaskBlindfold) and step.fovy_deg == 60.0
    out = step.observation({"wrist_1": frame.copy(), "wrist_1.hole_mask": np.zeros((SIZE, SIZE), bool),
                            "render": frame.copy()})
    assert "wrist_1.hole_mask" not in out  # the sim's exact mask never reaches the operator (nor is used)
    assert (out["wrist_1"][truth] == 0).all() and step.last["wrist_1"].status == "detected"
    assert (out["render"] == 0).all() and step.last["render"].status == "no_intrinsics"  # unknown camera: all
    rebuilt = MarkerHoleMaskBlindfold(**step.get_config())
    assert np.array_equal(rebuilt.observation({"wrist_1": frame.copy()})["wrist_1"], out["wrist_1"])

    with pytest.raises(ValueError, match="--blindfold.calibration=FILE"):
        MarkerHoleMaskConfig().steps("robot")  # a real robot must say what its cameras are
    cal = tmp_path / "cal.yaml"
    save_calibration(cal, "wrist", K60)
    steps = MarkerHoleMaskConfig(calibration=str(cal), max_noise=50).steps("robot")
    assert steps[0].cameras == {"wrist": K60.to_dict()} and len(steps) == 2
    masked = steps[0].observation({"wrist": frame.copy()})["wrist"]
    assert (masked[truth] == 0).all()
    with pytest.raises(ValueError, match="--blindfold.cover='ring' is not valid"):
        MarkerHoleMaskConfig(cover="ring")
    for flag, bad, match in (("margin_mm", -1.0, "--blindfold.margin_mm=-1.0 must be >= 0"),
                             ("hold_frames", -2, "--blindfold.hold_frames=-2 must be >= 0"),
                             ("min_markers", 0, "--blindfold.min_markers=0 must be >= 1"),
                             ("fovy_deg", 200.0, "--blindfold.fovy_deg=200.0 must be in \\(0, 180\\)")):
        with pytest.raises(ValueError, match=match):
            MarkerHoleMaskConfig(**{flag: bad})
    with pytest.raises(ValueError, match="marker_hole_mask is for the peg board .* not 'maze'"):
        MarkerHoleMaskConfig().steps("maze")


def test_sim_fovy_is_for_the_wrist_cameras_only_and_reset_forgets_the_pose() -> None:
    """In the peg sim a given field of view is the wrist cameras' only: the front render (another lens) would
    get a misplaced disc, so it is painted whole. The recorder's per-episode reset forgets the held pose."""
    pose = _look_down(tilt_deg=10.0, depth_mm=260.0)
    frame = _view(pose)
    step = MarkerHoleMaskConfig(fovy_deg=60.0).steps("peg")[0]
    out = step.observation({"wrist_2": frame.copy(), "render": frame.copy()})
    assert step.last["wrist_2"].status == "detected" and step.last["render"].status == "no_intrinsics"
    assert (out["render"] == 0).all()
    blank = np.full_like(frame, 110)
    step.observation({"wrist_2": blank.copy()})
    assert step.last["wrist_2"].status == "held"
    step.reset()
    assert (step.observation({"wrist_2": blank.copy()})["wrist_2"] == 0).all()
    assert step.last["wrist_2"].status == "fallback_frame"


def test_mask_through_a_distorted_lens() -> None:
    """A calibrated lens with strong barrel distortion (k1 = -0.25): the pose is solved and the disc projected
    through it (the polygon's 72 points follow the bent outline), also with the board off to an image corner
    where only 6 markers are in view."""
    k = np.array([[400.0, 0, 243.0], [0, 401.0, 237.5], [0, 0, 1]])
    dist = np.array([-0.25, 0.08, 0.0005, -0.0003, 0.0])
    intr = Intrinsics(SIZE, SIZE, tuple(map(tuple, k.tolist())), tuple(dist.tolist()))
    for pose in (_look_down(15.0, 230.0, (25.0, 10.0)), _look_down(-25.0, 200.0, (-30.0, 0.0)),
                 _look_down(0.0, 160.0, (60.0, 30.0))):
        hits = _hits(pose, k, dist)
        truth = (np.linalg.norm(hits, axis=1) <= SIM_BOARD.hole_radius_mm).reshape(SIZE, SIZE)
        result = MarkerHoleMasker(SIM_BOARD, intr, cover="disc").mask(_distorted_view(pose, k, dist))
        assert result.status == "detected", result.status
        assert not (truth & ~result.mask).any() and _iou(result.mask, truth) >= 0.9, _iou(result.mask, truth)
