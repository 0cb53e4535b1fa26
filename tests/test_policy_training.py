"""`blindfolded_bc` learns from recorded LeRobotDatasets: overfits a memory task, both heads, ResNet-10 cameras."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.policies.factory import make_policy, make_pre_post_processors
from safetensors.torch import save_file

from lerobot_blindfold.policies.blindfolded_bc import BlindfoldedBCConfig
from lerobot_blindfold.policies.blindfolded_bc.encoders import make_resnet10
from synthetic_data import continuous_code, write_memory_dataset

REPO = "local/memory_task"


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def load(root: Path, cfg: BlindfoldedBCConfig):
    """Policy + processors built as lerobot-train builds them, and one preprocessed batch of every window."""
    meta = LeRobotDatasetMetadata(REPO, root=root)
    policy = make_policy(cfg, ds_meta=meta)
    pre, post = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    ds = LeRobotDataset(REPO, root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta))
    batch = pre(next(iter(torch.utils.data.DataLoader(ds, batch_size=len(ds)))))
    return policy, pre, post, batch


def fit(policy, batch, *, lr: float, max_steps: int, stop) -> dict[str, float]:
    opt = torch.optim.Adam(policy.get_optim_params(), lr=lr)
    policy.train()
    info: dict[str, float] = {}
    for _ in range(max_steps):
        loss, info = policy.forward(batch)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
        opt.step()
        if stop(info):
            break
    return info


def rollout(policy, pre, post, root: Path, episode: int) -> torch.Tensor:
    """Replay one recorded episode's frames through preprocessor -> select_action -> postprocessor."""
    ds = LeRobotDataset(REPO, root=root, episodes=[episode])
    policy.eval()
    policy.reset()
    actions = []
    with torch.inference_mode():
        for i in range(len(ds)):
            frame = ds[i]
            obs = {k: frame[k] for k in policy.config.input_features} | {"task": frame["task"]}
            actions.append(post(policy.select_action(pre(obs))))
    return torch.cat(actions)


def test_synthetic_task_needs_memory(tmp_path: Path) -> None:
    cues = write_memory_dataset(tmp_path / "ds", n_episodes=2, episode_len=8, image_size=16)
    ds = LeRobotDataset(REPO, root=tmp_path / "ds")
    pairs = {(c, int(ds[e * 8 + t]["action"])) for e, ep in enumerate(cues) for t, c in enumerate(ep)}
    current_cues = {c for c, _ in pairs}
    # Some cue is followed by different actions: no function of the current frame alone fits the data.
    assert any(len({a for c2, a in pairs if c2 == c}) > 1 for c in current_cues)


def test_overfits_recorded_memory_task_to_near_zero_loss(tmp_path: Path) -> None:
    torch.manual_seed(0)
    root = tmp_path / "ds"
    cues = write_memory_dataset(root, n_episodes=2, episode_len=8, image_size=16, n_cues=4)
    cfg = BlindfoldedBCConfig(device="cpu", hidden_dim=32, history=8, impala_channels=[8, 16],
                              discrete_action_selection="argmax")
    policy, pre, post, batch = load(root, cfg)
    assert cfg.action_head == "categorical" and cfg.resolved_image_encoder() == "impala"
    assert batch["observation.image"].shape == (16, 8, 3, 16, 16) and batch["action_is_pad"].any()
    first, _ = policy.forward(batch)
    info = fit(policy, batch, lr=3e-3, max_steps=800, stop=lambda i: i["nll"] < 0.02)
    assert first.item() > 1.0
    assert info["nll"] < 0.05 and info["accuracy"] == 1.0, info
    for memory in ("episode", "window"):
        policy.config.rollout_memory = memory
        for ep, ep_cues in enumerate(cues):
            expected = torch.tensor([0, *ep_cues[:-1]])[:, None]
            assert torch.equal(rollout(policy, pre, post, root, ep), expected), (memory, ep)


def test_gaussian_head_trains_on_continuous_actions(tmp_path: Path) -> None:
    torch.manual_seed(0)
    root = tmp_path / "ds"
    cues = write_memory_dataset(root, n_episodes=2, episode_len=6, image_size=16, state_dim=4,
                                continuous_action_dim=6)
    cfg = BlindfoldedBCConfig(device="cpu", hidden_dim=32, history=6, impala_channels=[8, 16], state_embed_dim=8)
    policy, pre, post, batch = load(root, cfg)
    assert cfg.action_head == "gaussian"
    first, first_info = policy.forward(batch)
    info = fit(policy, batch, lr=3e-3, max_steps=500, stop=lambda i: i["action_mse"] < 2e-4)
    assert info["action_mse"] < 1e-3 and info["nll"] < first.item() - 5.0, (first_info, info)
    actions = rollout(policy, pre, post, root, 1)
    expected = torch.tensor(np.stack([continuous_code(c, 6) for c in [0, *cues[1][:-1]]]))
    torch.testing.assert_close(actions, expected, atol=0.1, rtol=0.0)


def test_resnet10_cameras_with_frozen_pretrained_trunk(tmp_path: Path) -> None:
    torch.manual_seed(0)
    weights = make_resnet10().state_dict()
    save_file({f"model.{k}": v.contiguous() for k, v in weights.items()}, str(tmp_path / "r10.safetensors"))
    root = tmp_path / "ds"
    write_memory_dataset(root, n_episodes=1, episode_len=4, image_size=32, state_dim=3, continuous_action_dim=6,
                         camera_keys=("observation.images.wrist_1", "observation.images.wrist_2"))
    cfg = BlindfoldedBCConfig(device="cpu", hidden_dim=16, history=2, image_embed_dim=8, state_embed_dim=8,
                              image_encoder="resnet10", resnet_pretrained_path=str(tmp_path / "r10.safetensors"),
                              freeze_image_encoder=True)
    policy, pre, post, batch = load(root, cfg)
    assert cfg.resolved_image_encoder() == "resnet10"
    trunk = policy.model.image_encoder.backbone
    for key, value in trunk.state_dict().items():
        assert torch.equal(value, weights[key]), key
    trainable = {id(p) for p in policy.get_optim_params()}
    assert not any(id(p) in trainable for p in trunk.parameters())
    proj_before = policy.model.image_encoder.proj.weight.detach().clone()
    fit(policy, batch, lr=1e-2, max_steps=2, stop=lambda i: False)
    for key, value in trunk.state_dict().items():  # weights and BatchNorm running stats
        assert torch.equal(value, weights[key]), key
    assert not torch.equal(policy.model.image_encoder.proj.weight, proj_before)
    assert rollout(policy, pre, post, root, 0).shape == (4, 6)


def test_resnet_weights_errors(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="never downloaded"):
        from lerobot_blindfold.policies.blindfolded_bc.encoders import ResNet10Encoder

        ResNet10Encoder(8, str(tmp_path / "missing.safetensors"))
    save_file({"conv1.weight": torch.zeros(1)}, str(tmp_path / "bad.safetensors"))
    with pytest.raises(ValueError, match="not a torchvision-layout ResNet-10 state dict"):
        ResNet10Encoder(8, str(tmp_path / "bad.safetensors"))
