"""The operator GUIs on a real X server (Xvfb), not SDL's dummy driver: maze, heist and peg record end to end.

The peg window used to die with ``X Error BadAccess (X_GLXMakeCurrent)`` once pygame's X11 window and
MuJoCo's EGL renderer shared the process; ``ui.window.import_pygame`` now gives SDL a software framebuffer.
Skipped where no ``Xvfb`` binary exists (``.ci/setup`` installs it where it may use apt).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

HERE = Path(__file__).parent
pytestmark = pytest.mark.skipif(shutil.which("Xvfb") is None, reason="needs Xvfb (apt-get install xvfb)")


@pytest.fixture(scope="module")
def display():
    for number in range(90, 110):
        if not Path(f"/tmp/.X11-unix/X{number}").exists() and not Path(f"/tmp/.X{number}-lock").exists():
            break
    server = subprocess.Popen(["Xvfb", f":{number}", "-screen", "0", "1280x1024x24", "-nolisten", "tcp"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 10
    while not Path(f"/tmp/.X11-unix/X{number}").exists():
        if server.poll() is not None or time.monotonic() > deadline:
            pytest.fail(f"Xvfb :{number} did not start")
        time.sleep(0.05)
    yield f":{number}"
    server.terminate()
    server.wait(10)


@pytest.mark.parametrize("game", ["maze", "heist", "peg"])
def test_gui_records_on_a_real_display(game: str, display: str, tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "SDL_VIDEODRIVER"}
    env.update(DISPLAY=display, MUJOCO_GL="egl", HF_HUB_OFFLINE="1")
    proc = subprocess.run([sys.executable, str(HERE / "gui" / "record_with_keys.py"), game, str(tmp_path / "ds")],
                          env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["driver"] == "x11"
    assert out["summary"]["episodes"] == 2 and out["summary"]["new_frames"] == 6  # 2 episodes x 3 steps
    assert out["mean"] > 5  # the window shows the view, not a black screen
    assert out["size"][0] == (512 if game == "peg" else 256)  # peg: two views side by side
