"""What a frozen, cached image trunk saves per training step (`--policy.cache_frozen_features`).

Peg-like batches (two wrist cameras, a state vector, 6-D actions; `history`-step windows over a pool of dataset
frames) train `blindfolded_bc` with a frozen ResNet-10 trunk three ways, each timed over the same steps after a
warm-up: the trunk run on every frame of every step ("live", the cache off), the cache's first pass over the pool
("cold": each frame encoded once, then reused), and a full cache ("warm", every later epoch). One table: steps/s,
ms/step and the ratio to live, measured in this run.

    .venv/bin/python benchmarks/feature_cache.py --image-size 128 --hidden 1024 --steps 20
"""

from __future__ import annotations

import argparse
import time

import torch
from lerobot.configs import FeatureType, PolicyFeature

from lerobot_blindfold.policies.blindfolded_bc import BlindfoldedBCConfig, BlindfoldedBCPolicy

CAMS = ("observation.images.wrist_1", "observation.images.wrist_2")


def config(args: argparse.Namespace, cache: bool) -> BlindfoldedBCConfig:
    inputs = {k: PolicyFeature(FeatureType.VISUAL, (3, args.image_size, args.image_size)) for k in CAMS}
    inputs["observation.state"] = PolicyFeature(FeatureType.STATE, (14,))
    return BlindfoldedBCConfig(
        device="cpu", input_features=inputs, output_features={"action": PolicyFeature(FeatureType.ACTION, (6,))},
        image_encoder="resnet10", freeze_image_encoder=True, cache_frozen_features=cache, hidden_dim=args.hidden,
        history=args.history, action_head="gmm",
    )


def frame_pool(args: argparse.Namespace) -> dict[str, torch.Tensor]:
    """The dataset: `args.frames` frames per camera (one long episode)."""
    gen = torch.Generator().manual_seed(0)
    return {k: torch.randn(args.frames, 3, args.image_size, args.image_size, generator=gen) for k in CAMS}


def batches(args: argparse.Namespace, pool: dict[str, torch.Tensor], n: int, seed: int):
    """`n` batches of windows ending at random frames of the pool."""
    gen = torch.Generator().manual_seed(seed)
    t = args.history
    for _ in range(n):
        end = torch.randint(0, args.frames, (args.batch,), generator=gen)
        rel = end[:, None] + torch.arange(1 - t, 1)[None, :]
        pad = rel < 0
        batch = {k: v[rel.clamp(min=0)] for k, v in pool.items()} | {f"{k}_is_pad": pad for k in CAMS}
        batch |= {"observation.state": torch.randn(args.batch, t, 14, generator=gen),
                  "action": torch.rand(args.batch, t, 6, generator=gen) * 2 - 1, "action_is_pad": pad, "index": end}
        yield batch


def timed(policy: BlindfoldedBCPolicy, steps) -> float:
    """Seconds per training step over `steps` (a list, or a generator: batches made on the fly are not timed)."""
    optim = torch.optim.Adam(policy.get_optim_params(), lr=3e-4)
    total, n = 0.0, 0
    for batch in steps:
        start = time.perf_counter()
        loss, _ = policy.forward(batch)
        optim.zero_grad()
        loss.backward()
        optim.step()
        total, n = total + time.perf_counter() - start, n + 1
    return total / n


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--image-size", type=int, default=128)
    p.add_argument("--hidden", type=int, default=1024, help="GRU size (paper peg: 1024)")
    p.add_argument("--history", type=int, default=8)
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--frames", type=int, default=400, help="dataset frames the windows are drawn from")
    p.add_argument("--steps", type=int, default=20, help="timed steps per mode")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    live = BlindfoldedBCPolicy(config(args, cache=False)).train()
    cached = BlindfoldedBCPolicy(config(args, cache=True)).train()
    cached.load_state_dict(live.state_dict())
    pool = frame_pool(args)
    steps = list(batches(args, pool, args.steps, seed=1))
    timed(live, steps[:2])  # warm-up (allocator, kernels)
    rows = {"live (trunk every step)": timed(live, steps)}
    cache = cached.model.feature_cache
    cache.clear()
    rows["cold cache (first pass)"] = timed(cached, steps)
    cold_misses = cache.misses
    # Fill the cache with every frame of the pool, then time the same steps again.
    timed(cached, batches(args, pool, 4 * args.frames // args.batch + 1, seed=2))
    hits_before = cache.hits
    misses_before = cache.misses
    rows["warm cache (later epochs)"] = timed(cached, steps)
    warm_hit = (cache.hits - hits_before) / max(1, cache.hits - hits_before + cache.misses - misses_before)
    print(f"peg-like training step: 2 cameras {args.image_size} px, frozen ResNet-10, GRU {args.hidden}, "
          f"batch {args.batch} x {args.history} steps, {args.threads} thread(s); cold pass encoded {cold_misses} "
          f"camera frames, warm pass hit {warm_hit:.0%}")
    print("| mode | ms/step | steps/s | x live |")
    print("| --- | ---: | ---: | ---: |")
    base = rows["live (trunk every step)"]
    for name, sec in rows.items():
        print(f"| {name} | {1000 * sec:.0f} | {1 / sec:.2f} | {base / sec:.2f} |")


if __name__ == "__main__":
    main()
