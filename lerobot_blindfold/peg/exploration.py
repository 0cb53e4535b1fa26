"""Wrist frames of random exploration around the hole, each with what the simulator knows about it.

The encoder-pretraining stage (``lerobot_blindfold.experiments.pretrain``) learns the wrist-camera encoder from
these frames: a separate dataset of the training shapes, played by neither expert, so it favours neither arm.
Each frame pair (both wrist cameras at one step) carries simulator-privileged labels, the quantities an
operator reads from the view to insert the peg:

- the yaw error folded by the shape's symmetry, as (sin, cos) of 2 pi error / period (a circle: (0, 1));
- the peg tip's xy offset from the hole centre in the hole's frame (cm);
- the tip's depth below the board top (cm, negative above it), clipped at 5 cm above;
- contact: 1 when the force on the peg exceeds 1 N;
- and the shape's index among the explored shapes.

The explorer: after the env's own reset (tip 10 cm over the hole, yaw within +-reset_yaw_deg), smoothed
random actions (an AR(1) process per axis; xy pulled back towards the hole, where the experts stay) with a
downward bias until the peg first touches, then a press; every third episode also turns towards alignment. The
frames cover the approach, the rim in contact at every yaw and partial insertions. Numpy and MuJoCo only.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .env import PegInsertionEnv
from .scene import WRIST_CAMERAS
from .shapes import get_shape

LABELS = ("yaw_sin", "yaw_cos", "dx_cm", "dy_cm", "depth_cm", "contact")
CONTACT_N = 1.0


def frame_labels(env: PegInsertionEnv) -> np.ndarray:
    """The privileged labels (``LABELS``) of the env's current state."""
    period = get_shape(env.shape).period_deg
    phase = 0.0 if period is None else 2 * np.pi * env.yaw_error() / np.deg2rad(period)
    tip = env.data.site_xpos[env.scene.tip_site][:2] - env.hole_xy
    c, s = np.cos(env.hole_yaw), np.sin(env.hole_yaw)
    dx, dy = c * tip[0] + s * tip[1], -s * tip[0] + c * tip[1]  # into the hole's frame
    depth = max(env.tip_depth(), -0.05)
    contact = float(np.linalg.norm(env._ft[:3]) > CONTACT_N)
    return np.array([np.sin(phase), np.cos(phase), dx * 100, dy * 100, depth * 100, contact], dtype=np.float32)


def explore(env_kwargs: dict[str, Any], shapes: Sequence[str], episodes_per_shape: int, episode_steps: int,
            seed: int = 0) -> dict[str, np.ndarray]:
    """Frames and labels of ``episodes_per_shape`` exploration episodes of ``episode_steps`` steps per shape.

    Returns ``frames`` (N, cameras, S, S, 3) uint8 (cameras in ``WRIST_CAMERAS`` order), ``labels`` (N, 6)
    float32, ``shape`` (N,) int16 (an index into ``shape_names``), ``episode`` (N,) int32, ``shape_names`` and
    their symmetry periods ``period_deg`` (deg; NaN: any yaw fits). Deterministic in ``seed``.
    """
    env = PegInsertionEnv(**{**env_kwargs, "shapes": list(shapes), "obs_type": "pixels_agent_pos",
                             "max_steps": episode_steps + 1})
    rng = np.random.default_rng(seed)
    frames, labels, shape_ids, episodes = [], [], [], []
    try:
        for k, (shape_id, shape) in enumerate((i, s) for _ in range(episodes_per_shape) for i, s in enumerate(shapes)):
            obs, _ = env.reset(seed=seed * 100_003 + k, options={"shape": shape})
            noise = np.zeros(6)
            touched, aligning = False, k % 3 == 2
            for t in range(episode_steps + 1):
                frames.append(np.stack([obs["pixels"][c] for c in WRIST_CAMERAS]))
                labels.append(frame_labels(env))
                shape_ids.append(shape_id)
                episodes.append(k)
                if t == episode_steps:
                    break
                noise = 0.8 * noise + 0.6 * rng.normal(size=6)
                touched = touched or labels[-1][5] > 0
                action = noise * np.array([0.08, 0.08, 0.2 if touched else 0.5, 0.0, 0.0, 1.0])
                action[:2] -= 0.25 * labels[-1][2:4]  # a pull back towards the hole: the experts stay within ~5 mm
                action[2] += -0.3 if touched else -0.6
                if aligning:  # turn towards the nearest aligned yaw, so some frames show the peg going in
                    action[5] = 0.3 * noise[5] - 0.5 * np.arctan2(labels[-1][0], labels[-1][1])
                action = np.clip(action, -1, 1)
                obs, _, terminated, truncated, _ = env.step(action)
                if terminated or truncated:
                    break
    finally:
        env.close()
    periods = [get_shape(s).period_deg for s in shapes]
    return {"frames": np.stack(frames), "labels": np.stack(labels), "shape": np.asarray(shape_ids, np.int16),
            "episode": np.asarray(episodes, np.int32), "shape_names": np.asarray(list(shapes)),
            "period_deg": np.asarray([np.nan if p is None else p for p in periods], np.float64)}
