"""Action heads of `blindfolded_bc`: how the GRU's output becomes a distribution over actions, its NLL and the action
taken. Each head is one class behind the same small interface, registered by name (`--policy.action_head=<name>`).

The head's parameters are the policy's one `nn.Linear` (`model.head`, of `out_dim` outputs); a head class only reads
its output, so checkpoints keep the same keys whatever the head.
"""

from __future__ import annotations

import math
from typing import ClassVar

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


class ActionHead:
    """The interface: `out_dim` outputs per step, `nll(out, target)` per step, `select(out)` the action taken."""

    name: ClassVar[str]
    discrete: ClassVar[bool] = False
    metric: ClassVar[str] = "action_mse"
    """Name of the per-step fit metric `fit(out, target)` logged next to the NLL."""

    def __init__(self, action_dim: int, config) -> None:  # config: BlindfoldedBCConfig (no import: no circle)
        self.action_dim = action_dim
        self.config = config

    @property
    def out_dim(self) -> int:
        raise NotImplementedError

    def nll(self, out: Tensor, target: Tensor) -> Tensor:
        """Negative log-likelihood of `target` per step: `out` `(B, T, out_dim)`, target `(B, T, A)` -> `(B, T)`."""
        raise NotImplementedError

    def select(self, out: Tensor) -> Tensor:
        """The action taken for `out` `(B, out_dim)`: `(B, 1)` int64 index or `(B, A)` float."""
        raise NotImplementedError

    def fit(self, out: Tensor, target: Tensor) -> Tensor:
        """Per-step fit `(B, T)`: squared error of the action `select` would take (continuous heads)."""
        b, t = out.shape[:2]
        return (self.select(out.reshape(b * t, -1)).reshape(b, t, -1) - target).square().mean(dim=-1)

    def _log_std(self, raw: Tensor) -> Tensor:
        return raw.clamp(self.config.min_log_std, self.config.max_log_std)


class CategoricalHead(ActionHead):
    """Softmax over `num_discrete_actions` indices; sampled or argmax (`discrete_action_selection`)."""

    name = "categorical"
    discrete = True
    metric = "accuracy"

    @property
    def out_dim(self) -> int:
        return int(self.config.num_discrete_actions)

    def nll(self, out: Tensor, target: Tensor) -> Tensor:
        b, t = out.shape[:2]
        target = target.reshape(b, t).long()
        k = self.out_dim
        bad = (target < 0) | (target >= k)
        if bool(bad.any()):
            raise ValueError(f"action index {int(target[bad][0])} is out of range for num_discrete_actions={k}")
        return F.cross_entropy(out.reshape(b * t, k), target.reshape(-1), reduction="none").view(b, t)

    def select(self, out: Tensor) -> Tensor:
        if self.config.discrete_action_selection == "argmax":
            return out.argmax(dim=-1, keepdim=True)
        return torch.distributions.Categorical(logits=out).sample().unsqueeze(-1)

    def fit(self, out: Tensor, target: Tensor) -> Tensor:
        return (out.argmax(dim=-1) == target.reshape(out.shape[:2]).long()).float()


class GaussianHead(ActionHead):
    """Diagonal Gaussian (mean, clamped log std per dimension); the action taken is the mean."""

    name = "gaussian"

    @property
    def out_dim(self) -> int:
        return 2 * self.action_dim

    def params(self, out: Tensor) -> tuple[Tensor, Tensor]:
        mean, log_std = out.split(self.action_dim, dim=-1)
        return mean, self._log_std(log_std)

    def nll(self, out: Tensor, target: Tensor) -> Tensor:
        mean, log_std = self.params(out)
        z = (target - mean) * torch.exp(-log_std)
        return (0.5 * z.square() + log_std + _LOG_SQRT_2PI).sum(dim=-1)

    def select(self, out: Tensor) -> Tensor:
        return self.params(out)[0]


class GMMHead(ActionHead):
    """A mixture of `gmm_modes` diagonal Gaussians (robomimic's BC-RNN head for human data). One Gaussian averages
    a two-way choice (turn left or right) into its mean, "don't turn"; the mixture keeps one mode per way. The action
    taken is the mean of the most likely mode (low-noise evaluation)."""

    name = "gmm"

    @property
    def modes(self) -> int:
        return int(self.config.gmm_modes)

    @property
    def out_dim(self) -> int:
        return self.modes * (2 * self.action_dim + 1)

    def params(self, out: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """(log mixture weights `(..., K)`, means `(..., K, A)`, log stds `(..., K, A)`)."""
        k, a = self.modes, self.action_dim
        logits, rest = out.split([k, 2 * k * a], dim=-1)
        mean, log_std = rest.reshape(*out.shape[:-1], k, 2 * a).split(a, dim=-1)
        return torch.log_softmax(logits, dim=-1), mean, self._log_std(log_std)

    def nll(self, out: Tensor, target: Tensor) -> Tensor:
        log_w, mean, log_std = self.params(out)
        z = (target.unsqueeze(-2) - mean) * torch.exp(-log_std)
        log_p = -(0.5 * z.square() + log_std + _LOG_SQRT_2PI).sum(dim=-1)  # (..., K)
        return -torch.logsumexp(log_w + log_p, dim=-1)

    def select(self, out: Tensor) -> Tensor:
        log_w, mean, _ = self.params(out)
        best = log_w.argmax(dim=-1)
        return torch.gather(mean, -2, best[..., None, None].expand(*best.shape, 1, self.action_dim)).squeeze(-2)


HEADS: dict[str, type[ActionHead]] = {h.name: h for h in (CategoricalHead, GaussianHead, GMMHead)}


def register_head(head: type[ActionHead]) -> type[ActionHead]:
    """Make `--policy.action_head=<head.name>` choose `head` (usable as a class decorator)."""
    HEADS[head.name] = head
    return head


def make_head(name: str, action_dim: int, config) -> ActionHead:
    if name not in HEADS:
        raise ValueError(f"action_head={name!r} is not valid; choose one of {sorted(HEADS)}")
    return HEADS[name](action_dim, config)
