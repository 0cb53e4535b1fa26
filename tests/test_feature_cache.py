"""A frozen trunk's features computed once (`feature_cache.py`): the same loss and gradients as encoding on the fly,
re-encoded when the frames or the weights change, and never used at rollout."""

from __future__ import annotations

import pytest
import torch
from lerobot.configs import FeatureType, PolicyFeature

from lerobot_blindfold.policies.blindfolded_bc import BlindfoldedBCConfig, BlindfoldedBCPolicy

pytestmark = pytest.mark.usefixtures("one_torch_thread")

CAMS = ("observation.images.left", "observation.images.right")


def peg_like_config(**kw) -> BlindfoldedBCConfig:
    inputs = {k: PolicyFeature(FeatureType.VISUAL, (3, 32, 32)) for k in CAMS}
    inputs["observation.state"] = PolicyFeature(FeatureType.STATE, (4,))
    return BlindfoldedBCConfig(
        device="cpu", input_features=inputs, output_features={"action": PolicyFeature(FeatureType.ACTION, (3,))},
        image_encoder="resnet10", freeze_image_encoder=True, hidden_dim=16, image_embed_dim=8, state_embed_dim=8,
        history=4, action_head="gmm", gmm_modes=2, **kw,
    )


def window_batch(seed: int, b: int = 3, t: int = 4) -> dict[str, torch.Tensor]:
    """Windows ending at dataset frames 10, 11, 12 of one episode starting at frame 9: the first rows are padded."""
    gen = torch.Generator().manual_seed(seed)
    frames = {k: torch.randn(20, 3, 32, 32, generator=gen) for k in CAMS}
    index = torch.tensor([10, 11, 12])[:b]
    rel = index[:, None] + torch.arange(1 - t, 1)[None, :]
    pad = rel < 9
    batch = {k: v[rel.clamp(min=9)] for k, v in frames.items()}
    batch |= {f"{k}_is_pad": pad for k in CAMS}
    batch["observation.state"] = torch.randn(b, t, 4, generator=gen)
    batch["action"] = torch.randn(b, t, 3, generator=gen).clamp(-1, 1)
    batch["action_is_pad"] = pad
    batch["index"] = index
    return batch


def loss_and_grads(policy: BlindfoldedBCPolicy, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict]:
    policy.zero_grad()
    loss, _ = policy.forward(batch)
    loss.backward()
    return loss.detach(), {n: p.grad.clone() for n, p in policy.named_parameters() if p.grad is not None}


def twins() -> tuple[BlindfoldedBCPolicy, BlindfoldedBCPolicy]:
    torch.manual_seed(0)
    cached = BlindfoldedBCPolicy(peg_like_config()).train()
    live = BlindfoldedBCPolicy(peg_like_config(cache_frozen_features=False)).train()
    live.load_state_dict(cached.state_dict())
    assert cached.model.feature_cache is not None and live.model.feature_cache is None
    return cached, live


def assert_same(a: tuple, b: tuple) -> None:
    torch.testing.assert_close(a[0], b[0], rtol=1e-5, atol=1e-6)
    assert a[1].keys() == b[1].keys() and not any("backbone" in n for n in a[1])
    for name in a[1]:
        torch.testing.assert_close(a[1][name], b[1][name], rtol=1e-4, atol=1e-6, msg=name)


def test_cached_training_gives_the_loss_and_gradients_of_encoding_on_the_fly() -> None:
    cached, live = twins()
    batch = window_batch(0)
    cache = cached.model.feature_cache
    first = loss_and_grads(cached, batch)  # fills the cache
    real = int((~batch[f"{CAMS[0]}_is_pad"]).sum())
    assert (cache.misses, cache.hits) == (2 * real, 0)  # padded steps are neither encoded nor stored
    second = loss_and_grads(cached, batch)  # served from it
    assert (cache.misses, cache.hits) == (2 * real, 2 * real)
    reference = loss_and_grads(live, batch)
    assert_same(first, reference)
    assert_same(second, reference)


def test_changed_frames_or_weights_are_re_encoded_not_served_stale() -> None:
    cached, live = twins()
    cache = cached.model.feature_cache
    loss_and_grads(cached, window_batch(0))
    misses = cache.misses
    # The same dataset indices with other pixels (another dataset, or augmentation): re-encoded.
    other = window_batch(1)
    assert_same(loss_and_grads(cached, other), loss_and_grads(live, other))
    assert cache.misses == 2 * misses
    # New trunk weights (load_state_dict bumps the tensors' versions): the cache starts again.
    torch.manual_seed(5)
    new = BlindfoldedBCPolicy(peg_like_config()).state_dict()
    cached.load_state_dict(new)
    live.load_state_dict(new)
    assert_same(loss_and_grads(cached, other), loss_and_grads(live, other))
    assert cache.hits == 0 and cache.misses == misses


def test_rollout_encodes_live_frames() -> None:
    cached, live = twins()
    loss_and_grads(cached, window_batch(0))
    cached.eval(), live.eval()
    gen = torch.Generator().manual_seed(3)
    obs = {k: torch.randn(2, 3, 32, 32, generator=gen) for k in CAMS} | {"observation.state": torch.randn(2, 4)}
    misses = cached.model.feature_cache.misses
    torch.testing.assert_close(cached.select_action(obs), live.select_action(obs))
    assert cached.model.feature_cache.misses == misses
