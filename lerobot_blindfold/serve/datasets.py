"""The study's datasets: one LeRobotDataset v3 per (game, condition), written through the recorder's own path.

Each dataset is what ``lerobot-blindfold-record --expert.type=human`` would make for that game and blindfold
(the same ``meta/blindfold.json`` description, so ``lerobot-blindfold-metrics`` and ``LeRobotDataset`` read it),
plus a per-frame ``client_latency_ms`` column and per-episode rows naming the participant, condition, level and
consent version. The recorder's rules hold: one writer per dataset (its ``DatasetLock``, held while the server
runs), a finished episode is journaled atomically before anything else, batches are appended between a snapshot
and ``finalize()``, and a restart rolls back a torn batch and replays the journal. Names are the planned
episode's (``<level>-r<repeat>``), so an episode appended and still journaled (a kill in between) is kept once.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path
from typing import Any

import numpy as np

from lerobot_blindfold.envs.procgen_configs import BlindfoldHeistEnv, BlindfoldMazeEnv
from lerobot_blindfold.experts.config import HumanExpertConfig
from lerobot_blindfold.levels import LevelRange
from lerobot_blindfold.procgen.core import MAX_LEVEL
from lerobot_blindfold.record.journal import DatasetLock, Journal
from lerobot_blindfold.record.recorder import RecordConfig, RecordDatasetConfig, Recorder
from lerobot_blindfold.record.sources import Source

from .study import StudyConfig, dataset_key

LATENCY_KEY = "client_latency_ms"
"""Per frame: key press to the next frame drawn in the participant's browser, in ms; -1 where not measured
(the step before a reconnect, or a final frame whose acknowledgement never came)."""
ENV_CONFIGS = {cls.facts.name: cls for cls in (BlindfoldMazeEnv, BlindfoldHeistEnv)}


class LatencySource:
    """A recorder source with one more per-frame feature, the client's latency (everything else is the inner
    source's, including ``describe()``: a dataset made here is described exactly as the recorder would)."""

    def __init__(self, inner: Source) -> None:
        self.inner = inner

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def features(self, video: bool) -> dict[str, dict]:
        return {**self.inner.features(video), LATENCY_KEY: {"dtype": "float32", "shape": (1,), "names": None}}


class _DatasetWriter(Recorder):
    """The recorder without its episode loop: the server plays the episodes, this writes them the same way."""

    def __init__(self, cfg: RecordConfig) -> None:
        super().__init__(cfg)
        self.source = LatencySource(self.source)


def env_config(study: StudyConfig, game: str) -> Any:
    """The LeRobot env config of ``game``'s block: its levels and difficulty, Procgen's actions and assets."""
    block = study.block(game)
    levels = block.level_range
    # The env config insists on a disjoint unseen range; recording never plays it, any disjoint one will do.
    unseen = LevelRange(levels.stop, MAX_LEVEL) if levels.stop < MAX_LEVEL else LevelRange(0, levels.start)
    return ENV_CONFIGS[game](train_levels=str(levels), unseen_levels=str(unseen),
                             distribution_mode=block.distribution_mode)


def record_config(study: StudyConfig, game: str, condition: str, root: Path) -> RecordConfig:
    """The recorder config a human recording of this (game, condition) would have."""
    return RecordConfig(
        env=env_config(study, game), expert=HumanExpertConfig(), blindfold=study.condition(condition).blindfold_config(),
        dataset=RecordDatasetConfig(repo_id=f"local/{study.name}_{dataset_key(game, condition)}", root=str(root),
                                    flush_every=study.flush_every),
        keep_failed=study.keep_failed, resume=True, seed=study.seed, max_steps=study.steps_limit(game),
        progress=False,
    )


class StudyDatasets:
    """Every dataset of a study under ``<out>/data/``, held open (locked) from ``open()`` to ``close()``.

    ``add``/``discard`` journal one episode: the crash-safe point, run in one thread (the server's disk thread),
    in order. ``flush`` appends journaled episodes (from another thread meanwhile: the recorder's append only
    touches the journal entries it listed). ``rows`` mirrors every episode row, kept or not, by dataset and name;
    only the event loop writes it (``note``), so the organiser's page never reads it half-changed.
    """

    def __init__(self, study: StudyConfig, out: Path) -> None:
        self.study = study
        self.base = out / "data"
        self.roots = {dataset_key(g.game, c.name): self.base / dataset_key(g.game, c.name)
                      for g in study.games for c in study.conditions}
        self.writers: dict[str, _DatasetWriter] = {}
        self.metas: dict[str, dict[str, Any]] = {}
        self.journals: dict[str, Journal] = {}
        self.rows: dict[str, dict[str, dict[str, Any]]] = {key: {} for key in self.roots}
        self._locks: list[DatasetLock] = []
        self._flush_lock = {key: threading.Lock() for key in self.roots}

    def open(self) -> None:
        """Lock every dataset, create or check-and-resume it, append what a killed run had journaled."""
        self.base.mkdir(parents=True, exist_ok=True)
        try:
            for game in self.study.games:
                for cond in self.study.conditions:
                    key = dataset_key(game.game, cond.name)
                    lock = DatasetLock(self.roots[key])
                    lock.__enter__()  # DatasetBusyError names the holder's pid
                    self._locks.append(lock)
                    writer = _DatasetWriter(record_config(self.study, game.game, cond.name, self.roots[key]))
                    self.writers[key] = writer
                    self.metas[key] = writer.open_dataset()
                    self.journals[key] = Journal(self.roots[key])
                    writer.append_journal(self.journals[key], self.metas[key])
                    for row in self.metas[key]["episodes"]:
                        self.rows[key][row["name"]] = {**row, "kept": True}
                    for row in self.journals[key].discarded():
                        self.rows[key].setdefault(row["name"], {**row, "kept": False})
        except BaseException:
            self.release()
            raise

    def done(self, key: str, name: str) -> bool:
        return name in self.rows[key]

    def add(self, key: str, name: str, arrays: dict[str, np.ndarray], row: dict[str, Any]) -> None:
        """Journal a kept episode (atomically: after this returns, a kill cannot lose it)."""
        self.journals[key].add(name, arrays, row)

    def discard(self, key: str, row: dict[str, Any]) -> None:
        """Log an attempt that is not kept (skipped, or failed with ``keep_failed: false``)."""
        self.journals[key].discard(row)

    def note(self, key: str, row: dict[str, Any], kept: bool) -> None:
        """Count a journaled episode in ``rows`` (on the event loop, after ``add`` / ``discard`` returned)."""
        self.rows[key][row["name"]] = {**row, "kept": kept}

    def in_dataset(self, key: str) -> int:
        """Episodes appended to the LeRobotDataset (read without the flush lock: a flush may take seconds, and the
        event loop must not wait for it; a list's length is read whole)."""
        return len(self.metas[key]["episodes"])

    def journaled(self, key: str) -> int:
        """Kept episodes waiting in the journal for the next append."""
        return sum(r["kept"] for r in self.rows[key].values()) - self.in_dataset(key)

    def flush(self, key: str | None = None) -> int:
        """Append the journaled episodes of one dataset (all when ``key`` is None); how many went in."""
        total = 0
        for k in [key] if key else list(self.roots):
            with self._flush_lock[k]:
                before = len(self.metas[k]["episodes"])
                self.writers[k].append_journal(self.journals[k], self.metas[k])
                total += len(self.metas[k]["episodes"]) - before
        return total

    def summary(self, key: str) -> dict[str, Any]:
        """Episodes in the dataset, waiting in the journal, and not kept; its path and how to load it."""
        rows = list(self.rows[key].values())
        in_dataset = self.in_dataset(key)
        return {"dataset": key, "root": str(self.roots[key].resolve()), "repo_id": self.writers[key].cfg.dataset.repo_id,
                "in_dataset": in_dataset, "journaled": sum(r["kept"] for r in rows) - in_dataset,
                "not_kept": sum(not r["kept"] for r in rows)}

    def close(self) -> None:
        """Append everything journaled, then let go of the locks."""
        try:
            if self.writers:
                self.flush()
        finally:
            self.release()

    def release(self) -> None:
        while self._locks:
            lock = self._locks.pop()
            try:
                lock.__exit__(None, None, None)
            except Exception as err:  # noqa: BLE001  (a lock is released when the process ends anyway)
                logging.warning("could not release %s: %s", lock.path, err)
