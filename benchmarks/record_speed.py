"""End-to-end scripted recording speed: env + expert + blindfold + dataset writing, frames/s.

Records maze demonstrations into a fresh LeRobotDataset v3 with each scripted expert, once with the project's
v3 writer (the default) and once with LeRobot's own writer, in the same run.

    .venv/bin/python benchmarks/record_speed.py --levels 0:200
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from lerobot_blindfold.blindfolds.config import LocalViewConfig, NoBlindfoldConfig
from lerobot_blindfold.envs.procgen_configs import BlindfoldMazeEnv
from lerobot_blindfold.experts.config import BlindfoldedExpertConfig, InformedExpertConfig
from lerobot_blindfold.record.recorder import RecordConfig, RecordDatasetConfig, Recorder


def measure(expert, blindfold, levels: str, writer: str, root: Path) -> tuple[int, float]:
    cfg = RecordConfig(
        env=BlindfoldMazeEnv(train_levels=levels), expert=expert, blindfold=blindfold,
        dataset=RecordDatasetConfig(root=str(root), writer=writer), progress=False,
    )
    t0 = time.perf_counter()
    summary = Recorder(cfg).run()  # includes creating the dataset and the final append
    return summary["new_frames"], time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--levels", default="0:200", help="training levels to demonstrate, one episode each")
    ap.add_argument("--lerobot-levels", default="0:50", help="levels for LeRobot's (slow) writer")
    args = ap.parse_args()
    import datasets

    datasets.disable_progress_bars()
    tmp = Path(tempfile.mkdtemp(prefix="record_speed_"))
    print("| expert | writer | frames | seconds | frames/s |")
    print("| --- | --- | ---: | ---: | ---: |")
    try:
        for name, expert, blindfold in (
            ("informed", InformedExpertConfig(), NoBlindfoldConfig()),
            ("blindfolded", BlindfoldedExpertConfig(), LocalViewConfig()),
        ):
            for writer, levels in (("fast", args.levels), ("lerobot", args.lerobot_levels)):
                frames, seconds = measure(expert, blindfold, levels, writer, tmp / f"{name}_{writer}")
                print(f"| {name} | {writer} | {frames} | {seconds:.1f} | {frames / seconds:,.0f} |", flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
