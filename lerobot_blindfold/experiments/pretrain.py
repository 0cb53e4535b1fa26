"""The experiment's encoder-pretraining stage: a wrist-camera encoder learnt once, then frozen for every run.

``--pretrain.enabled=true`` (peg) adds one job before training. It plays the game's explorer on the training
shapes only (``GameFacts.pretrain_frames``: frames with simulator-privileged labels, from neither expert, so it
favours neither arm), checks that no frame is of a shape outside the training suite, and trains the ResNet-10
trunk with a linear head to read those labels (the folded yaw error, the tip's offset and depth, contact, the
shape) from both cameras' frames, exactly as the policy will see them (ImageNet-standardised, pooled by
``--policy.image_downsample``). The trunk is written in torchvision layout; every run then trains with
``--policy.resnet_pretrained_path`` on it, frozen, its features cached per frame (``feature_cache.py``), so
only the projection, the GRU and the head learn. Rollout encodes live frames with the same weights.

On disk, in ``<output_dir>/encoder/<key>/``: ``frames.npz`` (the exploration), ``resnet10.safetensors`` and
``encoder.json`` (its settings, the key, the shapes it saw, its fit on held-out exploration episodes). The key
is a hash of everything the weights depend on, so a rerun with the same settings reuses them and a changed
setting builds new ones (the experiment's resume check refuses a changed setting in a folder whose runs
trained on the old ones).

    python -m lerobot_blindfold.experiments.pretrain --out DIR --env-json JSON --pretrain-json JSON --downsample 2
"""

from __future__ import annotations

import hashlib
import importlib
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = 1  # bump when what the stage writes changes meaning
WEIGHTS = "resnet10.safetensors"


@dataclass
class EncoderPretrainConfig:
    enabled: bool = False
    """Learn the image encoder once, before the runs, from exploration frames of the training shapes, and train
    every run on it frozen (``--policy.image_encoder=resnet10 --policy.freeze_image_encoder=true``, set for you)."""
    episodes_per_shape: int = 60
    """Exploration episodes per training shape."""
    episode_steps: int = 40
    """Steps per exploration episode (an inserted peg ends one sooner)."""
    steps: int = 800
    """Optimiser steps of the encoder (~0.3 s each on one core at 32 px)."""
    batch_size: int = 64
    """Frame pairs (both cameras at one step) per optimiser step."""
    lr: float = 1e-3
    """Adam learning rate, annealed by a cosine to zero over `steps`."""
    seed: int = 0
    """Seed of the exploration and of the encoder's initial weights."""
    holdout: float = 0.1
    """Share of exploration episodes held out to report the encoder's fit (never trained on)."""

    def __post_init__(self) -> None:
        for name in ("episodes_per_shape", "episode_steps", "steps", "batch_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"--pretrain.{name}={getattr(self, name)} must be >= 1")
        if not 0 < self.holdout < 0.5:
            raise ValueError(f"--pretrain.holdout={self.holdout} must be in (0, 0.5)")


def stage_key(pretrain: EncoderPretrainConfig, env: dict[str, Any], downsample: int) -> str:
    """What the weights depend on, hashed: the stage's settings, the game's (its shapes, image size, physics)
    and the pooling the policy applies before the encoder."""
    what = {"format": FORMAT, "pretrain": {k: v for k, v in asdict(pretrain).items() if k != "enabled"},
            "env": env, "downsample": downsample}
    return hashlib.sha256(json.dumps(what, sort_keys=True).encode()).hexdigest()[:16]


def check_shapes(shape_names: list[str], shape_ids: np.ndarray, train: tuple[str, ...]) -> None:
    """Refuse frames of any shape outside the training suite (the unseen shapes are a test set)."""
    counts = np.bincount(np.asarray(shape_ids, np.int64), minlength=len(shape_names))
    foreign = {name: int(n) for name, n in zip(shape_names, counts, strict=False) if n and name not in train}
    if foreign or counts.shape[0] > len(shape_names):
        raise ValueError(f"encoder pretraining frames hold shapes outside the training suite {list(train)}: "
                         f"{foreign or 'unnamed shape indices'}; it may read training shapes only")


def frames_in(frames: Any, downsample: int) -> Any:
    """uint8 frames ``(N, H, W, 3)`` as the policy's encoder takes them: [0, 1], ImageNet-standardised (what
    lerobot-train's preprocessor does), pooled by ``downsample`` (``BlindfoldedBC._frames_in``), NCHW."""
    import torch
    import torch.nn.functional as F
    from lerobot.utils.constants import IMAGENET_STATS  # lerobot-train's --dataset.use_imagenet_stats (default)

    x = torch.as_tensor(frames).permute(0, 3, 1, 2).to(torch.float32) / 255.0
    mean = torch.tensor(IMAGENET_STATS["mean"], dtype=torch.float32).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STATS["std"], dtype=torch.float32).view(1, 3, 1, 1)
    x = (x - mean) / std
    return F.avg_pool2d(x, downsample) if downsample > 1 else x


def _losses(pred: Any, labels: Any, shapes: Any, n_shapes: int) -> dict[str, Any]:
    import torch.nn.functional as F

    out = {"yaw": F.mse_loss(pred[:, 0:2], labels[:, 0:2]), "xy": F.mse_loss(pred[:, 2:4], labels[:, 2:4]),
           "depth": F.mse_loss(pred[:, 4], labels[:, 4]),
           "contact": F.binary_cross_entropy_with_logits(pred[:, 5], labels[:, 5])}
    if n_shapes > 1:
        out["shape"] = F.cross_entropy(pred[:, 6:6 + n_shapes], shapes)
    return out


def _fit_metrics(pred: Any, labels: Any, shapes: Any, n_shapes: int, periods: list[float | None]) -> dict:
    """Held-out fit in the labels' units: yaw error (deg, folded), tip xy (mm), depth (mm), contact and shape
    accuracy."""
    import torch

    phase = torch.atan2(pred[:, 0], pred[:, 1]) - torch.atan2(labels[:, 0], labels[:, 1])
    phase = torch.remainder(phase + math.pi, 2 * math.pi) - math.pi
    period = torch.tensor([p or 0.0 for p in periods])[shapes]
    out = {"yaw_error_deg": float((phase.abs() * period / (2 * math.pi)).mean()),
           "xy_error_mm": float((pred[:, 2:4] - labels[:, 2:4]).norm(dim=1).mean() * 10),
           "depth_error_mm": float((pred[:, 4] - labels[:, 4]).abs().mean() * 10),
           "contact_accuracy": float(((pred[:, 5] > 0) == (labels[:, 5] > 0.5)).float().mean())}
    if n_shapes > 1:
        out["shape_accuracy"] = float((pred[:, 6:6 + n_shapes].argmax(1) == shapes).float().mean())
    return out


def train_encoder(data: dict[str, np.ndarray], shape_names: list[str], periods: list[float | None],
                  cfg: EncoderPretrainConfig, downsample: int, progress: Any = None) -> tuple[dict, dict]:
    """The trunk's state dict (torchvision layout, no ``fc``) and its held-out fit, trained on ``data``."""
    import torch
    from torch import nn

    from lerobot_blindfold.policies.blindfolded_bc.encoders import make_resnet10

    torch.manual_seed(cfg.seed)
    n_shapes = len(shape_names)
    trunk = make_resnet10()
    trunk.fc = nn.Identity()  # type: ignore[assignment]
    n_cams = data["frames"].shape[1]
    head = nn.Linear(512 * n_cams, 6 + (n_shapes if n_shapes > 1 else 0))
    episodes = np.unique(data["episode"])
    rng = np.random.default_rng(cfg.seed)
    held = set(rng.choice(episodes, size=max(1, round(cfg.holdout * len(episodes))), replace=False).tolist())
    test = np.isin(data["episode"], list(held))
    train_idx, test_idx = np.flatnonzero(~test), np.flatnonzero(test)
    labels = torch.as_tensor(data["labels"])
    shapes = torch.as_tensor(data["shape"].astype(np.int64))

    def predict(idx: np.ndarray) -> Any:
        frames = data["frames"][idx]  # (B, cams, H, W, 3)
        x = frames_in(frames.reshape(-1, *frames.shape[2:]), downsample).contiguous(memory_format=torch.channels_last)
        return head(trunk(x).view(len(idx), -1))

    params = [*trunk.parameters(), *head.parameters()]
    opt = torch.optim.Adam(params, lr=cfg.lr)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: 0.5 * (1 + math.cos(math.pi * min(s, cfg.steps) / cfg.steps)))
    trunk.train()
    for _ in range(cfg.steps):
        idx = rng.choice(train_idx, size=min(cfg.batch_size, len(train_idx)), replace=False)
        parts = _losses(predict(idx), labels[idx], shapes[idx], n_shapes)
        loss = sum(parts.values())
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        if progress is not None:
            progress(float(loss.detach()))
    trunk.eval()
    with torch.no_grad():
        pred = torch.cat([predict(test_idx[i:i + 256]) for i in range(0, len(test_idx), 256)])
    fit = _fit_metrics(pred, labels[test_idx], shapes[test_idx], n_shapes, periods)
    fit["held_out_frames"] = int(len(test_idx))
    return {k: v.detach().clone().contiguous() for k, v in trunk.state_dict().items()}, fit


def run_stage(out: Path, env_cfg: Any, cfg: EncoderPretrainConfig, downsample: int, env_json: dict[str, Any]) -> Path:
    """The stage: ``<out>/<key>/resnet10.safetensors``, made unless it is already there (see the module doc).
    ``env_json``: the env config as the experiment saves it (``config.encode_env``), part of the key."""
    from safetensors.torch import save_file
    from tqdm import tqdm

    facts = env_cfg.facts
    if not facts.pretrain_frames:
        raise ValueError(f"--pretrain.enabled=true needs a game with an explorer (GameFacts.pretrain_frames); "
                         f"--env.type={env_cfg.type} has none")
    key = stage_key(cfg, env_json, downsample)
    folder = out / key
    weights, meta = folder / WEIGHTS, folder / "encoder.json"
    if meta.exists() and weights.exists() and json.loads(meta.read_text()).get("key") == key:
        return weights
    folder.mkdir(parents=True, exist_ok=True)
    train = tuple(env_cfg.suite_tasks()[facts.suites[0]])
    frames_file = folder / "frames.npz"
    if not frames_file.exists():
        module, name = facts.pretrain_frames.split(":")
        made = getattr(importlib.import_module(module), name)(env_cfg, cfg.episodes_per_shape, cfg.episode_steps,
                                                             cfg.seed)
        tmp = folder / "frames.tmp.npz"
        np.savez(tmp, **made)
        tmp.replace(frames_file)
    data = dict(np.load(frames_file))  # read back from disk: what trains is what is checked
    names = [str(s) for s in data.pop("shape_names")]
    periods = [None if math.isnan(p) else float(p) for p in data.pop("period_deg")]
    check_shapes(names, data["shape"], train)
    bar = tqdm(total=cfg.steps, desc="pretrain encoder", unit="step")
    with bar:
        state, fit = train_encoder(data, names, periods, cfg, downsample,
                                   progress=lambda loss: (bar.update(1), bar.set_postfix(loss=f"{loss:.3f}")))
    tmp = folder / "resnet10.tmp.safetensors"
    save_file(state, str(tmp))
    tmp.replace(weights)
    meta.write_text(json.dumps({"key": key, "settings": asdict(cfg), "downsample": downsample, "shapes": names,
                                "frames": int(len(data["shape"])), "held_out_fit": fit}, indent=1))
    return weights


def main(argv: list[str] | None = None) -> None:
    import argparse

    import torch
    from lerobot.envs.configs import EnvConfig

    ap = argparse.ArgumentParser(description="The experiment's encoder-pretraining stage")
    ap.add_argument("--out", required=True, help="the experiment's encoder folder")
    ap.add_argument("--env-json", required=True, help="the env config as JSON (its type and fields)")
    ap.add_argument("--env-module", default=None, help="a module to import first (a user's game)")
    ap.add_argument("--pretrain-json", required=True, help="the EncoderPretrainConfig as JSON")
    ap.add_argument("--downsample", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    if args.env_module:
        importlib.import_module(args.env_module)
    env_json = json.loads(args.env_json)
    fields = dict(env_json)
    env_cfg = EnvConfig.get_choice_class(fields.pop("type"))(**fields)
    weights = run_stage(Path(args.out), env_cfg, EncoderPretrainConfig(**json.loads(args.pretrain_json)),
                        args.downsample, env_json)
    print(f"encoder: {weights}")


if __name__ == "__main__":
    main()
