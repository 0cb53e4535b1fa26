"""Training throughput of `blindfolded_bc` vs LeRobot's ACT: samples/s and the share of each step spent on data.

Runs lerobot-train's own loop pieces (``make_dataset`` with delta timestamps, ``EpisodeAwareSampler``, the
DataLoader with lerobot-train's worker options, the policy preprocessor, forward / backward / grad clip / Adam)
on a maze dataset recorded by the project's recorder (PNG 64x64 frames; recorded once into ``--data-dir``).
A step's data time is what lerobot-train logs as ``data_s`` (``next(dataloader)`` + uint8 -> float + the
preprocessor); the rest is ``updt_s``. The share is data / (data + update); samples/s = batch / step time.

    .venv/bin/python benchmarks/train_speed.py                     # both policies, 2 cores, workers 0 and 2
    .venv/bin/python benchmarks/train_speed.py --policies bc --workers 2 --steps 6

Also printed: the policy's multiply-adds (MACs) per frame forward and per training step forward + backward,
counted by torch's own FLOP counter (``torch.utils.flop_counter``, 2 FLOPs per MAC) on one real batch; the MACs
per second the timed steps achieved; and this machine's peak, a large fp32 matmul timed in the same run on one
core and on all the run's cores, so the distance from the hardware's limit is a printed ratio, not a guess.

`blindfolded_bc`: batch 64 windows x history 32 (2048 frames per step), IMPALA 16/32/32, GRU `--hidden`
(default 1024, the paper's maze size). ACT at a comparable size: ResNet-18 backbone (its smallest), one encoder
/ decoder / VAE layer of width 256, chunk 32 (as many action targets per sample as the BC window), batch 64.
ACT regresses continuous actions, so its batches get the action index as a float (B, 32, 1) tensor, and ACT
0.6.1 reads `observation.state` (only for its device) even without a state feature, so it gets a dummy one
(both counted in data time); everything else is the same dataset and loader.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

REPO = Path(__file__).resolve().parents[1]


def record_dataset(root: Path, levels: str, per_level: int) -> None:
    """Blindfolded-expert maze demonstrations, written by the project's recorder (what training uses)."""
    from lerobot_blindfold.blindfolds.config import LocalViewConfig
    from lerobot_blindfold.envs.procgen_configs import BlindfoldMazeEnv
    from lerobot_blindfold.experts.config import BlindfoldedExpertConfig
    from lerobot_blindfold.record.recorder import RecordConfig, RecordDatasetConfig, Recorder

    cfg = RecordConfig(
        env=BlindfoldMazeEnv(train_levels=levels), expert=BlindfoldedExpertConfig(), blindfold=LocalViewConfig(),
        dataset=RecordDatasetConfig(repo_id="local/bench_maze", root=str(root), episodes_per_level=per_level),
        keep_failed=False, progress=False,
    )
    Recorder(cfg).run()


def policy_config(name: str, hidden: int, history: int, impala: list[int] | None = None,
                  channels_last: bool = True, bc_extra: dict[str, Any] | None = None) -> Any:
    if name == "bc":
        from lerobot_blindfold.policies.blindfolded_bc import BlindfoldedBCConfig

        extra = {"channels_last": channels_last} if hasattr(BlindfoldedBCConfig, "channels_last") else {}
        return BlindfoldedBCConfig(device="cpu", push_to_hub=False, hidden_dim=hidden, history=history,
                                   impala_channels=impala or [16, 32, 32], **extra, **(bc_extra or {}))
    from lerobot.policies.act.configuration_act import ACTConfig

    return ACTConfig(
        device="cpu", push_to_hub=False, chunk_size=history, n_action_steps=history, dim_model=256, n_heads=8,
        dim_feedforward=1024, n_encoder_layers=1, n_decoder_layers=1, n_vae_encoder_layers=1,
        pretrained_backbone_weights=None,
    )


def matmul_peak_gmacs(threads: int, n: int = 2048, reps: int = 20) -> float:
    """GMAC/s of an n x n fp32 matmul on `threads` threads (best of `reps`): what these cores can do at best."""
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b  # warm-up: BLAS's first call allocates
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t0)
    torch.set_num_threads(before)
    return n**3 / best / 1e9


def count_macs(policy: Any, batch: dict[str, Any]) -> tuple[float, float]:
    """(forward MACs, forward + backward MACs) of one training step on `batch`, by torch's FLOP counter."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as forward:
        loss, _ = policy.forward(batch)
    with FlopCounterMode(display=False) as backward:
        loss.backward()
    policy.zero_grad(set_to_none=True)
    fwd = forward.get_total_flops() / 2
    return fwd, fwd + backward.get_total_flops() / 2


def measure(name: str, root: Path, args: argparse.Namespace, workers: int, layout: str = "nhwc",
            table: str = "on", precision: str = "fp32") -> dict[str, Any]:
    from lerobot.configs.default import DatasetConfig
    from lerobot.configs.train import TrainPipelineConfig
    from lerobot.datasets.factory import make_dataset
    from lerobot.datasets.sampler import EpisodeAwareSampler
    from lerobot.optim.factory import make_optimizer_and_scheduler
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.scripts.lerobot_train import _dataloader_worker_kwargs
    from lerobot.utils.utils import cycle

    try:
        from lerobot_blindfold import lerobot_patches

        lerobot_patches.apply()  # as the plugins do in lerobot-train; "off" keeps LeRobot's own frame reads
    except ImportError:  # an older checkout (--reference-python): LeRobot's path
        pass
    os.environ["LEROBOT_BLINDFOLD_FRAME_TABLE_MB"] = "1024" if table == "on" else "0"
    torch.manual_seed(0)
    cfg = TrainPipelineConfig(
        dataset=DatasetConfig(repo_id="local/bench_maze", root=str(root)),
        policy=policy_config(name, args.hidden, args.history, args.impala, layout == "nhwc", args.bc_extra), batch_size=args.batch, num_workers=workers,
        steps=args.warmup + args.steps, output_dir=Path(tempfile.mkdtemp()) / "out",
    )
    cfg.validate()
    dataset = make_dataset(cfg)
    policy = make_policy(cfg.policy, ds_meta=dataset.meta)
    pre, _ = make_pre_post_processors(cfg.policy, dataset_stats=dataset.meta.stats)
    optimizer, _ = make_optimizer_and_scheduler(cfg, policy)
    sampler = EpisodeAwareSampler(
        dataset.meta.episodes["dataset_from_index"], dataset.meta.episodes["dataset_to_index"],
        episode_indices_to_use=dataset.episodes, shuffle=True, seed=0,
        absolute_to_relative_idx=dataset.absolute_to_relative_idx,
    )
    loader = torch.utils.data.DataLoader(
        dataset, num_workers=workers, batch_size=cfg.batch_size, sampler=sampler, drop_last=False,
        **_dataloader_worker_kwargs(cfg),
    )
    batches = cycle(loader)
    policy.train()

    def next_batch() -> dict[str, Any]:
        batch = next(batches)
        for key in dataset.meta.camera_keys:
            if key in batch and batch[key].dtype == torch.uint8:
                batch[key] = batch[key].to(torch.float32) / 255.0
        if name == "act":
            batch["action"] = batch["action"].to(torch.float32).unsqueeze(-1)
            batch["observation.state"] = torch.zeros(batch["action"].shape[0], 1)
        return pre(batch)

    fwd_macs, step_macs = count_macs(policy, next_batch())

    def autocast() -> Any:  # lerobot-train's --policy.use_amp=true: accelerate's autocast, bf16 on a CPU
        return torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16")

    data_s, update_s = [], []
    for step in range(cfg.steps):
        t0 = time.perf_counter()
        batch = next_batch()
        t1 = time.perf_counter()
        with autocast():
            loss, _ = policy.forward(batch)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.optimizer.grad_clip_norm)
        optimizer.step()
        optimizer.zero_grad()
        t2 = time.perf_counter()
        if step >= args.warmup:
            data_s.append(t1 - t0)
            update_s.append(t2 - t1)
        print(f"  {name} {layout} table={table} {precision} workers={workers} step {step}: data {t1 - t0:.3f}s update {t2 - t1:.3f}s", flush=True)
    del batches, loader  # stop the workers before the next run
    data, update = sum(data_s), sum(update_s)
    frames = args.batch * (args.history if name == "bc" else 1)
    return {
        "policy": "blindfolded_bc" if name == "bc" else "act",
        "layout": layout if name == "bc" else "-",
        "frame_table": table,
        "precision": precision,
        "workers": workers,
        "frames_per_s": round(frames * len(data_s) / (data + update), 1),
        "params_M": round(sum(p.numel() for p in policy.parameters()) / 1e6, 2),
        "frames_per_step": frames,
        "fwd_MMAC_per_frame": round(fwd_macs / frames / 1e6, 2),
        "step_GMAC": round(step_macs / 1e9, 2),
        "achieved_GMAC_s": round(step_macs * len(update_s) / update / 1e9, 2),
        "samples_per_s": round(args.batch * len(data_s) / (data + update), 2),
        "step_s": round((data + update) / len(data_s), 3),
        "data_wait_share": round(data / (data + update), 4),
        "data_s_median": round(statistics.median(data_s), 4),
        "update_s_median": round(statistics.median(update_s), 4),
    }


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policies", nargs="+", default=["bc", "act"], choices=["bc", "act"])
    parser.add_argument("--workers", nargs="+", type=int, default=[0, 2], help="DataLoader workers to try")
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--history", type=int, default=32, help="BC window length and ACT chunk size")
    parser.add_argument("--hidden", type=int, default=1024, help="blindfolded_bc hidden_dim")
    parser.add_argument("--impala", type=lambda v: [int(c) for c in v.split(",")], default=None,
                        help="IMPALA channels, e.g. 8,16,16 (default 16,32,32)")
    parser.add_argument("--layouts", nargs="+", default=["nhwc"], choices=["nchw", "nhwc"],
                        help="blindfolded_bc image layouts to compare (nchw: channels_last=false, the old path)")
    parser.add_argument("--frame-table", nargs="+", default=["on"], choices=["on", "off"],
                        help="the frame-table patch (lerobot_patches; off: LeRobot's per-frame reads, the old path)")
    parser.add_argument("--precision", nargs="+", default=["fp32"], choices=["fp32", "bf16"],
                        help="bf16: forward under CPU autocast, as lerobot-train's --policy.use_amp=true")
    parser.add_argument("--reference-python", type=Path, default=None,
                        help="also measure another checkout (e.g. the parent commit's .venv/bin/python) in this run")
    parser.add_argument("--label", default="this checkout", help=argparse.SUPPRESS)
    parser.add_argument("--maze-quick", action="store_true",
                        help="maze-quick's settings: batch 16, history 8, hidden 128, IMPALA 8,16,16")
    parser.add_argument("--cpu-presets", action="store_true",
                        help="the 2-CPU presets' network (maze-quick, heist-cpu: presets.CPU_POLICY): batch 16, "
                             "history 8, hidden 256, IMPALA 8,16,16 on frames pooled to 32 px, LayerNorm")
    parser.add_argument("--steps", type=int, default=8, help="timed steps per run")
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--cores", type=int, default=2, help="CPU cores the run is pinned to")
    parser.add_argument("--data-dir", type=Path, default=REPO / "outputs" / "benchmarks" / "train_speed_maze")
    parser.add_argument("--levels", default="0:60", help="levels recorded for the dataset (once)")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = parser.parse_args(argv)
    args.bc_extra = None
    if args.maze_quick:
        args.batch, args.history, args.hidden, args.impala = 16, 8, 128, [8, 16, 16]
    if args.cpu_presets:
        args.batch, args.history, args.hidden, args.impala = 16, 8, 256, [8, 16, 16]
        args.bc_extra = {"image_downsample": 2, "feature_norm": True}

    cores = sorted(os.sched_getaffinity(0))[: args.cores]
    os.sched_setaffinity(0, set(cores))  # DataLoader workers inherit the same cores
    torch.set_num_threads(len(cores))
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    if not (args.data_dir / "meta" / "info.json").exists():
        print(f"recording the benchmark dataset into {args.data_dir} ...", flush=True)
        record_dataset(args.data_dir, args.levels, per_level=1)
    info = json.loads((args.data_dir / "meta" / "info.json").read_text())
    print(f"dataset: {info['total_episodes']} episodes, {info['total_frames']} frames; cores {cores}", flush=True)

    rows = []
    if args.reference_python:  # the other checkout's own code, on the same dataset and cores, first
        import subprocess

        out = Path(tempfile.mkdtemp()) / "reference.json"
        same = [a for a in (argv if argv is not None else sys.argv[1:])]
        skip = {"--reference-python", "--layouts", "--frame-table", "--json", "--precision"}
        keep, i = [], 0
        while i < len(same):
            if same[i].split("=")[0] in skip:
                i += 1
                while i < len(same) and not same[i].startswith("--"):
                    i += 1
                continue
            keep.append(same[i])
            i += 1
        subprocess.run([str(args.reference_python), __file__, *keep, "--layouts", "nchw", "--frame-table", "off",
                        "--json", str(out), "--label", "reference", "--data-dir", str(args.data_dir)], check=True)
        rows += json.loads(out.read_text())
    rows += [measure(name, args.data_dir, args, w, layout, table, precision) for name in args.policies
             for w in args.workers for table in args.frame_table for precision in args.precision
             for layout in (args.layouts if name == "bc" else ["-"])]
    # Best of many: this VM's matmul timings vary by ~40% between bursts (best of 6 read 27-43 GMAC/s on one core).
    peak_one = matmul_peak_gmacs(1)
    peak_all = peak_one if len(cores) == 1 else matmul_peak_gmacs(len(cores))
    for row in rows:
        row.setdefault("code", args.label)
        if "achieved_GMAC_s" in row:  # a reference checkout older than the counter has none
            row["of_peak"] = f"{row['achieved_GMAC_s'] / peak_all:.1%}"
    header = ("code", "policy", "layout", "frame_table", "precision", "workers", "params_M", "frames_per_step", "frames_per_s", "samples_per_s",
              "step_s", "data_wait_share", "fwd_MMAC_per_frame", "step_GMAC", "achieved_GMAC_s", "of_peak")
    print("\n| " + " | ".join(header) + " |\n|" + "---|" * len(header))
    for row in rows:
        print("| " + " | ".join(str(row.get(h, "-")) for h in header) + " |")
    print(f"\npeak (a 2048 x 2048 fp32 matmul, best of 20, this run): {peak_one:.1f} GMAC/s on 1 core, "
          f"{peak_all:.1f} GMAC/s on {len(cores)}; of_peak = achieved (forward + backward MACs of the timed steps "
          f"/ their update time) / the {len(cores)}-core peak")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return rows


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
