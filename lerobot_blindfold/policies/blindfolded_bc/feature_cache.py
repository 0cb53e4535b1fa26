"""Trunk features of training frames, computed once: a frozen image trunk gives a frame the same features at every
step, so `blindfolded_bc` keeps them by the frame's dataset `index` and only the trainable layers run per step.

An entry is served only if the frame it was computed from has the same checksum as the frame in the batch (two
float64 moments of the normalised image) and the trunk's weights are the ones it was computed with (the tensors'
in-place version counters: `load_state_dict` and any in-place edit bump them). So a different dataset under the same
indices, image augmentation, or new weights re-encode instead of serving stale features.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import torch
from torch import Tensor, nn


@functools.lru_cache(maxsize=8)
def _ramp(size: int, device: torch.device) -> Tensor:
    return torch.linspace(1.0, 2.0, size, dtype=torch.float64, device=device)


def frame_checksums(images: Tensor) -> Tensor:
    """`(N, 2)` float64: each image's sum and its position-weighted sum (a cheap fingerprint of its pixels)."""
    flat = images.reshape(images.shape[0], -1).to(torch.float64)
    return torch.stack((flat.sum(dim=1), flat @ _ramp(flat.shape[1], flat.device)), dim=1)


class FrozenFeatureCache:
    """Trunk features `(dim,)` per (camera, dataset frame index), filled on first sight; grows with the indices."""

    def __init__(self, n_cameras: int, dim: int) -> None:
        self.n_cameras, self.dim = n_cameras, dim
        self.features = torch.empty(n_cameras, 0, dim)
        self.checksums = torch.empty(n_cameras, 0, 2, dtype=torch.float64)
        self.filled = torch.zeros(n_cameras, 0, dtype=torch.bool)
        self._weights_key: tuple[int, ...] | None = None
        self.hits = 0
        self.misses = 0

    def clear(self) -> None:
        self.__init__(self.n_cameras, self.dim)  # type: ignore[misc]

    def _grow(self, size: int, device: torch.device) -> None:
        old = self.filled.shape[1]
        if size <= old and self.features.device == device:
            return
        # At least double: an episode-chunk sampler walks the indices upwards, and growing by a few frames at a
        # time would copy the whole cache every step of the first epoch.
        size = max(size, 2 * old)
        n = self.n_cameras
        features = torch.zeros(n, size, self.dim, device=device)
        checksums = torch.zeros(n, size, 2, dtype=torch.float64, device=device)
        filled = torch.zeros(n, size, dtype=torch.bool, device=device)
        features[:, :old] = self.features.to(device)
        checksums[:, :old] = self.checksums.to(device)
        filled[:, :old] = self.filled.to(device)
        self.features, self.checksums, self.filled = features, checksums, filled

    def check_weights(self, trunk: nn.Module) -> None:
        """Forget every entry if the trunk's weights are not those the entries were computed with."""
        key = tuple(t._version for t in (*trunk.parameters(), *trunk.buffers())) + tuple(
            t.data_ptr() for t in trunk.parameters()
        )
        if key != self._weights_key:
            self.clear()
            self._weights_key = key

    def encode(self, camera: int, index: Tensor, images: Tensor, trunk: Callable[[Tensor], Tensor]) -> Tensor:
        """Trunk features `(N, dim)` of `images` `(N, C, H, W)`, the frames of dataset indices `index` `(N,)`:
        cached entries whose checksum matches are reused, the rest are encoded by `trunk` and stored."""
        index = index.to(images.device, torch.long)
        self._grow(int(index.max()) + 1 if index.numel() else 0, images.device)
        sums = frame_checksums(images)
        same = torch.isclose(self.checksums[camera, index], sums, rtol=1e-9, atol=1e-6).all(dim=1)
        hit = self.filled[camera, index] & same
        out = torch.empty(index.shape[0], self.dim, device=images.device)
        if bool(hit.any()):
            out[hit] = self.features[camera, index[hit]]
        miss = ~hit
        if bool(miss.any()):
            with torch.no_grad():
                fresh = trunk(images[miss]).to(out.dtype)
            out[miss] = fresh
            self.features[camera, index[miss]] = fresh
            self.checksums[camera, index[miss]] = sums[miss]
            self.filled[camera, index[miss]] = True
        self.hits += int(hit.sum())
        self.misses += int(miss.sum())
        return out
