"""Unit tests of the `blindfolded_bc` policy: registration, config checks, recurrence, reset, save/load."""

from __future__ import annotations

import importlib

import pytest
import torch
from lerobot.configs import FeatureType, PolicyFeature, PreTrainedConfig
from lerobot.policies.factory import get_policy_class, make_pre_post_processors
from safetensors.torch import save_model
from torch import nn

from lerobot_blindfold.policies.blindfolded_bc import (
    BlindfoldedBCConfig,
    BlindfoldedBCPolicy,
    StepDecaySchedulerConfig,
)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def make_config(
    head: str = "categorical", size: int = 16, state_dim: int = 0, cams: int = 1, **kw
) -> BlindfoldedBCConfig:
    cam_keys = ["observation.image"] if cams == 1 else [f"observation.images.cam{i}" for i in range(cams)]
    inputs = {k: PolicyFeature(FeatureType.VISUAL, (3, size, size)) for k in cam_keys}
    if state_dim:
        inputs["observation.state"] = PolicyFeature(FeatureType.STATE, (state_dim,))
    action = PolicyFeature(FeatureType.ACTION, (1,) if head != "gaussian" else (3,))
    kw = {"hidden_dim": 16, "impala_channels": [4, 8], "history": 4, "action_head": head, **kw}
    return BlindfoldedBCConfig(device="cpu", input_features=inputs, output_features={"action": action}, **kw)


def obs_sequence(config: BlindfoldedBCConfig, n: int, seed: int) -> list[dict[str, torch.Tensor]]:
    """`n` batched (B=2) observation dicts as the preprocessor hands them to `select_action`."""
    gen = torch.Generator().manual_seed(seed)
    return [
        {k: torch.randn(2, *ft.shape, generator=gen) for k, ft in config.input_features.items()} for _ in range(n)
    ]


def run(policy: BlindfoldedBCPolicy, seq: list[dict[str, torch.Tensor]]) -> torch.Tensor:
    with torch.inference_mode():
        return torch.stack([policy.select_action(obs) for obs in seq])


# -- registration -------------------------------------------------------------------------------------------------
def test_plugin_registers_policy_by_lerobot_conventions() -> None:
    importlib.import_module("lerobot_policy_blindfolded_bc")  # what LeRobot's plugin discovery imports
    assert PreTrainedConfig.get_choice_class("blindfolded_bc") is BlindfoldedBCConfig
    assert get_policy_class("blindfolded_bc") is BlindfoldedBCPolicy
    pre, post = make_pre_post_processors(make_config())
    names = [type(s).__name__ for s in pre.steps]
    assert "DeviceProcessorStep" in names and "RenameObservationsProcessorStep" in names
    assert "NormalizerProcessorStep" in names
    assert [type(s).__name__ for s in post.steps][0] == "UnnormalizerProcessorStep"


def test_delta_indices_cover_the_history_window() -> None:
    cfg = make_config(history=5)
    assert cfg.observation_delta_indices == [-4, -3, -2, -1, 0]
    assert cfg.action_delta_indices == [-4, -3, -2, -1, 0]
    assert cfg.reward_delta_indices is None
    chunks = make_config(history=5, train_memory="episode")  # a chunk is read forward from its first frame
    assert chunks.observation_delta_indices == chunks.action_delta_indices == [0, 1, 2, 3, 4]


@pytest.mark.parametrize(
    ("field", "value"),
    [("rollout_memory", "forever"), ("train_memory", "chunks"), ("image_encoder", "vit"), ("action_head", "beta"),
     ("discrete_action_selection", "greedy")],
)
def test_bad_choice_raises_naming_value_and_choices(field: str, value: str) -> None:
    with pytest.raises(ValueError, match=rf"{field}='{value}' is not valid; choose one of \["):
        make_config(**{field: value})


def test_feature_checks() -> None:
    with pytest.raises(ValueError, match="could not be resolved"):
        BlindfoldedBCPolicy(make_config(head="auto"))
    cfg = make_config()
    cfg.output_features = {"action": PolicyFeature(FeatureType.ACTION, (2,))}
    with pytest.raises(ValueError, match=r"shape \(1,\)"):
        BlindfoldedBCPolicy(cfg)
    stats = {"action": {"max": torch.tensor([15.0])}}
    with pytest.raises(ValueError, match="num_discrete_actions=15"):
        BlindfoldedBCPolicy(make_config(), dataset_stats=stats)


def test_auto_resolution_of_head_and_encoder() -> None:
    cfg = make_config(head="auto")
    cfg.set_dataset_feature_metadata({"action": {"dtype": "int64", "shape": (1,)}})
    assert cfg.action_head == "categorical"
    cfg = make_config(head="auto")
    cfg.set_dataset_feature_metadata({"action": {"dtype": "float32", "shape": (6,)}})
    assert cfg.action_head == "gaussian"
    assert make_config(size=64).resolved_image_encoder() == "impala"
    assert make_config(size=128, cams=2).resolved_image_encoder() == "resnet10"


def test_optimizer_and_step_decay_presets() -> None:
    cfg = make_config(optimizer_lr=1e-3, lr_decay_steps=[2, 4], lr_decay_factor=0.5)
    policy = BlindfoldedBCPolicy(cfg)
    opt = cfg.get_optimizer_preset().build(policy.get_optim_params())
    assert isinstance(policy.get_optim_params(), list)
    sched = cfg.get_scheduler_preset().build(opt, num_training_steps=10)
    lrs = []
    for _ in range(6):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    assert lrs == pytest.approx([1e-3, 1e-3, 5e-4, 5e-4, 2.5e-4, 2.5e-4])
    assert make_config().get_scheduler_preset() is None
    with pytest.raises(ValueError, match="factor=1.5"):
        StepDecaySchedulerConfig(milestones=[1], factor=1.5)


def test_cosine_anneal_reaches_zero_at_its_own_length_whatever_lerobot_train_steps() -> None:
    """The anneal's length is the policy's field, not lerobot-train's --steps: a run trained piecewise (each
    checkpoint interval a lerobot-train call) follows one cosine over all of its steps."""
    cfg = make_config(optimizer_lr=1e-3, lr_cosine_steps=4)
    opt = cfg.get_optimizer_preset().build(BlindfoldedBCPolicy(cfg).get_optim_params())
    sched = cfg.get_scheduler_preset().build(opt, num_training_steps=2)  # one interval of two
    lrs = []
    for _ in range(6):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    assert lrs == pytest.approx([1e-3, 1e-3 * (1 + 0.5**0.5) / 2, 5e-4, 1e-3 * (1 - 0.5**0.5) / 2, 0, 0], abs=1e-12)
    both = make_config(optimizer_lr=1e-3, lr_cosine_steps=4, lr_decay_steps=[2]).get_scheduler_preset()
    assert both.build(opt, 4).lr_lambdas[0](2) == pytest.approx(0.5 * 0.5)  # the decay and the anneal multiply
    with pytest.raises(ValueError, match="lr_cosine_steps=0 must be a positive step count"):
        make_config(lr_cosine_steps=0)


# -- recurrence ---------------------------------------------------------------------------------------------------
def test_padded_steps_neither_read_nor_update_the_state() -> None:
    torch.manual_seed(0)
    policy = BlindfoldedBCPolicy(make_config())
    x = torch.randn(3, 6, 10)
    gru = nn.GRU(10, 16, batch_first=True)
    policy.model.gru = gru
    valid = torch.ones(3, 6, dtype=torch.bool)
    valid[0, :2] = False  # leading pads (window before the episode start)
    valid[2, 5:] = False  # a trailing pad
    out, _ = policy.model.unroll(x, valid)
    torch.testing.assert_close(out[0, 2:], gru(x[0:1, 2:])[0][0])
    torch.testing.assert_close(out[1], gru(x[1:2])[0][0])
    torch.testing.assert_close(out[2, :5], gru(x[2:3, :5])[0][0])
    assert out[0, :2].abs().sum() == 0 and out[2, 5:].abs().sum() == 0


@pytest.mark.parametrize("memory", ["episode", "window"])
def test_rollout_matches_training_unroll_over_a_padded_window(memory: str) -> None:
    """select_action over the first k steps of an episode == forward()'s outputs on a window with leading pads."""
    torch.manual_seed(0)
    cfg = make_config(head="gaussian", state_dim=2, history=6, rollout_memory=memory)
    policy = BlindfoldedBCPolicy(cfg).eval()
    seq = obs_sequence(cfg, 4, seed=1)
    actions = run(policy, seq)  # (4, B, 3)
    pads = 2  # window of 6 = 2 clamped copies of frame 0 + 4 real frames
    window = {
        k: torch.stack([seq[0][k]] * pads + [o[k] for o in seq], dim=1) for k in cfg.input_features
    }
    valid = torch.ones(2, 6, dtype=torch.bool)
    valid[:, :pads] = False
    with torch.no_grad():
        feats, _ = policy.model.unroll(policy.model.encode(window, 2, 6), valid)
        means = policy.model.action_head.select(policy.model.head(feats))
    torch.testing.assert_close(means[:, pads:].transpose(0, 1), actions, rtol=1e-5, atol=1e-6)


def test_window_memory_forgets_beyond_history_episode_memory_does_not() -> None:
    torch.manual_seed(0)
    for memory, should_match in (("window", True), ("episode", False)):
        policy = BlindfoldedBCPolicy(make_config(head="gaussian", history=3, rollout_memory=memory)).eval()
        a, b = obs_sequence(policy.config, 7, seed=2), obs_sequence(policy.config, 7, seed=3)
        b[4:] = a[4:]  # same last 3 observations, different earlier ones
        out_a, _ = run(policy, a), policy.reset()
        out_b = run(policy, b)
        policy.reset()
        assert torch.equal(out_a[-1], out_b[-1]) is should_match, memory


@pytest.mark.parametrize("memory", ["episode", "window"])
def test_reset_makes_the_next_episode_a_fresh_one(memory: str) -> None:
    torch.manual_seed(0)
    policy = BlindfoldedBCPolicy(make_config(head="gaussian", rollout_memory=memory)).eval()
    ep_a, ep_b = obs_sequence(policy.config, 5, seed=4), obs_sequence(policy.config, 5, seed=5)
    run(policy, ep_a)
    policy.reset()
    after_a = run(policy, ep_b)
    policy.reset()
    fresh = run(policy, ep_b)
    assert torch.equal(after_a, fresh)
    run(policy, ep_a)  # without reset the state leaks into the next episode
    assert not torch.equal(run(policy, ep_b), fresh)


def test_batch_size_change_without_reset_is_an_error() -> None:
    policy = BlindfoldedBCPolicy(make_config()).eval()
    seq = obs_sequence(policy.config, 1, seed=0)
    run(policy, seq)
    with pytest.raises(ValueError, match="call reset"):
        run(policy, [{k: v[:1] for k, v in seq[0].items()}])


def test_discrete_actions_are_indices_and_argmax_is_deterministic() -> None:
    torch.manual_seed(0)
    policy = BlindfoldedBCPolicy(make_config(discrete_action_selection="argmax")).eval()
    seq = obs_sequence(policy.config, 6, seed=6)
    first = run(policy, seq)
    policy.reset()
    assert first.shape == (6, 2, 1) and first.dtype == torch.int64
    assert torch.equal(first, run(policy, seq))
    assert int(first.min()) >= 0 and int(first.max()) < 15
    assert policy.predict_action_chunk(seq[0]).shape == (2, 1, 1)


# -- save / load ----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("head", ["categorical", "gaussian"])
def test_checkpoint_reloads_to_bit_identical_actions(head: str, tmp_path) -> None:
    torch.manual_seed(0)
    cfg = make_config(head=head, state_dim=3, history=3)
    stats = {"observation.state": {"mean": torch.zeros(3) + 0.5, "std": torch.ones(3) * 2.0}}
    policy = BlindfoldedBCPolicy(cfg)
    opt = torch.optim.Adam(policy.get_optim_params(), lr=1e-2)
    target = torch.randint(0, 15, (4, 3)) if head == "categorical" else torch.rand(4, 3, 3)
    batch = {k: torch.randn(4, 3, *ft.shape) for k, ft in cfg.input_features.items()} | {"action": target}
    for _ in range(3):  # move the weights away from their initialisation
        loss, _ = policy.forward(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    pre, post = make_pre_post_processors(cfg, dataset_stats=stats)
    policy.save_pretrained(tmp_path)
    pre.save_pretrained(tmp_path)
    post.save_pretrained(tmp_path)

    loaded = BlindfoldedBCPolicy.from_pretrained(tmp_path)
    overrides = {"device_processor": {"device": "cpu"}, "rename_observations_processor": {"rename_map": {}}}
    pre2, post2 = make_pre_post_processors(loaded.config, pretrained_path=str(tmp_path),
                                           preprocessor_overrides=overrides)
    assert loaded.config.action_head == head and loaded.config.history == 3
    for key, value in policy.state_dict().items():
        assert torch.equal(value, loaded.state_dict()[key]), key

    raw = [{k: v[0] for k, v in o.items()} | {"task": "t"} for o in obs_sequence(cfg, 6, seed=7)]
    policy.eval()
    outs = []
    for pol, pr, po in ((policy, pre, post), (loaded, pre2, post2)):
        pol.reset()
        torch.manual_seed(123)  # the categorical head samples
        with torch.inference_mode():
            outs.append(torch.stack([po(pol.select_action(pr(dict(o)))) for o in raw]))
    assert torch.equal(outs[0], outs[1])


def test_save_survives_gru_weights_sharing_one_flat_buffer(tmp_path) -> None:
    """cuDNN makes GRU weights views of one buffer; emulate that on CPU and check save -> load still works."""
    torch.manual_seed(0)
    policy = BlindfoldedBCPolicy(make_config())
    gru = policy.model.gru
    flat = torch.cat([getattr(gru, n).detach().reshape(-1) for n in gru._flat_weights_names])
    offset = 0
    for name in gru._flat_weights_names:
        n = getattr(gru, name).numel()
        setattr(gru, name, nn.Parameter(flat[offset : offset + n].view_as(getattr(gru, name))))
        offset += n
    with pytest.raises(RuntimeError, match="covering the entire storage"):
        save_model(policy, str(tmp_path / "plain.safetensors"))  # the failure our override avoids
    policy.save_pretrained(tmp_path / "ckpt")
    loaded = BlindfoldedBCPolicy.from_pretrained(tmp_path / "ckpt")
    for key, value in policy.state_dict().items():
        assert torch.equal(value, loaded.state_dict()[key]), key


def test_image_downsample_is_the_encoder_on_average_pooled_frames() -> None:
    pooled_policy = BlindfoldedBCPolicy(make_config(size=16, image_downsample=2))
    small = BlindfoldedBCPolicy(make_config(size=8))
    small.load_state_dict(pooled_policy.state_dict())  # same weights: the encoder sees 8x8 frames in both
    frames = torch.randn(3, 3, 16, 16)
    with torch.no_grad():
        a = pooled_policy.model.encode({"observation.image": frames}, 3, 1)
        b = small.model.encode({"observation.image": torch.nn.functional.avg_pool2d(frames, 2)}, 3, 1)
    torch.testing.assert_close(a, b)
    with pytest.raises(ValueError, match="image_downsample=3 must divide"):
        BlindfoldedBCPolicy(make_config(size=16, image_downsample=3))


def test_feature_norm_hands_the_gru_unit_scale_features() -> None:
    policy = BlindfoldedBCPolicy(make_config(state_dim=3, feature_norm=True))
    seq = obs_sequence(policy.config, 1, seed=0)[0]
    with torch.no_grad():
        feats = policy.model.encode({k: v * 50 for k, v in seq.items()}, 2, 1)  # inputs far off unit scale
    torch.testing.assert_close(feats.mean(dim=-1), torch.zeros(2, 1), atol=1e-5, rtol=0)
    torch.testing.assert_close(feats.std(dim=-1, unbiased=False), torch.ones(2, 1), atol=1e-3, rtol=0)
    plain = BlindfoldedBCPolicy(make_config(state_dim=3))
    assert not any("feature_norm" in k for k in plain.state_dict())  # off: old checkpoints load unchanged
