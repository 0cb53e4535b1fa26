"""``lerobot-blindfold-calibrate``: the sheets to print and the camera intrinsics the marker hole mask needs.

    lerobot-blindfold-calibrate board   --out=board.yaml                 # the sim board's description, to edit
    lerobot-blindfold-calibrate sheet   --out=board.pdf [--board=FILE]   # the markers at true scale (PDF/PNG)
    lerobot-blindfold-calibrate charuco --out=charuco.pdf                # the calibration target
    lerobot-blindfold-calibrate camera  --camera=wrist --views=DIR|GLOB|VIDEO|INDEX --out=calibration.yaml

``camera`` runs OpenCV's ChArUco calibration on views of the printed ChArUco sheet (15 or more, tilted and
spread over the image) and adds that camera's matrix and distortion to ``--out`` (other cameras in the file
are kept); its RMS reprojection error is printed and stored. The ChArUco sheet uses another dictionary
(5x5) than the board (4x4), so neither is taken for the other.
"""

from __future__ import annotations

import argparse
import glob
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from lerobot_blindfold.peg.board_markers import SIM_BOARD, MarkerBoard, dictionary

from .markers import Intrinsics, load_board, save_board, save_calibration

PAGES_MM = {"a4": (210.0, 297.0), "letter": (215.9, 279.4)}
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
MIN_CORNERS = 6  # ChArUco corners a view needs to count (fewer give an ill-posed homography)


@dataclass(frozen=True)
class Charuco:
    """A ChArUco target: ``squares`` x ``rows`` chessboard squares of ``square_mm`` with ``marker_mm`` markers."""

    squares: int = 7
    rows: int = 5
    square_mm: float = 30.0
    marker_mm: float = 22.0
    dictionary: str = "DICT_5X5_100"

    def board(self) -> cv2.aruco.CharucoBoard:
        if not 0 < self.marker_mm < self.square_mm or self.squares < 3 or self.rows < 3:
            raise ValueError(f"ChArUco {self.squares}x{self.rows}, square {self.square_mm} mm, marker "
                             f"{self.marker_mm} mm is not valid: >= 3x3 squares and 0 < marker_mm < square_mm")
        return cv2.aruco.CharucoBoard((self.squares, self.rows), self.square_mm, self.marker_mm,
                                      dictionary(self.dictionary))


# -- calibration ----------------------------------------------------------------------------------------------
def calibrate(frames: list[np.ndarray] | Iterator[np.ndarray], target: Charuco = Charuco(),
              min_views: int = 4) -> tuple[Intrinsics, float, int]:
    """(intrinsics, RMS reprojection error in px, views used) from frames showing the ChArUco target."""
    board = target.board()
    detector = cv2.aruco.CharucoDetector(board)
    objects, images, size = [], [], None
    for frame in frames:
        gray = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)
        if size is None:
            size = gray.shape[::-1]
        elif gray.shape[::-1] != size:
            raise ValueError(f"calibration views differ in size: {gray.shape[::-1]} after {size}; use one camera mode")
        corners, ids, _, _ = detector.detectBoard(gray)
        if ids is None or len(ids) < MIN_CORNERS:
            continue
        obj, img = board.matchImagePoints(corners, ids)
        objects.append(obj.astype(np.float32))
        images.append(img.astype(np.float32))
    if size is None:
        raise ValueError("no calibration views were given")
    if len(objects) < min_views:
        raise ValueError(f"the ChArUco target was found in {len(objects)} views; at least {min_views} are needed "
                         f"(15+ recommended: tilted, at several distances, covering the whole image)")
    rms, k, dist, _, _ = cv2.calibrateCamera(objects, images, size, None, None)
    return (Intrinsics(int(size[0]), int(size[1]), tuple(map(tuple, k.tolist())), tuple(dist.ravel().tolist())),
            float(rms), len(objects))


def read_views(source: str, every: int = 10, max_views: int = 60) -> Iterator[np.ndarray]:
    """RGB frames from a folder or glob of images, a video file, or a camera index (every ``every``-th frame)."""
    path = Path(source)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    elif not path.exists() and not source.isdigit():
        files = [Path(p) for p in sorted(glob.glob(source))]
        if not files:
            raise FileNotFoundError(f"--views={source!r} matches no file; give a folder, a glob, a video or a "
                                    "camera index")
    else:
        files = []
    if files:
        for f in files[:max_views]:
            bgr = cv2.imread(str(f), cv2.IMREAD_COLOR)
            if bgr is None:
                raise ValueError(f"{str(f)!r} is not an image OpenCV can read")
            yield cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        return
    cap = cv2.VideoCapture(int(source) if source.isdigit() else source)  # a live camera needs the hardware
    if not cap.isOpened():
        raise ValueError(f"--views={source!r}: OpenCV cannot open this video or camera")
    try:
        n = kept = 0
        while kept < max_views:
            ok, bgr = cap.read()
            if not ok:
                break
            if n % every == 0:
                kept += 1
                yield cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            n += 1
    finally:
        cap.release()


# -- sheets at true scale ---------------------------------------------------------------------------------------
def page_pixels(dpi: float, page: str, landscape: bool = False) -> tuple[int, int]:
    """(width, height) in pixels of a page at ``dpi``."""
    if page not in PAGES_MM:
        raise ValueError(f"page={page!r} is not valid; choose one of {list(PAGES_MM)}")
    w_mm, h_mm = PAGES_MM[page][::-1] if landscape else PAGES_MM[page]
    return int(round(w_mm * dpi / 25.4)), int(round(h_mm * dpi / 25.4))


def sheet_transform(board: MarkerBoard, dpi: float = 300.0, page: str = "a4") -> np.ndarray:
    """3x3: board-frame mm (x, y, 1) -> ``board_sheet`` pixel (col, row, 1), pixel centres at integers. The
    hole centre sits mid-width, 42 % down the page (the text goes below)."""
    px = dpi / 25.4
    w, h = page_pixels(dpi, page)
    return np.array([[px, 0.0, w / 2 - 0.5 - board.hole_x_mm * px],
                     [0.0, -px, 0.42 * h - 0.5 + board.hole_y_mm * px],
                     [0.0, 0.0, 1.0]])


def board_sheet(board: MarkerBoard = SIM_BOARD, dpi: float = 300.0, page: str = "a4") -> np.ndarray:
    """(H, W) uint8 page: the markers around the hole centre, the disc and board outlines, a 100 mm bar."""
    w, h = page_pixels(dpi, page)
    if 2 * board.board_radius_mm > PAGES_MM[page][0] - 20:
        raise ValueError(f"a board of radius {board.board_radius_mm} mm does not fit a {page} page with margins")
    px = dpi / 25.4
    sheet = np.full((h, w), 255, dtype=np.uint8)
    m_sheet = sheet_transform(board, dpi, page)

    def to_px(pts: np.ndarray) -> np.ndarray:
        pts = np.asarray(pts, dtype=np.float64)
        return pts @ m_sheet[:2, :2].T + m_sheet[:2, 2]

    shift = 4
    for m in board.markers:
        for cell in board.black_cells(m):
            poly = np.round(to_px(cell) * (1 << shift)).astype(np.int32)
            cv2.fillConvexPoly(sheet, poly, 0, lineType=cv2.LINE_8, shift=shift)
    centre = tuple(int(round(v)) for v in to_px(np.array([board.hole_x_mm, board.hole_y_mm])))
    line = max(1, int(round(0.25 * px)))
    grey = 150  # guides stay light: the detector must never take them for a marker edge
    cv2.circle(sheet, centre, int(round(board.hole_radius_mm * px)), grey, line, cv2.LINE_AA)
    cv2.circle(sheet, centre, int(round(board.board_radius_mm * px)), grey, line, cv2.LINE_AA)
    arm = int(round(5 * px))
    cv2.line(sheet, (centre[0] - arm, centre[1]), (centre[0] + arm, centre[1]), grey, line)
    cv2.line(sheet, (centre[0], centre[1] - arm), (centre[0], centre[1] + arm), grey, line)
    y_bar = int(round(h - 40 * px))
    x0 = int(round(w / 2 - 50 * px))
    cv2.rectangle(sheet, (x0, y_bar), (x0 + int(round(100 * px)) - 1, y_bar + int(round(2 * px))), 0, -1)
    font, scale, thick = cv2.FONT_HERSHEY_SIMPLEX, 0.9 * dpi / 300, max(1, int(dpi / 150))
    lines = [f"print at 100% (actual size): the bar is 100 mm; markers {board.marker_mm:g} mm, {board.dictionary}",
             f"inner circle: the hole's painted disc ({board.hole_radius_mm:g} mm radius); cross: the hole centre",
             "cut the hole out and glue the sheet flat with the cross on the hole's centre (board +x: right)"]
    for i, text in enumerate(lines):
        cv2.putText(sheet, text, (int(round(15 * px)), y_bar + int(round((9 + 6 * i) * px))), font, scale, 0, thick,
                    cv2.LINE_AA)
    return sheet


def charuco_sheet(target: Charuco = Charuco(), dpi: float = 300.0, page: str = "a4") -> np.ndarray:
    """(H, W) uint8 landscape page holding the ChArUco target at true scale, centred."""
    w, h = page_pixels(dpi, page, landscape=True)
    h_mm, w_mm = PAGES_MM[page]
    px = dpi / 25.4
    bw, bh = target.squares * target.square_mm, target.rows * target.square_mm
    if bw > w_mm - 10 or bh > h_mm - 10:
        raise ValueError(f"a {bw:g} x {bh:g} mm ChArUco target does not fit a landscape {page} page")
    sheet = np.full((h, w), 255, dtype=np.uint8)
    board_img = target.board().generateImage((int(round(bw * px)), int(round(bh * px))), marginSize=0, borderBits=1)
    y0, x0 = (h - board_img.shape[0]) // 2, (w - board_img.shape[1]) // 2
    sheet[y0:y0 + board_img.shape[0], x0:x0 + board_img.shape[1]] = board_img
    return sheet


def save_sheet(sheet: np.ndarray, path: str | Path, dpi: float) -> None:
    """PNG (with its dpi) or PDF (the page size follows from the dpi: print at 100 %)."""
    path = Path(path)
    img = Image.fromarray(sheet)
    if path.suffix.lower() == ".pdf":
        img.save(path, "PDF", resolution=float(dpi))
    elif path.suffix.lower() == ".png":
        img.save(path, dpi=(dpi, dpi))
    else:
        raise ValueError(f"--out={str(path)!r}: write a .pdf or a .png")


# -- command line ---------------------------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="lerobot-blindfold-calibrate", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    b = sub.add_parser("board", help="write the sim board's description (YAML) to edit for a real board")
    b.add_argument("--out", required=True)
    s = sub.add_parser("sheet", help="the board's markers at true scale")
    s.add_argument("--out", required=True)
    s.add_argument("--board", default=None, help="YAML board description (default: the sim board)")
    for q in (s, c := sub.add_parser("charuco", help="the ChArUco calibration target at true scale")):
        q.add_argument("--dpi", type=float, default=300.0)
        q.add_argument("--page", default="a4", choices=list(PAGES_MM))
    c.add_argument("--out", required=True)
    cam = sub.add_parser("camera", help="calibrate one camera from views of the ChArUco target")
    cam.add_argument("--camera", required=True, help="the camera's name, as the robot's observation names it")
    cam.add_argument("--views", required=True, help="a folder or glob of images, a video file, or a camera index")
    cam.add_argument("--out", required=True, help="calibration YAML (created, or this camera added/replaced)")
    cam.add_argument("--every", type=int, default=10, help="video/camera: keep every N-th frame")
    cam.add_argument("--max_views", type=int, default=60)
    for q in (c, cam):
        d = Charuco()
        q.add_argument("--squares", type=int, default=d.squares)
        q.add_argument("--rows", type=int, default=d.rows)
        q.add_argument("--square_mm", type=float, default=d.square_mm)
        q.add_argument("--marker_mm", type=float, default=d.marker_mm)
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "board":
            save_board(SIM_BOARD, args.out)
            print(f"wrote {args.out}: edit the marker positions (mm, board frame centred on the hole) to your board")
        elif args.command == "sheet":
            save_sheet(board_sheet(load_board(args.board), args.dpi, args.page), args.out, args.dpi)
            print(f"wrote {args.out}: print at 100 % (actual size) and check the 100 mm bar")
        elif args.command == "charuco":
            target = Charuco(args.squares, args.rows, args.square_mm, args.marker_mm)
            save_sheet(charuco_sheet(target, args.dpi, args.page), args.out, args.dpi)
            print(f"wrote {args.out}: print at 100 % and glue it flat; measure a square ({args.square_mm:g} mm)")
        else:
            target = Charuco(args.squares, args.rows, args.square_mm, args.marker_mm)
            intrinsics, rms, views = calibrate(read_views(args.views, args.every, args.max_views), target)
            save_calibration(args.out, args.camera, intrinsics, rms_px=round(rms, 4), views=views)
            k = intrinsics.k
            print(f"{args.camera}: {intrinsics.width}x{intrinsics.height}, fx {k[0, 0]:.1f} fy {k[1, 1]:.1f} "
                  f"cx {k[0, 2]:.1f} cy {k[1, 2]:.1f}, RMS reprojection {rms:.3f} px over {views} views -> {args.out}")
            if rms > 1.0:
                print("warning: RMS above 1 px; take sharper views, more tilted, covering the image corners")
    except (ValueError, FileNotFoundError) as e:
        print(f"lerobot-blindfold-calibrate: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
