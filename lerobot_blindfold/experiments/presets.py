"""The experiment's named presets (``--preset=NAME``) and its command line: a preset is the flags it stands for, and
the user's flags follow and override them. A wrong flag or value is one line (``cli.check_flags``); ``--help``
lists the experiment's own flags and the presets, one line each, and ``--help=env`` / ``--help=policy`` /
``--help=ray`` the fields of a nested config (the env's for the ``--env.type`` given), ``--help=all`` every flag
as LeRobot's own ``--help`` prints them."""

from __future__ import annotations

import difflib
import json
import textwrap
from typing import Any

import draccus
from lerobot.envs.configs import EnvConfig

from lerobot_blindfold.cli import Flag, FlagError, check_flags, config_flags, parse_error_line, split_args
from lerobot_blindfold.envs.configs import env_class
from lerobot_blindfold.experiments.config import (
    DERIVED_ENV_FIELDS,
    LEGACY_ENV_FIELDS,
    ExperimentConfig,
    game_env_types,
)

PROG = "lerobot-blindfold-experiment"


def _peg_split(k: int) -> list[str]:
    """peg-k<k>: train on the first k of the paper's five training shapes, test on the other shapes."""
    from lerobot_blindfold.peg.shapes import TRAIN_SHAPES

    return [f"--env.train_shapes={','.join(TRAIN_SHAPES[:k])}", "--env.unseen_shapes=rest"]


# Maze on levels 0:100, tested on levels from 1000 on: the CPU presets' split.
MAZE_100 = ["--env.type=blindfold_maze", "--env.train_levels=0:100", "--env.unseen_levels=1000:max"]

# The network and learning rate of the 2-CPU-core procgen presets: a small IMPALA on frames average-pooled to
# 32 px (3x faster steps; maze's walls, mouse and cheese and heist's keys and locks stay visible), LayerNorm
# before a GRU of 256 (without it the blindfolded clone's loss sat at its action prior, ln 4, for 2200 steps;
# with it the prior is left by ~600), 8-step windows (as fast as episode chunks and not worse: docs/measurements.md).
CPU_POLICY = ["--policy.history=8", "--policy.hidden_dim=256", "--policy.impala_channels=[8,16,16]",
              "--policy.optimizer_lr=1e-3", "--policy.feature_norm=true", "--policy.image_downsample=2",
              "--policy.train_memory=window"]
# The earlier CPU network (GRU of 128 on full 64 px frames, no LayerNorm): peg-cpu and sweep-radius were measured
# with it (docs/measurements.md) and keep it.
SMALL_POLICY = ["--policy.history=8", "--policy.hidden_dim=128", "--policy.impala_channels=[8,16,16]",
                "--policy.optimizer_lr=1e-3"]

# The paper's peg protocol (400 demonstrations per training shape and expert, 24 attempts per shape, a GRU of
# 1024 over a ResNet-10 of both wrist cameras and an MLP of the state, Gaussian head): a GPU job. The paper's
# batch of 1024 is of single transitions; ours are 32-step windows, so 64 of them hold 2048 transitions.
PEG_PAPER = [
    "--env.type=blindfold_peg", "--arms=[informed,blindfolded]", "--episodes_per_level=400", "--seeds=[0,1,2]",
    "--steps=20000", "--eval_points=5", "--batch_size=64", "--policy.history=32", "--policy.hidden_dim=1024",
    "--policy.optimizer_lr=3e-4", "--eval_episodes=24", "--eval_batch_size=24", "--policy.device=cuda",
    "--num_workers=8",
]


# Each preset is the list of flags it stands for; flags given on the command line come after and win.
PRESETS: dict[str, list[str]] = {
    # The README default: 2 CPU cores, <= 15 minutes after the set-up; both clones competent on their training
    # levels. Each arm trains 4 epochs of its own data (informed ~1400 steps, blindfolded ~4300: its
    # demonstrations are 3x longer), so neither is left at its action prior. Two checkpoints (2 and 4 epochs):
    # with 4 every run still selected its last one, and the evaluations cost ~1.5 minutes of the 15.
    "maze-quick": [
        *MAZE_100, "--arms=[informed,blindfolded]",
        "--episodes_per_level=4", "--seeds=[0,1,2]", "--epochs=4", "--eval_points=2", "--batch_size=16",
        *CPU_POLICY, "--eval_episodes=60", "--eval_batch_size=60",
    ],
    # maze-quick's data and network with 5 seeds, 6 epochs per arm and 5 checkpoints; a run stops once its
    # training-level score is 10/10 or has not improved for 2 checkpoints. Measured: 21 minutes on 2 cores, both
    # clones competent (informed 9.63, blindfolded 9.40 on training levels; docs/measurements.md).
    "maze-cpu": [
        *MAZE_100, "--arms=[informed,blindfolded]",
        "--episodes_per_level=4", "--seeds=[0,1,2,3,4]", "--epochs=6", "--eval_points=5", "--stop_patience=2",
        "--batch_size=16", *CPU_POLICY, "--eval_episodes=60", "--eval_batch_size=60",
    ],
    # Heist on 2 CPU cores: 3 demonstrations on each of 100 levels (informed ~32 steps each, blindfolded ~70),
    # 8 epochs per arm, 5 seeds. At 4 epochs the blindfolded clone was not competent (5.9 on 3 seeds; the figure
    # is 6); a probe of 8 epochs on its training levels only (seeds 0, 1: 4.2 / 4.8 at 4 epochs, 5.5 / 6.8 at 6,
    # 6.7 / 7.0 at 8; docs/measurements.md) set 8.
    "heist-cpu": [
        "--env.type=blindfold_heist", "--env.train_levels=0:100", "--env.unseen_levels=1000:max",
        "--arms=[informed,blindfolded]",
        "--episodes_per_level=3", "--seeds=[0,1,2,3,4]", "--epochs=8", "--eval_points=4", "--batch_size=16",
        *CPU_POLICY, "--eval_episodes=60", "--eval_batch_size=60",
    ],
    # The paper's Table 8 at its data size on 2 CPU cores: 100 levels x 20 demonstrations, BC, BC-ext (the informed
    # expert with as many demonstrations as give the blindfolded arm's total steps) and BF-BC, 5 seeds, 6
    # checkpoints (every third of an epoch). maze-quick's network; 2 epochs per arm, set from the training-level
    # curves at 10 per level (1 epoch there: informed 6.0, blindfolded 7.0; 2: 9.2, 9.2; 4: 9.9, 9.6), since 2
    # epochs at 20 per level are 4 at 10 in steps and frames and 4 epochs would not fit 3 hours on 2 cores;
    # `--expert_player=humanlike` for the people-like experts.
    "maze-table8": [
        *MAZE_100, "--arms=[informed,informed-ext,blindfolded]",
        "--episodes_per_level=20", "--seeds=[0,1,2,3,4]", "--epochs=2", "--eval_points=6", "--batch_size=16",
        *CPU_POLICY, "--eval_episodes=60", "--eval_batch_size=60",
    ],
    # A few minutes: the end-to-end test's preset.
    "maze-tiny": [
        "--env.type=blindfold_maze", "--env.train_levels=0:12", "--env.unseen_levels=1000:max",
        "--arms=[informed,blindfolded]",
        "--episodes_per_level=2", "--seeds=[0,1]", "--steps=30", "--eval_points=2", "--batch_size=4",
        "--policy.history=4", "--policy.hidden_dim=16", "--policy.impala_channels=[4,8,8]",
        "--policy.optimizer_lr=1e-3", "--eval_episodes=6", "--eval_batch_size=6",
        "--forecast=false",  # a pipeline check of a minute or two: a forecast would be a share of it
    ],
    # The paper's protocol (200 levels, 20 demonstrations per level, 10 seeds, its hyperparameters, 40 epochs as
    # its Table 8): a GPU job.
    "maze-paper": [
        "--env.type=blindfold_maze", "--env.train_levels=0:200", "--env.unseen_levels=250:max",
        "--arms=[informed,blindfolded]",
        "--episodes_per_level=20", "--seeds=[0,1,2,3,4,5,6,7,8,9]", "--epochs=40", "--eval_points=10",
        "--batch_size=256", "--policy.history=32", "--policy.hidden_dim=1024", "--policy.optimizer_lr=1e-5",
        "--eval_episodes=100", "--policy.device=cuda", "--num_workers=8",
    ],
    "heist-paper": [
        "--env.type=blindfold_heist", "--env.train_levels=0:200", "--env.unseen_levels=250:max",
        "--arms=[informed,blindfolded]",
        "--episodes_per_level=20", "--seeds=[0,1,2,3,4,5,6,7,8,9]", "--epochs=40", "--eval_points=10",
        "--batch_size=128", "--policy.history=32", "--policy.hidden_dim=1024", "--policy.optimizer_lr=1e-5",
        "--eval_episodes=100", "--policy.device=cuda", "--num_workers=8",
    ],
    # 100 levels with the BC-ext arm (paper Table 8).
    "maze-100": [
        "--env.type=blindfold_maze", "--env.train_levels=0:100", "--env.unseen_levels=250:max",
        "--arms=[informed,informed-ext,blindfolded]", "--episodes_per_level=20", "--seeds=[0,1,2,3,4]",
        "--epochs=40", "--eval_points=8", "--batch_size=256", "--policy.history=32", "--policy.hidden_dim=1024",
        "--policy.optimizer_lr=1e-5", "--eval_episodes=100", "--policy.device=cuda", "--num_workers=8",
    ],
    # Peg: train on k shapes, test on the rest (paper Figs. 6 and 8).
    **{f"peg-k{k}": [*PEG_PAPER, *_peg_split(k)] for k in (2, 3, 4, 5)},
    # Peg noise study (paper Table 2): train square, star; test plus, ellipse; 400 demonstrations per P level.
    "peg-noise": [
        *PEG_PAPER, "--env.train_shapes=square,star", "--env.unseen_shapes=plus,ellipse",
        "--arms=[informed,noise@100,noise@170,noise@200]", "--episodes_per_level=200",
    ],
    # Peg on 2 CPU cores: train hexagon and star (peg-k2's split), the paper's 400 demonstrations per shape, SERL's
    # short episodes (150 steps: the experts need 20-90), 64 px cameras pooled to 32 px into an IMPALA trained end
    # to end (no ImageNet trunk offline; a frozen random ResNet-10 never inserted the star), the mixture head (the
    # yaw command is bimodal), lr halved at 3k and 4.5k steps (constant lr left checkpoints swinging 6% -> 59% ->
    # 6% on the training shapes), 16 attempts per shape and checkpoint. Chosen on training-shape probes (docs/measurements.md).
    "peg-cpu": [
        "--env.type=blindfold_peg", *_peg_split(2), "--env.image_size=64", "--env.max_steps=150",
        "--arms=[informed,blindfolded]",
        "--episodes_per_level=400", "--seeds=[0,1,2,3,4]", "--steps=6000", "--eval_points=3", "--batch_size=16",
        *SMALL_POLICY, "--policy.action_head=gmm", "--policy.image_downsample=2",
        "--policy.lr_decay_steps=[3000,4500]", "--eval_episodes=16", "--eval_batch_size=32",
    ],
    # A few minutes on a CPU: the peg end-to-end test's preset (small images, short episodes, few steps).
    "peg-tiny": [
        "--env.type=blindfold_peg", "--env.train_shapes=square", "--env.unseen_shapes=circle",
        "--env.image_size=64",
        "--policy.image_encoder=resnet10", "--policy.freeze_image_encoder=true", "--policy.action_head=gmm",
        "--arms=[informed,blindfolded]", "--episodes_per_level=2", "--seeds=[0]",
        "--steps=6", "--eval_points=1", "--batch_size=2", "--policy.history=4", "--policy.hidden_dim=16",
        "--policy.optimizer_lr=1e-3", "--eval_episodes=2", "--eval_batch_size=2",
        "--forecast=false",  # a pipeline check, as maze-tiny
    ],
    # Beyond the paper: blindfold strength from none (a disc wider than the frame) to very small, with
    # maze-quick's settings per arm (about 45 minutes on 2 CPU cores).
    "sweep-radius": [
        *MAZE_100,
        "--arms=[informed,blindfolded@1.5,blindfolded@0.35,blindfolded@0.25,blindfolded@0.125,blindfolded@0.08]",
        "--episodes_per_level=4", "--seeds=[0,1,2]", "--steps=300", "--eval_points=2", "--batch_size=16",
        *SMALL_POLICY, "--eval_episodes=60", "--eval_batch_size=60",
    ],
}


# One line per preset for --help.
PRESET_SUMMARIES: dict[str, str] = {
    "maze-quick": "the default: informed vs blindfolded on 100 maze levels, 3 seeds, 4 epochs (~14 min on 2 CPU cores)",
    "maze-cpu": "maze-quick's data with 5 seeds, up to 6 epochs, stopped on a plateau (~21 min on 2 CPU cores)",
    "heist-cpu": "heist on 100 levels, 3 demonstrations each, 5 seeds, 8 epochs (2 CPU cores)",
    "maze-table8": "the paper's Table 8 on 2 CPU cores: BC, BC-ext, BF-BC, 100 maze levels x 20, 5 seeds (hours)",
    "maze-tiny": "a pipeline check: every stage on 12 levels for 30 steps (minutes); its scores measure nothing",
    "maze-paper": "the paper's maze protocol: 200 levels, 20 demonstrations each, 10 seeds, 40 epochs (a GPU job)",
    "heist-paper": "the paper's heist protocol: 200 levels, 20 demonstrations each, 10 seeds, 40 epochs (a GPU job)",
    "maze-100": "100 maze levels with the informed-ext arm (the paper's Table 8; a GPU job)",
    **{f"peg-k{k}": f"peg: train on {k} of the paper's shapes, test on the rest (its Figs. 6 and 8; a GPU job)"
       for k in (2, 3, 4, 5)},
    "peg-noise": "peg's noise study: the hole mask plus pixel noise 100, 170, 200 (the paper's Table 2; a GPU job)",
    "peg-cpu": "peg on 2 CPU cores: hexagon and star, 400 demonstrations each, 5 seeds, 6000 steps",
    "peg-tiny": "a pipeline check: peg end to end for 6 steps (minutes); its scores measure nothing",
    "sweep-radius": "beyond the paper: the local view's radius from none to very small (~45 min on 2 CPU cores)",
}

# What the paper measured for a preset's protocol, shown beside its results (results.md, scores.png): (where,
# {arm: (unseen-level score, its +-)}). Table 8: maze, 100 levels x 20 demonstrations, epoch 40, 10 seeds.
TABLE_8 = ("the paper's Table 8 (100 levels x 20 demonstrations, epoch 40, 10 seeds)",
           {"informed": (3.35, 0.29), "informed-ext": (3.65, 0.30), "blindfolded": (6.37, 0.47)})
PAPER_SCORES: dict[str, tuple[str, dict[str, tuple[float, float]]]] = {"maze-table8": TABLE_8, "maze-100": TABLE_8}

# The presets that check the pipeline (every stage runs, on tiny data for a few steps) and measure nothing, with
# the preset that measures the same game; the console and results.md say so beside their scores.
PIPELINE_CHECKS: dict[str, str] = {"maze-tiny": "maze-quick", "peg-tiny": "peg-cpu"}


def pipeline_check_note(preset: str) -> str | None:
    """The sentence the console and results.md give a pipeline-check preset's scores; None for other presets."""
    if preset not in PIPELINE_CHECKS:
        return None
    return (f"{preset} is a pipeline check: it runs every stage on tiny data for a few training steps, so its "
            f"scores measure nothing (--preset={PIPELINE_CHECKS[preset]} measures).")


# Before any preset: the experiment never pushes to the Hub. (draccus rebuilds the nested policy from its class
# defaults once any --policy.* flag is given, so this is a flag rather than the field's default.)
BASE_FLAGS = ["--policy.push_to_hub=false"]
DEVICES = ("cuda", "mps", "xpu", "cpu")  # LeRobot's order (lerobot.utils.device_utils.auto_select_torch_device)
DEVICE_ORDER = ", ".join(DEVICES)


def device_flag(flags: list[str]) -> tuple[str, bool]:
    """The --policy.device flag to put before the preset's and user's `flags`, and whether it was chosen here:
    the first device of `DEVICE_ORDER` this machine has, unless a flag names one (that one wins)."""
    given = [f.split("=", 1)[1] for f in flags if f.startswith("--policy.device=")]
    if given:
        return f"--policy.device={given[-1]}", False
    import torch

    # LeRobot's auto_select_torch_device without its log line (on a CPU a warning would come before a bad flag's
    # one-line error).
    available = {"cuda": torch.cuda.is_available, "mps": torch.backends.mps.is_available,
                 "xpu": torch.xpu.is_available, "cpu": lambda: True}
    return f"--policy.device={next(d for d in DEVICES if available[d]())}", True


def parse_args(argv: list[str]) -> ExperimentConfig:
    """``--preset=NAME`` expands to that preset's flags; the user's flags follow and override them. A ``--env.type``
    other than the preset's starts that env from its own defaults: the preset's ``--env.*`` flags are dropped.
    ``--help[=SECTION]`` prints the help and exits; a wrong flag or value exits with its one line."""
    preset = "maze-quick"
    for name, value in split_args(argv):
        if name == "preset" and value is not None:
            preset = value
    for arg in argv:
        _refuse_legacy_flag(arg)
    if preset not in PRESETS:
        near = difflib.get_close_matches(preset, PRESETS, n=1, cutoff=0.6)
        raise SystemExit(f"error: --preset={preset!r} is not valid; {f'did you mean {near[0]}? ' if near else ''}"
                         f"choose one of {sorted(PRESETS)} ({PROG} --help says what each is)")
    flags = PRESETS[preset]
    if any(a.startswith("--steps=") for a in argv) and not any(a.startswith("--epochs=") for a in argv):
        flags = [f for f in flags if not f.startswith("--epochs=")]  # the user's --steps beats the preset's epochs
    env_type = [a for a in argv if a.startswith("--env.type=")]
    if env_type and env_type[-1] not in flags:  # another env: the preset's settings were for its own
        flags = [f for f in flags if not f.startswith("--env.")]
    helps = [value or "" for name, value in split_args(argv) if name in ("help", "h")]
    if helps:
        print_help(helps[-1], preset, [f"--preset={preset}", *BASE_FLAGS, *flags, *_without_help(argv)])
        raise SystemExit(0)
    device, chosen_here = device_flag([*flags, *argv])
    args = [f"--preset={preset}", *BASE_FLAGS, device, *flags, *argv]
    try:
        check_flags(ExperimentConfig, argv, PROG, _help_for, chosen_by=args, choices={"env.type": game_env_types()})
        cfg = draccus.parse(ExperimentConfig, args=args)
        cfg.device_chosen_here = chosen_here  # not a field: the console says how the device was chosen
        return cfg
    except FlagError as err:
        raise SystemExit(f"error: {err}") from None
    except draccus.utils.ParsingError as err:  # draccus hides the config's own message behind its own
        raise SystemExit(f"error: {parse_error_line(err, f' ({PROG} --help says what each flag takes)')}") from None


def _without_help(argv: list[str]) -> list[str]:
    """``argv`` without its ``--help`` / ``-h`` and the section after one (``--help env``), for the help's values;
    the flags a help would not take (a typo beside --help) are left out too."""
    out, skip = [], False
    for arg in argv:
        if skip and not arg.startswith("-"):
            skip = False
            continue
        skip = arg in ("--help", "-h")
        if not skip and arg.split("=")[0] not in ("--help", "-h"):
            out.append(arg)
    try:
        check_flags(ExperimentConfig, out, PROG)
    except FlagError:
        return []
    return out


def _help_for(name: str) -> str:
    section = name.split(".")[0] if "." in name else ""
    if section in HELP_SECTIONS:
        return f"{PROG} --help={section} lists them"
    return f"{PROG} --help lists them"


# The nested configs' --help sections: what each is, in one line.
HELP_SECTIONS = {"env": "the game (LeRobot's env config)", "policy": "the policy every arm trains (blindfolded_bc)",
                 "ray": "the --launcher=ray settings"}
# Left out of the sections: the env's fields that follow from its others, and the policy's that lerobot-train sets
# from the dataset or that only a push to the Hub reads (the experiment never pushes).
HIDDEN = {*(f"env.{name}" for name in DERIVED_ENV_FIELDS),
          *(f"policy.{name}" for name in ("input_features", "output_features", "push_to_hub", "repo_id", "private",
                                          "tags", "license"))}


def print_help(section: str, preset: str, args: list[str]) -> None:
    """``--help`` (the experiment's flags and the presets), ``--help=env|policy|ray`` (one nested config's flags),
    ``--help=all`` (every flag, as LeRobot's --help scoped to the chosen types prints them)."""
    if section == "all":  # LeRobot's own --help, scoped to the chosen env and to blindfolded_bc
        from lerobot.configs.parser import print_scoped_help

        print_scoped_help(ExperimentConfig, [*args, "--policy.type=blindfolded_bc"])
        return
    if section and section not in HELP_SECTIONS:
        raise SystemExit(f"error: --help={section} is not a section; choose one of {['all', *HELP_SECTIONS]} "
                         f"(or --help alone)")
    try:
        flags = config_flags(ExperimentConfig, args, default=draccus.parse(ExperimentConfig, args=args))
    except (draccus.utils.ParsingError, ValueError):  # a wrong value beside --help: the fields' own defaults
        flags = config_flags(ExperimentConfig, args)
    if section:
        choice = flags.get(f"{section}.type")
        if choice is not None and section == "env":
            print(f"--env.type={choice.default}: {HELP_SECTIONS[section]}; values as --preset={preset} sets them")
            games = f"(another game's flags: --env.type=NAME --help=env; the games: {', '.join(game_env_types())})"
            print(textwrap.fill(games, LINE, subsequent_indent=" ", break_on_hyphens=False) + "\n")  # users' games too
        else:
            print(f"--{section}.<field>=VALUE: {HELP_SECTIONS[section]}; values as --preset={preset} sets them\n")
        _print_flags([f for n, f in flags.items() if n.startswith(f"{section}.") and n != f"{section}.type"
                      and n not in HIDDEN])
        return
    print(f"usage: {PROG} [--preset=NAME] [--FIELD=VALUE ...]  (--help=env|policy|ray|all for more)\n")
    print("Record each arm's demonstrations, train blindfolded_bc on each arm and seed through lerobot-train, "
          "evaluate every\ncheckpoint on the training and unseen suites, write results.json, results.md and plots "
          "to --output_dir.\nRerunning the same command resumes from what is there.\n")
    print("presets (--preset=NAME; any flag after it overrides its values):")
    width = max(map(len, PRESETS)) + 2
    for name in PRESETS:
        print(f"  {name:<{width}}{PRESET_SUMMARIES[name]}")
    print(f"\nflags (values as --preset={preset} sets them):")
    top = [f for f in flags.values() if "." not in f.name and not f.nested]
    if flags["output_dir"].default is None:
        flags["output_dir"].default = f"outputs/experiments/{preset}"
    _print_flags(top)
    print("\nnested configs, as LeRobot nests them:")
    # "--help=SECTION" first: a long line is cut at its end
    rows = [Flag(f"env.type={flags['env.type'].default}", doc=f"--help=env lists its --env.<field>=VALUE flags; "
                 f"{HELP_SECTIONS['env']}: one of {', '.join(game_env_types())}")]
    rows += [Flag(f"{name}.<field>=VALUE", doc=f"--help={name} lists them; {what}") for name, what in HELP_SECTIONS.items()
             if name != "env"]
    _print_flags(rows, values=False)


LINE = 120  # characters of a help line; a longer summary is cut at a word (--help=all has every word)


def _print_flags(flags: list[Flag], values: bool = True) -> None:
    shown = [(f"--{f.name}={_shown(f.default)}" if values else f"--{f.name}", f.summary.replace("``", ""))
             for f in flags]
    width = min(34, max((len(left) for left, _ in shown), default=0)) + 2
    for left, summary in shown:
        line = f"  {left:<{width}}{summary}" if len(left) <= width - 2 else f"  {left}  {summary}"
        if len(line) > LINE:
            line = line[: line.rfind(" ", 0, LINE - 3)].rstrip(",;:(") + " ..."
        print(line)


def _shown(value: Any) -> str:
    """A value as it is written on the command line (YAML), shortened to one column."""
    value = draccus.encode(value)
    text = "null" if value is None else str(value).lower() if isinstance(value, bool) else (
        json.dumps(value, separators=(",", ":")) if isinstance(value, (list, dict)) else str(value))
    return text if len(text) <= 30 else text[:27] + "..."


def _refuse_legacy_flag(arg: str) -> None:
    """The experiment's env flags before it took LeRobot's ``--env.*`` (``--game``, ``--train_levels``, ...): a
    one-line error naming the flag to write instead."""
    name, _, value = arg.removeprefix("--").partition("=")
    if name == "game":
        try:
            new = f"--env.type={EnvConfig.get_choice_name(env_class(value))}"
        except ValueError:
            new = f"--env.type=<one of {game_env_types()}>"
    elif name in LEGACY_ENV_FIELDS:
        new = f"--env.{LEGACY_ENV_FIELDS[name]}={value}"
    else:
        return
    raise SystemExit(f"error: --{name}={value} is now {new} (the experiment takes its env as LeRobot does: "
                     "--env.type=..., --env.<field>=...)")
