"""Success rate, steps and yaw coverage of the scripted peg experts, per shape (the paper's Tables 1 and 4).

    python -m lerobot_blindfold.experiments.peg_experts [--episodes 20] [--shapes square,star] [--noise 0]
        [--clearance_mm 1.0]

Episodes use reset seeds 1000, 1001, ...; the informed expert reads the env, the blindfolded one sees the
operator's view with the hole mask (plus ``--noise``) and nothing else. Coverage is the paper's C: the
rotation about z travelled in an episode divided by 2 pi.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from lerobot_blindfold.blindfolds.masks import add_noise
from lerobot_blindfold.metrics import yaw_exploration

from lerobot_blindfold.experts.peg import BlindfoldedPegExpert, InformedPegExpert
from lerobot_blindfold.peg.env import PegInsertionEnv, yaw_of
from lerobot_blindfold.peg.mask import apply_hole_mask, operator_view
from lerobot_blindfold.peg.scene import WRIST_CAMERAS
from lerobot_blindfold.peg.shapes import SHAPES


def run_episode(env: PegInsertionEnv, expert: Any, seed: int, blind: bool, noise: int = 0) -> dict[str, float]:
    """One episode; returns success, steps and coverage."""
    obs, _ = env.reset(seed=seed)
    expert.reset(seed)
    rng = np.random.default_rng(seed)
    yaws = [yaw_of(env.controller.tcp_pose()[1])]
    steps, info = 0, {"is_success": False}
    done = False
    while not done:
        if blind:
            view = apply_hole_mask(operator_view(env, obs))
            for cam in WRIST_CAMERAS:
                view[cam] = add_noise(view[cam], noise, rng)
            action = expert.act(view, None)
        else:
            action = expert.act(obs, env)
        obs, _, terminated, truncated, info = env.step(action)
        yaws.append(yaw_of(env.controller.tcp_pose()[1]))
        steps, done = steps + 1, terminated or truncated
    return {"success": float(info["is_success"]), "steps": float(steps),
            "coverage": yaw_exploration(np.array(yaws))["coverage"]}  # as the dataset metrics define it


def evaluate(shapes: list[str], episodes: int, max_steps: int, noise: int, clearance_mm: float = 1.0
             ) -> list[dict[str, Any]]:
    rows = []
    for shape in shapes:
        env = PegInsertionEnv(shape=shape, max_steps=max_steps, clearance_mm=clearance_mm)
        for name, make, blind in (("informed", InformedPegExpert, False), ("blindfolded", BlindfoldedPegExpert, True)):
            start = time.perf_counter()
            res = [run_episode(env, make(), 1000 + k, blind, noise) for k in range(episodes)]
            steps = np.array([r["steps"] for r in res if r["success"]])
            rows.append({
                "shape": shape, "expert": name, "success": np.mean([r["success"] for r in res]),
                "steps": steps.mean() if len(steps) else float("nan"),
                "steps_se": steps.std() / np.sqrt(len(steps)) if len(steps) > 1 else 0.0,
                "steps_max": steps.max() if len(steps) else float("nan"),
                "coverage": np.mean([r["coverage"] for r in res]), "seconds": time.perf_counter() - start,
            })
            r = rows[-1]
            print(f"{shape:17s} {name:12s} success {100 * r['success']:5.1f}%  steps {r['steps']:6.1f} "
                  f"+- {r['steps_se']:4.1f} (max {r['steps_max']:.0f})  coverage {r['coverage']:.3f}  "
                  f"[{r['seconds']:.0f} s]", flush=True)
        env.close()
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--shapes", default=",".join(SHAPES))
    parser.add_argument("--max_steps", type=int, default=300)
    parser.add_argument("--noise", type=int, default=0, help="noise blindfold U[0, noise] on the masked view")
    parser.add_argument("--clearance_mm", type=float, default=1.0)
    args = parser.parse_args(argv)
    shapes = [s.strip() for s in args.shapes.split(",") if s.strip()]
    bad = [s for s in shapes if s not in SHAPES]
    if bad:
        parser.error(f"--shapes {bad} are not valid; choose from {list(SHAPES)}")
    evaluate(shapes, args.episodes, args.max_steps, args.noise, args.clearance_mm)


if __name__ == "__main__":
    main()
