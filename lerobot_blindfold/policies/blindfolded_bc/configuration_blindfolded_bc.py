"""Config of the `blindfolded_bc` policy (recurrent behavioural cloning), registered as `--policy.type=blindfolded_bc`.

Each field is a `--policy.<field>` flag of lerobot-train / lerobot-eval and is saved in the checkpoint's
`config.json`. Architecture follows the paper: per-step image encoder -> single GRU -> action head.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from lerobot.configs import FeatureType, NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamConfig, LRSchedulerConfig

from lerobot_blindfold.policies.blindfolded_bc.heads import HEADS
from lerobot_blindfold.policies.blindfolded_bc.schedulers import StepDecaySchedulerConfig

IMAGE_ENCODERS = ("auto", "impala", "resnet10")
ROLLOUT_MEMORIES = ("episode", "window")
TRAIN_MEMORIES = ("window", "episode")
DISCRETE_SELECTIONS = ("sample", "argmax")
# Frames smaller than this on their longer side are game frames (IMPALA); larger ones are camera frames.
AUTO_IMPALA_MAX_SIDE = 96


def _check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name}={value!r} is not valid; choose one of {list(choices)}")


@PreTrainedConfig.register_subclass("blindfolded_bc")
@dataclass
class BlindfoldedBCConfig(PreTrainedConfig):
    """Recurrent BC policy of "Blindfolded Experts Generalize Better": per-step encoder -> single GRU -> head."""

    # -- sequence / memory
    history: int = 32
    """Length T of the training windows or chunks (see `train_memory`), unrolled by the GRU; the loss covers
    every non-padded step. Also the window re-run at rollout when `rollout_memory="window"`."""
    train_memory: str = "window"
    """"window": each batch row is an independent window of the T steps ending at a random frame (delta indices
    `range(1-T, 1)`), unrolled from a zero GRU state. "episode": each row is a lane that walks whole demonstrations
    T steps per optimiser step (delta indices `range(0, T)`), the GRU state carried from chunk to chunk of one
    episode (truncated BPTT, detached) and reset at the next episode, so training sees the context rollout keeps
    (`episode_sampler.py`; lerobot-train's sampler is swapped by `lerobot_patches.episode_chunks`)."""
    window_run: int = 1
    """With `train_memory="window"`: 1 draws each batch's windows independently (LeRobot's sampler); K > 1 fills
    each batch with runs of K windows ending at consecutive frames, and each frame is encoded once for all the
    windows of its batch that hold it (`window_run_sampler.py`): the same windows and loss terms per epoch, with
    batch 16, T = 8 and K = 8 30 frames encoded per step instead of 128."""
    rollout_memory: str = "episode"
    """"episode" carries the GRU state through the whole episode (cleared by `reset()`); "window" re-runs the GRU
    from a zero state over the last `history` steps each step, exactly as in training."""

    # -- architecture
    image_encoder: str = "auto"
    """"impala" (IMPALA ResNet for 64x64 game frames), "resnet10" (camera frames; cameras share its weights) or
    "auto" (impala when every frame's longer side is < 96 px, else resnet10)."""
    impala_channels: list[int] = field(default_factory=lambda: [16, 32, 32])
    """Channels of the IMPALA stages (paper: 16, 32, 32)."""
    image_downsample: int = 1
    """Average-pool every frame by this factor before the image encoder (1: none). 2 turns 64x64 game frames
    into 32x32 ones, where a maze cell is still ~2 px: the encoder, most of a training step, runs ~3x faster."""
    hidden_dim: int = 256
    """GRU hidden size, also the IMPALA fc output size (paper: 1024 maze, 512/1024 heist, 1024 peg)."""
    image_embed_dim: int | None = None
    """Per-camera feature size of the ResNet-10 projection (None: `hidden_dim`)."""
    state_embed_dim: int = 64
    """Output size of the MLP over the concatenated state vectors (`observation.state`, ...)."""
    gru_layers: int = 1
    """Number of stacked GRU layers (paper: 1)."""
    feature_norm: bool = False
    """LayerNorm over each step's features (all cameras and the state MLP) before the GRU."""
    channels_last: bool = True
    """Run the image encoder on NHWC (channels-last) tensors. Same network and weights; on the CPU the IMPALA
    encoder's max-pools and small convolutions run about 2x faster forward, 1.4x forward+backward than NCHW."""
    resnet_pretrained_path: str | None = None
    """Local file with torchvision-layout ResNet-10 weights (never downloaded)."""
    freeze_image_encoder: bool = False
    """Keep the ResNet-10 trunk frozen (paper: a frozen ImageNet ResNet-10 for peg). Without
    `resnet_pretrained_path` the trunk is a fixed random one (seeded by `--seed`)."""
    cache_frozen_features: bool = True
    """With a frozen trunk, encode each dataset frame once in training: its trunk features are kept by the frame's
    dataset `index` and reused (only the projection, GRU and head then run per step). Each entry is checked against
    a checksum of the frame it was computed from and the trunk weights' version, so changed data (or image
    augmentation) or changed weights are re-encoded, never served stale. Rollout always encodes live frames."""

    # -- head
    action_head: str = "auto"
    """"categorical" (discrete action index, softmax + NLL), "gaussian" (continuous actions, diagonal Gaussian NLL;
    the action taken is the mean), "gmm" (a mixture of `gmm_modes` diagonal Gaussians; the action taken is the most
    likely mode's mean), a head registered with `heads.register_head`, or "auto" (categorical if the dataset's
    `action` dtype is an integer type, else gaussian; resolved when the policy is built from a dataset and saved
    resolved)."""
    gmm_modes: int = 5
    """Number of mixture components of the "gmm" head (robomimic's BC-RNN: 5)."""
    num_discrete_actions: int = 15
    """Number of classes of the categorical head (Procgen: 15)."""
    discrete_action_selection: str = "sample"
    """"sample" from the softmax (the gen_dgrl protocol) or "argmax"."""
    min_log_std: float = -3.0
    """Lower clamp of the Gaussian head's log standard deviation. The floor (sigma >= 0.05 on the [-1, 1] action
    scale) keeps the NLL from collapsing sigma on easy steps and neglecting hard ones."""
    max_log_std: float = 2.0
    """Upper clamp of the Gaussian head's log standard deviation."""

    # -- optimisation
    optimizer_lr: float = 3e-4
    """Adam learning rate (paper: 1e-5 Procgen, 3e-4 peg)."""
    optimizer_weight_decay: float = 0.0
    """Adam weight decay."""
    optimizer_grad_clip_norm: float = 10.0
    """Gradient-norm clip (0 disables it)."""
    lr_decay_steps: list[int] = field(default_factory=list)
    """Multiply the lr by `lr_decay_factor` at each listed step (paper peg: x0.5 at 10K/50K, 100K, 150K, 200K);
    empty: constant lr."""
    lr_decay_factor: float = 0.5
    """Factor of each step decay."""
    lr_cosine_steps: int | None = None
    """Anneal the lr by a cosine from `optimizer_lr` to zero at this step (None: no anneal). The experiment's
    `--lr_schedule=cosine` sets it to each run's own step count."""

    # Frames are standardised per channel (dataset stats, or ImageNet stats under lerobot-train's default
    # `--dataset.use_imagenet_stats=true`): raw [0, 1] inputs leave the IMPALA features so small that the GRU learns
    # very slowly. Discrete action indices must not be rescaled; continuous peg actions are already in [-1, 1].
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.MEAN_STD,
            "STATE": NormalizationMode.MEAN_STD,
            "ENV": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.IDENTITY,
        }
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_choice("rollout_memory", self.rollout_memory, ROLLOUT_MEMORIES)
        _check_choice("train_memory", self.train_memory, TRAIN_MEMORIES)
        _check_choice("image_encoder", self.image_encoder, IMAGE_ENCODERS)
        _check_choice("action_head", self.action_head, ("auto", *HEADS))
        _check_choice("discrete_action_selection", self.discrete_action_selection, DISCRETE_SELECTIONS)
        for name in ("history", "hidden_dim", "state_embed_dim", "gru_layers", "num_discrete_actions",
                     "image_downsample", "gmm_modes", "window_run"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}={getattr(self, name)!r} must be a positive integer")
        if self.window_run > 1 and self.train_memory != "window":
            raise ValueError(f"window_run={self.window_run} needs train_memory='window' (episode chunks already "
                             f"encode each frame once), not {self.train_memory!r}")
        if self.lr_cosine_steps is not None and self.lr_cosine_steps < 1:
            raise ValueError(f"lr_cosine_steps={self.lr_cosine_steps!r} must be a positive step count or None")
        if self.image_embed_dim is not None and self.image_embed_dim < 1:
            raise ValueError(f"image_embed_dim={self.image_embed_dim!r} must be a positive integer or None")
        if self.min_log_std >= self.max_log_std:
            raise ValueError(f"min_log_std={self.min_log_std} must be < max_log_std={self.max_log_std}")
        if self.normalization_mapping.get("ACTION", NormalizationMode.IDENTITY) != NormalizationMode.IDENTITY:
            if self.action_head in HEADS and HEADS[self.action_head].discrete:
                raise ValueError(
                    "normalization_mapping['ACTION'] must be IDENTITY for action_head='categorical' "
                    "(class indices cannot be rescaled)"
                )

    # -- LeRobot hooks ------------------------------------------------------------------------------------------
    def set_dataset_feature_metadata(self, features: dict[str, Any]) -> None:
        """Called by `make_policy` with the dataset's raw features: resolve `action_head="auto"` from the dtype."""
        if self.action_head != "auto" or "action" not in features:
            return
        dtype = str(features["action"].get("dtype", "float32"))
        self.action_head = "categorical" if dtype.startswith(("int", "uint")) else "gaussian"

    @property
    def observation_delta_indices(self) -> list[int]:
        if self.train_memory == "episode":  # a chunk read forward from its first frame
            return list(range(self.history))
        return list(range(1 - self.history, 1))

    @property
    def action_delta_indices(self) -> list[int]:
        return self.observation_delta_indices

    @property
    def reward_delta_indices(self) -> None:
        return None

    def get_optimizer_preset(self) -> AdamConfig:
        return AdamConfig(
            lr=self.optimizer_lr,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self) -> LRSchedulerConfig | None:
        if not self.lr_decay_steps and self.lr_cosine_steps is None:
            return None
        return StepDecaySchedulerConfig(milestones=list(self.lr_decay_steps), factor=self.lr_decay_factor,
                                        cosine_steps=self.lr_cosine_steps)

    # -- feature helpers ----------------------------------------------------------------------------------------
    @property
    def state_feature_keys(self) -> list[str]:
        """Non-image observation keys fed to the state MLP (STATE and ENV features), in config order."""
        return [k for k, ft in (self.input_features or {}).items() if ft.type in (FeatureType.STATE, FeatureType.ENV)]

    def resolved_image_encoder(self) -> str:
        if self.image_encoder != "auto":
            return self.image_encoder
        sides = [max(ft.shape[-2:]) for ft in self.image_features.values()]
        return "impala" if sides and max(sides) < AUTO_IMPALA_MAX_SIDE else "resnet10"

    def validate_features(self) -> None:
        if not self.image_features and not self.state_feature_keys:
            raise ValueError("blindfolded_bc needs at least one image or state input feature, got none")
        act = self.action_feature
        if act is None:
            raise ValueError("blindfolded_bc needs an 'action' output feature, got none")
        if self.action_head == "auto":
            raise ValueError(
                "action_head='auto' could not be resolved (no dataset metadata); set --policy.action_head to one "
                f"of {sorted(HEADS)}"
            )
        if HEADS[self.action_head].discrete and tuple(act.shape) != (1,):
            raise ValueError(f"action_head={self.action_head!r} needs an action of shape (1,), got {tuple(act.shape)}")
        if len(act.shape) != 1:
            raise ValueError(f"blindfolded_bc needs a flat action vector, got shape {tuple(act.shape)}")
        shapes = {tuple(ft.shape) for ft in self.image_features.values()}
        if len(shapes) > 1:
            raise ValueError(f"all cameras share one encoder, so they need one shape; got {sorted(shapes)}")
        for key, ft in self.image_features.items():
            if len(ft.shape) != 3 or ft.shape[0] != 3:
                raise ValueError(f"image feature {key!r} must be (3, H, W), got {tuple(ft.shape)}")
