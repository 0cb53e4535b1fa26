"""Write a new blindfold, record with it and run it as an arm of an experiment: a cone of sight facing the
agent's last move (plus a small lit disc around it), as a registered LeRobot processor step and a
`--blindfold.type=cone` choice.

    .venv/bin/python examples/custom_blindfold.py [--half-angle 35] [--out outputs/examples/custom_blindfold]

Blindfold design is the paper's open question; this is how to try one. A blindfold is a processor step that
changes only the operator's observation (the recorder keeps the raw frames), plus a `BlindfoldConfig` choice that
builds it for a game. The cone says which pixels it left lit (`view_lit`, a bool mask beside the frame), which
is all the scripted blindfolded expert needs to explore behind it: it reads walls and the cheese from lit pixels
only. (The informed expert reads the level, not the view: behind any blindfold it plays as it does unmasked.)

The script saves what the blindfolded expert sees through the cone as it plays (`cone.png`, the raw frame above
the operator's view), records with `--blindfold.type=cone --expert.type=blindfolded` through
`lerobot-blindfold-record`'s own parser (registered in this process; put the classes in a module your command
imports to use them from the shell) and compares its demonstrations with the `local_view` disc's, then runs a
tiny `lerobot-blindfold-experiment` (through its own parser) with the cone as an arm: an arm holds any
registered blindfold, `--arms='[informed, {name: cone, expert: blindfolded, blindfold: {type: cone}}]'`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from lerobot.processor import ObservationProcessorStep, ProcessorStepRegistry

from lerobot_blindfold.blindfolds.config import BlindfoldConfig
from lerobot_blindfold.envs.configs import BlindfoldMazeEnv
from lerobot_blindfold.experiments.run import run_experiment
from lerobot_blindfold.experts.config import BlindfoldedExpertConfig
from lerobot_blindfold.pictures import sheet
from lerobot_blindfold.record.recorder import record
from lerobot_blindfold.record.sources import make_source


@ProcessorStepRegistry.register("example_blindfold_cone")
@dataclass
class ConeBlindfold(ObservationProcessorStep):
    """Black outside a cone from the agent along its last move, except a lit disc of radius `near` around it."""

    half_angle_deg: float = 35.0
    near: float = 0.07
    center_key: str = "agent_center"
    image_key: str = "pixels"
    _last: np.ndarray | None = field(default=None, init=False, repr=False)
    _heading: np.ndarray = field(default_factory=lambda: np.array([-1.0, 0.0]), init=False, repr=False)

    def reset(self) -> None:  # the recorder resets the pipeline at every episode: face up again
        self._last, self._heading = None, np.array([-1.0, 0.0])

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        centre = np.asarray(observation[self.center_key], dtype=np.float64).reshape(2)  # (row, col) fractions
        if self._last is not None and np.linalg.norm(centre - self._last) > 1e-6:
            self._heading = (centre - self._last) / np.linalg.norm(centre - self._last)
        self._last = centre
        frame = observation[self.image_key].copy()
        h, w = frame.shape[:2]
        rc = np.stack(np.meshgrid((np.arange(h) + 0.5) / h, (np.arange(w) + 0.5) / w, indexing="ij"), -1) - centre
        dist = np.linalg.norm(rc, axis=-1)
        facing = rc @ self._heading >= np.cos(np.deg2rad(self.half_angle_deg)) * dist
        lit = facing | (dist <= self.near)
        frame[~lit] = 0
        observation[self.image_key] = frame
        observation["view_lit"] = lit  # what a scripted expert may read (the recorder keeps the raw frame)
        return observation

    def transform_features(self, features: dict) -> dict:
        return features  # a mask never changes a shape

    def get_config(self) -> dict[str, Any]:
        return {"half_angle_deg": self.half_angle_deg, "near": self.near, "center_key": self.center_key,
                "image_key": self.image_key}


@BlindfoldConfig.register_subclass("cone")
@dataclass
class ConeConfig(BlindfoldConfig):
    half_angle_deg: float = 35.0
    """Half-angle of the cone of sight (degrees)."""

    def steps(self, game: str) -> list:
        if game not in ("maze", "heist"):
            raise ValueError(f"the cone blindfold needs an agent position; {game!r} has none (use hole_mask)")
        return [ConeBlindfold(half_angle_deg=self.half_angle_deg)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--half-angle", type=float, default=35.0)
    ap.add_argument("--out", default="outputs/examples/custom_blindfold")
    args = ap.parse_args()
    fast = bool(os.environ.get("LEROBOT_BLINDFOLD_EXAMPLES_FAST"))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    # 1. What the blindfolded expert sees through the cone while it explores level 1: raw frames above views.
    env_cfg = BlindfoldMazeEnv(train_levels="1:2")
    source = make_source(env_cfg)
    env, pipeline = source.make_env(), ConeConfig(args.half_angle).pipeline("maze")
    expert = BlindfoldedExpertConfig().build("maze", env_cfg.gym_kwargs)
    spec = source.plan(1, 0)[0]
    obs, raws, views = source.reset(env, spec), [], []
    expert.reset(spec.seed)
    for _ in range(3 if fast else 8):
        raw = source.view(env, obs, False)
        raws.append(raw["pixels"].copy())
        view = pipeline(raw)
        views.append(view["pixels"])
        obs, _, terminated, truncated, _ = env.step(source.to_env_action(expert.act(view, env)))
        if terminated or truncated:
            break
    sheet([raws, views], [f"step {k + 1}" for k in range(len(views))], row_labels=["raw (recorded)", "the cone"],
          title=f"maze level {spec.task}: the blindfolded expert behind a {args.half_angle:g} degree cone").save(
        out / "cone.png")
    print(f"raw frames (top) and the view through the cone (bottom), {len(views)} steps -> {out / 'cone.png'}")

    # 2. Record the blindfolded expert behind the cone, and behind the game's own disc, through the recorder's
    #    command-line parser; the same levels and seeds, so the two differ only in what the expert was shown.
    levels = f"0:{2 if fast else 6}"
    steps = {}
    for name, flags in (("cone", ["--blindfold.type=cone", f"--blindfold.half_angle_deg={args.half_angle}"]),
                        ("disc", ["--blindfold.type=local_view"])):
        root = out / f"maze_{name}"
        sys.argv = ["lerobot-blindfold-record", "--env.type=blindfold_maze", f"--env.train_levels={levels}",
                    "--expert.type=blindfolded", *flags, f"--dataset.repo_id=local/maze_{name}",
                    f"--dataset.root={root}", "--progress=false", f"--resume={str(root.exists()).lower()}"]
        record()
        meta = json.loads((root / "meta" / "blindfold.json").read_text())
        info = json.loads((root / "meta" / "info.json").read_text())
        steps[name] = info["total_frames"] / info["total_episodes"]
        print(f"{name}: meta/blindfold.json records the blindfold as {meta['blindfold']}; "
              f"{len(meta['episodes'])} episodes, {steps[name]:.1f} steps each")
    print(f"the blindfolded expert took {steps['cone']:.1f} steps per demonstration behind the cone, "
          f"{steps['disc']:.1f} behind the disc")

    # 3. The cone as an arm of a (tiny) experiment: record, lerobot-train, evaluate, report.
    arm = f"{{name: cone, expert: blindfolded, blindfold: {{type: cone, half_angle_deg: {args.half_angle}}}}}"
    results = run_experiment([
        "--preset=maze-tiny", f"--output_dir={out / 'experiment'}", f"--arms=[informed,{arm}]",
        f"--env.train_levels=0:{2 if fast else 12}", "--episodes_per_level=1", "--seeds=[0]",
        f"--steps={4 if fast else 30}",
        "--eval_points=1", f"--eval_episodes={2 if fast else 6}", f"--eval_batch_size={2 if fast else 6}",
        "--baselines=[random]",
    ])
    cone = results["arms"]["cone"]
    print(f"the cone arm: {cone['demonstrations']} demonstrations; its clone scores "
          f"{cone['final']['unseen_levels'][0]:.2f} on unseen levels (results in {out / 'experiment'})")


if __name__ == "__main__":
    main()
