"""Record two short episodes with the human expert on a real display while a thread presses keys.

Run by ``tests/test_gui_x11.py`` in a child process whose ``DISPLAY`` is an Xvfb server (no dummy video
driver), so pygame's X11 window and MuJoCo's EGL renderer live in one process, as for a person at the peg.
Usage: python record_with_keys.py GAME ROOT; prints one JSON line (summary, SDL driver, pixels shown).
"""

from __future__ import annotations

import json
import sys
import threading
import time

from lerobot_blindfold.blindfolds.config import HoleMaskConfig, LocalViewConfig
from lerobot_blindfold.envs.peg_config import BlindfoldPegEnv
from lerobot_blindfold.envs.procgen_configs import BlindfoldHeistEnv, BlindfoldMazeEnv
from lerobot_blindfold.experts.config import HumanExpertConfig
from lerobot_blindfold.record.recorder import RecordConfig, RecordDatasetConfig, Recorder
from lerobot_blindfold.ui import window as window_module


def press_keys(pg, keys: list[int], hold: bool, stop: threading.Event) -> None:
    """Post key presses until ``stop`` (held keys: one KEYDOWN, re-sent after each episode's reset)."""
    while not stop.is_set():
        try:
            for key in keys:
                pg.event.post(pg.event.Event(pg.KEYDOWN, key=key, mod=0, unicode="", scancode=0))
                if not hold:
                    pg.event.post(pg.event.Event(pg.KEYUP, key=key, mod=0, unicode="", scancode=0))
        except pg.error:  # the display is not up yet
            pass
        time.sleep(0.05)


def main(game: str, root: str) -> None:
    env = {"maze": BlindfoldMazeEnv(train_levels="0:2"), "heist": BlindfoldHeistEnv(train_levels="0:2"),
           "peg": BlindfoldPegEnv(train_shapes="star,square", unseen_shapes="", image_size=64)}[game]
    blindfold = HoleMaskConfig() if game == "peg" else LocalViewConfig()
    cfg = RecordConfig(env=env, expert=HumanExpertConfig(window_size=256), blindfold=blindfold,
                       dataset=RecordDatasetConfig(repo_id=f"local/{game}", root=root), max_steps=3,
                       keep_failed=True, progress=False)
    pg = window_module.import_pygame()
    stop = threading.Event()
    keys = [pg.K_f] if game == "peg" else [pg.K_RIGHT]
    threading.Thread(target=press_keys, args=(pg, keys, game == "peg", stop), daemon=True).start()
    shown = {}
    original_show = window_module.GameWindow.show

    def show(self, frame, status="", frame_id=None):
        original_show(self, frame, status, frame_id)
        shown["driver"] = pg.display.get_driver()
        shown["mean"] = float(self.shown().mean())
        shown["size"] = list(self.screen.get_size())

    window_module.GameWindow.show = show
    summary = Recorder(cfg).run()
    stop.set()
    print(json.dumps({"summary": summary, **shown}))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
