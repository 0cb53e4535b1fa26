"""Gymnasium registration of every env id the package defines (done on ``import lerobot_blindfold``)."""

from __future__ import annotations

import gymnasium as gym

NAMESPACE = "lerobot_blindfold"

# id -> (single-env entry point, vector entry point or None, max_episode_steps)
ENV_IDS: dict[str, tuple[str, str | None, int]] = {
    f"{NAMESPACE}/Maze-v0": (
        "lerobot_blindfold.procgen.gym_env:MazeEnv",
        "lerobot_blindfold.procgen.gym_env:MazeVectorEnv",
        500,
    ),
    f"{NAMESPACE}/Heist-v0": (
        "lerobot_blindfold.procgen.gym_env:HeistEnv",
        "lerobot_blindfold.procgen.gym_env:HeistVectorEnv",
        1000,
    ),
    f"{NAMESPACE}/PegInsertion-v0": ("lerobot_blindfold.peg.env:PegInsertionEnv", None, 300),
}


def register_gym_envs() -> None:
    for env_id, (entry, vector_entry, max_steps) in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point=entry,
            vector_entry_point=vector_entry,
            max_episode_steps=max_steps,
            disable_env_checker=True,
        )
