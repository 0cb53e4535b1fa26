"""The command line a newcomer meets (issue 34): a wrong flag or value is a few lines, the one error line last with
the closest valid name and a pointer to --help; ``--help`` is the experiment's own flags and its presets, one line
each (LeRobot's nested configs under their own ``--help=SECTION``); an error about a path names the flag that
chose it and the real cause; the pipeline-check presets say that their scores measure nothing."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from lerobot_blindfold.experiments.presets import PRESETS, parse_args
from lerobot_blindfold.experiments.run import run_experiment

from conftest import TINY_EXPERIMENT as TINY

from test_record_safety import _no_root_override, read_only  # noqa: F401  (read_only: a fixture)

EXPERIMENT = "lerobot-blindfold-experiment"


def output_of(capsys, call) -> tuple[object, list[str]]:
    """(exit code, every line the command prints) of ``call()``, a command's main run in this process: what it
    printed, then its SystemExit message, which Python prints last."""
    with pytest.raises(SystemExit) as stop:
        call()
    printed = capsys.readouterr()
    lines = (printed.out + printed.err).strip().splitlines()
    if isinstance(stop.value.code, str):
        lines.append(stop.value.code)
    return stop.value.code, lines


@pytest.mark.parametrize(("argv", "error"), [
    (["--setps=3"], f"error: --setps is not a flag of {EXPERIMENT}; did you mean --steps? ({EXPERIMENT} --help "
                    "lists them)"),
    (["--env.type=blindfold_mazee"], "error: --env.type=blindfold_mazee is not valid; did you mean blindfold_maze? "
                                     "(choose one of ['blindfold_heist', 'blindfold_maze', 'blindfold_peg'"),
    (["--policy.hiden_dim=16"], f"error: --policy.hiden_dim is not a flag of {EXPERIMENT} with "
                                "--policy.type=blindfolded_bc; did you mean --policy.hidden_dim? "
                                f"({EXPERIMENT} --help=policy lists them)"),
    (["--env.train_levls=0:5"], f"error: --env.train_levls is not a flag of {EXPERIMENT} with "
                                "--env.type=blindfold_maze; did you mean --env.train_levels?"),
    (["--preset=maze-tinyy"], "error: --preset='maze-tinyy' is not valid; did you mean maze-tiny?"),
    (["--steps=abc"], f"error: --steps: Couldn't parse 'abc' into an int ({EXPERIMENT} --help"),
    (["maze-tiny"], f"error: unexpected argument 'maze-tiny': {EXPERIMENT} takes --name=value flags only"),
])
def test_a_wrong_flag_or_value_is_one_line_with_the_nearest_name(capsys, argv, error) -> None:
    code, lines = output_of(capsys, lambda: parse_args(["--preset=maze-tiny", *argv]))
    assert len(lines) == 1 and lines[-1].startswith(error), lines[-20:]  # was: 115-158 lines of usage first
    assert "--help" in lines[-1] or "choose one of" in lines[-1]  # where to look, or every valid value


def test_the_recorder_answers_a_wrong_type_in_one_line(capsys, monkeypatch, tmp_path) -> None:
    from lerobot_blindfold.record import recorder

    root = tmp_path / "ds"
    monkeypatch.setattr(sys, "argv", ["lerobot-blindfold-record", "--env.type=blindfold_maze",
                                      "--expert.type=informd", "--dataset.repo_id=local/x", f"--dataset.root={root}"])
    _, lines = output_of(capsys, recorder.main)
    assert len(lines) == 1 and lines[-1].startswith("error: --expert.type=informd is not valid; did you mean "
                                                    "informed?"), lines[-20:]
    assert not root.exists()


def test_help_lists_the_experiments_flags_and_presets_one_line_each(capsys) -> None:
    code, lines = output_of(capsys, lambda: parse_args(["--help"]))
    assert code == 0 and len(lines) < 70, len(lines)  # was 164 lines, most of them gym_manipulator's
    for name in PRESETS:
        assert sum(line.split()[:1] == [name] for line in lines) == 1, name  # its name, then what it is
    assert any("maze-tiny" in line and "pipeline check" in line for line in lines)
    for flag in ("--preset=maze-quick", "--output_dir=", "--steps=", "--seeds=", "--arms=", "--launcher=local"):
        assert sum(line.lstrip().startswith(flag) for line in lines) == 1, flag
    assert not any(line.lstrip().startswith(("--env.task", "--env.robot", "--policy.hidden_dim")) for line in lines)
    assert any("--help=env" in line for line in lines) and any("--help=policy" in line for line in lines)

    # A nested config's own section: the fields of the env the preset chose, as the preset sets them.
    _, env = output_of(capsys, lambda: parse_args(["--preset=peg-tiny", "--help=env"]))
    assert any(line.lstrip().startswith("--env.train_shapes=square") for line in env), env
    assert not any(line.lstrip().startswith(("--env.train_levels", "--env.robot", "--steps")) for line in env)
    _, policy = output_of(capsys, lambda: parse_args(["--help=policy"]))
    assert any(line.lstrip().startswith("--policy.hidden_dim=256") for line in policy)
    assert all(len(line) <= 120 for line in lines + env + policy)
    code, every = output_of(capsys, lambda: parse_args(["--help=all"]))  # LeRobot's own, for the chosen types
    assert code == 0 and any("--policy.hidden_dim" in line for line in every)
    assert any("--env.train_levels" in line for line in every)


def test_help_and_a_wrong_flag_as_the_commands_print_them(tmp_path) -> None:
    """The real command: its whole output, stderr last."""
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run([sys.executable, "-m", "lerobot_blindfold.experiments.run", "--preset=maze-tiny",
                           "--setps=3", f"--output_dir={tmp_path / 'exp'}"], env=env, capture_output=True, text=True,
                          timeout=300)
    lines = (proc.stdout + proc.stderr).strip().splitlines()
    assert proc.returncode == 1 and len(lines) == 1, lines[-20:]
    assert "did you mean --steps?" in lines[0] and f"{EXPERIMENT} --help" in lines[0]
    assert not (tmp_path / "exp").exists()


def test_a_read_only_output_folder_names_the_flag(tmp_path, read_only) -> None:  # noqa: F811
    folder = tmp_path / "ro"
    folder.mkdir()
    read_only(folder)
    for out in (folder, folder / "exp"):  # the folder itself, or the folder it would be made in
        proc = subprocess.run([sys.executable, "-m", "lerobot_blindfold.experiments.run", "--preset=maze-tiny",
                               f"--output_dir={out}"], env={**os.environ, "HF_HUB_OFFLINE": "1"},
                              capture_output=True, text=True, timeout=300, preexec_fn=_no_root_override)
        assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
        assert proc.stderr.strip().splitlines()[-1] == (f"error: cannot write --output_dir={out}: {folder} is "
                                                        "read-only; choose another --output_dir or make it writable")
    assert list(folder.iterdir()) == []


def test_metrics_says_a_missing_path_does_not_exist(tmp_path) -> None:
    from lerobot_blindfold.metrics import run

    with pytest.raises(SystemExit, match=rf"^error: {tmp_path / 'nope'} does not exist; give the folder of a "
                                         "dataset lerobot-blindfold-record wrote$"):
        run([str(tmp_path / "nope")])
    (tmp_path / "a_file").write_text("x")
    with pytest.raises(SystemExit, match=rf"^error: {tmp_path / 'a_file'} is a file; "):
        run([str(tmp_path / "a_file")])


def test_an_experiment_refuses_a_folder_that_is_not_its_own(tmp_path, monkeypatch) -> None:
    """Before anything is written: a dataset, someone's files; an empty folder and its own folder are fine."""
    from lerobot_blindfold.experiments import run as run_module

    def must_not_run(self):
        raise AssertionError("the experiment ran in a folder that is not its own")

    monkeypatch.setattr(run_module.Experiment, "_run", must_not_run)
    dataset = tmp_path / "dataset"
    (dataset / "meta").mkdir(parents=True)
    (dataset / "meta" / "info.json").write_text('{"total_frames": 218}')
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "todo.txt").write_text("mine")
    for folder, held in ((dataset, r"a LeRobotDataset \(meta/info.json\)"), (notes, "todo.txt")):
        before = sorted(p.relative_to(folder) for p in folder.rglob("*"))
        with pytest.raises(SystemExit, match=rf"^error: --output_dir={folder} holds {held}, not an experiment \(no "
                                             r"experiment.json\); .*choose another --output_dir$"):
            run_experiment(["--preset=maze-tiny", f"--output_dir={folder}"])
        assert sorted(p.relative_to(folder) for p in folder.rglob("*")) == before

    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(AssertionError, match="not its own"):  # accepted: it is marked, then the work starts
        run_experiment(["--preset=maze-tiny", f"--output_dir={empty}"])
    assert sorted(p.name for p in empty.iterdir()) == ["config.json", "experiment.json"]
    with pytest.raises(AssertionError, match="not its own"):  # its own folder: a resume
        run_experiment(["--preset=maze-tiny", f"--output_dir={empty}"])


def test_an_experiment_and_a_recording_never_share_a_folder(tmp_path, monkeypatch) -> None:
    """The real commands: an experiment into a recorded dataset, and a recording into an experiment's folder, are
    refused in one line naming the flag, the folder left byte for byte as it was."""
    from lerobot_blindfold.experiments import run as run_module

    from test_folder_safety import tree
    from test_record_safety import record_cli

    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    dataset = tmp_path / "maze_bf"
    assert record_cli(dataset).returncode == 0
    before = tree(dataset)
    proc = subprocess.run([sys.executable, "-m", "lerobot_blindfold.experiments.run", *TINY,
                           f"--output_dir={dataset}"], env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 1, proc.stderr[-3000:]  # was 0, with data/, runs/, evals/ inside the dataset
    assert proc.stderr.strip().splitlines()[-1] == (
        f"error: --output_dir={dataset} holds a LeRobotDataset (meta/info.json), not an experiment (no "
        "experiment.json); an experiment writes only into a new or empty folder or its own: choose another "
        "--output_dir")
    assert tree(dataset) == before

    # An experiment's folder, as it is once its driver has started (its marker and config.json; no work run).
    monkeypatch.setattr(run_module.Experiment, "_run", lambda self: {"timings_s": {}, "output_dir": str(self.out)})
    experiment = tmp_path / "exp"
    run_experiment([*TINY, f"--output_dir={experiment}"])
    before = tree(experiment)
    proc = record_cli(experiment)
    assert proc.returncode == 1 and proc.stderr.strip().splitlines()[-1] == (
        f"error: --dataset.root={experiment} holds an experiment (lerobot-blindfold-experiment's experiment.json "
        "or config.json), not a dataset; choose another --dataset.root"), proc.stderr[-3000:]
    assert tree(experiment) == before
