"""Blindfold masks and their LeRobot processor steps."""

from __future__ import annotations

import numpy as np
import pytest
from lerobot.processor import DataProcessorPipeline

from lerobot_blindfold.blindfolds.config import LocalViewConfig, NoiseConfig
from lerobot_blindfold.blindfolds.masks import add_noise, disc_mask, local_view
from lerobot_blindfold.blindfolds.steps import HoleMaskBlindfold, LocalViewBlindfold, NoBlindfold, NoiseBlindfold
from lerobot_blindfold.envs.configs import game_blindfold


def _frame(h: int = 64, w: int = 64, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(1, 256, size=(h, w, 3), dtype=np.uint8)


def test_local_view_keeps_exactly_the_disc() -> None:
    frame = _frame(512, 512)
    out = local_view(frame, (0.25, 0.75), 1 / 8)
    keep = disc_mask(512, 512, (128.0, 384.0), 64.0)
    np.testing.assert_array_equal(out[keep], frame[keep])
    assert not out[~keep].any()
    assert abs(keep.sum() - np.pi * 64**2) < 2 * np.pi * 64  # a filled disc of radius 64 px


def test_local_view_is_resolution_independent() -> None:
    small = local_view(np.full((64, 64, 3), 200, np.uint8), (0.5, 0.5), 1 / 8)
    big = local_view(np.full((512, 512, 3), 200, np.uint8), (0.5, 0.5), 1 / 8)
    assert abs((small[..., 0] > 0).mean() - (big[..., 0] > 0).mean()) < 0.01


def test_noise_is_bounded_and_reproducible() -> None:
    frame = np.full((64, 64, 3), 100, np.uint8)
    a = add_noise(frame, 170, np.random.default_rng(1))
    b = add_noise(frame, 170, np.random.default_rng(1))
    np.testing.assert_array_equal(a, b)
    assert a.min() >= 100 and a.max() == 255 and (a.astype(int) - 100).max() >= 150
    np.testing.assert_array_equal(add_noise(frame, 0, np.random.default_rng(1)), frame)


def test_steps_serialise_and_reload(tmp_path) -> None:
    pipe = DataProcessorPipeline(
        steps=[LocalViewBlindfold(radius=0.2), NoiseBlindfold(max_noise=50, seed=3)], name="blindfold"
    )
    pipe.save_pretrained(tmp_path)
    again = DataProcessorPipeline.from_pretrained(tmp_path, config_filename="blindfold.json")
    assert [type(s) for s in again.steps] == [LocalViewBlindfold, NoiseBlindfold]
    assert again.steps[0].radius == 0.2 and again.steps[1].max_noise == 50 and again.steps[1].seed == 3


def test_pipeline_composes_and_never_touches_its_input() -> None:
    raw = _frame()
    obs = {"pixels": raw.copy(), "agent_center": np.array([0.5, 0.5])}
    out = LocalViewConfig(radius=0.125).pipeline("maze")(obs)
    np.testing.assert_array_equal(obs["pixels"], raw)  # the caller's (recorded) frame is unchanged
    assert not out["pixels"][0, 0].any() and out["pixels"][32, 32].any()
    assert out["view_radius"] == 0.125
    noisy = NoiseConfig(max_noise=100).pipeline("maze")({"pixels": raw.copy()})
    assert not np.array_equal(noisy["pixels"], raw)


def test_hole_mask_paints_only_the_mask() -> None:
    img = _frame()
    mask = np.zeros((64, 64), bool)
    mask[10:20, 30:40] = True
    out = HoleMaskBlindfold(fill=(255, 0, 255)).observation({"wrist_1": img.copy(), "wrist_1.hole_mask": mask})
    assert "wrist_1.hole_mask" not in out
    assert (out["wrist_1"][mask] == [255, 0, 255]).all()
    np.testing.assert_array_equal(out["wrist_1"][~mask], img[~mask])


def test_none_is_identity() -> None:
    obs = {"pixels": _frame()}
    assert NoBlindfold().observation(dict(obs))["pixels"] is obs["pixels"]


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: LocalViewBlindfold(radius=0), "radius=0"),
        (lambda: NoiseBlindfold(max_noise=300), "max_noise=300"),
        (lambda: game_blindfold(LocalViewConfig(), "peg"), r"no default radius for 'peg'; games with one: \[.*'maze'"),
        (lambda: LocalViewConfig().steps("maze"), "local_view has no radius for 'maze'.*game_blindfold"),
    ],
)
def test_bad_configs_raise_clear_errors(make, message) -> None:
    with pytest.raises(ValueError, match=message):
        make()


def test_local_view_without_agent_position_says_so() -> None:
    with pytest.raises(KeyError, match="agent_center"):
        LocalViewBlindfold(radius=0.125).observation({"pixels": _frame()})
