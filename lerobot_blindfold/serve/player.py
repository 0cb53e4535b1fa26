"""One participant's game on the server: the env, the blindfold's processor steps, the encoded operator's view.

The frame a browser gets is ``blindfold(source.view(...))["render"]`` (the 512 px render after the blindfold,
what the pygame window shows), encoded as an image; the raw observation stays here and goes to the dataset
row, as in the recorder. Runs in a worker thread: the env, the mask and the encoder are NumPy / OpenCV work.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from lerobot_blindfold.metrics import visitation
from lerobot_blindfold.record.sources import EpisodeSpec, Source

from .datasets import LATENCY_KEY
from .study import IMAGE_FORMATS

NOT_MEASURED = -1.0


def encode_image(rgb: np.ndarray, image_format: str, quality: int) -> bytes:
    ext = IMAGE_FORMATS[image_format]
    params = {".jpg": [cv2.IMWRITE_JPEG_QUALITY, quality], ".webp": [cv2.IMWRITE_WEBP_QUALITY, quality],
              ".png": [cv2.IMWRITE_PNG_COMPRESSION, 1]}[ext]
    ok, buf = cv2.imencode(ext, np.ascontiguousarray(rgb[..., ::-1]), params)  # OpenCV wants BGR
    if not ok:
        raise RuntimeError(f"OpenCV could not encode a {rgb.shape} frame as {image_format}")
    return buf.tobytes()


class Player:
    """Plays episodes of one (game, condition) for one participant; one step per call, as the pygame GUI."""

    def __init__(self, source: Source, blindfold: Any, max_steps: int, image_format: str, quality: int) -> None:
        self.source = source
        self.env = source.make_env()
        self.blindfold = blindfold
        self.max_steps = max_steps
        self.image_format, self.quality = image_format, quality
        self.spec: EpisodeSpec | None = None
        self.image = b""

    def start(self, spec: EpisodeSpec) -> bytes:
        """(Re)start ``spec``'s level from its first frame; the encoded first view."""
        self.spec = spec
        self.obs = self.source.reset(self.env, spec)
        self.blindfold.reset()
        for step in self.blindfold.steps:
            if hasattr(step, "seed"):  # per-episode noise, reproducible (as the recorder seeds it)
                step.seed = spec.seed
                step.reset()
        self.frames: list[dict[str, np.ndarray]] = []
        self.latency: list[float] = []
        self.cells = [self.env.agent_cell()]
        self.accessible = int((~self.env.walls()).sum())
        self.total = 0.0
        self.success = False
        self.done = False
        self.image = self._encode()
        return self.image

    def step(self, action: int) -> bytes:
        if self.done or self.spec is None:
            raise RuntimeError("the episode has ended; start the next one")
        env_action = self.source.to_env_action(action)
        next_obs, reward, terminated, truncated, info = self.env.step(env_action)
        self.total += float(reward)
        self.success = bool(info.get("is_success", terminated))
        self.done = bool(terminated or truncated or len(self.frames) + 1 >= self.max_steps)
        self.frames.append(self.source.frame(self.obs, env_action, float(reward), self.done, self.spec))
        self.latency.append(NOT_MEASURED)
        self.cells.append(self.env.agent_cell())
        self.obs = next_obs
        self.image = self._encode()
        return self.image

    def set_latency(self, step: int, ms: float | None) -> None:
        """The client's key-to-frame time of step ``step`` (it arrives with the next message)."""
        if ms is not None and 0 <= step < len(self.latency):
            self.latency[step] = float(ms)

    def _encode(self) -> bytes:
        view = self.blindfold(self.source.view(self.env, self.obs, with_render=True))
        return encode_image(view["render"], self.image_format, self.quality)

    def arrays(self) -> dict[str, np.ndarray]:
        arrays = {key: np.stack([f[key] for f in self.frames]) for key in self.frames[0]}
        arrays[LATENCY_KEY] = np.asarray(self.latency, dtype=np.float32)[:, None]
        return arrays

    def exploration(self) -> dict[str, float]:
        """Coverage and visitation entropy of the episode so far: ``metrics.visitation`` on the cells the agent
        stood on, start included (what ``lerobot-blindfold-metrics`` recovers by replaying the actions)."""
        return visitation(self.cells, self.accessible)

    def latency_summary(self) -> dict[str, float | int | None]:
        measured = np.asarray([v for v in self.latency if v >= 0])
        if not len(measured):
            return {"mean": None, "p50": None, "p99": None, "max": None, "missing": len(self.latency)}
        return {"mean": round(float(measured.mean()), 2), "p50": round(float(np.percentile(measured, 50)), 2),
                "p99": round(float(np.percentile(measured, 99)), 2), "max": round(float(measured.max()), 2),
                "missing": len(self.latency) - len(measured)}

    def close(self) -> None:
        self.env.close()
