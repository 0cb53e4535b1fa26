"""Per-step observation encoders of `blindfolded_bc`: IMPALA ResNet (game frames), ResNet-10 (cameras), state MLP.

All encoders map one time step to a flat feature vector; the policy folds the time axis into the batch before
calling them, so they never see sequences.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import torch
from torch import Tensor, nn
from torchvision.models.resnet import BasicBlock, ResNet

def _pooled_side(side: int) -> int:
    """Output side of a 3x3 / stride 2 / pad 1 max-pool."""
    return (side + 2 - 3) // 2 + 1


class _ResidualBlock(nn.Module):
    """IMPALA residual block: relu -> conv3x3 -> relu -> conv3x3, plus the identity skip."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.conv0 = nn.Conv2d(channels, channels, kernel_size=3, padding=1)
        self.conv1 = nn.Conv2d(channels, channels, kernel_size=3, padding=1)

    def forward(self, x: Tensor) -> Tensor:
        out = self.conv0(torch.relu(x))
        out = self.conv1(torch.relu(out))
        return x + out


class _ImpalaStage(nn.Module):
    """conv3x3 (stride 1, 'same') -> max-pool 3x3 stride 2 -> two residual blocks."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, kernel_size=3, padding=1)
        self.pool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self.res0 = _ResidualBlock(out_channels)
        self.res1 = _ResidualBlock(out_channels)

    def forward(self, x: Tensor) -> Tensor:
        return self.res1(self.res0(self.pool(self.conv(x))))


class ImpalaEncoder(nn.Module):
    """IMPALA-style ResNet of the paper's Procgen policies (gen_dgrl `PPOResNetBaseEncoder` layout).

    Stages of `channels` (default 16, 32, 32), then flatten -> relu -> fc to `out_dim` -> relu. For 64x64 frames
    the flattened size is 32*8*8 = 2048. Conv weights are xavier-uniform, the fc orthogonal with relu gain.
    """

    def __init__(self, image_shape: Sequence[int], out_dim: int, channels: Sequence[int] = (16, 32, 32)) -> None:
        super().__init__()
        in_channels, height, width = (int(s) for s in image_shape)
        if not channels:
            raise ValueError("impala_channels must name at least one stage, got an empty list")
        stages = []
        for ch in channels:
            stages.append(_ImpalaStage(in_channels, int(ch)))
            in_channels = int(ch)
            height, width = _pooled_side(height), _pooled_side(width)
        self.stages = nn.Sequential(*stages)
        self.flat_dim = in_channels * height * width
        self.fc = nn.Linear(self.flat_dim, out_dim)
        self.out_dim = out_dim
        for module in self.stages.modules():
            if isinstance(module, nn.Conv2d):
                nn.init.xavier_uniform_(module.weight)
                nn.init.zeros_(module.bias)
        nn.init.orthogonal_(self.fc.weight, gain=nn.init.calculate_gain("relu"))
        nn.init.zeros_(self.fc.bias)

    def forward(self, images: Tensor) -> Tensor:
        x = self.stages(images)
        x = torch.relu(torch.flatten(x, start_dim=1))
        return torch.relu(self.fc(x))


def make_resnet10() -> ResNet:
    """ResNet-10: torchvision's ResNet with one BasicBlock per stage (64, 128, 256, 512 channels)."""
    return ResNet(BasicBlock, [1, 1, 1, 1])


def load_resnet10_weights(backbone: ResNet, path: str | Path) -> None:
    """Load a local ResNet-10 state dict in torchvision layout (`conv1.*`, `bn1.*`, `layer1.0.*`, ...).

    Accepts `.safetensors` or a torch pickle (`.pt`, `.pth`, `.bin`, optionally wrapping the weights in a
    `state_dict` key). Common wrapper prefixes (`module.`, `model.`, `backbone.`, `encoder.`) are stripped and a
    classifier `fc.*` is ignored. Never downloads: a missing file is an error.
    """
    path = Path(path).expanduser()
    if not path.is_file():
        raise FileNotFoundError(f"resnet_pretrained_path={str(path)!r} is not a file (weights are never downloaded)")
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        state = load_file(str(path))
    else:
        state = torch.load(str(path), map_location="cpu", weights_only=True)
        if isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
            state = state["state_dict"]
    if not isinstance(state, dict):
        raise ValueError(f"resnet_pretrained_path={str(path)!r} holds {type(state).__name__}, expected a state dict")

    wanted = set(backbone.state_dict())
    cleaned: dict[str, Tensor] = {}
    for key, value in state.items():
        name = key
        for prefix in ("module.", "model.", "backbone.", "encoder."):
            if name.startswith(prefix) and name[len(prefix) :] in wanted | {"fc.weight", "fc.bias"}:
                name = name[len(prefix) :]
        if name.startswith("fc."):
            continue
        cleaned[name] = value
    missing = sorted(wanted - set(cleaned) - {"fc.weight", "fc.bias"})
    unexpected = sorted(set(cleaned) - wanted)
    if missing or unexpected:
        raise ValueError(
            f"resnet_pretrained_path={str(path)!r} is not a torchvision-layout ResNet-10 state dict: "
            f"missing {missing[:4]}{'...' if len(missing) > 4 else ''}, "
            f"unexpected {unexpected[:4]}{'...' if len(unexpected) > 4 else ''}"
        )
    backbone.load_state_dict(cleaned, strict=False)


class ResNet10Encoder(nn.Module):
    """ResNet-10 trunk (global average pool, 512 features) + linear projection to `out_dim` + relu.

    `pretrained_path` loads local torchvision-layout weights; `freeze` keeps the trunk fixed (no gradients and its
    BatchNorm statistics stay in eval mode), as the paper's frozen ImageNet ResNet-10. The projection always trains.
    """

    trunk_dim = 512  # the pooled backbone features (what a frozen trunk's cache holds)

    def __init__(self, out_dim: int, pretrained_path: str | None = None, freeze: bool = False) -> None:
        super().__init__()
        backbone = make_resnet10()
        if pretrained_path:
            load_resnet10_weights(backbone, pretrained_path)
        backbone.fc = nn.Identity()  # type: ignore[assignment]
        self.backbone = backbone
        self.freeze = freeze
        if freeze:
            self.backbone.requires_grad_(False)
        self.proj = nn.Linear(self.trunk_dim, out_dim)
        self.out_dim = out_dim

    def train(self, mode: bool = True) -> ResNet10Encoder:
        super().train(mode)
        if self.freeze:
            self.backbone.eval()  # frozen BatchNorm must not update its running statistics
        return self

    def trunk(self, images: Tensor) -> Tensor:
        """The backbone's pooled features `(N, 512)`; constant per frame when frozen (see `feature_cache.py`)."""
        # Inputs arrive normalised by the preprocessor (VISUAL MEAN_STD; lerobot-train's default
        # `--dataset.use_imagenet_stats=true` makes those the ImageNet statistics pretrained weights expect).
        return self.backbone(images)

    def project(self, features: Tensor) -> Tensor:
        return torch.relu(self.proj(features))

    def forward(self, images: Tensor) -> Tensor:
        return self.project(self.trunk(images))


class StateEncoder(nn.Module):
    """Two-layer MLP over the (normalised) state vector: Linear -> LayerNorm -> tanh -> Linear -> relu."""

    def __init__(self, in_dim: int, out_dim: int) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(in_dim, out_dim), nn.LayerNorm(out_dim), nn.Tanh(), nn.Linear(out_dim, out_dim), nn.ReLU()
        )
        self.out_dim = out_dim

    def forward(self, state: Tensor) -> Tensor:
        return self.net(state)


def flat_size(shape: Sequence[int]) -> int:
    return int(math.prod(int(s) for s in shape))
