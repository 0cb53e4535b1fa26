"""Training order for `window_run=K > 1`: each batch holds runs of K windows ending at consecutive frames.

A training window of T steps ends at each frame once per epoch (as LeRobot's `EpisodeAwareSampler` draws them), so
every frame sits in T windows and is encoded T times an epoch. When a batch holds K windows ending at consecutive
frames, they share all but K - 1 + T of their K x T frames, and the policy encodes each frame of the batch once
(`modeling_blindfolded_bc`): the same windows and loss terms, a fraction of the encoder's work (K = 8, T = 8:
15 frames per run instead of 64). The price is batches of fewer, correlated places in the data.

The frames are cut once, in dataset order, into runs of K consecutive positions (a run may cross into the next
episode; its windows there are padded as LeRobot pads them); each epoch yields the runs in a permutation seeded by
`(seed, epoch)`, so the order is a pure function of both and a resume continues it from its position, with
LeRobot's `compute_sampler_state` (positions per epoch: the frames, as LeRobot's).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np
import torch

from lerobot_blindfold.policies.blindfolded_bc.resumable_sampler import ResumableSampler


class WindowRunSampler(ResumableSampler):
    """Dataset indices, one per frame and epoch, in runs of `run` consecutive frames shuffled as runs.

    Duck-types LeRobot's `EpisodeAwareSampler` where `lerobot-train` uses it: `__len__`, `__iter__` (one epoch,
    advancing it) and the resume interface of `ResumableSampler`.
    """

    def __init__(self, dataset_from_indices: Sequence[int], dataset_to_indices: Sequence[int], *, run: int,
                 **kwargs: object) -> None:
        if run < 1:
            raise ValueError(f"run={run} must be a positive integer")
        super().__init__(dataset_from_indices, dataset_to_indices, **kwargs)  # type: ignore[arg-type]
        self._frames = np.concatenate([np.arange(a, b) for a, b in zip(self._starts, self._ends, strict=True)])
        self._runs = -(-len(self._frames) // int(run))
        self.run = int(run)

    def __len__(self) -> int:
        return len(self._frames)

    def order(self, epoch: int) -> np.ndarray:
        """Every frame's dataset index once, in epoch `epoch`'s order."""
        runs = np.arange(self._runs)
        if self.shuffle:
            seed = int(np.random.SeedSequence([self.seed, epoch]).generate_state(1, dtype=np.uint64)[0])
            runs = torch.randperm(self._runs, generator=torch.Generator().manual_seed(seed)).numpy()
        positions = (runs[:, None] * self.run + np.arange(self.run)[None, :]).reshape(-1)
        return self._frames[positions[positions < len(self._frames)]]

    def __iter__(self) -> Iterator[int]:
        epoch, start = self._advance()
        return (self._relative(int(i)) for i in self.order(epoch)[start:])
