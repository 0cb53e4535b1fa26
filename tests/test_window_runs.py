"""`window_run=K`: batches of K windows ending at consecutive frames, each frame encoded once for all of them.

The sampler covers every frame once per epoch in runs of K, in an order that is a pure function of (seed, epoch)
and resumes from a position; the shared encoding gives the loss and gradients of encoding every window alone.
"""

from __future__ import annotations

import pytest
import torch
from lerobot.configs import FeatureType, PolicyFeature

from lerobot_blindfold.policies.blindfolded_bc import BlindfoldedBCConfig, BlindfoldedBCPolicy
from lerobot_blindfold.policies.blindfolded_bc.episode_sampler import EpisodeChunkSampler, make_sampler
from lerobot_blindfold.policies.blindfolded_bc.window_run_sampler import WindowRunSampler

STARTS, ENDS = [0, 5, 7, 20], [5, 7, 20, 23]  # four episodes, 23 frames


def config(**kw) -> BlindfoldedBCConfig:
    return BlindfoldedBCConfig(
        device="cpu", input_features={"observation.image": PolicyFeature(FeatureType.VISUAL, (3, 16, 16))},
        output_features={"action": PolicyFeature(FeatureType.ACTION, (1,))}, hidden_dim=16,
        impala_channels=[4, 8], history=4, action_head="categorical", **kw)


def test_every_frame_once_per_epoch_in_runs_in_a_seeded_order_that_resumes() -> None:
    s = WindowRunSampler(STARTS, ENDS, run=4, seed=3)
    first, second = list(s), list(s)  # each iteration is the next epoch
    assert sorted(first) == sorted(second) == list(range(23)) and first != second and len(s) == 23
    i = 0  # the epoch is the runs of the cut 0-3, 4-7, ..., 20-22, each whole, in some order
    while i < 23:
        run = list(range(first[i], min(first[i] + 4, 23)))
        assert first[i] % 4 == 0 and first[i:i + len(run)] == run, first
        i += len(run)
    again = WindowRunSampler(STARTS, ENDS, run=4, seed=3)
    assert list(again) == first  # a pure function of (seed, epoch)
    again.load_state_dict({"epoch": 1, "start_index": 9})  # lerobot-train's resume: epoch and position
    assert list(again) == second[9:]
    assert list(WindowRunSampler(STARTS, ENDS, run=4, seed=4)) != first
    assert list(WindowRunSampler(STARTS, ENDS, run=4, shuffle=False)) == list(range(23))
    with pytest.raises(ValueError, match="run=0 must be a positive integer"):
        WindowRunSampler(STARTS, ENDS, run=0)


def test_lerobot_train_gets_the_sampler_the_config_names() -> None:
    assert make_sampler(config(), 16, STARTS, ENDS) is None  # LeRobot's own independent windows
    assert isinstance(make_sampler(config(window_run=4), 16, STARTS, ENDS, seed=1), WindowRunSampler)
    assert isinstance(make_sampler(config(train_memory="episode"), 16, STARTS, ENDS), EpisodeChunkSampler)
    with pytest.raises(ValueError, match="window_run=4 needs train_memory='window'"):
        config(window_run=4, train_memory="episode")
    with pytest.raises(ValueError, match="window_run=0 must be a positive integer"):
        config(window_run=0)


def window_batch(frames: torch.Tensor, ends: list[int], t: int) -> dict[str, torch.Tensor]:
    """LeRobot's window items ending at `ends`: steps before the episode's start padded (the first frame)."""
    ep_start = {i: max(s for s in STARTS if s <= i) for i in range(len(frames))}
    idx = torch.tensor([[e + d for d in range(1 - t, 1)] for e in ends])
    pad = torch.tensor([[e + d < ep_start[e] for d in range(1 - t, 1)] for e in ends])
    clamped = torch.where(pad, torch.tensor([[ep_start[e]] for e in ends]), idx)
    return {"observation.image": frames[clamped], "observation.image_is_pad": pad,
            "action": (clamped * 7 % 15).long(), "action_is_pad": pad, "index": torch.tensor(ends)}


def test_shared_encoding_gives_the_loss_and_gradients_of_encoding_each_window() -> None:
    torch.manual_seed(0)
    frames = torch.rand(23, 3, 16, 16)
    batch = window_batch(frames, [5, 6, 7, 8, 9, 10, 21, 22], 4)  # overlapping windows, two crossing a start
    alone, shared = BlindfoldedBCPolicy(config()), BlindfoldedBCPolicy(config(window_run=4))
    shared.load_state_dict(alone.state_dict())
    calls: list[int] = []
    shared.model.image_encoder.register_forward_hook(lambda m, i, o: calls.append(i[0].shape[0]))
    losses = []
    for policy in (alone, shared):
        policy.train()
        loss, _ = policy.forward(dict(batch))
        loss.backward()
        losses.append(loss)
    assert calls == [9]  # the 32 steps hold 9 distinct frames of their episodes: 5-6, 7-10, 20-22
    assert losses[1].item() == pytest.approx(losses[0].item(), rel=1e-5)
    for (name, a), (_, b) in zip(alone.named_parameters(), shared.named_parameters(), strict=True):
        assert torch.allclose(a.grad, b.grad, rtol=1e-4, atol=1e-6), name
    shared.eval()  # rollout encodes what it is given, as before
    with torch.inference_mode():
        shared.reset()
        assert shared.select_action({"observation.image": frames[:2]}).shape == (2, 1)
