"""``lerobot-blindfold-record``: demonstrations from a chosen expert and blindfold into a LeRobotDataset v3.

    lerobot-blindfold-record --env.type=blindfold_maze --env.train_levels=0:200 \
        --expert.type=blindfolded --blindfold.type=local_view \
        --dataset.repo_id=local/maze_bf --dataset.root=data/maze_bf --dataset.episodes_per_level=20

The operator (human or scripted) is shown the blindfolded view; the dataset stores the raw observation, the
action, reward and done, and the level seed per frame. ``meta/blindfold.json`` holds the env, expert and
blindfold configs and one row per episode. Episodes end when the env ends them; ``--keep_failed=false`` keeps
only successes. Finished episodes survive a kill: rerun with ``--resume=true`` and recording continues.
"""

import logging
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from lerobot.configs import parser
from tqdm import tqdm

from lerobot_blindfold.cli import FlagError, check_flags, split_args
from lerobot_blindfold.envs.configs import game_blindfold
from lerobot_blindfold.experts.base import EpisodeControl
from lerobot_blindfold.folders import EXPERIMENT_MARKER, is_experiment, on_path

from .card import write_card
from .config import RecordConfig, RecordDatasetConfig, as_applied, describe, first_difference, non_finite
from .journal import (
    META_FILE,
    SNAPSHOT_DIR,
    DatasetBusyError,
    DatasetLock,
    Journal,
    atomic_write_json,
    check_consistent,
    drop_snapshot,
    first_missing,
    os_error_line,
    read_meta,
    remove_made,
    restore_snapshot,
    take_snapshot,
    uninterrupted,
)
from .sources import EpisodeSpec, make_source
from .v3_writer import append_episodes

__all__ = ["MAX_EPISODES", "RecordConfig", "RecordDatasetConfig", "Recorder", "RecordingInterrupted", "main", "record"]

MAX_EPISODES = 1_000_000
"""The most episodes one dataset may plan. Each episode is a row of meta/blindfold.json, which every flush
rewrites whole (a million rows: ~170 MB per flush), and a million maze episodes are already ~100 M frames."""


class RecordingInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped the recording; the finished episodes are in the dataset (still a KeyboardInterrupt to a
    caller of ``Recorder.run``)."""


class Recorder:
    """Runs the plan of episodes and keeps the dataset consistent on disk at every moment that matters."""

    def __init__(self, cfg: RecordConfig) -> None:
        self.cfg = cfg
        self.root = Path(cfg.dataset.root)
        self.source = make_source(cfg.env)
        self.game = self.source.game
        self.description = describe(cfg, self.source)  # the blindfold as given: radius None stays None
        # Built (and so validated) before any file exists; a local view without a radius gets the game's own.
        self.blindfold = game_blindfold(cfg.blindfold, self.game).pipeline(self.game)
        bad = non_finite(self.description)
        if bad:
            raise ValueError(f"--{bad[0]}={bad[1]} is not a finite number; meta/{META_FILE} could not hold it")
        # The plan is lazy, so its length is only a product; bounding it here refuses a huge plan at once.
        self.plan = self.source.plan(cfg.dataset.episodes_per_level, cfg.seed)
        if self.plan.size > MAX_EPISODES:
            raise ValueError(
                f"refusing to plan {self.plan.size} episodes ({self.source.tasks_flag} x "
                f"--dataset.episodes_per_level={cfg.dataset.episodes_per_level}); a dataset holds at most "
                f"{MAX_EPISODES} (meta/{META_FILE} keeps a row per episode and each flush rewrites it): record "
                "fewer levels or episodes per level"
            )

    # -- dataset ------------------------------------------------------------------------------------
    def _is_new(self) -> bool:
        """Whether the recording makes a new dataset: no --dataset.root yet, or an empty folder there."""
        return not self.root.exists() or (self.root.is_dir() and not any(self.root.iterdir()))

    def _check_paths(self) -> None:
        """Refuse, before anything is made, a --dataset.root the recording could not write (a file, a read-only
        folder on the way or inside the dataset) rather than fail with an episode recorded or a folder left."""
        if self.root.exists() and not self.root.is_dir():
            raise FileExistsError(f"--dataset.root={self.root} is a file, not a folder; choose another --dataset.root")
        if self.root.is_dir() and is_experiment(self.root):  # its datasets are in its data/ folder, never at its top
            raise FileExistsError(f"--dataset.root={self.root} holds an experiment (lerobot-blindfold-experiment's "
                                  f"{EXPERIMENT_MARKER} or config.json), not a dataset; choose another --dataset.root")
        if self.root.exists() and not self._is_new() and not self.cfg.resume:
            raise FileExistsError(
                f"{self.root} already exists; pass --resume=true to continue it or choose another --dataset.root"
            )
        existing = next(p for p in [self.root.parent.absolute(), *self.root.parent.absolute().parents] if p.exists())
        folders = [existing]  # where the lock file and the dataset (or the folders above it) are made
        if self.root.exists():
            folders += [Path(d) for d, _, _ in os.walk(self.root)]  # every folder a resume writes into
        for folder in folders:
            if not folder.is_dir():
                raise NotADirectoryError(f"cannot write {self.root}: {folder} is a file, not a folder")
            if not os.access(folder, os.W_OK | os.X_OK):
                raise PermissionError(f"cannot write {self.root}: {folder} is read-only; choose another "
                                      "--dataset.root or make it writable")

    def open_dataset(self) -> dict[str, Any]:
        """The dataset's meta, after checking that a resume builds on a sound dataset recorded the same way;
        a new dataset is created in a side folder and renamed into place, so a kill leaves nothing half-made."""
        if not self._is_new():
            if restore_snapshot(self.root):
                logging.warning("rolled back an interrupted append; its episodes are replayed from the journal")
            meta = read_meta(self.root)
            theirs = {k: meta.get(k, "<missing>") for k in self.description}
            diff = first_difference(as_applied(self.description, self.game), as_applied(theirs, self.game))
            if diff:
                field_name, ours, theirs = diff
                raise ValueError(f"cannot resume {self.root}: {field_name} is {ours!r} here but {theirs!r} in the "
                                 f"dataset; rerun with the dataset's value or choose another --dataset.root")
            check_consistent(self.root, len(meta["episodes"]))
            write_card(self.root, self.cfg.dataset.repo_id, meta)  # a dataset from before cards, or a card behind
            return meta
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        staging = self.root.with_name(f".{self.root.name}.creating")
        if staging.exists():  # a creation that was killed (we hold the lock: nobody else is making it)
            shutil.rmtree(staging)
        try:
            ds = LeRobotDataset.create(
                repo_id=self.cfg.dataset.repo_id,
                fps=self.source.fps,
                features=self.source.features(self.cfg.dataset.video),
                root=staging,
                use_videos=self.cfg.dataset.video,
            )
            ds.finalize()
            meta = {**self.description, "format": 1, "episodes": []}
            atomic_write_json(staging / "meta" / META_FILE, meta)
            write_card(staging, self.cfg.dataset.repo_id, meta)
            os.replace(staging, self.root)  # onto an empty folder too: rename(2) replaces an empty directory
        except BaseException:  # an error or Ctrl-C half way: leave nothing of it
            shutil.rmtree(staging, ignore_errors=True)
            raise
        return meta

    def append_journal(self, journal: Journal, meta: dict[str, Any]) -> None:
        """Append every journaled episode to the dataset, then finalize; crash-safe through the snapshot, and
        a Ctrl-C waits for the batch to be in (so the dataset loads as soon as the recorder has stopped)."""
        with uninterrupted():
            self._append(journal, meta)

    def _append(self, journal: Journal, meta: dict[str, Any]) -> None:
        pending = journal.pending()
        if not pending:
            return
        known = {ep["name"] for ep in meta["episodes"]}
        loaded, fresh = [], []
        for path in pending:
            arrays, ep = journal.load(path)
            if ep["name"] in known:  # appended already; the run died before its journal entry was deleted
                path.unlink()
                continue
            loaded.append((arrays, ep))
            fresh.append(path)
        if not loaded:
            return
        take_snapshot(self.root)
        task = self.source.task_text
        if self.cfg.dataset.video or self.cfg.dataset.writer == "lerobot":
            indices = self._append_with_lerobot([arrays for arrays, _ in loaded], task)
        else:
            indices = append_episodes(self.root, [(arrays, task) for arrays, _ in loaded])
        for index, (_, ep) in zip(indices, loaded, strict=True):
            meta["episodes"].append({**ep, "episode_index": index})
        atomic_write_json(self.root / "meta" / META_FILE, meta)
        drop_snapshot(self.root)  # the dataset now holds the batch: the journal entries can go
        write_card(self.root, self.cfg.dataset.repo_id, meta)  # derived; a kill before it leaves one a batch behind
        for path in fresh:
            path.unlink()

    def _append_with_lerobot(self, episodes: list[dict[str, np.ndarray]], task: str) -> list[int]:
        """Video datasets go through LeRobot's own writer (it encodes the videos); slower, same format."""
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        ds = LeRobotDataset.resume(self.cfg.dataset.repo_id, root=self.root)
        first = ds.meta.total_episodes
        for arrays in episodes:
            for t in range(len(arrays["action"])):
                ds.add_frame({key: value[t] for key, value in arrays.items()} | {"task": task})
            ds.save_episode()
        ds.finalize()
        return list(range(first, first + len(episodes)))

    # -- episodes -----------------------------------------------------------------------------------
    def _episode(self, env: Any, expert: Any, blindfold: Any, spec: EpisodeSpec) -> tuple[dict, dict] | None:
        obs = self.source.reset(env, spec)
        expert.reset(spec.seed)
        if hasattr(expert, "set_status"):  # the human's window shows where they are
            expert.set_status(f"level {spec.task}  repeat {spec.repeat}")
        blindfold.reset()
        for step in blindfold.steps:
            if hasattr(step, "seed"):
                step.seed = spec.seed  # per-episode noise, reproducible
                step.reset()
        frames: list[dict] = []
        total = 0.0
        success = False
        limit = self.cfg.max_steps
        privileged = env if expert.privileged else None
        while True:
            view = blindfold(self.source.view(env, obs, expert.needs_render))
            action = expert.act(view, privileged)
            if action is None:
                return None  # the operator stopped
            if action is EpisodeControl.RERECORD:
                return self._episode(env, expert, blindfold, spec)  # the same level from its first frame
            if action is EpisodeControl.SKIP:
                return {}, {"task": spec.task, "repeat": spec.repeat, "seed": spec.seed, "name": spec.name,
                            "success": False, "length": len(frames), "return": total, "skipped": True}
            env_action = self.source.to_env_action(action)
            next_obs, reward, terminated, truncated, info = env.step(env_action)
            total += float(reward)
            success = bool(info.get("is_success", terminated))
            done = terminated or truncated or (limit is not None and len(frames) + 1 >= limit)
            frames.append(self.source.frame(obs, env_action, float(reward), done, spec))
            obs = next_obs
            if done:
                break
        arrays = {key: np.stack([f[key] for f in frames]) for key in frames[0]}
        info = {"task": spec.task, "repeat": spec.repeat, "seed": spec.seed, "name": spec.name,
                "success": success, "length": len(frames), "return": total}
        return arrays, info

    def demonstrations(self, specs: Any = None) -> Any:
        """Play planned episodes (default: the whole plan) exactly as a recording would, writing nothing: yields
        ``(spec, arrays, info)``, the dataset's rows and the episode's meta row (calibration, tests)."""
        expert = self.cfg.expert.build(self.game, self.cfg.env.gym_kwargs)
        env = self.source.make_env()
        try:
            for spec in self.plan if specs is None else specs:
                result = self._episode(env, expert, self.blindfold, spec)
                if result is None:
                    return
                yield spec, *result
        finally:
            expert.close()
            env.close()

    def run(self) -> dict[str, Any]:
        """Record the plan. Every check comes before the first file: a refusal leaves the file system as it was
        (no dataset, no lock file, no folder made on the way to --dataset.root)."""
        self._check_paths()
        expert = self.cfg.expert.build(self.game, self.cfg.env.gym_kwargs)  # an expert the game lacks: refused here
        env = None
        made = first_missing(self.root.parent)
        try:
            env = self.source.make_env()
            self.root.parent.mkdir(parents=True, exist_ok=True)
            with DatasetLock(self.root):
                return self._run(env, expert)
        finally:
            expert.close()
            if env is not None:
                env.close()
            if not self.root.exists():  # no dataset came of it: remove the folders made on the way
                remove_made(self.root.parent, made)

    def _run(self, env: Any, expert: Any) -> dict[str, Any]:
        meta = self.open_dataset()
        journal = Journal(self.root)
        self.append_journal(journal, meta)  # episodes a killed run had finished
        done = {ep["name"] for ep in meta["episodes"]} | {d["name"] for d in journal.discarded()}
        todo = (spec for spec in self.plan if spec.name not in done)  # lazy, as the plan
        blindfold = self.blindfold
        frames = kept = 0
        start = time.perf_counter()
        bar = tqdm(todo, total=max(0, len(self.plan) - len(done)), unit="ep", disable=not self.cfg.progress,
                   desc=f"record {self.game} ({self.cfg.expert.type}, {self.cfg.blindfold.type})")
        interrupted = False
        try:
            since_flush = 0
            for spec in bar:
                result = self._episode(env, expert, blindfold, spec)
                if result is None:
                    logging.warning("the operator stopped the recording")
                    break
                arrays, info = result
                frames += info["length"]
                if (info["success"] or self.cfg.keep_failed) and not info.get("skipped"):
                    journal.add(spec.name, arrays, info)
                    kept += 1
                    since_flush += 1
                else:
                    journal.discard(info)
                bar.set_postfix(frames=frames, kept=kept)
                if since_flush >= self.cfg.dataset.flush_every:
                    self.append_journal(journal, meta)
                    since_flush = 0
        except KeyboardInterrupt:  # Ctrl-C: the episodes finished so far go into the dataset below
            if (self.root / SNAPSHOT_DIR).exists():
                # It came inside an append, so not from Ctrl-C (held off there) but raised in this thread: the
                # dataset is half-appended, and the next start rolls it back and replays the journal.
                raise
            interrupted = True
        finally:
            bar.close()
        try:
            self.append_journal(journal, meta)
        except KeyboardInterrupt:  # a second Ctrl-C, held off until the batch was in: stop as asked
            interrupted = True
        if interrupted:
            raise RecordingInterrupted(
                f"interrupted (Ctrl-C): {self.root} holds {len(meta['episodes'])} episodes, {kept} of them from "
                "this run; rerun the same command with --resume=true to record the rest"
            )
        elapsed = time.perf_counter() - start
        return {"episodes": len(meta["episodes"]), "new_frames": frames, "kept": kept, "seconds": elapsed}


@parser.wrap()
def record(cfg: RecordConfig) -> dict[str, Any]:
    logging.basicConfig(level=logging.INFO)
    import datasets

    datasets.disable_progress_bars()  # one bar per appended episode otherwise; ours shows the progress
    summary = Recorder(cfg).run()
    print(
        f"dataset {cfg.dataset.root}: {summary['episodes']} episodes; this run recorded {summary['new_frames']} "
        f"frames in {summary['seconds']:.1f} s"
    )
    return summary


def main() -> None:
    # Every way this command ends short of a result is one line, the last of its output (config errors:
    # lerobot_patches.plugin_errors makes LeRobot's parser print them so; a wrong flag or --x.type: check_flags,
    # before LeRobot's parser would print its whole usage).
    try:
        check_flags(RecordConfig, sys.argv[1:], "lerobot-blindfold-record",
                    lambda name: "lerobot-blindfold-record --help lists them, for the --x.type given")
    except FlagError as err:
        raise SystemExit(f"error: {err}") from None
    root = next((value for name, value in split_args(sys.argv[1:]) if name == "dataset.root"), None)
    try:
        record()
    except RecordingInterrupted as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(130) from None
    except KeyboardInterrupt:
        print("error: interrupted (Ctrl-C) before this run recorded an episode", file=sys.stderr)
        raise SystemExit(130) from None
    except (DatasetBusyError, ValueError) as err:
        raise SystemExit(f"error: {err}") from None
    except OSError as err:  # one line naming the path, and the flag when it is about the dataset's
        where = f"--dataset.root={root}: " if root and on_path(err, Path(root)) else ""
        raise SystemExit(f"error: {where}{os_error_line(err)}") from None


if __name__ == "__main__":
    main()
