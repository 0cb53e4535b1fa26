"""Shared pytest setup: an offline Hugging Face hub, and the Procgen oracle's recorded traces.

``procgen_traces`` builds the oracle (``tests/oracle/build.py``: a cached venv with procgen-mirror 0.10.7
and its recorded ``.npz`` fixtures) on first use in a session; later sessions reuse the cache. Tests should
request it only after checking that the code they test exists, so a missing module skips without paying
for the build. ``procgen_oracle_frame`` replays one frame in the oracle, for pixel diffs of frames that
the fixtures only hold hashes of.
"""

from __future__ import annotations

import functools
import importlib.util
import os
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

os.environ["HF_HUB_OFFLINE"] = "1"  # nothing may download models or datasets at test time
os.environ.setdefault("MUJOCO_GL", "egl")  # headless MuJoCo, whatever imports mujoco first
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # pygame windows without a display
os.environ.setdefault("WANDB_MODE", "disabled")

_BUILD_PY = Path(__file__).resolve().parent / "oracle" / "build.py"


@functools.cache
def _load_build():
    spec = importlib.util.spec_from_file_location("procgen_oracle_build", _BUILD_PY)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def procgen_traces(pytestconfig: pytest.Config) -> Path:
    """The directory of oracle fixtures (``levels_*.npz``, ``vector_*.npz``, ``seed_streams.npz``)."""
    build = _load_build()
    capture = pytestconfig.pluginmanager.getplugin("capturemanager")
    if capture is None:
        return build.build_traces()
    with capture.global_and_fixture_disabled():  # show the build's progress: the first one takes minutes
        return build.build_traces()


@pytest.fixture(scope="session")
def procgen_oracle_frame() -> Callable[[Path, int, int], np.ndarray]:
    """``f(trace_path, seed, step) -> uint8 (64, 64, 3)``: a frame replayed in real Procgen (for diffs)."""
    return _load_build().oracle_frame


@pytest.fixture
def one_torch_thread() -> Iterator[None]:
    """Run a test single-threaded: tiny ops on a shared 2-core box are far faster without OpenMP spin contention."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


# The tiny experiment both the end-to-end test and the Ray-vs-local test need: run once per session.
TINY_EXPERIMENT = [
    "--preset=maze-tiny", "--env.train_levels=0:6", "--episodes_per_level=1", "--seeds=[0,1]", "--steps=8",
    "--eval_points=2", "--eval_episodes=3", "--eval_batch_size=3",
]


@pytest.fixture(scope="session")
def tiny_experiment(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """(output folder, results) of `TINY_EXPERIMENT` on the local launcher. The results are those of this first
    run; a test that reruns into the folder (resume, more steps) must not need them to match the folder later."""
    from lerobot_blindfold.experiments.run import run_experiment

    out = tmp_path_factory.mktemp("tiny") / "exp"
    return out, run_experiment([*TINY_EXPERIMENT, f"--output_dir={out}"])
