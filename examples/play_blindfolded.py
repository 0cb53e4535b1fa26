"""What a blindfolded operator sees, next to what the dataset stores: maze and heist with the local view, peg
insertion with the hole mask.

    .venv/bin/python examples/play_blindfolded.py [--steps 6] [--out outputs/examples/play_blindfolded]

The informed scripted expert plays a few steps of each game; every step, the recorder's source gives the raw
frames (what `lerobot-blindfold-record` writes into the dataset) and the operator's view, which goes through the
blindfold's LeRobot processor pipeline. One PNG per game: one row per step, raw frames left, operator's view
right. Peg needs MuJoCo's headless renderer (`MUJOCO_GL=egl`, set here when unset).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np
from PIL import Image

os.environ.setdefault("MUJOCO_GL", "egl")

from lerobot_blindfold.blindfolds.config import BlindfoldConfig  # noqa: E402
from lerobot_blindfold.envs.configs import BlindfoldHeistEnv, BlindfoldMazeEnv, BlindfoldPegEnv  # noqa: E402
from lerobot_blindfold.experts.config import InformedExpertConfig  # noqa: E402
from lerobot_blindfold.pictures import sheet  # noqa: E402
from lerobot_blindfold.record.sources import make_source  # noqa: E402


def images(frame: dict) -> dict[str, np.ndarray]:
    """The HxWx3 uint8 images of a frame or a view, by key, in key order."""
    return {k: v for k, v in sorted(frame.items())
            if isinstance(v, np.ndarray) and v.dtype == np.uint8 and v.ndim == 3}


def play(env_cfg, blindfold: BlindfoldConfig, steps: int) -> Image.Image:
    """A labelled (steps x [raw | operator]) sheet of frames from the informed expert's first episode."""
    source = make_source(env_cfg)
    env = source.make_env()
    pipeline = blindfold.pipeline(source.game)
    expert = InformedExpertConfig().build(source.game, env_cfg.gym_kwargs)
    spec = source.plan(1, 0)[0]
    obs = source.reset(env, spec)
    expert.reset(spec.seed)
    rows, captions = [], []
    for _ in range(steps):
        view = pipeline(source.view(env, obs, False))
        raw = source.frame(obs, np.zeros(6), 0.0, False, spec)  # the dataset's frame (action unused here)
        rows.append([*images(raw).values(), *images(view).values()])
        captions = [f"recorded: {k}" for k in images(raw)] + [f"operator sees: {k}" for k in images(view)]
        action = expert.act(view, env if expert.privileged else None)
        obs, _, terminated, truncated, _ = env.step(source.to_env_action(action))
        if terminated or truncated:
            break
    env.close()
    return sheet(rows, captions, row_labels=[f"step {k}" for k in range(len(rows))],
                 title=f"{source.game}: what the dataset stores (left), what the operator sees (right)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--out", default="outputs/examples/play_blindfolded")
    args = ap.parse_args()
    if os.environ.get("LEROBOT_BLINDFOLD_EXAMPLES_FAST"):
        args.steps = 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    games = {
        "maze": BlindfoldMazeEnv(train_levels="1:2"),
        "heist": BlindfoldHeistEnv(train_levels="0:1"),
        "peg": BlindfoldPegEnv(train_shapes="square", image_size=64),
    }
    for game, env_cfg in games.items():
        picture = play(env_cfg, env_cfg.facts.blindfold, args.steps)  # the game's own blindfold
        path = out / f"{game}.png"
        picture.save(path)
        print(f"{game}: raw frames (left) and the operator's view (right) -> {path}")


if __name__ == "__main__":
    main()
