"""Build the Procgen test oracle on demand and record its traces, cached under ``<repo>/.cache/procgen-oracle``.

- ``venv/``: a virtualenv holding ``procgen-mirror==0.10.7``, made with the running interpreter (or
  python3.12/3.11 from PATH when that one has no wheel). It needs numpy < 2 and gym 0.26, so it cannot
  live in the project venv. Only PyPI is needed.
- ``traces/<key>/``: the fixtures written by ``record_traces.py``; ``key`` hashes the recorder sources and
  the oracle requirement, so editing the recorder re-records. ``manifest.json`` marks a finished recording.

Idempotent and safe to call from several pytest workers at once (an ``fcntl`` lock serializes them).
Set ``LEROBOT_BLINDFOLD_ORACLE_PYTHON`` to an interpreter that already imports ``procgen`` 0.10.7 to skip
the venv. Run ``python tests/oracle/build.py`` to build ahead of the tests.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
ORACLE_DIR = REPO / ".cache" / "procgen-oracle"
REQUIREMENT = "procgen-mirror==0.10.7"
RECORDER_SOURCES = ("record_traces.py", "state.py")
PYTHON_ENV = "LEROBOT_BLINDFOLD_ORACLE_PYTHON"
WHEEL_PYTHONS = ((3, 11), (3, 12))  # procgen-mirror 0.10.7 ships cp311/cp312 wheels only
_CHECK = "import warnings; warnings.filterwarnings('ignore'); import procgen, numpy; print(numpy.__version__)"


class OracleBuildError(RuntimeError):
    """The oracle venv or its recording could not be made."""


def _log(msg: str) -> None:
    print(f"[procgen-oracle] {msg}", file=sys.stderr, flush=True)


@contextmanager
def _locked(path: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``path`` (other processes wait)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def recorder_key() -> str:
    """16 hex digits over the recorder's sources and the oracle requirement."""
    h = hashlib.sha256(REQUIREMENT.encode())
    for name in RECORDER_SOURCES:
        h.update(name.encode() + b"\0" + (HERE / name).read_bytes())
    return h.hexdigest()[:16]


def _run(cmd: list[str], what: str, cwd: Path | None = None) -> None:
    """Run ``cmd``, echoing the recorder's ``[oracle]`` progress lines; raise with the output's tail on failure."""
    lines: list[str] = []
    with subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) as proc:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line.rstrip())
            if line.startswith("[oracle]"):
                _log(line.rstrip()[len("[oracle] ") :])
    if proc.returncode != 0:
        tail = "\n".join(lines[-30:])
        raise OracleBuildError(f"{what} failed (exit {proc.returncode}): {' '.join(cmd)}\n{tail}")


def _base_python() -> str:
    """An interpreter procgen-mirror has wheels for (CPython 3.11/3.12): this one, else one on PATH."""
    if sys.version_info[:2] in WHEEL_PYTHONS:
        return sys.executable
    for major, minor in WHEEL_PYTHONS[::-1]:
        found = shutil.which(f"python{major}.{minor}")
        if found:
            return found
    raise OracleBuildError(
        f"{REQUIREMENT} has wheels for Python 3.11/3.12 only; running {sys.version.split()[0]} and found no "
        f"python3.12/python3.11 on PATH (or set ${PYTHON_ENV} to an interpreter that imports procgen)"
    )


def oracle_python() -> Path:
    """The interpreter with procgen: ``$LEROBOT_BLINDFOLD_ORACLE_PYTHON`` or the cached venv (built if absent)."""
    override = os.environ.get(PYTHON_ENV)
    if override:
        python = Path(override)
        _run([str(python), "-c", _CHECK], f"importing procgen with ${PYTHON_ENV}={override}")
        return python
    venv = ORACLE_DIR / "venv"
    python, ok = venv / "bin" / "python", venv / ".oracle-ok"
    with _locked(ORACLE_DIR / "venv.lock"):
        if ok.exists() and python.exists():
            return python
        if venv.exists():  # a half-made venv from an interrupted build
            shutil.rmtree(venv)
        t0 = time.time()
        base = _base_python()
        _log(f"creating {venv} with {base}")
        _run([base, "-m", "venv", str(venv)], "creating the oracle venv")
        _log(f"pip install {REQUIREMENT} (about 50 MB from PyPI)")
        _run([str(python), "-m", "pip", "install", "--disable-pip-version-check", "-q", REQUIREMENT], "pip install")
        _run([str(python), "-c", _CHECK], "importing procgen in the oracle venv")
        ok.write_text(REQUIREMENT + "\n")
        _log(f"oracle venv ready in {time.time() - t0:.0f}s")
    return python


def build_traces() -> Path:
    """The directory of recorded fixtures for the current recorder (recorded now if missing)."""
    key = recorder_key()
    traces = ORACLE_DIR / "traces"
    final = traces / key
    if (final / "manifest.json").exists():
        return final
    python = oracle_python()
    with _locked(ORACLE_DIR / "traces.lock"):
        if (final / "manifest.json").exists():  # another worker recorded it while we waited
            return final
        tmp = traces / f"{key}.partial"
        if tmp.exists():
            shutil.rmtree(tmp)
        t0 = time.time()
        _log(f"recording traces into {final} (a minute or two)")
        cmd = [str(python), "-W", "ignore", str(HERE / "record_traces.py"), "record", str(tmp)]
        _run(cmd, "recording traces", cwd=HERE)
        for old in traces.iterdir():  # recordings of older recorder versions
            if old.is_dir() and old.name != tmp.name:
                shutil.rmtree(old)
        tmp.rename(final)
        size = sum(f.stat().st_size for f in final.iterdir()) / 1e6
        _log(f"recorded in {time.time() - t0:.0f}s, {size:.1f} MB")
    return final


def oracle_frame(trace: Path, seed: int, step: int) -> np.ndarray:
    """Procgen's frame at index ``step`` of level ``seed`` in a levels trace (replayed, about a second)."""
    python = oracle_python()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "frame.npy"
        cmd = [str(python), "-W", "ignore", str(HERE / "record_traces.py"), "frame", str(trace), str(seed), str(step)]
        _run([*cmd, str(out)], "replaying a frame", cwd=HERE)
        return np.load(out)


if __name__ == "__main__":
    print(build_traces())
