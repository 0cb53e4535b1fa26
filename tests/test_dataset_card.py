"""Every dataset the package records carries LeRobot's dataset card (README.md with the Hub's metadata header,
from LeRobot's own ``create_lerobot_dataset_card``), naming the game, the expert and the operator's blindfold,
kept current as episodes are appended, and the folder stays a LeRobotDataset (``test_recorder`` opens one in
lerobot-dataset-viz)."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import pytest
from huggingface_hub import DatasetCard

from lerobot_blindfold.blindfolds.config import LocalViewConfig, NoBlindfoldConfig
from lerobot_blindfold.experts.config import BlindfoldedExpertConfig, InformedExpertConfig
from lerobot_blindfold.record.card import card_text
from lerobot_blindfold.record.recorder import Recorder

from test_recorder import load, make_cfg


def structure(card: DatasetCard) -> dict:
    """The meta/info.json the card shows (LeRobot puts it in a json block under "Dataset Structure")."""
    block = card.text.split("## Dataset Structure", 1)[1].split("```json", 1)[1].split("```", 1)[0]
    return json.loads(block)


def test_a_recording_carries_lerobots_card_and_keeps_it_current(tmp_path) -> None:
    root = tmp_path / "ds"
    Recorder(make_cfg(root, BlindfoldedExpertConfig(), LocalViewConfig(radius=0.3), levels="0:2")).run()
    card = DatasetCard.load(root / "README.md")
    assert {"LeRobot", "lerobot-blindfold", "maze", "blindfold-local_view", "expert-blindfolded"} <= set(card.data.tags)
    assert card.data.task_categories == ["robotics"] and card.data.configs[0]["data_files"] == "data/*/*.parquet"
    assert "**Operator's blindfold:** `local_view`" in card.text and '"radius": 0.3' in card.text
    assert "arxiv.org/abs/2510.24194" in card.text and "visualize_dataset" not in card.text  # a local/ id: no link
    assert "- **Task:** `" in card.text
    info = json.loads((root / "meta" / "info.json").read_text())
    assert structure(card) == info and info["total_episodes"] == 2
    assert load(root).num_episodes == 2  # the card changes nothing LeRobot reads

    Recorder(make_cfg(root, BlindfoldedExpertConfig(), LocalViewConfig(radius=0.3), levels="0:2", repeats=3,
                      resume=True)).run()
    again = DatasetCard.load(root / "README.md")
    assert structure(again)["total_episodes"] == 6 == load(root).num_episodes
    assert "6 episodes" in again.text


def test_an_informed_recording_says_no_blindfold_and_a_hub_id_gets_the_viewer_link(tmp_path) -> None:
    root = tmp_path / "ds"
    cfg = make_cfg(root, InformedExpertConfig(), NoBlindfoldConfig(), levels="0:1")
    cfg.dataset.repo_id = "someone/maze_informed"
    Recorder(cfg).run()
    card = DatasetCard.load(root / "README.md")
    assert {"blindfold-none", "expert-informed"} <= set(card.data.tags)
    assert "visualize_dataset?path=someone/maze_informed" in card.text


@pytest.mark.slow
def test_an_experiments_datasets_carry_cards(tiny_experiment) -> None:
    out, _ = tiny_experiment
    for arm, blindfold in (("informed", "none"), ("blindfolded", "local_view")):
        card = DatasetCard.load(out / "data" / arm / "README.md")
        assert f"blindfold-{blindfold}" in card.data.tags
        assert structure(card) == json.loads((out / "data" / arm / "meta" / "info.json").read_text())


def test_cards_made_in_threads_at_once(tmp_path) -> None:
    """An experiment records its arms in parallel threads: each makes a card while huggingface_hub's package
    check may not have run yet (it caches "not installed" while it looks, and raised ImportError in the other
    thread)."""
    from huggingface_hub.utils import _runtime

    root = tmp_path / "ds"
    Recorder(make_cfg(root, InformedExpertConfig(), NoBlindfoldConfig(), levels="0:1")).run()
    errors: list[BaseException] = []
    for _ in range(5):
        _runtime._package_versions.pop("jinja", None)  # as in a fresh process
        start = threading.Barrier(8)

        def make() -> None:
            start.wait()
            try:
                card_text(root)
            except BaseException as err:  # noqa: BLE001
                errors.append(err)

        threads = [threading.Thread(target=make) for _ in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert not errors, errors[0]
