"""The documentation's commands and links stay honest.

* Every command in README.md, docs/*.md and examples/*.md (fenced ``bash`` blocks, and inline code that starts
  with a command) that runs one of the package's console scripts, or LeRobot's `lerobot-record`,
  `lerobot-train` or `lerobot-eval`, uses only flags that command's ``--help`` lists. Each command's help is
  asked with the command's own choices (`--env.type=...`, `--robot.inner.type=...`, the experiment's
  `--preset=...`, a sub-command), so the nested flags of the chosen types are listed too (draccus prints them).
* Every relative link (and image) in those files points at a file in the repository, and a `#anchor` into a
  Markdown file names one of its headings.

The help texts come from two Python processes run side by side, one for this package's commands and one for
LeRobot's: each imports its commands' `main`s once (torch and LeRobot once), then calls one in a fork of itself
for each help request.
"""

from __future__ import annotations

import functools
import json
import re
import shlex
import subprocess
import sys
import tomllib
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), *sorted((ROOT / "examples").glob("*.md"))]

# How each command lists its flags. "help": the argument that makes it print every flag it takes (the
# experiment's plain --help is a summary; --help=all is draccus' full list). "choices": flags whose values pick
# a config type, passed along with the help request. "subcommand": the first positional picks a sub-parser.
# "path_fields": LeRobot's `--<field>.path=...` (a pretrained config to load; `__get_path_fields__`), which its
# parser takes out before draccus sees the rest, so help never lists it.
TYPE_CHOICE = r"--(?:[\w]+\.)*type"
CLIS: dict[str, dict] = {
    "lerobot-blindfold-experiment": {"help": "--help=all", "choices": rf"{TYPE_CHOICE}|--preset"},
    "lerobot-blindfold-record": {"help": "--help", "choices": TYPE_CHOICE},
    "lerobot-blindfold-metrics": {"help": "--help"},
    "lerobot-blindfold-serve": {"help": "--help"},
    "lerobot-blindfold-demo": {"help": "--help"},
    "lerobot-blindfold-calibrate": {"help": "--help", "subcommand": True},
    "lerobot-blindfold-fetch-assets": {"help": None},  # takes no arguments (it would fetch, not print help)
    "lerobot-blindfold-results": {"help": "--help", "subcommand": True},
    "lerobot-record": {"help": "--help", "choices": TYPE_CHOICE, "path_fields": {"policy"}},
    "lerobot-train": {"help": "--help", "choices": TYPE_CHOICE, "path_fields": {"policy", "reward_model"}},
    "lerobot-eval": {"help": "--help", "choices": TYPE_CHOICE, "path_fields": {"policy"}},
}
PROGRAM = re.compile(r"(?:\.venv/bin/)?(lerobot-[\w-]+)")
SHELL_BLOCK = re.compile(r"^(\s*)```(bash|sh|shell|console)\s*$")
PLACEHOLDER = re.compile(r"^(?:[A-Z][A-Z0-9_]*|.*\.\.\..*|<.*>)$")  # NAME, ..., <the copy>


@dataclass(frozen=True)
class Command:
    file: str  # relative to the repository
    line: int
    program: str  # the console script's name
    args: tuple[str, ...]

    @property
    def where(self) -> str:
        return f"{self.file}:{self.line}"


# ---------------------------------------------------------------------------------------------------------------
# Finding the commands


def _strip_comment(line: str) -> str:
    """`line` without its shell comment: a `#` outside quotes at the start of a word."""
    quote = None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i]
    return line


def _split(text: str) -> list[list[str]]:
    """The simple commands of a shell line (split at `&&`, `||`, `;`, `|`), each as its words."""
    lex = shlex.shlex(text, posix=True, punctuation_chars=True)
    lex.whitespace_split = True
    lex.commenters = ""
    commands: list[list[str]] = [[]]
    for token in lex:
        if token in {"&&", "||", ";", "|", "&"}:
            commands.append([])
        else:
            commands[-1].append(token)
    return [c for c in commands if c]


def _commands_in(text: str, file: str, line: int) -> Iterator[Command]:
    for words in _split(text):
        while words and re.fullmatch(r"\w+=\S*", words[0]):  # VAR=value before the program
            words = words[1:]
        if not words:
            continue
        m = PROGRAM.fullmatch(words[0])
        if m and (m.group(1) in CLIS or m.group(1).startswith("lerobot-blindfold")):
            yield Command(file, line, m.group(1), tuple(words[1:]))


def _shell_lines(lines: list[str]) -> Iterator[tuple[int, str]]:
    """(first line number, logical line) of every fenced shell block, continuation lines joined."""
    i = 0
    while i < len(lines):
        m = SHELL_BLOCK.match(lines[i])
        i += 1
        if not m:
            continue
        buffer, start = "", None
        while i < len(lines) and lines[i].strip() != "```":
            text = _strip_comment(lines[i]).rstrip()
            start = i + 1 if start is None else start
            if text.endswith("\\"):
                buffer += text[:-1] + " "
            else:
                yield start, buffer + text
                buffer, start = "", None
            i += 1
        if buffer:
            yield start, buffer
        i += 1


def _prose(lines: list[str]) -> Iterator[tuple[int, str]]:
    """(line number, text) of the lines outside fenced blocks."""
    fenced = False
    for n, line in enumerate(lines, 1):
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        if not fenced:
            yield n, line


def _inline_code(lines: list[str]) -> Iterator[tuple[int, str]]:
    """(line number, content) of every inline code span outside fenced blocks (a span may wrap lines)."""
    numbered = list(_prose(lines))
    text = "\n".join(line for _, line in numbered)
    starts = [0]
    for _, line in numbered:
        starts.append(starts[-1] + len(line) + 1)
    for m in re.finditer(r"(?<!`)`([^`]+)`(?!`)", text):
        index = next(k for k in range(len(numbered)) if starts[k + 1] > m.start())
        yield numbered[index][0], " ".join(m.group(1).split())


@functools.cache
def doc_commands() -> tuple[Command, ...]:
    found: list[Command] = []
    for path in DOCS:
        lines = path.read_text(encoding="utf-8").splitlines()
        rel = str(path.relative_to(ROOT))
        for line, text in _shell_lines(lines):
            found.extend(_commands_in(text, rel, line))
        for line, code in _inline_code(lines):
            if PROGRAM.match(code) and " " in code:
                found.extend(_commands_in(code, rel, line))
    return tuple(found)


def _flags(cmd: Command) -> list[str]:
    """The `--flag` names a command uses (up to a bare `--`)."""
    names = []
    for word in cmd.args:
        if word == "--":
            break
        if word.startswith("--") and len(word) > 2:
            names.append(word.split("=", 1)[0])
    return names


def _help_argv(cmd: Command) -> tuple[str, ...]:
    """What to pass with --help so that the help lists the flags of the command's chosen types."""
    spec = CLIS[cmd.program]
    argv: list[str] = []
    if spec.get("subcommand"):
        positional = [w for w in cmd.args if not w.startswith("-")][:1]
        argv += positional
    if "choices" in spec:
        for word in cmd.args:
            name, _, value = word.partition("=")
            if value and re.fullmatch(spec["choices"], name) and not PLACEHOLDER.match(value):
                argv.append(word)
    return (*argv, spec["help"])


# ---------------------------------------------------------------------------------------------------------------
# Asking the commands for their flags

_HELPER = r"""
import contextlib, io, json, os, sys, traceback
from importlib.metadata import entry_points
requests = json.loads(sys.argv[1])  # [[program, argv], ...]
scripts = {e.name: e for e in entry_points(group="console_scripts")}
mains = {name: scripts[name].load() for name in sorted({name for name, _ in requests})}
answers = []
for name, argv in requests:  # each in a fork of this process: a parse leaves state behind (draccus' choices)
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(read)
        sys.argv = [name, *argv]
        out, code = io.StringIO(), 0
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            try:
                mains[name]()
            except SystemExit as e:
                code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
            except BaseException:
                code = -1
                traceback.print_exc()
        with os.fdopen(write, "w") as pipe:
            pipe.write(json.dumps({"code": code, "text": out.getvalue()}))
        os._exit(0)
    os.close(write)
    with os.fdopen(read) as pipe:
        answers.append(json.loads(pipe.read()))
    os.waitpid(pid, 0)
print("\n@@HELP@@" + json.dumps(answers))
"""


def _ask(requests: list[tuple[str, tuple[str, ...]]]) -> dict[tuple[str, tuple[str, ...]], tuple[int, str]]:
    """(program, argv) -> (exit code, output) of each request, from one process that imports the programs once."""
    proc = subprocess.run([sys.executable, "-c", _HELPER, json.dumps(requests)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    if "@@HELP@@" not in proc.stdout:
        raise AssertionError(f"the help helper failed (rc {proc.returncode}):\n{proc.stderr[-3000:]}")
    answers = json.loads(proc.stdout.rsplit("@@HELP@@", 1)[1])
    return {req: (a["code"], a["text"]) for req, a in zip(requests, answers)}


def accepted_flags(help_text: str) -> set[str]:
    """The flags of an argparse/draccus help text: every `--flag` of its usage block (which lists every option,
    unlike the descriptions, whose prose may name flags of other commands)."""
    start = help_text.find("usage:")
    if start < 0:
        return set()
    usage = help_text[start:].split("\n\n", 1)[0]
    return {f.rstrip(".") for f in re.findall(r"(?<![\w-])--[A-Za-z0-9][\w.\-]*", usage)}


@pytest.fixture(scope="session")
def helps() -> dict[tuple[str, tuple[str, ...]], tuple[int, str]]:
    """(program, help argv) -> (exit code, help text), for every command the docs use. This package's commands
    share one process and LeRobot's share another (so theirs find this package's plugins as they do alone)."""
    groups: dict[bool, set[tuple[str, tuple[str, ...]]]] = {}
    for cmd in doc_commands():
        if cmd.program in CLIS and CLIS[cmd.program]["help"] is not None:
            groups.setdefault(cmd.program.startswith("lerobot-blindfold"), set()).add((cmd.program, _help_argv(cmd)))
    with ThreadPoolExecutor(max_workers=2) as pool:
        futures = [pool.submit(_ask, sorted(requests)) for requests in groups.values()]
        return {key: answer for f in futures for key, answer in f.result().items()}


# ---------------------------------------------------------------------------------------------------------------
# The tests


def test_the_known_commands_are_the_packages_console_scripts():
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    ours = {name for name in CLIS if name.startswith("lerobot-blindfold")}
    assert ours == set(scripts), "CLIS must name every console script of pyproject.toml (and no other)"


def test_the_docs_have_commands_to_check():
    programs = {cmd.program for cmd in doc_commands()}
    for program in ("lerobot-blindfold-experiment", "lerobot-blindfold-record", "lerobot-record", "lerobot-train"):
        assert program in programs, f"no {program} command found in the docs: is the extraction broken?"
    readme = [c for c in doc_commands() if c.file == "README.md" and c.program == "lerobot-blindfold-experiment"]
    assert any(c.args == ("--preset=maze-quick",) for c in readme)


def test_extraction():
    text = "```bash\nA=1 .venv/bin/lerobot-blindfold-record --env.type=x \\\n    --y=1  # a 'comment'\n```\n"
    lines = text.splitlines()
    (cmd,) = [c for line, t in _shell_lines(lines) for c in _commands_in(t, "f.md", line)]
    assert (cmd.line, cmd.program, cmd.args) == (2, "lerobot-blindfold-record", ("--env.type=x", "--y=1"))
    assert _flags(Command("f", 1, "lerobot-blindfold-serve", ("--a=1", "--b", "c", "--", "--d"))) == ["--a", "--b"]
    assert accepted_flags("usage: x [-h] [--a.b int] --c C\n  [--d.]\n\n  --e  prose --f") == {"--a.b", "--c", "--d"}


# Config types whose --help raises, so that a command choosing them cannot have its flags checked: each entry an
# expected failure (strict: once the help works, the entry must go).
KNOWN_BROKEN_HELP: dict[str, str] = {}  # a CLI whose --help is broken upstream: its value -> why (xfail)


def _check(cmd: Command, helps: dict) -> list[str]:
    """What is wrong with one command's flags (empty: nothing)."""
    spec = CLIS[cmd.program]
    if spec["help"] is None:
        return [f"{cmd.where}: {cmd.program} takes no flags, got {flag}" for flag in _flags(cmd)]
    code, text = helps[(cmd.program, _help_argv(cmd))]
    accepted = accepted_flags(text)
    if code != 0 or not accepted:
        return [f"{cmd.where}: `{cmd.program} {' '.join(_help_argv(cmd))}` failed (exit {code}): {text.strip()[-600:]}"]
    bad = []
    for flag in _flags(cmd):
        if flag.endswith(".path") and flag[2:].removesuffix(".path") in spec.get("path_fields", ()):
            continue
        if flag not in accepted:
            bad.append(f"{cmd.where}: {cmd.program} does not accept {flag}")
    return bad


@pytest.mark.parametrize("cmd", [c for c in doc_commands() if c.program in CLIS],
                         ids=lambda c: f"{c.where} {c.program}")
def test_every_documented_flag_is_accepted(cmd, helps, request):
    for word in _help_argv(cmd):
        reason = KNOWN_BROKEN_HELP.get(word.partition("=")[2])
        if reason:
            request.applymarker(pytest.mark.xfail(strict=True, reason=reason))
    bad = _check(cmd, helps)
    assert not bad, "\n".join(bad)


def test_unknown_blindfold_commands():
    unknown = [f"{c.where}: {c.program}" for c in doc_commands() if c.program not in CLIS]
    assert not unknown, "commands that are not console scripts of this package:\n" + "\n".join(unknown)


# Links ----------------------------------------------------------------------------------------------------------

LINK = re.compile(r"!?\[(?:[^\]\[]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")


def github_slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped (not `-` or `_`), spaces to hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading.strip())  # a link's text only
    text = re.sub(r"[^\w\- ]", "", text.lower())
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    for _, line in _prose(path.read_text(encoding="utf-8").splitlines()):
        m = re.match(r"#{1,6}\s+(.*?)\s*#*\s*$", line)
        if not m:
            continue
        slug = github_slug(m.group(1))
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def _links(path: Path) -> Iterator[tuple[int, str]]:
    """(line number, target) of every Markdown link and image outside code (a code span may wrap lines)."""
    numbered = list(_prose(path.read_text(encoding="utf-8").splitlines()))
    text = "\n".join(line for _, line in numbered)
    text = re.sub(r"(?<!`)`[^`]+`(?!`)", lambda m: re.sub(r"[^\n]", " ", m.group(0)), text)  # keeps the lines
    for m in LINK.finditer(text):
        yield numbered[text.count("\n", 0, m.start())][0], m.group(1)


def test_relative_links_point_at_files():
    bad = []
    for path in DOCS:
        rel = path.relative_to(ROOT)
        for n, target in _links(path):
            if re.match(r"[a-z][a-z0-9+.-]*:", target):  # https:, mailto:
                continue
            file, _, anchor = target.partition("#")
            dest = (path.parent / file).resolve() if file else path
            if ROOT not in dest.parents and dest != ROOT:
                bad.append(f"{rel}:{n}: {target} leaves the repository")
            elif not dest.exists():
                bad.append(f"{rel}:{n}: {target} does not exist")
            elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                bad.append(f"{rel}:{n}: {target}: no heading of {dest.relative_to(ROOT)} has the anchor #{anchor}")
    assert not bad, "\n".join(bad)


def test_github_slug():
    assert github_slug("In people's browsers: `lerobot-serve`") == "in-peoples-browsers-lerobot-serve"
    assert github_slug("What the GRU trains on: windows (`--policy.train_memory`)") == (
        "what-the-gru-trains-on-windows---policytrain_memory")
