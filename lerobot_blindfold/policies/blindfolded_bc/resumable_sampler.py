"""The resume interface this package's training samplers share with LeRobot's `EpisodeAwareSampler`
(`episode_sampler.EpisodeChunkSampler`, `window_run_sampler.WindowRunSampler`)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class ResumableSampler:
    """What LeRobot's `EpisodeAwareSampler` gives `lerobot-train` besides its order, for this package's samplers:
    the non-empty episodes used (`_starts`, `_ends`), `set_epoch`, `state_dict` / `load_state_dict` with
    `{"epoch", "start_index"}` as `compute_sampler_state` computes them for a resume, and relative indices."""

    def __init__(
        self,
        dataset_from_indices: Sequence[int],
        dataset_to_indices: Sequence[int],
        *,
        seed: int = 0,
        shuffle: bool = True,
        episode_indices_to_use: Sequence[int] | None = None,
        absolute_to_relative_idx: dict[int, int] | None = None,
    ) -> None:
        starts = np.asarray(dataset_from_indices, dtype=np.int64)
        ends = np.asarray(dataset_to_indices, dtype=np.int64)
        used = np.arange(len(starts)) if episode_indices_to_use is None else np.asarray(episode_indices_to_use)
        used = used[ends[used] > starts[used]]
        if len(used) == 0:
            raise ValueError(f"{type(self).__name__}: the dataset has no non-empty episode")
        self._starts, self._ends = starts[used], ends[used]
        self.seed, self.shuffle = int(seed), shuffle
        self._absolute_to_relative = absolute_to_relative_idx
        self._epoch = 0
        self._start_index = 0

    def set_epoch(self, epoch: int) -> None:
        self._epoch = epoch

    def state_dict(self) -> dict:
        return {"epoch": self._epoch, "start_index": self._start_index}

    def load_state_dict(self, state: dict) -> None:
        self._epoch, self._start_index = int(state["epoch"]), int(state["start_index"])

    def _advance(self) -> tuple[int, int]:
        """(epoch, start position) of the epoch `__iter__` yields now; the next one starts at its beginning."""
        epoch, start = self._epoch, self._start_index
        self._epoch += 1
        self._start_index = 0
        return epoch, start

    def _relative(self, index: int) -> int:
        return self._absolute_to_relative[index] if self._absolute_to_relative is not None else index
