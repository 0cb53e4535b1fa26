"""Train `blindfolded_bc` from Python through LeRobot's own training entry point, then evaluate its checkpoint on
the training levels and on unseen levels.

    .venv/bin/python examples/record_and_inspect.py      # first: records outputs/examples/maze_bf
    .venv/bin/python examples/train_and_evaluate.py [--steps 200] [--dataset outputs/examples/maze_bf]

`lerobot.scripts.lerobot_train.train` is what `lerobot-train` runs; here it gets a `TrainPipelineConfig` built in
Python instead of flags. The evaluation plays LeRobot's rollout on the `blindfold_maze` env's two suites (the
code path `lerobot-eval --env.type=blindfold_maze` takes) and prints each suite's mean return (10 = solved).
A few hundred steps teach an action prior, not a maze: see docs/measurements.md for what competence costs.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from lerobot.configs.default import DatasetConfig, WandBConfig
from lerobot.configs.train import TrainPipelineConfig
from lerobot.scripts.lerobot_train import train
from lerobot.utils.import_utils import register_third_party_plugins

from lerobot_blindfold.envs.configs import BlindfoldMazeEnv
from lerobot_blindfold.experiments.evaluate import evaluate_checkpoint
from lerobot_blindfold.policies.blindfolded_bc.configuration_blindfolded_bc import BlindfoldedBCConfig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", default="outputs/examples/maze_bf")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--episodes", type=int, default=20, help="evaluation episodes per suite")
    ap.add_argument("--out", default="outputs/examples/train_and_evaluate")
    args = ap.parse_args()
    if os.environ.get("LEROBOT_BLINDFOLD_EXAMPLES_FAST"):
        args.steps, args.episodes = 4, 2
    out = Path(args.out)
    if out.exists():
        raise SystemExit(f"error: {out} exists (LeRobot never overwrites a run); remove it or pass --out")
    register_third_party_plugins()  # what lerobot-train's main() does: our env and policy plugins

    cfg = TrainPipelineConfig(
        dataset=DatasetConfig(repo_id="local/maze_bf", root=args.dataset),
        policy=BlindfoldedBCConfig(history=8, hidden_dim=64, impala_channels=[8, 16, 16], optimizer_lr=1e-3,
                                   device="cpu", push_to_hub=False),
        output_dir=out, steps=args.steps, batch_size=8, save_freq=args.steps, log_freq=max(1, args.steps // 4),
        num_workers=0, seed=0, env_eval_freq=0, wandb=WandBConfig(enable=False),
    )
    train(cfg)
    checkpoint = out / "checkpoints" / "last" / "pretrained_model"

    levels = json.loads((Path(args.dataset) / "meta" / "blindfold.json").read_text())["env"]["levels"]
    env = BlindfoldMazeEnv(train_levels=levels, unseen_levels="1000:max")  # the dataset's levels, and unseen ones
    suites = evaluate_checkpoint(checkpoint, env, n_episodes=args.episodes, batch_size=args.episodes, seed=1000)
    for suite, result in suites.items():
        print(f"{suite}: mean return {result['score']:.2f} over {result['n_episodes']} episodes "
              f"(success {result['success']:.0%})")


if __name__ == "__main__":
    main()
