"""A short GPU check: train the maze-paper and peg-k2 settings for a few steps (fp32 and bf16 autocast),
evaluate one checkpoint, and project the wall time of the paper presets as they stand.

    .venv/bin/python benchmarks/gpu_check.py                      # on a GPU: about 5 minutes
    .venv/bin/python benchmarks/gpu_check.py --device=cpu --tiny  # the same code path, seconds (the test)

Training uses lerobot-train's pieces (``make_dataset`` with the policy's delta timestamps, LeRobot's sampler and
DataLoader options, the preprocessor, forward / backward / clip / Adam) on small datasets recorded here by the
project's recorder. Rows: samples/s (training windows), frames/s (windows x history), peak GPU memory. The
projection: each preset's steps per arm (from its epochs and the experts' measured frames per demonstration), its
runs (arms x seeds) and evaluations, at the measured rates; "runs per GPU" is how many such runs fit in the GPU's
memory at once (their throughput then shares the GPU's compute, so the wall time divides by at most that).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import torch

REPO = Path(__file__).resolve().parents[1]
# Expert frames per demonstration, measured by the experiments (docs/measurements.md: maze-quick; heist and peg: expert tables).
FRAMES_PER_DEMO = {("maze", "informed"): 14.0, ("maze", "blindfolded"): 43.1,
                   ("heist", "informed"): 60.0, ("heist", "blindfolded"): 180.0,
                   ("peg", "informed"): 60.0, ("peg", "blindfolded"): 120.0}


def record(root: Path, game: str, tiny: bool) -> Path:
    from lerobot_blindfold.blindfolds.config import NoBlindfoldConfig
    from lerobot_blindfold.envs.configs import BlindfoldMazeEnv, BlindfoldPegEnv
    from lerobot_blindfold.experts.config import InformedExpertConfig
    from lerobot_blindfold.record.recorder import RecordConfig, RecordDatasetConfig, Recorder

    if (root / "meta" / "info.json").exists():
        return root
    if game == "maze":
        env, per = BlindfoldMazeEnv(train_levels="0:4" if tiny else "0:40"), 2
    else:
        env, per = BlindfoldPegEnv(train_shapes="hexagon,star", image_size=64 if tiny else 128), 1 if tiny else 3
    Recorder(RecordConfig(env=env, expert=InformedExpertConfig(), blindfold=NoBlindfoldConfig(),
                          dataset=RecordDatasetConfig(repo_id=f"local/{root.name}", root=str(root),
                                                      episodes_per_level=per),
                          keep_failed=False, progress=False)).run()
    return root


def settings(tiny: bool) -> dict[str, dict[str, Any]]:
    """The presets' training shapes (presets.PRESETS), or tiny stand-ins with the same code path."""
    if tiny:
        return {"maze-paper": dict(batch=4, history=4, hidden=16, impala=[4, 8, 8]),
                "peg-k2": dict(batch=2, history=4, hidden=16, impala=None)}
    return {"maze-paper": dict(batch=256, history=32, hidden=1024, impala=[16, 32, 32]),
            "peg-k2": dict(batch=64, history=32, hidden=1024, impala=None)}


def train_rate(root: Path, s: dict[str, Any], device: str, bf16: bool, steps: int, warmup: int) -> dict[str, Any]:
    from lerobot.configs.default import DatasetConfig
    from lerobot.configs.train import TrainPipelineConfig
    from lerobot.datasets.factory import make_dataset
    from lerobot.datasets.sampler import EpisodeAwareSampler
    from lerobot.optim.factory import make_optimizer_and_scheduler
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.scripts.lerobot_train import _dataloader_worker_kwargs
    from lerobot.utils.utils import cycle

    from lerobot_blindfold import lerobot_patches
    from lerobot_blindfold.policies.blindfolded_bc import BlindfoldedBCConfig

    lerobot_patches.apply()
    kw = {"impala_channels": s["impala"]} if s["impala"] else {}
    policy_cfg = BlindfoldedBCConfig(device=device, push_to_hub=False, hidden_dim=s["hidden"], history=s["history"], **kw)
    cfg = TrainPipelineConfig(dataset=DatasetConfig(repo_id=f"local/{root.name}", root=str(root)), policy=policy_cfg,
                              batch_size=s["batch"], num_workers=0 if device == "cpu" else 4,
                              steps=steps + warmup, output_dir=Path(tempfile.mkdtemp()) / "out")
    cfg.validate()
    dataset = make_dataset(cfg)
    policy = make_policy(cfg.policy, ds_meta=dataset.meta)
    pre, _ = make_pre_post_processors(cfg.policy, dataset_stats=dataset.meta.stats)
    optimizer, _ = make_optimizer_and_scheduler(cfg, policy)
    sampler = EpisodeAwareSampler(dataset.meta.episodes["dataset_from_index"], dataset.meta.episodes["dataset_to_index"],
                                  episode_indices_to_use=dataset.episodes, shuffle=True, seed=0,
                                  absolute_to_relative_idx=dataset.absolute_to_relative_idx)
    loader = torch.utils.data.DataLoader(dataset, batch_size=cfg.batch_size, sampler=sampler, drop_last=False,
                                         num_workers=cfg.num_workers, **_dataloader_worker_kwargs(cfg))
    batches = cycle(loader)
    policy.train()
    if device.startswith("cuda"):
        torch.cuda.reset_peak_memory_stats()
    autocast = torch.autocast(device_type=device.split(":")[0], dtype=torch.bfloat16) if bf16 else nullcontext()
    for step in range(steps + warmup):
        if step == warmup:
            if device.startswith("cuda"):
                torch.cuda.synchronize()
            start = time.perf_counter()
        batch = pre(next(batches))
        with autocast:
            loss, _ = policy.forward(batch)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 10.0)
        optimizer.step()
        optimizer.zero_grad()
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    wall = time.perf_counter() - start
    out = Path(tempfile.mkdtemp()) / "ckpt"
    policy.save_pretrained(out)
    pre.save_pretrained(out)
    _, post = make_pre_post_processors(cfg.policy, dataset_stats=dataset.meta.stats)
    post.save_pretrained(out)
    mem = torch.cuda.max_memory_allocated() / 2**30 if device.startswith("cuda") else float("nan")
    return {"samples_per_s": s["batch"] * steps / wall, "frames_per_s": s["batch"] * s["history"] * steps / wall,
            "gpu_mem_gb": mem, "checkpoint": out}


def eval_rate(checkpoint: Path, device: str, episodes: int) -> float:
    """Policy frames per second evaluating a maze checkpoint on both suites (the experiment's loop)."""
    from lerobot_blindfold.envs.configs import BlindfoldMazeEnv
    from lerobot_blindfold.experiments.evaluate import evaluate_checkpoint

    timings: dict[str, float] = {}
    start = time.perf_counter()
    evaluate_checkpoint(checkpoint, BlindfoldMazeEnv(train_levels="0:200", unseen_levels="250:max"), episodes,
                        episodes, 1000, device, timings=timings)
    return timings["policy_frames"] / (time.perf_counter() - start)


def project(preset: str, frames_per_s: float, eval_fps: float, mem_gb: float, gpu_gb: float) -> dict[str, Any]:
    """Wall time of a preset as presets.PRESETS has it, at the measured training frames/s (windows x history) and
    evaluation frames/s, one run at a time."""
    from lerobot_blindfold.experiments.run import epochs_to_steps, parse_args

    cfg = parse_args([f"--preset={preset}"])
    steps_per_s = frames_per_s / (cfg.batch_size * cfg.policy.history)
    game = cfg.facts.name
    levels = 200 if game != "peg" else len(cfg.env.train_shape_list)
    train_s = evals = 0.0
    for arm in cfg.arm_specs:
        frames = levels * cfg.episodes_per_level * FRAMES_PER_DEMO[(game, arm.expert)]
        steps = epochs_to_steps(cfg.epochs, int(frames), cfg.batch_size) if cfg.epochs else cfg.steps
        train_s += len(cfg.seeds) * steps / steps_per_s
        # Worst case for evaluation: every episode runs to the timeout on both suites.
        timeout = {"maze": 500, "heist": 1000, "peg": 150}[game]
        evals += len(cfg.seeds) * cfg.eval_points * 2 * cfg.eval_episodes * timeout / eval_fps
    fit = max(1, int(gpu_gb // mem_gb)) if mem_gb == mem_gb and mem_gb > 0 else 1
    return {"preset": preset, "runs": len(cfg.arm_specs) * len(cfg.seeds), "train_h": train_s / 3600,
            "eval_h_worst": evals / 3600, "runs_per_gpu": fit,
            "wall_h_shared": (train_s + evals) / 3600 / fit}


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default="cuda")
    p.add_argument("--tiny", action="store_true", help="tiny settings (the CPU test of this script)")
    p.add_argument("--steps", type=int, default=None, help="timed steps per setting (default 20; tiny 2)")
    p.add_argument("--data-dir", type=Path, default=REPO / "outputs" / "benchmarks" / "gpu_check")
    args = p.parse_args(argv)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("MUJOCO_GL", "egl")
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        raise SystemExit("error: --device=cuda but no CUDA device is visible; use --device=cpu --tiny for the check")
    steps = args.steps or (2 if args.tiny else 20)
    gpu_gb = torch.cuda.get_device_properties(0).total_memory / 2**30 if args.device.startswith("cuda") else float("nan")
    data = args.data_dir / ("tiny" if args.tiny else "full")
    roots = {"maze-paper": record(data / "maze", "maze", args.tiny), "peg-k2": record(data / "peg", "peg", args.tiny)}
    rows, rates = [], {}
    for name, s in settings(args.tiny).items():
        for bf16 in (False, True):
            r = train_rate(roots[name], s, args.device, bf16, steps, warmup=1 if args.tiny else 3)
            rates[(name, bf16)] = r
            rows.append({"setting": name, "precision": "bf16 autocast" if bf16 else "fp32",
                         "samples_per_s": round(r["samples_per_s"], 1), "frames_per_s": round(r["frames_per_s"], 0),
                         "gpu_mem_gb": round(r["gpu_mem_gb"], 2)})
    fps = eval_rate(rates[("maze-paper", False)]["checkpoint"], args.device, 4 if args.tiny else 100)
    print(f"\ndevice: {torch.cuda.get_device_name(0) if args.device.startswith('cuda') else 'cpu'}; "
          f"maze evaluation: {fps:.0f} policy frames/s\n")
    print("| setting | precision | samples/s | frames/s | peak GPU memory (GB) |\n|---|---|---|---|---|")
    for row in rows:
        print(f"| {row['setting']} | {row['precision']} | {row['samples_per_s']} | {row['frames_per_s']:.0f} | "
              f"{row['gpu_mem_gb']} |")
    best = {name: max((rates[(name, b)] for b in (False, True)), key=lambda r: r["frames_per_s"])
            for name in ("maze-paper", "peg-k2")}
    print("\n| preset (as configured) | runs | train (h, one at a time) | eval (h, worst case) | runs per GPU | "
          "wall (h, runs sharing the GPU) |\n|---|---|---|---|---|---|")
    projections = []
    for preset, rate in (("maze-paper", best["maze-paper"]), ("heist-paper", best["maze-paper"]),
                         ("peg-k2", best["peg-k2"])):
        pr = project(preset, rate["frames_per_s"], fps, rate["gpu_mem_gb"], gpu_gb)
        projections.append(pr)
        print(f"| {preset} | {pr['runs']} | {pr['train_h']:.2f} | {pr['eval_h_worst']:.2f} | {pr['runs_per_gpu']} | "
              f"{pr['wall_h_shared']:.2f} |")
    print("\n(heist-paper is projected at maze-paper's measured frames/s: the same encoder and window.)")
    return rows + projections


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
