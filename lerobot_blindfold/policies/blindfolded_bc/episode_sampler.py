"""Training order for `train_memory="episode"`: consecutive chunks of whole demonstrations, one episode per lane.

LeRobot's sampler draws training windows independently, so a recurrent policy only ever learns from a zero state
`history` steps back. Here a batch of `B` rows is `B` *lanes*: lane `l` plays its episode chunk by chunk, one chunk
of `chunk` frames per optimiser step (the dataset's delta indices `range(0, chunk)` read it forward from its first
frame), and when the episode ends the lane takes the next one from a queue of shuffled passes over the dataset. The
policy carries each lane's GRU state from one chunk to the next (truncated BPTT) and resets it at a new episode.

The order is a pure function of `(seed, step)`: every pass over the queue is a permutation seeded by
`(seed, pass)` (as LeRobot's `EpisodeAwareSampler` seeds its epochs), so a resumed run continues the exact stream.
One "epoch" of LeRobot's loop is `steps_per_epoch(...)` steps, i.e. as many chunk slots as the dataset has chunks;
the queue itself runs on across epochs, so no episode is cut or repeated at an epoch boundary.

Under accelerate's data parallelism each process takes every N-th batch of `batch_size` rows, so the sampler lays
out `batch_size x num_processes` lanes per step and each process sees the same lanes at every one of its steps.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence

import numpy as np
import torch

from lerobot_blindfold.policies.blindfolded_bc.resumable_sampler import ResumableSampler


def chunks_per_episode(lengths: Sequence[int], chunk: int) -> np.ndarray:
    """How many `chunk`-frame pieces each episode is cut into (the last one padded at the episode's end)."""
    return -(-np.asarray(lengths, dtype=np.int64) // int(chunk))


def steps_per_epoch(lengths: Sequence[int], chunk: int, lanes: int) -> int:
    """Optimiser steps for one pass over the dataset: one slot per chunk, `lanes` chunks per step."""
    return max(1, math.ceil(int(chunks_per_episode(lengths, chunk).sum()) / int(lanes)))


class EpisodeChunkSampler(ResumableSampler):
    """Dataset indices of chunk starts, `lanes` per step, each lane walking whole episodes in order.

    Duck-types LeRobot's `EpisodeAwareSampler` where `lerobot-train` uses it: `__len__` (positions per epoch),
    `__iter__` (one epoch, advancing it) and the resume interface of `ResumableSampler`.
    """

    def __init__(
        self,
        dataset_from_indices: Sequence[int],
        dataset_to_indices: Sequence[int],
        *,
        chunk: int,
        lanes: int,
        **kwargs: object,
    ) -> None:
        if chunk < 1 or lanes < 1:
            raise ValueError(f"chunk={chunk} and lanes={lanes} must be positive integers")
        super().__init__(dataset_from_indices, dataset_to_indices, **kwargs)  # type: ignore[arg-type]
        self._chunks = chunks_per_episode(self._ends - self._starts, chunk)
        self.chunk, self.lanes = int(chunk), int(lanes)
        self.steps_per_epoch = steps_per_epoch(self._ends - self._starts, chunk, lanes)

    # -- LeRobot's sampler interface ----------------------------------------------------------------------------
    def __len__(self) -> int:
        return self.steps_per_epoch * self.lanes

    def __iter__(self) -> Iterator[int]:
        epoch, start = self._advance()
        first = epoch * self.steps_per_epoch + start // self.lanes
        last = (epoch + 1) * self.steps_per_epoch
        return (self._relative(int(i)) for row in self.rows(first, last) for i in row)

    # -- the stream ---------------------------------------------------------------------------------------------
    def _queue(self, position: int) -> int:
        """The episode (index into the used episodes) at `position` of the endless queue of passes."""
        n = len(self._starts)
        pass_, k = divmod(position, n)
        if not self.shuffle:
            return k
        seed = int(np.random.SeedSequence([self.seed, pass_]).generate_state(1, dtype=np.uint64)[0])
        if getattr(self, "_perm_pass", None) != pass_:
            self._perm = torch.randperm(n, generator=torch.Generator().manual_seed(seed)).numpy()
            self._perm_pass = pass_
        return int(self._perm[k])

    def rows(self, first: int, last: int) -> Iterator[np.ndarray]:
        """Chunk-start indices `(lanes,)` of global steps `first .. last - 1`.

        Lanes start with queue positions 0 .. lanes-1; whenever a lane's episode runs out, it takes the next queue
        position (lanes in order). The stream before `first` is replayed on integers only (no data read).
        """
        episode = np.array([self._queue(q) for q in range(self.lanes)], dtype=np.int64)
        piece = np.zeros(self.lanes, dtype=np.int64)
        next_q = self.lanes
        for step in range(last):
            if step >= first:
                yield self._starts[episode] + piece * self.chunk
            piece += 1
            for lane in np.flatnonzero(piece >= self._chunks[episode]):
                episode[lane], piece[lane] = self._queue(next_q), 0
                next_q += 1


def make_sampler(policy: object, lanes: int, dataset_from_indices: Sequence[int], dataset_to_indices: Sequence[int],
                 **kwargs: object) -> object | None:
    """lerobot-train's sampler for a `blindfolded_bc` config (``lerobot_patches.register_sampler``): the chunk
    sampler for `train_memory="episode"`, runs of consecutive windows for `window_run > 1`
    (``window_run_sampler``), None (LeRobot's own independent windows) otherwise."""
    common = dict(
        seed=int(kwargs.get("seed", 0)), shuffle=bool(kwargs.get("shuffle", True)),
        episode_indices_to_use=kwargs.get("episode_indices_to_use"),
        absolute_to_relative_idx=kwargs.get("absolute_to_relative_idx"),
    )
    if getattr(policy, "train_memory", "window") == "episode":
        return EpisodeChunkSampler(dataset_from_indices, dataset_to_indices, chunk=policy.history,  # type: ignore[attr-defined]
                                   lanes=lanes, **common)  # type: ignore[arg-type]
    if int(getattr(policy, "window_run", 1)) > 1:
        from lerobot_blindfold.policies.blindfolded_bc.window_run_sampler import WindowRunSampler

        return WindowRunSampler(dataset_from_indices, dataset_to_indices, run=policy.window_run,  # type: ignore[attr-defined]
                                **common)  # type: ignore[arg-type]
    return None
