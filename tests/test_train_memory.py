"""`train_memory="episode"`: chunks of whole demonstrations with the GRU state carried (truncated BPTT).

Checked on hand-built datasets with known episode boundaries: a chunk that holds a whole episode is exactly one
window over it; consecutive chunks with the state carried are exactly one unroll over the episode, and the state
starts from zero at each new episode; the sampler's lanes, passes and resume; lerobot-train's sampler swap.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata, compute_sampler_state
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.policies.factory import make_policy, make_pre_post_processors

from lerobot_blindfold.policies.blindfolded_bc import BlindfoldedBCConfig
from lerobot_blindfold.policies.blindfolded_bc.episode_sampler import EpisodeChunkSampler, steps_per_epoch
from synthetic_data import write_memory_dataset

REPO = "local/memory_task"
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def config(memory: str, history: int) -> BlindfoldedBCConfig:
    return BlindfoldedBCConfig(device="cpu", push_to_hub=False, train_memory=memory, history=history, hidden_dim=16,
                               impala_channels=[4, 8], image_embed_dim=None)


def dataset(tmp_path: Path, lengths: list[int]) -> Path:
    root = tmp_path / "ds"
    write_memory_dataset(root, n_episodes=len(lengths), episode_len=lengths, image_size=16, seed=3)
    return root


def policy_and_items(root: Path, cfg: BlindfoldedBCConfig, weights: dict | None = None):
    meta = LeRobotDatasetMetadata(REPO, root=root)
    torch.manual_seed(0)
    policy = make_policy(cfg, ds_meta=meta)
    if weights is not None:
        policy.load_state_dict(weights)
    pre, _ = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    ds = LeRobotDataset(REPO, root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta))

    def batch(indices: list[int]) -> dict:
        items = [ds[int(i)] for i in indices]
        return pre(torch.utils.data.default_collate(items))

    bounds = list(zip(meta.episodes["dataset_from_index"], meta.episodes["dataset_to_index"], strict=True))
    return policy, batch, bounds


def loss_and_grads(policy, batch: dict) -> tuple[torch.Tensor, list[torch.Tensor]]:
    policy.train()
    policy.zero_grad()
    loss, _ = policy.forward(batch)
    loss.backward()
    return loss.detach(), [p.grad.clone() for p in policy.parameters() if p.grad is not None]


def test_a_chunk_holding_the_whole_episode_is_one_window_over_it(tmp_path: Path) -> None:
    root = dataset(tmp_path, [3, 5, 4, 6])
    chunked, chunk_batch, bounds = policy_and_items(root, config("episode", 6))
    windowed, window_batch, _ = policy_and_items(root, config("window", 6), chunked.state_dict())
    starts, ends = [int(a) for a, _ in bounds], [int(b) - 1 for _, b in bounds]
    loss_c, grads_c = loss_and_grads(chunked, chunk_batch(starts))  # chunks read forward from the first frame
    loss_w, grads_w = loss_and_grads(windowed, window_batch(ends))  # windows end at the last frame
    assert torch.allclose(loss_c, loss_w, atol=1e-6), (loss_c, loss_w)
    assert len(grads_c) == len(grads_w) > 0
    for gc, gw in zip(grads_c, grads_w, strict=True):
        assert torch.allclose(gc, gw, atol=1e-6, rtol=1e-5)


def _nll_sums(policy, batch: dict) -> tuple[float, int]:
    loss, info = policy.forward(batch)
    n = int(round(info["valid_frac"] * batch["action"].numel()))
    return float(loss) * n, n


def test_state_is_carried_between_chunks_and_reset_between_episodes(tmp_path: Path) -> None:
    lengths = [10, 7, 12]
    root = dataset(tmp_path, lengths)
    chunked, chunk_batch, bounds = policy_and_items(root, config("episode", 4))
    whole, whole_batch, _ = policy_and_items(root, config("window", 12), chunked.state_dict())
    chunked.train(), whole.train()
    sampler = EpisodeChunkSampler([a for a, _ in bounds], [b for _, b in bounds], chunk=4, lanes=1, shuffle=False)
    per_episode = dict.fromkeys(range(3), 0.0)
    with torch.no_grad():
        for row in sampler.rows(0, steps_per_epoch(lengths, 4, 1)):  # 3 + 2 + 3 chunks, episodes in order
            episode = next(e for e, (a, b) in enumerate(bounds) if a <= row[0] < b)
            per_episode[episode] += _nll_sums(chunked, chunk_batch(list(row)))[0]
        for e, (_, b) in enumerate(bounds):
            total, n = _nll_sums(whole, whole_batch([int(b) - 1]))
            assert n == lengths[e]
            assert per_episode[e] == pytest.approx(total, rel=1e-5), e
        # Without the carried state the later chunks of an episode see less context, and the sums differ.
        forgetful = 0.0
        for row in sampler.rows(0, 3):
            chunked._lanes = None
            forgetful += _nll_sums(chunked, chunk_batch(list(row)))[0]
        assert abs(forgetful - per_episode[0]) > 1e-3


def test_lanes_walk_whole_episodes_and_every_chunk_is_seen_once_per_pass() -> None:
    lengths = np.array([5, 17, 3, 9, 30, 1, 12, 8, 22, 4])
    ends = np.cumsum(lengths)
    starts = ends - lengths
    chunk, lanes = 4, 3
    sampler = EpisodeChunkSampler(starts, ends, chunk=chunk, lanes=lanes, seed=7)
    per_pass = steps_per_epoch(lengths, chunk, lanes)
    assert len(sampler) == per_pass * lanes
    rows = np.stack(list(sampler.rows(0, 5 * per_pass)))
    for lane in range(lanes):
        seq = rows[:, lane]
        for prev, cur in zip(seq[:-1], seq[1:], strict=True):
            episode = int(np.searchsorted(ends, prev, side="right"))
            if cur != prev + chunk:  # the lane moved on: only after the last chunk, to a new episode's start
                assert prev + chunk >= ends[episode] and cur in starts
    # 5 passes: each chunk start appears 5 times, give or take the lanes still in an episode at the end
    counts = {int(s): 0 for a, b in zip(starts, ends, strict=True) for s in range(a, b, chunk)}
    for i in rows.ravel():
        counts[int(i)] += 1
    assert set(counts.values()) <= {4, 5, 6}
    assert sum(counts.values()) == 5 * per_pass * lanes


def test_resume_continues_the_exact_stream() -> None:
    lengths = [5, 17, 3, 9, 30, 1, 12, 8]
    ends = np.cumsum(lengths)
    lanes = 2

    def make() -> EpisodeChunkSampler:
        return EpisodeChunkSampler(ends - np.array(lengths), ends, chunk=4, lanes=lanes, seed=1)

    whole, flat = make(), []
    for _ in range(3):  # lerobot-train's cycle(dataloader): __iter__ once per epoch
        flat += list(whole)
    for step in (0, 5, make().steps_per_epoch, make().steps_per_epoch + 3):
        resumed = make()
        resumed.load_state_dict(compute_sampler_state(step, len(resumed), lanes, 1))
        tail = list(resumed) + list(resumed)
        assert tail == flat[step * lanes : step * lanes + len(tail)]


def test_lerobot_train_gets_the_chunk_sampler_only_for_episode_memory() -> None:
    import lerobot.datasets as datasets_pkg

    import lerobot_policy_blindfolded_bc  # noqa: F401  (registers the plugin and applies the patches)

    def train(cfg: object, accelerator: object) -> object:  # stands in for lerobot_train.train's frame
        return datasets_pkg.EpisodeAwareSampler([0, 10], [10, 25], shuffle=True, seed=0)

    accelerator = SimpleNamespace(num_processes=2)
    chunks = train(SimpleNamespace(batch_size=3, policy=config("episode", 5)), accelerator)
    assert isinstance(chunks, EpisodeChunkSampler) and chunks.lanes == 6 and chunks.chunk == 5
    windows = train(SimpleNamespace(batch_size=3, policy=config("window", 5)), accelerator)
    assert type(windows).__name__ == "EpisodeAwareSampler" and len(windows) == 25
    if "lerobot.scripts.lerobot_train" in sys.modules:
        assert sys.modules["lerobot.scripts.lerobot_train"].EpisodeAwareSampler is datasets_pkg.EpisodeAwareSampler


@pytest.mark.parametrize("memory", ["window", "episode"])
def test_epochs_train_each_arm_the_passes_it_says(tmp_path: Path, memory: str) -> None:
    from lerobot_blindfold.experiments.run import epochs_to_steps, samples_per_epoch

    short, long = dataset(tmp_path / "a", [3, 5, 4]), dataset(tmp_path / "b", [13, 9, 20, 6])
    cfg = config(memory, 4)
    for root, lengths in ((short, [3, 5, 4]), (long, [13, 9, 20, 6])):
        steps = epochs_to_steps(3, samples_per_epoch(root, cfg), 2)
        if memory == "window":
            assert steps == math.ceil(3 * sum(lengths) / 2)
        else:  # 3 passes of the chunk sampler: every chunk start seen 3 times (+-1 at the stream's ends)
            ends = np.cumsum(lengths)
            sampler = EpisodeChunkSampler(ends - np.array(lengths), ends, chunk=4, lanes=2, seed=0)
            seen = np.concatenate(list(sampler.rows(0, steps)))
            chunk_starts = [s for a, b in zip(ends - np.array(lengths), ends, strict=True) for s in range(a, b, 4)]
            assert steps == math.ceil(3 * len(chunk_starts) / 2)
            counts = np.array([(seen == s).sum() for s in chunk_starts])
            assert counts.min() >= 2 and counts.max() <= 4 and abs(counts.mean() - 3) <= 2 / len(chunk_starts) + 1e-9
