"""Latency of the marker hole mask per camera frame on one CPU core (the issue's budget: 10 ms at 480x480).

    python benchmarks/marker_mask_speed.py [--repeats 5] [--core N]

Frames: the peg sim's wrist cameras with markers on the board (``board_markers=True``; a seeded descent from
10 cm above the board to contact, so near and far views and the peg in front of the markers), rendered
once per size and then masked ``--repeats`` times each; and a 640x480 view of the printed sheet (a typical
USB camera mode), warped synthetically. Per row: the ArUco detection alone, then the whole step (grey,
detection, pose, projection, painting), median / 90th percentile / max, and how many frames had a pose.
The process pins itself to one core and runs OpenCV, llvmpipe and BLAS single-threaded. Times are the
thread's CPU time (what one core spends on a frame, also on a shared machine); the wall-clock median is
printed beside it, and matches it on an idle core.
"""

from __future__ import annotations

import argparse
import os
import time

for _var in ("LP_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from lerobot_blindfold.blindfolds.calibrate import board_sheet, sheet_transform  # noqa: E402
from lerobot_blindfold.blindfolds.markers import Intrinsics, MarkerHoleMasker  # noqa: E402
from lerobot_blindfold.blindfolds.masks import fill_mask  # noqa: E402
from lerobot_blindfold.peg.board_markers import SIM_BOARD  # noqa: E402


def sim_frames(size: int, steps: int = 12) -> list[np.ndarray]:
    from lerobot_blindfold.peg.env import PegInsertionEnv

    env = PegInsertionEnv(shape="square", image_size=size, board_markers=True, hole_yaw_deg=30.0)
    obs, _ = env.reset(seed=0)
    frames = []
    for k in range(steps):
        frames += [obs["pixels"][c] for c in ("wrist_1", "wrist_2")]
        obs, *_ = env.step(np.array([0.0, 0.0, -0.6, 0.0, 0.0, 0.3 * (-1) ** k]))
    env.close()
    return frames


def sheet_frames(width: int = 640, height: int = 480, n: int = 12) -> tuple[list[np.ndarray], Intrinsics]:
    """The printed board seen from 200-300 mm, tilted, by a 640x480 pinhole of 60 deg vertical view."""
    intr = Intrinsics.from_fovy(60.0, width, height)
    sheet = cv2.GaussianBlur(board_sheet(SIM_BOARD, 200.0), (0, 0), 1.5)
    to_sheet = sheet_transform(SIM_BOARD, 200.0)
    rng = np.random.default_rng(0)
    frames = []
    for _ in range(n):
        rot, _ = cv2.Rodrigues(np.array([np.pi + rng.uniform(-0.35, 0.35), rng.uniform(-0.35, 0.35), 0.0]))
        t = np.array([rng.uniform(-20, 20), rng.uniform(-20, 20), rng.uniform(200, 300)])
        homography = intr.k @ np.column_stack([rot[:, 0], rot[:, 1], t])
        gray = cv2.warpPerspective(sheet, homography @ np.linalg.inv(to_sheet), (width, height), borderValue=110)
        frames.append(np.repeat(gray[..., None], 3, axis=2))
    return frames, intr


def measure(frames: list[np.ndarray], intr: Intrinsics, cover: str, repeats: int) -> dict[str, float]:
    masker = MarkerHoleMasker(SIM_BOARD, intr, cover=cover)
    detector = masker.detector
    detect, total, wall, detected = [], [], [], 0
    for frame in frames[:2]:  # warm-up
        masker.mask(frame)
    for _ in range(repeats):
        for frame in frames:
            gray = cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)
            t0 = time.thread_time()
            detector.detectMarkers(gray)
            t1, w1 = time.thread_time(), time.perf_counter()
            masker.reset()  # every frame on its own: no held pose makes a frame cheap
            result = masker.mask(frame)
            fill_mask(frame, result.mask)  # the painting itself, as the step does
            t2, w2 = time.thread_time(), time.perf_counter()
            detect.append(t1 - t0)
            total.append(t2 - t1)
            wall.append(w2 - w1)
            detected += result.status == "detected"
    ms = np.array(total) * 1e3
    return {"detect": float(np.median(detect) * 1e3), "median": float(np.median(ms)),
            "wall": float(np.median(wall) * 1e3),
            "p90": float(np.percentile(ms, 90)), "max": float(ms.max()), "detected": detected / repeats,
            "frames": len(frames)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--core", type=int, default=None, help="CPU core to pin to (default: the last allowed)")
    args = parser.parse_args()
    core = None
    if hasattr(os, "sched_setaffinity"):
        core = args.core if args.core is not None else max(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {core})
    cv2.setNumThreads(1)

    rows = []
    for size in (480, 256):
        frames = sim_frames(size)
        intr = Intrinsics.from_fovy(60.0, size, size)
        for cover in ("disc_and_markers", "disc"):
            rows.append((f"sim wrist, {size}x{size}", cover, measure(frames, intr, cover, args.repeats)))
    frames, intr = sheet_frames()
    rows.append(("printed sheet, 640x480", "disc_and_markers", measure(frames, intr, "disc_and_markers", args.repeats)))
    blank = [np.full((480, 480, 3), 110, np.uint8)] * 8
    rows.append(("no marker in view, 480x480", "disc_and_markers",
                 measure(blank, Intrinsics.from_fovy(60.0, 480, 480), "disc_and_markers", args.repeats)))

    print(f"marker hole mask, CPU ms per frame per camera on one core (core {core}), {args.repeats} passes")
    print("| frames | cover | ArUco detection (median) | whole step: median | p90 | max | wall median "
          "| frames with a pose |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, cover, r in rows:
        print(f"| {name} | {cover} | {r['detect']:.2f} | {r['median']:.2f} | {r['p90']:.2f} | {r['max']:.2f} | "
              f"{r['wall']:.2f} | {r['detected']:.0f} / {r['frames']} |")
    budget = next(r for name, _, r in rows if name.startswith("sim wrist, 480"))
    verdict = "within" if budget["p90"] <= 10.0 else "OVER"
    print(f"480x480 sim frames: p90 {budget['p90']:.2f} ms, {verdict} the 10 ms budget")


if __name__ == "__main__":
    main()
