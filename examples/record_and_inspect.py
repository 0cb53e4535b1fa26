"""Record scripted demonstrations into a local LeRobotDataset from Python, load it back with LeRobot, and look
at it: per-episode lengths, the exploration metrics, and proof that the stored frames are raw (unmasked).

    .venv/bin/python examples/record_and_inspect.py [--levels 0:8] [--root outputs/examples/maze_bf]

The blindfolded maze expert is shown only a disc around the agent (`local_view`), so it explores; the dataset
still holds the full 64x64 frame of every step. Rerunning continues the same dataset (`resume=True`).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_blindfold.blindfolds.config import LocalViewConfig
from lerobot_blindfold.envs.configs import BlindfoldMazeEnv
from lerobot_blindfold.experts.config import BlindfoldedExpertConfig
from lerobot_blindfold.metrics import dataset_metrics, markdown_table
from lerobot_blindfold.procgen.gym_env import MazeEnv
from lerobot_blindfold.record.recorder import RecordConfig, RecordDatasetConfig, Recorder


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", default="0:8", help="training levels to record, 'lo:hi'")
    ap.add_argument("--root", default="outputs/examples/maze_bf")
    args = ap.parse_args()
    if os.environ.get("LEROBOT_BLINDFOLD_EXAMPLES_FAST"):
        args.levels = "0:3"
    root = Path(args.root)

    # 1. Record: the same RecordConfig that `lerobot-blindfold-record` parses from its flags.
    cfg = RecordConfig(
        env=BlindfoldMazeEnv(train_levels=args.levels),
        expert=BlindfoldedExpertConfig(),
        blindfold=LocalViewConfig(),  # what the expert sees; never what is stored
        dataset=RecordDatasetConfig(repo_id="local/maze_bf", root=str(root), episodes_per_level=1),
        keep_failed=False,
        resume=root.exists(),
    )
    summary = Recorder(cfg).run()
    print(f"recorded {summary['kept']} new episodes; the dataset holds {summary['episodes']}")

    # 2. Load it with LeRobot, as lerobot-train will.
    ds = LeRobotDataset("local/maze_bf", root=root)
    print(f"LeRobotDataset: {ds.num_episodes} episodes, {ds.num_frames} frames at {ds.fps} fps, "
          f"features {sorted(ds.features)}")
    frames = ds.hf_dataset.with_format("numpy")[:]
    meta = json.loads((root / "meta" / "blindfold.json").read_text())
    for ep in meta["episodes"]:
        sel = frames["episode_index"] == ep["episode_index"]
        print(f"  episode {ep['episode_index']}: level {ep['task']}, {int(sel.sum())} steps, "
              f"success {ep['success']}, actions {np.bincount(frames['action'][sel].ravel(), minlength=9)[[1, 3, 5, 7]]}"
              " (left, down, up, right)")

    # 3. Exploration metrics (what `lerobot-blindfold-metrics ROOT` prints).
    print(markdown_table([dataset_metrics(root)]))

    # 4. The stored first frame is the env's raw observation of that level, not the operator's masked view.
    first = meta["episodes"][0]
    env = MazeEnv()
    raw, _ = env.reset(options={"level_seed": int(first["task"])})
    stored = (ds[int(np.flatnonzero(frames["episode_index"] == first["episode_index"])[0])]["observation.image"]
              .permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
    dark = float((stored.sum(-1) == 0).mean())
    print(f"first stored frame equals the raw observation: {np.array_equal(stored, raw['pixels'])}; "
          f"black pixels {dark:.0%} (the operator's view is black outside its disc)")


if __name__ == "__main__":
    main()
