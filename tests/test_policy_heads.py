"""The action heads of `blindfolded_bc` (`heads.py`): the mixture NLL by hand, and why a multimodal head exists."""

from __future__ import annotations

import math

import pytest
import torch
from lerobot.configs import FeatureType, PolicyFeature

from lerobot_blindfold.policies.blindfolded_bc import BlindfoldedBCConfig, BlindfoldedBCPolicy
from lerobot_blindfold.policies.blindfolded_bc.heads import HEADS, ActionHead, GMMHead, register_head

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def state_config(head: str, action_dim: int = 1, **kw) -> BlindfoldedBCConfig:
    return BlindfoldedBCConfig(
        device="cpu", input_features={"observation.state": PolicyFeature(FeatureType.STATE, (2,))},
        output_features={"action": PolicyFeature(FeatureType.ACTION, (action_dim,))},
        hidden_dim=16, state_embed_dim=16, history=2, action_head=head, optimizer_lr=1e-2, **kw,
    )


def test_gmm_nll_matches_a_hand_computation() -> None:
    cfg = state_config("gmm", action_dim=2, gmm_modes=2)
    head = GMMHead(2, cfg)
    assert head.out_dim == 2 * (2 * 2 + 1)
    logits, means, log_stds = [0.3, -0.4], [[0.5, -1.0], [-0.2, 0.7]], [[-0.5, 0.1], [0.2, -1.2]]
    # The layout: K logits, then per mode (A means, A log stds).
    out = torch.tensor([*logits, *means[0], *log_stds[0], *means[1], *log_stds[1]]).view(1, 1, -1)
    x = [0.1, 0.4]
    weights = [math.exp(v) / sum(math.exp(u) for u in logits) for v in logits]
    density = sum(
        w * math.prod(
            math.exp(-0.5 * ((x[a] - m[a]) / math.exp(s[a])) ** 2) / (math.exp(s[a]) * math.sqrt(2 * math.pi))
            for a in range(2)
        )
        for w, m, s in zip(weights, means, log_stds)
    )
    nll = head.nll(out, torch.tensor(x).view(1, 1, 2))
    assert nll.shape == (1, 1)
    assert nll.item() == pytest.approx(-math.log(density), rel=1e-6)
    # The action taken is the mean of the most likely mode (mode 0: logit 0.3).
    assert head.select(out[0])[0].tolist() == pytest.approx(means[0])


def fit_two_way_choice(head: str) -> torch.Tensor:
    """Train on a constant observation whose demonstrated action is +1 or -1 with equal chance; the taken actions."""
    torch.manual_seed(0)
    policy = BlindfoldedBCPolicy(state_config(head, gmm_modes=3))
    optim = torch.optim.Adam(policy.get_optim_params(), lr=1e-2)
    gen = torch.Generator().manual_seed(1)
    for _ in range(300):
        action = torch.randint(0, 2, (64, 2, 1), generator=gen).float() * 2 - 1
        loss, _ = policy.forward({"observation.state": torch.zeros(64, 2, 2), "action": action})
        optim.zero_grad()
        loss.backward()
        optim.step()
    policy.eval()
    policy.reset()
    with torch.no_grad():
        return policy.select_action({"observation.state": torch.zeros(8, 2)})


def test_one_gaussian_averages_a_two_way_choice_the_mixture_picks_a_way() -> None:
    gaussian = fit_two_way_choice("gaussian")
    gmm = fit_two_way_choice("gmm")
    assert gaussian.abs().max().item() < 0.2, gaussian  # "don't turn"
    assert (gmm.abs() - 1).abs().max().item() < 0.1, gmm  # +1 or -1


def test_a_registered_head_is_a_policy_choice() -> None:
    @register_head
    class Laplace(ActionHead):
        name = "laplace_test"

        @property
        def out_dim(self) -> int:
            return 2 * self.action_dim

        def nll(self, out: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
            mean, log_b = out.split(self.action_dim, dim=-1)
            return ((target - mean).abs() * torch.exp(-log_b) + log_b + math.log(2)).sum(dim=-1)

        def select(self, out: torch.Tensor) -> torch.Tensor:
            return out[..., : self.action_dim]

    try:
        policy = BlindfoldedBCPolicy(state_config("laplace_test", action_dim=3))
        loss, info = policy.forward({"observation.state": torch.zeros(4, 2, 2), "action": torch.zeros(4, 2, 3)})
        assert torch.isfinite(loss) and "action_mse" in info
        assert policy.select_action({"observation.state": torch.zeros(4, 2)}).shape == (4, 3)
    finally:
        HEADS.pop("laplace_test")
    with pytest.raises(ValueError, match=r"action_head='laplace_test' is not valid; choose one of"):
        state_config("laplace_test")
