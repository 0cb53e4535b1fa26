"""Synthetic "recall the previous cue" LeRobotDataset for testing and benchmarking recurrent policies offline.

Each frame shows a cue colour c_t (one of `n_cues`) as a centred square over a blocky random background; the
demonstrated action at step t encodes the *previous* cue c_{t-1} (c_{-1} := 0). A feed-forward policy cannot fit
it, a recurrent one can. Written with the recorder's schema: games `observation.image` (H, W, 3) + int64 `action`
(1,) + `next.reward` / `next.done`; peg-like `observation.images.<cam>` + float32 `observation.state` + float32
`action` (A,) in [-1, 1].
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

CUE_COLOURS = np.array(
    [[230, 25, 75], [60, 180, 75], [255, 225, 25], [0, 130, 200], [245, 130, 48], [145, 30, 180], [70, 240, 240]],
    dtype=np.uint8,
)


def cue_frame(rng: np.random.Generator, cue: int, size: int, block: int = 8) -> np.ndarray:
    """A (size, size, 3) uint8 frame: dim random blocks (unique per frame) and a bright centred cue square."""
    cells = -(-size // block)
    background = rng.integers(0, 90, size=(cells, cells, 3), dtype=np.uint8)
    frame = np.repeat(np.repeat(background, block, axis=0), block, axis=1)[:size, :size].copy()
    lo, hi = size // 4, size - size // 4
    frame[lo:hi, lo:hi] = CUE_COLOURS[cue % len(CUE_COLOURS)]
    return frame


def continuous_code(cue: int, action_dim: int) -> np.ndarray:
    """Fixed code in [-1, 1]^A of a cue (the continuous action target)."""
    angles = (cue + 1) * np.arange(1, action_dim + 1) * 0.9
    return np.sin(angles).astype(np.float32)


def write_memory_dataset(
    root: str | Path,
    *,
    repo_id: str = "local/memory_task",
    n_episodes: int = 3,
    episode_len: int | Sequence[int] = 8,
    image_size: int = 64,
    n_cues: int = 4,
    camera_keys: Sequence[str] = ("observation.image",),
    state_dim: int = 0,
    continuous_action_dim: int | None = None,
    use_videos: bool = False,
    fps: int = 15,
    seed: int = 0,
) -> list[list[int]]:
    """Write the dataset at `root` (must not exist) and return the cue sequence of every episode.

    `continuous_action_dim=None` writes discrete actions (int64 index of the previous cue); an int writes float32
    codes of that size. `episode_len` may list one length per episode.
    """
    from lerobot.datasets import LeRobotDataset

    if n_cues > len(CUE_COLOURS):
        raise ValueError(f"n_cues={n_cues} exceeds the {len(CUE_COLOURS)} available cue colours")
    image_dtype = "video" if use_videos else "image"
    features: dict[str, dict] = {
        key: {"dtype": image_dtype, "shape": (image_size, image_size, 3), "names": ["height", "width", "channels"]}
        for key in camera_keys
    }
    if state_dim:
        features["observation.state"] = {"dtype": "float32", "shape": (state_dim,), "names": None}
    if continuous_action_dim is None:
        features["action"] = {"dtype": "int64", "shape": (1,), "names": None}
    else:
        features["action"] = {"dtype": "float32", "shape": (continuous_action_dim,), "names": None}
    features["next.reward"] = {"dtype": "float32", "shape": (1,), "names": None}
    features["next.done"] = {"dtype": "bool", "shape": (1,), "names": None}

    dataset = LeRobotDataset.create(
        repo_id, fps, features, root=root, use_videos=use_videos, image_writer_processes=0, image_writer_threads=0
    )
    rng = np.random.default_rng(seed)
    all_cues: list[list[int]] = []
    lengths = [episode_len] * n_episodes if isinstance(episode_len, int) else list(episode_len)
    if len(lengths) != n_episodes:
        raise ValueError(f"episode_len lists {len(lengths)} lengths for n_episodes={n_episodes}")
    for length in lengths:
        cues = [int(c) for c in rng.integers(0, n_cues, size=length)]
        for t, cue in enumerate(cues):
            previous = cues[t - 1] if t > 0 else 0
            frame: dict[str, object] = {key: cue_frame(rng, cue, image_size) for key in camera_keys}
            if state_dim:
                frame["observation.state"] = rng.normal(size=state_dim).astype(np.float32)
            if continuous_action_dim is None:
                frame["action"] = np.array([previous], dtype=np.int64)
            else:
                frame["action"] = continuous_code(previous, continuous_action_dim)
            last = t == length - 1
            frame["next.reward"] = np.array([10.0 if last else 0.0], dtype=np.float32)
            frame["next.done"] = np.array([last])
            frame["task"] = "recall the previous cue"
            dataset.add_frame(frame)
        dataset.save_episode()
        all_cues.append(cues)
    dataset.finalize()
    return all_cues
