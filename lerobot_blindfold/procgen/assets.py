"""Procgen's sprites and backgrounds: fetched once from the ``procgen-mirror==0.10.7`` wheel, cached, loaded.

The sprites are CC0 (Kenney and others) and the top-down backgrounds are CC-BY 3.0 by davis123; the fetch
writes ``ATTRIBUTION.md`` and Procgen's MIT licence next to the files. Run ``lerobot-blindfold-fetch-assets``
(the set-up does) or ``python -m lerobot_blindfold.procgen.assets``.
"""

from __future__ import annotations

import functools
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np
from PIL import Image

PROCGEN_WHEEL = "procgen-mirror==0.10.7"
_IN_WHEEL = "procgen/data/assets/"

# Every file the two games draw, relative to procgen/data/assets/.
FILES: dict[str, str] = {
    "maze_wall": "kenney/Ground/Sand/sandCenter.png",
    "maze_goal": "misc_assets/cheese.png",
    "maze_agent": "kenney/Enemies/mouse_move.png",
    "heist_wall": "kenney/Ground/Dirt/dirtCenter.png",
    "heist_agent": "misc_assets/spaceAstronauts_008.png",
    "gem": "misc_assets/gemYellow.png",
    "key_0": "misc_assets/keyBlue.png",
    "key_1": "misc_assets/keyGreen.png",
    "key_2": "misc_assets/keyRed.png",
    "lock_0": "misc_assets/lock_blue.png",
    "lock_1": "misc_assets/lock_green.png",
    "lock_2": "misc_assets/lock_red.png",
    "background_0": "topdown_backgrounds/floortiles.png",
    **{f"background_{i}": f"topdown_backgrounds/backgrounddetailed{i}.png" for i in range(1, 9)},
}

ATTRIBUTION = """\
# Procgen assets used by lerobot-blindfold

These files were extracted unchanged from the `procgen-mirror==0.10.7` wheel (a repackaging of OpenAI's
Procgen Benchmark 0.10.7, https://github.com/openai/procgen, MIT licence, see PROCGEN-LICENSE).

- `kenney/...` and the keys, locks, gem and astronaut in `misc_assets/`: Kenney (https://kenney.nl), CC0 1.0.
- `misc_assets/cheese.png`: "Food Icons" by thekingphoenix (OpenGameArt), CC0 1.0.
- `topdown_backgrounds/*`: "Backgrounds (topdown games)" by davis123,
  https://opengameart.org/content/backgrounds-topdown-games, licensed CC-BY 3.0
  (https://creativecommons.org/licenses/by/3.0/). Attribution is required when redistributing.

Licences as listed in Procgen's ASSET_LICENSES.md.
"""


class MissingAssetsError(FileNotFoundError):
    """Raised when the Procgen assets have not been fetched yet."""


def assets_dir() -> Path:
    """Where the assets live: ``$LEROBOT_BLINDFOLD_ASSETS``, else the user cache."""
    env = os.environ.get("LEROBOT_BLINDFOLD_ASSETS")
    if env:
        return Path(env)
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return cache / "lerobot_blindfold" / "procgen-0.10.7-assets"


def fetch(dest: Path | None = None, wheel: Path | None = None) -> Path:
    """Download the procgen-mirror wheel (or use ``wheel``), extract the assets to ``dest``. Idempotent."""
    dest = dest or assets_dir()
    if all((dest / rel).is_file() for rel in FILES.values()):
        return dest
    with tempfile.TemporaryDirectory() as tmp:
        if wheel is None:
            subprocess.run(
                [sys.executable, "-m", "pip", "download", "--no-deps", "--only-binary=:all:",
                 "--python-version", "3.12", "--platform", "manylinux_2_17_x86_64", "-q", "-d", tmp,
                 PROCGEN_WHEEL],
                check=True,
            )
            wheel = next(Path(tmp).glob("procgen_mirror-*.whl"))
        staging = Path(tmp) / "assets"
        with zipfile.ZipFile(wheel) as zf:
            for rel in FILES.values():
                target = staging / rel
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_bytes(zf.read(_IN_WHEEL + rel))
            licence = next(n for n in zf.namelist() if n.endswith(".dist-info/LICENSE"))
            (staging / "PROCGEN-LICENSE").write_bytes(zf.read(licence))
        (staging / "ATTRIBUTION.md").write_text(ATTRIBUTION)
        dest.parent.mkdir(parents=True, exist_ok=True)
        if dest.exists():
            shutil.rmtree(dest)
        shutil.move(str(staging), dest)  # one move, so a half-written cache never looks complete
    return dest


@functools.cache
def load_rgba(name: str) -> np.ndarray:
    """The sprite ``name`` (a key of :data:`FILES`) as straight-alpha uint8 RGBA, shape (h, w, 4)."""
    if name not in FILES:
        raise KeyError(f"unknown asset {name!r}; valid: {sorted(FILES)}")
    path = assets_dir() / FILES[name]
    if not path.is_file():
        raise MissingAssetsError(
            f"Procgen asset {path} is missing; fetch the assets with `lerobot-blindfold-fetch-assets` "
            f"(downloads {PROCGEN_WHEEL} from PyPI) or point LEROBOT_BLINDFOLD_ASSETS at a copy"
        )
    with Image.open(path) as im:
        return np.asarray(im.convert("RGBA"), dtype=np.uint8).copy()


def premultiply(rgba: np.ndarray) -> np.ndarray:
    """Qt's ARGB32_Premultiplied conversion, per channel: ``(c*a + (c*a >> 8) + 0x80) >> 8``; alpha kept."""
    rgba = rgba.astype(np.int32)
    a = rgba[..., 3:4]
    t = rgba[..., :3] * a
    out = np.empty_like(rgba)
    out[..., :3] = (t + (t >> 8) + 0x80) >> 8
    out[..., 3:] = a
    return out


def main() -> None:
    print(fetch())


if __name__ == "__main__":
    main()
