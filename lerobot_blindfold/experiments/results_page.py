"""``lerobot-blindfold-results``: the results page, written from small summaries of real runs.

    lerobot-blindfold-results add outputs/experiments/maze-quick [--wall=12m25s --commit=... --machine=...]
    lerobot-blindfold-results render            # docs/results.md and the marked blocks of README.md, docs/*.md
    lerobot-blindfold-results render --check    # exit 1, naming each file that is not what render writes

``add`` keeps an experiment's ``results.json`` as ``docs/results/<preset>[-<label>]-<commit>.json``: the results
without the run's paths, plus where they came from (``provenance``: the commit, the machine, the device, the
command, the wall time; an experiment records its own, older runs take them as flags). ``render`` writes
``docs/results.md``, one section per summary with the experiment's own report (``report.markdown``), and fills
every ``<!-- results:NAME -->`` ... ``<!-- /results -->`` block of the README and the docs with NAME's short table
(``<!-- results:scaling -->``: the maze runs by demonstrations per level, ``scaling.py``, which also draws
``docs/results/scaling.png``).
Nothing on the page is typed by hand, so no number on it can drift from its run (tests/test_results_page.py
checks that the committed page is what ``render`` writes, and that each stored comparison is the one its stored
episodes give).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any

from lerobot_blindfold.experiments.scaling import FIGURE, SCALING_BLOCK, draw_scaling, render_scaling_block

REPO = Path(__file__).resolve().parents[2]
SUMMARIES = Path("docs/results")
PAGE = Path("docs/results.md")
BLOCK = re.compile(r"(<!-- results:(?P<name>[\w.+-]+) -->\n)(?P<body>.*?)(<!-- /results -->)", re.S)
_WALL = re.compile(r"^(?:(?P<h>\d+)h)?(?:(?P<m>\d+)m)?(?:(?P<s>\d+(?:\.\d+)?)s?)?$")


# -- where a run came from --------------------------------------------------------------------------------------
def machine_text() -> str:
    """This machine as a results table names it: CPU model, the cores this process may use, its vector unit."""
    model, flags = platform.processor() or platform.machine(), ""
    try:
        info = Path("/proc/cpuinfo").read_text()
        model = re.search(r"^model name\s*:\s*(.+)$", info, re.M).group(1).strip()  # type: ignore[union-attr]
        flags = re.search(r"^flags\s*:\s*(.+)$", info, re.M).group(1)  # type: ignore[union-attr]
    except (OSError, AttributeError):
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    vector = " with AVX-512" if "avx512f" in flags.split() else " with AVX2" if "avx2" in flags.split() else ""
    return f"{cores} cores of {'an' if model[:1].upper() in 'AEIOU' else 'a'} {model}{vector}"


def commit_text() -> str:
    """The package's git commit (``+changes`` when tracked files differ from it), or its version outside git."""
    try:
        head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short=7", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True).stdout.strip()
        return head + ("+changes" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        from importlib.metadata import PackageNotFoundError, version

        try:
            return f"v{version('lerobot-blindfold')}"
        except PackageNotFoundError:
            return "unknown"


def provenance(argv: list[str], wall_s: float, device: str, commit: str | None = None) -> dict[str, Any]:
    """What ``results.json`` records of its run: the commit (``commit``: read when the run started; else now),
    machine, device, command and wall time."""
    import shlex

    return {"commit": commit or commit_text(), "machine": machine_text(), "device": device,
            "command": shlex.join(["lerobot-blindfold-experiment", *argv]), "wall_s": round(wall_s, 1),
            "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d")}


def parse_wall(text: str) -> float:
    """``12m25s``, ``1h7m``, ``745`` (seconds) -> seconds."""
    m = _WALL.match(text.strip())
    if not text.strip() or not m or not any(m.groups()):
        raise ValueError(f"--wall={text!r} is not a duration; write it as 12m25s, 1h7m or 745 (seconds)")
    return 3600 * int(m["h"] or 0) + 60 * int(m["m"] or 0) + float(m["s"] or 0)


def wall_text(seconds: float) -> str:
    s = round(seconds)
    h, m, s = s // 3600, s // 60 % 60, s % 60
    return f"{h} h {m} min {s} s" if h else f"{m} min {s} s"


# -- summaries ---------------------------------------------------------------------------------------------------
def summarize(out: Path, label: str | None = None, **given: Any) -> tuple[str, dict[str, Any]]:
    """``(name, summary)`` of the experiment in ``out``: its ``results.json`` without paths, with its provenance
    (what the run recorded, or ``given``: commit, machine, device, command, wall_s, date; given ones win)."""
    path = out / "results.json"
    if not path.is_file():
        raise ValueError(f"{out} has no results.json: pass the --output_dir of a finished experiment")
    data = json.loads(path.read_text())
    prov = {**data.pop("provenance", {}), **{k: v for k, v in given.items() if v is not None}}
    missing = [k for k in ("commit", "machine", "command", "wall_s") if not prov.get(k)]
    if missing:
        flags = ", ".join(f"--{k.removesuffix('_s')}" for k in missing)
        raise ValueError(f"{path} does not record its {', '.join(missing)} (written before runs kept them); "
                         f"pass {flags}")
    prov.setdefault("device", data["config"].get("policy", {}).get("device", "cpu"))
    player = data["config"].get("expert_player", "optimal")
    label = label if label is not None else ("" if player == "optimal" else player)
    prov["label"] = label
    data["output_dir"] = ""
    data["config"] = {**data["config"], "output_dir": None}
    # the command as a reader reruns it: without the folder it wrote into (this machine's path)
    prov["command"] = shlex.join(a for a in shlex.split(str(prov["command"])) if not a.startswith("--output_dir="))
    for arm in data["arms"].values():
        arm["dataset"] = Path(arm["dataset"]).name  # the folder's name under data/, not this machine's path
    commit = str(prov["commit"]).split("+")[0]
    name = "-".join(x for x in (data["preset"], label, commit) if x)
    return name, {"provenance": prov, "results": data}


def load_summaries(repo: Path = REPO) -> dict[str, dict[str, Any]]:
    """Every summary in ``docs/results/``, by name (its file's stem), in the page's order."""
    found = {p.stem: json.loads(p.read_text()) for p in sorted((repo / SUMMARIES).glob("*.json"))}
    return dict(sorted(found.items(), key=lambda kv: (kv[1]["results"]["preset"], kv[1]["provenance"]["label"],
                                                      kv[1]["provenance"].get("date", ""), kv[0])))


def results_of(summary: dict[str, Any]) -> Any:
    from lerobot_blindfold.experiments.results import Results

    return Results.from_json(summary["results"])


# -- rendering ---------------------------------------------------------------------------------------------------
def _where(name: str, summary: dict[str, Any]) -> str:
    p = summary["provenance"]
    when = f", {p['date']}" if p.get("date") else ""
    note = f" ({p['wall_note']})" if p.get("wall_note") else ""
    return (f"`{p['command']}` at {p['commit']}{when}; {p['machine']}, device {p['device']}; wall "
            f"{wall_text(p['wall_s'])}{note} ([summary](results/{name}.json))")


def render_page(summaries: dict[str, dict[str, Any]]) -> str:
    from lerobot_blindfold.experiments.report import markdown

    lines = ["# Results", "",
             "Every measured run kept in `docs/results/` (one small JSON each: the experiment's `results.json` "
             "without paths, with its commit, machine, command and wall time). This page is written by "
             "`lerobot-blindfold-results render`; do not edit it by hand (tests/test_results_page.py checks it). "
             "Runs repeat to the last digit on one machine type only.", ""]
    lines += ["| run | arm | train score | unseen score | unseen vs the best baseline |",
              "| --- | --- | ---: | ---: | --- |"]
    for name, s in summaries.items():
        r = results_of(s)
        rows = [(arm, a.final, next((c.short(r.score.unit) for k, c in r.unseen_vs_best_baseline.items()
                                     if k.startswith(f"{arm} - ")), "")) for arm, a in r.arms.items()]
        if r.best_baseline:
            rows.append((f"{r.best_baseline} (best baseline)", r.baselines[r.best_baseline].final, ""))
        for i, (arm, final, versus) in enumerate(rows):
            tr, un = final[r.train_suite], final[r.unseen_suite]
            lines.append(f"| {f'[{name}](#{name})' if i == 0 else ''} | {arm} | {tr[0]:.2f} ± {tr[1]:.2f} | "
                         f"{un[0]:.2f} ± {un[1]:.2f} | {versus} |")
    for name, s in summaries.items():
        report = re.sub(r"^## ", "### ", markdown(results_of(s)), flags=re.M)
        lines += ["", f"## {name}", "", _where(name, s), "", report]
    return "\n".join(lines) + "\n"


def render_block(name: str, summary: dict[str, Any]) -> str:
    """NAME's short table for a README or docs page: each arm and baseline on both suites, the comparisons."""
    r = results_of(summary)
    train, unseen, unit = r.train_suite, r.unseen_suite, r.score.unit
    lines = [f"| arm | {train.replace('_', ' ')} | {unseen.replace('_', ' ')} | unseen vs informed | "
             f"unseen vs best baseline ({r.best_baseline}) |", "| --- | ---: | ---: | --- | --- |"]
    for arm, a in r.arms.items():
        vs_inf = next((c.short(unit) for k, c in r.unseen_comparisons.items() if k == f"{arm} - informed"), "")
        vs_base = next((c.short(unit) for k, c in r.unseen_vs_best_baseline.items() if k.startswith(f"{arm} - ")),
                       "")
        lines.append(f"| {arm} | {a.final[train][0]:.2f} ± {a.final[train][1]:.2f} | "
                     f"{a.final[unseen][0]:.2f} ± {a.final[unseen][1]:.2f} | {vs_inf} | {vs_base} |")
    for kind, b in r.baselines.items():
        lines.append(f"| {kind} (untrained) | {b.final[train][0]:.2f} ± {b.final[train][1]:.2f} | "
                     f"{b.final[unseen][0]:.2f} ± {b.final[unseen][1]:.2f} | | |")
    seeds = len(r.config["seeds"])
    lines += ["", f"Mean ± std over {seeds} seeds; {_where(name, summary).replace('](results/', '](docs/results/')}"]
    return "\n".join(lines) + "\n"


def _fill_blocks(text: str, summaries: dict[str, dict[str, Any]], where: Path) -> str:
    def fill(m: re.Match) -> str:
        name = m["name"]
        if name == SCALING_BLOCK:  # the kept maze runs by demonstrations per level (scaling.py)
            body = render_scaling_block(summaries)
        elif name not in summaries:
            raise ValueError(f"{where}: <!-- results:{name} --> names no summary; choose one of {list(summaries)}")
        else:
            body = render_block(name, summaries[name])
        if where.parent.name == "docs":  # a docs page links its summaries relative to docs/
            body = body.replace("](docs/results/", "](results/")
        return m.group(1) + body + m.group(4)

    return BLOCK.sub(fill, text)


def rendered(repo: Path = REPO) -> dict[Path, str]:
    """What ``render`` writes: the results page and every file with a results block, by path."""
    summaries = load_summaries(repo)
    out = {repo / PAGE: render_page(summaries)}
    for path in [repo / "README.md", *sorted((repo / "docs").glob("*.md"))]:
        if path.is_file() and path != repo / PAGE:
            text = path.read_text()
            if BLOCK.search(text):
                out[path] = _fill_blocks(text, summaries, path.relative_to(repo))
    return out


# -- the command ---------------------------------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="lerobot-blindfold-results", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    add = sub.add_parser("add", help="keep an experiment's results as docs/results/<name>.json")
    add.add_argument("output_dir", type=Path, help="a finished experiment's --output_dir")
    add.add_argument("--wall", help="its wall time as measured (12m25s); default: what the run recorded")
    add.add_argument("--wall_note", help="how the wall was taken, e.g. 'shared cores'")
    add.add_argument("--commit", help="the commit it ran at; default: what the run recorded")
    add.add_argument("--machine", help="e.g. '2 cores of an AMD EPYC with AVX-512'; default: what the run recorded")
    add.add_argument("--command", help="the command as run; default: what the run recorded")
    add.add_argument("--date", help="YYYY-MM-DD; default: what the run recorded")
    add.add_argument("--label", help="a word between preset and commit in its name (default: the expert player "
                                     "where it is not optimal)")
    add.add_argument("--repo", type=Path, default=REPO, help=argparse.SUPPRESS)
    render = sub.add_parser("render", help="write docs/results.md and the results blocks of README.md, docs/*.md")
    render.add_argument("--check", action="store_true", help="write nothing; exit 1 if a file is not as rendered")
    render.add_argument("--repo", type=Path, default=REPO, help=argparse.SUPPRESS)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.cmd == "add":
            name, summary = summarize(
                args.output_dir, args.label, commit=args.commit, machine=args.machine, command=args.command,
                date=args.date, wall_note=args.wall_note, wall_s=parse_wall(args.wall) if args.wall else None)
            target = args.repo / SUMMARIES / f"{name}.json"
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(json.dumps(summary, indent=1) + "\n")
            print(f"kept {target}; run `lerobot-blindfold-results render` to write the pages")
            return 0
        pages = rendered(args.repo)
    except ValueError as err:
        raise SystemExit(f"error: {err}") from None
    stale = [p for p, text in pages.items() if not p.is_file() or p.read_text() != text]
    if args.check:
        for p in stale:
            print(f"{p.relative_to(args.repo)} is not what `lerobot-blindfold-results render` writes", file=sys.stderr)
        return 1 if stale else 0
    for p in stale:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(pages[p])
        print(f"wrote {p.relative_to(args.repo)}")
    figure = draw_scaling(load_summaries(args.repo), args.repo / FIGURE)
    if figure is not None:
        print(f"drew {figure.relative_to(args.repo)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
