"""The dataset card (``README.md`` with the Hub's metadata header) of a dataset the package records, made by
LeRobot's own ``create_lerobot_dataset_card`` as ``LeRobotDataset.push_to_hub`` makes it, so a recorded folder
is ready to upload as it is (``hf upload <user>/<name> <folder> --repo-type=dataset``).

The card is derived from ``meta/info.json`` and ``meta/blindfold.json`` and rewritten after every append: a kill
between an append and its card leaves a card one batch behind, which the next append or resume rewrites.
"""

from __future__ import annotations

import json
import os
import threading
from pathlib import Path
from typing import Any

CARD_FILE = "README.md"
# huggingface_hub's package check (is_jinja_available, behind DatasetCard.from_template) caches "N/A" before it
# looks the version up, so a second thread asking meanwhile reads "not installed" and raises ImportError: two
# recordings of an experiment starting together did. Cards are made one at a time.
_CARD_LOCK = threading.Lock()
PAPER = "https://arxiv.org/abs/2510.24194"  # Zisselman et al., Blindfolded Experts Generalize Better (NeurIPS 2025)


def _type(section: Any) -> str:
    return str(section.get("type", "none")) if isinstance(section, dict) else "none"


def _tasks(root: Path) -> list[str]:
    path = root / "meta" / "tasks.parquet"
    if not path.exists():  # no episode yet
        return []
    import pandas as pd

    return [str(t) for t in pd.read_parquet(path).index]


def card_text(root: Path, repo_id: str | None = None, meta: dict[str, Any] | None = None) -> str:
    """The card of the dataset at ``root`` (its meta/info.json, and meta/blindfold.json unless the caller holds
    it as `meta`), as text."""
    from lerobot.datasets.utils import DatasetInfo, create_lerobot_dataset_card

    info = json.loads((root / "meta" / "info.json").read_text())
    if meta is None:
        meta = json.loads((root / "meta" / "blindfold.json").read_text())
    described = {k: v for k, v in meta.items() if k != "episodes"}
    episodes = meta.get("episodes", [])
    env, expert, blindfold = described.get("env", {}), described.get("expert", {}), described.get("blindfold", {})
    game = env.get("game") or env.get("type", "unknown")
    player = expert.get("player") if isinstance(expert, dict) else None
    tags = ["lerobot-blindfold", "blindfolded-experts", str(game), f"blindfold-{_type(blindfold)}",
            f"expert-{_type(expert)}"]
    description = "\n".join([
        f"Demonstrations of {game} recorded with lerobot-blindfold for behavioural cloning "
        f"from blindfolded experts ([the paper]({PAPER})).",
        "",
        f"- **Task:** {', '.join(f'`{t}`' for t in _tasks(root)) or '-'}.",
        f"- **Expert:** `{_type(expert)}`{f' ({player} player)' if player else ''}.",
        f"- **Operator's blindfold:** `{_type(blindfold)}`. Only the operator's view was masked: the frames recorded "
        "here are the unmasked observations the policy trains on.",
        f"- **Levels / shapes:** `{env.get('levels', env.get('shapes', '-'))}`; {len(episodes)} episodes, "
        f"{info.get('total_frames', 0)} frames at {info.get('fps', '-')} fps.",
        "- Per-episode rows (level, steps, success) and the full recording settings are in `meta/blindfold.json`;",
        "  `lerobot-blindfold-metrics <folder>` summarises them (steps, coverage, entropy).",
        "",
        "Recording settings (`meta/blindfold.json` without its episode rows):",
        "",
        "```json",
        json.dumps(described, indent=1, sort_keys=True),
        "```",
    ])
    public = repo_id if repo_id and not repo_id.startswith("local/") else None  # the Hub's viewer link: a real id
    with _CARD_LOCK:
        card = create_lerobot_dataset_card(tags=tags, dataset_info=DatasetInfo.from_dict(info), repo_id=public,
                                           dataset_description=description, paper=PAPER)
    return str(card)


def write_card(root: Path, repo_id: str | None = None, meta: dict[str, Any] | None = None) -> None:
    """Write (atomically) the card of the dataset at ``root`` into ``root/README.md`` (`meta`: its blindfold.json
    as the recorder holds it, so a large one is not read back)."""
    path = root / CARD_FILE
    tmp = path.with_name(f".{CARD_FILE}.tmp")
    tmp.write_text(card_text(root, repo_id, meta))
    os.replace(tmp, path)
