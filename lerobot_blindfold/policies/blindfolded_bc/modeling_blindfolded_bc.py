"""The `blindfolded_bc` policy: per-step encoder -> single GRU -> action head (`heads.py`: categorical, Gaussian, GMM).

Training (`forward`) unrolls the GRU over LeRobot's delta-index windows `(B, T, ...)`, skipping padded steps
(`<key>_is_pad`) both in the recurrence and in the loss: from a zero state (`train_memory="window"`), or, for
`train_memory="episode"`, from the state the same lane reached at the end of the previous chunk of its episode
(recognised by the batch's `episode_index` and `index`), detached: truncated BPTT. Rollout (`select_action`) gets one step
`(B, ...)` at a time and either carries the GRU state through the episode or re-runs the last `history` steps,
per `config.rollout_memory`; `reset()` clears it. A frozen image trunk's features of training frames are computed
once (`feature_cache.py`).
"""

from __future__ import annotations

from collections import deque
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F  # noqa: N812
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION
from torch import Tensor, nn

from lerobot_blindfold.policies.blindfolded_bc.configuration_blindfolded_bc import BlindfoldedBCConfig
from lerobot_blindfold.policies.blindfolded_bc.encoders import (
    ImpalaEncoder,
    ResNet10Encoder,
    StateEncoder,
    flat_size,
)
from lerobot_blindfold.policies.blindfolded_bc.feature_cache import FrozenFeatureCache
from lerobot_blindfold.policies.blindfolded_bc.heads import ActionHead, make_head


class BlindfoldedBCModel(nn.Module):
    """The network: observation encoder (shared across cameras) + state MLP -> GRU -> head."""

    def __init__(self, config: BlindfoldedBCConfig) -> None:
        super().__init__()
        self.config = config
        self.image_keys = list(config.image_features)
        self.state_keys = config.state_feature_keys
        self.state_dims = [flat_size(config.input_features[k].shape) for k in self.state_keys]

        in_dim = 0
        self.image_encoder: nn.Module | None = None
        if self.image_keys:
            c, h, w = config.image_features[self.image_keys[0]].shape
            k = config.image_downsample
            if h % k or w % k:
                raise ValueError(f"image_downsample={k} must divide the frames' {h}x{w} size")
            image_shape = (c, h // k, w // k)
            embed = config.image_embed_dim or config.hidden_dim
            if config.resolved_image_encoder() == "impala":
                self.image_encoder = ImpalaEncoder(image_shape, embed, config.impala_channels)
            else:
                self.image_encoder = ResNet10Encoder(
                    embed, config.resnet_pretrained_path, freeze=config.freeze_image_encoder
                )
            in_dim += embed * len(self.image_keys)
        self.state_encoder: StateEncoder | None = None
        if self.state_keys:
            self.state_encoder = StateEncoder(sum(self.state_dims), config.state_embed_dim)
            in_dim += config.state_embed_dim

        # LayerNorm over the per-step features: the GRU then sees unit-scale inputs from the first step on.
        self.feature_norm = nn.LayerNorm(in_dim) if config.feature_norm else nn.Identity()
        self.gru = nn.GRU(in_dim, config.hidden_dim, num_layers=config.gru_layers, batch_first=True)
        self.action_dim = int(config.action_feature.shape[0])
        self.action_head: ActionHead = make_head(config.action_head, self.action_dim, config)
        self.head = nn.Linear(config.hidden_dim, self.action_head.out_dim)
        # Orthogonal, gain 1. gen_dgrl's feed-forward head uses gain 0.01, but behind a GRU that starves the
        # recurrence of gradient: a memory task then stalls at the marginal action distribution.
        nn.init.orthogonal_(self.head.weight, gain=1.0)
        nn.init.zeros_(self.head.bias)
        # Training frames' trunk features, when the trunk is frozen (ResNet-10 with freeze_image_encoder).
        self.feature_cache: FrozenFeatureCache | None = None
        if isinstance(self.image_encoder, ResNet10Encoder) and self.image_encoder.freeze and config.cache_frozen_features:
            self.feature_cache = FrozenFeatureCache(len(self.image_keys), ResNet10Encoder.trunk_dim)

    def _frame_indices(self, batch: dict[str, Tensor], b: int, t: int) -> Tensor | None:
        """Dataset index of every step of a training batch `(B*T,)` (window or chunk offsets from the item's
        `index`), or None when the batch carries no `index` (rollout)."""
        if "index" not in batch or t != len(self.config.observation_delta_indices):
            return None
        offsets = torch.tensor(self.config.observation_delta_indices, device=batch["index"].device)
        return (batch["index"].reshape(b, -1)[:, :1] + offsets[None, :]).reshape(-1)

    def encode(self, batch: dict[str, Tensor], b: int, t: int) -> Tensor:
        """Encode observations shaped `(B, T, ...)` (or `(B, ...)` when `t == 1`) into `(B, T, E)` features."""
        parts: list[Tensor] = []
        if self.image_encoder is not None:
            cache = self.feature_cache if self.training else None
            share = self.training and cache is None and self.config.window_run > 1
            index = self._frame_indices(batch, b, t) if cache is not None or share else None
            if cache is not None and index is not None:
                cache.check_weights(self.image_encoder.backbone)
            for cam, key in enumerate(self.image_keys):
                img = batch[key].reshape(b * t, *batch[key].shape[-3:])
                if share and index is not None:
                    parts.append(self._shared_image_features(key, batch, index, img, b, t))
                elif index is not None:
                    parts.append(self._cached_image_features(cam, key, batch, index, self._frames_in(img), b, t))
                else:
                    parts.append(self.image_encoder(self._frames_in(img)).view(b, t, -1))
        if self.state_encoder is not None:
            states = [batch[k].reshape(b, t, d).to(torch.float32) for k, d in zip(self.state_keys, self.state_dims)]
            parts.append(self.state_encoder(torch.cat(states, dim=-1)))
        return self.feature_norm(torch.cat(parts, dim=-1))

    def _frames_in(self, img: Tensor) -> Tensor:
        """Frames `(N, C, H, W)` as the image encoder takes them: float, pooled, in its memory layout."""
        img = img.to(torch.float32)
        if self.config.image_downsample > 1:
            img = F.avg_pool2d(img, self.config.image_downsample)
        if self.config.channels_last:
            img = img.contiguous(memory_format=torch.channels_last)
        return img

    def _shared_image_features(self, key: str, batch: dict[str, Tensor], index: Tensor, img: Tensor, b: int,
                               t: int) -> Tensor:
        """`window_run > 1`: each frame of the batch encoded once for all the windows holding it (its dataset
        `index`), its features handed to each; padded steps (before an episode's start: masked out of the loss and
        never read by the GRU) are not encoded. Exact: the encoder sees each sample alone (no batch statistics)."""
        pad = batch.get(f"{key}_is_pad")
        real = torch.ones(b * t, dtype=torch.bool, device=img.device) if pad is None else ~pad.reshape(-1).to(img.device)
        ids = index.to(img.device)[real]
        unique, inverse = torch.unique(ids, return_inverse=True)
        order = torch.arange(ids.numel(), device=ids.device)
        first = torch.full((unique.numel(),), ids.numel(), dtype=torch.long, device=ids.device)
        first = first.scatter_reduce(0, inverse, order, reduce="amin")
        feats = self.image_encoder(self._frames_in(img[real][first]))
        out = feats.new_zeros(b * t, feats.shape[-1])
        out[real] = feats[inverse]
        return out.view(b, t, -1)

    def _cached_image_features(
        self, cam: int, key: str, batch: dict[str, Tensor], index: Tensor, img: Tensor, b: int, t: int
    ) -> Tensor:
        """The frozen trunk's features from the cache (padded steps, outside the episode, are neither looked up nor
        stored: they are masked out of the loss), then the trainable projection."""
        assert self.feature_cache is not None and isinstance(self.image_encoder, ResNet10Encoder)
        pad = batch.get(f"{key}_is_pad")
        real = torch.ones(b * t, dtype=torch.bool, device=img.device) if pad is None else ~pad.reshape(-1).to(img.device)
        trunk = torch.zeros(b * t, ResNet10Encoder.trunk_dim, device=img.device)
        if bool(real.any()):
            trunk[real] = self.feature_cache.encode(cam, index[real], img[real], self.image_encoder.trunk)
        return self.image_encoder.project(trunk).view(b, t, -1)

    def unroll(self, x: Tensor, valid: Tensor | None, h0: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Run the GRU over `(B, T, E)` from `h0` (None: zeros); invalid (padded) steps neither read nor update the
        state. Returns the outputs `(B, T, H)` and the final state `(L, B, H)`, which is the state after the row's last
        step only for rows without padding (a padded row's chunk ends its episode: nothing carries it on).

        Valid steps of each row are moved to the front (time order kept) and the GRU runs over the whole window
        at once: the recurrence is causal, so the outputs of the valid (front) steps never see the padded steps
        behind them. The outputs are scattered back; those at padded positions are zeroed and must be masked out by
        the caller. (One fused GRU call, no packing: cheaper than `pack_padded_sequence` on short windows.)
        """
        if valid is None or bool(valid.all()):
            return self.gru(x, h0)
        b, t, e = x.shape
        order = torch.argsort((~valid).to(torch.int8), dim=1, stable=True)
        lengths = valid.sum(dim=1)
        compact = torch.gather(x, 1, order.unsqueeze(-1).expand(b, t, e))
        out, last = self.gru(compact, h0)
        out = out * (torch.arange(t, device=x.device)[None, :] < lengths[:, None]).unsqueeze(-1)
        return torch.zeros_like(out).scatter(1, order.unsqueeze(-1).expand_as(out), out), last


class BlindfoldedBCPolicy(PreTrainedPolicy):
    """Recurrent behavioural cloning (LeRobot policy type `blindfolded_bc`)."""

    config_class = BlindfoldedBCConfig
    name = "blindfolded_bc"

    def __init__(
        self,
        config: BlindfoldedBCConfig,
        dataset_stats: dict[str, dict[str, Tensor]] | None = None,
        **kwargs: Any,  # make_policy / from_pretrained pass dataset_meta=..., and may add more
    ) -> None:
        super().__init__(config)
        config.validate_features()
        self.config: BlindfoldedBCConfig = config
        if config.action_head == "categorical" and dataset_stats and ACTION in dataset_stats:
            top = int(torch.as_tensor(dataset_stats[ACTION]["max"]).max().item())
            if top >= config.num_discrete_actions:
                raise ValueError(
                    f"dataset action index {top} is out of range for num_discrete_actions="
                    f"{config.num_discrete_actions}; raise --policy.num_discrete_actions"
                )
        self.model = BlindfoldedBCModel(config)
        self._hidden: Tensor | None = None
        self._window: deque[Tensor] = deque(maxlen=config.history)
        self._batch_size: int | None = None
        # train_memory="episode": per lane, the GRU state after its last chunk and where that chunk's episode goes on
        self._lanes: tuple[Tensor, Tensor, Tensor] | None = None  # (state (L, B, H), episode_index, next index)

    # -- LeRobot API --------------------------------------------------------------------------------------------
    def get_optim_params(self) -> list[nn.Parameter]:
        # A list (not a dict): lerobot passes it straight to torch.optim; a frozen trunk is left out.
        return [p for p in self.parameters() if p.requires_grad]

    def reset(self) -> None:
        """Forget the episode: the next `select_action` starts from a zero GRU state and an empty window."""
        self._hidden = None
        self._window.clear()
        self._batch_size = None

    def keep_envs(self, keep: Tensor) -> None:
        """Keep only the rows of the recurrent state where `keep` (bool `(B,)`) is True, in order: for an evaluator
        that stops stepping envs whose episode ended (the next `select_action` gets the remaining rows only)."""
        keep = keep.to(torch.bool)
        if self._batch_size is None or keep.shape != (self._batch_size,):
            raise ValueError(f"keep_envs needs a bool mask of the current {self._batch_size} envs, got {tuple(keep.shape)}")
        if self._hidden is not None:
            self._hidden = self._hidden[:, keep.to(self._hidden.device)]
        self._window = deque((x[keep.to(x.device)] for x in self._window), maxlen=self.config.history)
        self._batch_size = int(keep.sum())

    def _time_layout(self, batch: dict[str, Tensor]) -> tuple[int, int]:
        """(B, T) of a training batch, read from the action (`(B, T)` discrete, `(B, T, A)` continuous)."""
        action = batch[ACTION]
        windowed_ndim = 2 if self.model.action_head.discrete else 3
        if action.ndim == windowed_ndim:
            return int(action.shape[0]), int(action.shape[1])
        return int(action.shape[0]), 1

    def _valid_mask(self, batch: dict[str, Tensor], b: int, t: int) -> Tensor | None:
        keys = [*self.model.image_keys, *self.model.state_keys, ACTION]
        pads = [batch[f"{k}_is_pad"].reshape(b, t) for k in keys if f"{k}_is_pad" in batch]
        if not pads:
            return None
        return ~torch.stack(pads).any(dim=0)

    def forward(self, batch: dict[str, Tensor], reduction: str = "mean") -> tuple[Tensor, dict[str, float]]:
        """NLL of the demonstrated actions over every valid step of the windows.

        `reduction="none"` returns the per-window mean NLL `(B,)` (LeRobot's sample weighting).
        """
        if reduction not in ("mean", "none"):
            raise ValueError(f"reduction={reduction!r} is not valid; choose one of ['mean', 'none']")
        b, t = self._time_layout(batch)
        valid = self._valid_mask(batch, b, t)
        h0 = self._carried_state(batch, b) if self.training and self.config.train_memory == "episode" else None
        feats, last = self.model.unroll(self.model.encode(batch, b, t), valid, h0)
        if h0 is not None:
            n_valid = torch.full((b,), t, device=last.device) if valid is None else valid.sum(dim=1)
            self._lanes = (last.detach(), batch["episode_index"].reshape(b, -1)[:, 0],
                           batch["index"].reshape(b, -1)[:, 0] + n_valid.to(batch["index"].device))
        head = self.model.action_head
        out = self.model.head(feats)
        target = batch[ACTION].reshape(b, t, -1)
        if not head.discrete:  # class indices stay integers
            target = target.to(out.dtype)
        nll = head.nll(out, target)
        weight = torch.ones_like(nll) if valid is None else valid.to(nll.dtype)
        n_valid = weight.sum().clamp(min=1.0)
        with torch.no_grad():
            info = {
                "nll": ((nll * weight).sum() / n_valid).item(),
                head.metric: ((head.fit(out, target) * weight).sum() / n_valid).item(),
                "valid_frac": weight.mean().item(),
            }
            cache = self.model.feature_cache
            if cache is not None and cache.hits + cache.misses:
                info["feature_cache_hit_frac"] = cache.hits / (cache.hits + cache.misses)
        if reduction == "none":
            return (nll * weight).sum(dim=1) / weight.sum(dim=1).clamp(min=1.0), info
        return (nll * weight).sum() / n_valid, info

    def _carried_state(self, batch: dict[str, Tensor], b: int) -> Tensor:
        """Initial GRU state of each row: the state its lane reached if the row's chunk continues the lane's
        previous chunk (same episode, starting at the frame after it), else zeros (a new episode)."""
        if "episode_index" not in batch or "index" not in batch:
            raise ValueError("train_memory='episode' needs the batch's 'episode_index' and 'index' (LeRobotDataset "
                             "items carry them); got keys " + str(sorted(batch)))
        cfg = self.config
        h0 = torch.zeros(cfg.gru_layers, b, cfg.hidden_dim, device=self.model.head.weight.device)
        if self._lanes is not None and self._lanes[0].shape[1] == b:
            state, episode, next_index = self._lanes
            cont = (batch["episode_index"].reshape(b, -1)[:, 0] == episode) & \
                   (batch["index"].reshape(b, -1)[:, 0] == next_index)
            h0 = torch.where(cont.to(h0.device)[None, :, None], state, h0)
        return h0

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        """One action per env for the current step: `(B, 1)` int64 index or `(B, A)` float (the head's `select`)."""
        first_key = (self.model.image_keys or self.model.state_keys)[0]
        obs = batch[first_key]
        b = int(obs.shape[0]) if obs.ndim > len(self.config.input_features[first_key].shape) else 1
        if self._batch_size is not None and b != self._batch_size:
            raise ValueError(
                f"select_action got a batch of {b} envs but the episode started with {self._batch_size}; "
                "call reset() between episodes"
            )
        self._batch_size = b
        x = self.model.encode(batch, b, 1)
        if self.config.rollout_memory == "episode":
            out, self._hidden = self.model.gru(x, self._hidden)
        else:
            self._window.append(x[:, 0])
            out, _ = self.model.gru(torch.stack(tuple(self._window), dim=1))
        return self.model.action_head.select(self.model.head(out[:, -1]))

    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        """A one-step chunk `(B, 1, A)`; like `select_action` it advances the recurrent state."""
        return self.select_action(batch)[:, None]

    def _save_pretrained(self, save_directory: Path, state_dict: dict[str, Tensor] | None = None) -> None:
        # cuDNN flattens GRU weights into views of one buffer, which safetensors refuses to save; cloned
        # contiguous tensors save on every device.
        if state_dict is None:
            state_dict = {k: v.detach().clone().contiguous() for k, v in self.state_dict().items()}
        super()._save_pretrained(save_directory, state_dict=state_dict)
