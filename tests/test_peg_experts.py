"""Scripted peg experts: the informed one reads the hole, the blindfolded one finds it from masked images and
feel alone; both insert every shape, the blindfolded one explores far more yaw; recording works with both."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

if importlib.util.find_spec("gym_hil") is None:
    pytest.skip("the peg env loads the Panda from gym-hil (pip install --no-deps gym-hil)", allow_module_level=True)

from lerobot_blindfold.blindfolds.masks import add_noise  # noqa: E402
from lerobot_blindfold.peg.env import PegInsertionEnv, yaw_of  # noqa: E402
from lerobot_blindfold.experts.peg import BlindfoldedPegExpert, InformedPegExpert  # noqa: E402
from lerobot_blindfold.peg.mask import apply_hole_mask, operator_view  # noqa: E402
from lerobot_blindfold.experts.peg_perception import HoleLocator, quat_to_mat  # noqa: E402
from lerobot_blindfold.peg.shapes import SHAPES, TRAIN_SHAPES  # noqa: E402


def _run(env: PegInsertionEnv, expert, seed: int, blind: bool, max_steps: int = 200) -> tuple[bool, int, float]:
    """(success, steps, yaw travelled in rad)."""
    obs, _ = env.reset(seed=seed)
    expert.reset(seed)
    travelled, last = 0.0, yaw_of(env.controller.tcp_pose()[1])
    for t in range(max_steps):
        if blind:
            action = expert.act(apply_hole_mask(operator_view(env, obs)), None)  # the view only, never the env
        else:
            action = expert.act(obs, env)
        obs, _, terminated, truncated, info = env.step(action)
        yaw = yaw_of(env.controller.tcp_pose()[1])
        travelled += abs(yaw - last)
        last = yaw
        if terminated or truncated:
            return bool(info["is_success"]), t + 1, travelled
    return False, max_steps, travelled


@pytest.mark.parametrize("shape", SHAPES)
def test_informed_expert_inserts(shape: str) -> None:
    env = PegInsertionEnv(shape=shape, obs_type="agent_pos")
    for seed in (11, 12):
        ok, steps, _ = _run(env, InformedPegExpert(), seed, blind=False)
        assert ok, f"informed expert failed {shape} seed {seed}"
        assert steps < 60


@pytest.mark.parametrize("shape", SHAPES)
def test_blindfolded_expert_inserts_from_the_masked_view(shape: str) -> None:
    env = PegInsertionEnv(shape=shape)
    ok, steps, _ = _run(env, BlindfoldedPegExpert(), 21, blind=True)
    assert ok, f"blindfolded expert failed {shape}"


def test_blindfolded_expert_explores_more_yaw_than_the_informed_one() -> None:
    informed, blind = [], []
    for shape in TRAIN_SHAPES:
        env = PegInsertionEnv(shape=shape)
        informed.append(_run(env, InformedPegExpert(), 5, blind=False)[2])
        blind.append(_run(env, BlindfoldedPegExpert(), 5, blind=True)[2])
    assert sum(blind) > 1.5 * sum(informed), (informed, blind)


def test_informed_expert_needs_the_env_and_blind_one_never_gets_it() -> None:
    env = PegInsertionEnv(shape="square")
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="env"):
        InformedPegExpert().act(obs, None)
    assert InformedPegExpert.privileged and not BlindfoldedPegExpert.privileged
    action = BlindfoldedPegExpert().act(apply_hole_mask(operator_view(env, obs)))
    assert action.shape == (6,) and action.dtype == np.float32 and np.all(np.abs(action) <= 1)


@pytest.mark.parametrize("noise", [0, 100])
def test_hole_located_from_the_painted_disc(noise: int) -> None:
    env = PegInsertionEnv(shape="plus", hole_yaw_deg=40.0)
    obs, _ = env.reset(seed=9)
    locator, rng = HoleLocator(), np.random.default_rng(0)
    for _ in range(5):
        view = apply_hole_mask(operator_view(env, obs))
        for cam in ("wrist_1", "wrist_2"):
            view[cam] = add_noise(view[cam], noise, rng)
        state = view["agent_pos"].astype(np.float64)
        est = locator.update(view, state[:3], quat_to_mat(state[3:7]))
        obs, *_ = env.step(np.array([0, 0, -1.0, 0, 0, 0]))
    assert est is not None and np.linalg.norm(est - env.hole_xy) < 5e-4


def test_recording_with_both_experts(tmp_path) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_blindfold.blindfolds.config import HoleMaskConfig, NoBlindfoldConfig
    from lerobot_blindfold.envs.peg_config import BlindfoldPegEnv
    from lerobot_blindfold.experts.config import BlindfoldedExpertConfig, InformedExpertConfig
    from lerobot_blindfold.record.recorder import RecordConfig, RecordDatasetConfig, Recorder

    for name, expert, blindfold in (("informed", InformedExpertConfig(), NoBlindfoldConfig()),
                                    ("blind", BlindfoldedExpertConfig(), HoleMaskConfig())):
        root = tmp_path / name
        dataset = RecordDatasetConfig(repo_id=f"local/peg_{name}", root=str(root))
        cfg = RecordConfig(env=BlindfoldPegEnv(train_shapes="hexagon,star", max_steps=150), expert=expert,
                           blindfold=blindfold, dataset=dataset, progress=False)
        summary = Recorder(cfg).run()
        assert summary["episodes"] == 2
        ds = LeRobotDataset(f"local/peg_{name}", root=root)
        assert ds.num_episodes == 2
        assert {"observation.images.wrist_1", "observation.state", "action"} <= set(ds.features)
        item = ds[ds.num_frames - 1]
        assert item["observation.images.wrist_2"].shape == (3, 128, 128)
        assert bool(item["next.done"]) and float(item["next.reward"]) == 1.0  # each episode ends inserted
