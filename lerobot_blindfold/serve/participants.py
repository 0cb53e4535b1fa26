"""Who takes part: pseudonymous participants, their join tokens (only a SHA-256 of each is stored), their consent,
and the study's two secrets (the organiser's token, the recruitment link's).

On disk, in the study folder: ``secrets.json`` (0600) and ``participants.json``, each written whole under a
temporary name and renamed. A participant is ``p000``, ``p001``, ... in the order they joined; nothing else
about them is kept.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import secrets
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from lerobot_blindfold.record.journal import atomic_write_json

TOKEN = re.compile(r"^[A-Za-z0-9_-]{20,64}$")  # what secrets.token_urlsafe makes; anything else is not looked up
TOKEN_BYTES = 24  # 192 random bits per participant link: not guessable, not enumerable


def now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def sha256(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def same_secret(given: str, secret: str) -> bool:
    """Constant-time comparison (a timing side channel must not spell the token out)."""
    return isinstance(given, str) and secrets.compare_digest(given.encode(), secret.encode())


@dataclass
class Participant:
    index: int
    pid: str
    token_sha256: str
    joined_at: str
    consent: dict[str, str] | None = None


class Participants:
    """The study's participants and secrets, in memory, with the files they are saved to."""

    def __init__(self, folder: Path, capacity: int) -> None:
        self.folder, self.capacity = folder, capacity
        self.path = folder / "participants.json"
        self.all: list[Participant] = []
        self.by_hash: dict[str, Participant] = {}
        self.secrets: dict[str, str] = {}

    def load(self) -> None:
        """Read (or, for a new study, make) the secrets, and read the participants who joined so far."""
        self.secrets = self._load_secrets()
        if self.path.exists():
            self.all = [Participant(**p) for p in json.loads(self.path.read_text())["participants"]]
        self.by_hash = {p.token_sha256: p for p in self.all}

    def _load_secrets(self) -> dict[str, str]:
        path = self.folder / "secrets.json"
        if path.exists():
            return json.loads(path.read_text())
        data = {"organiser_token": secrets.token_urlsafe(32), "join_token": secrets.token_urlsafe(TOKEN_BYTES)}
        tmp = path.with_suffix(".tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)  # readable by the organiser only
        with os.fdopen(fd, "w") as f:
            json.dump(data, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        return data

    @property
    def organiser_token(self) -> str:
        return self.secrets["organiser_token"]

    @property
    def join_token(self) -> str:
        return self.secrets["join_token"]

    @property
    def full(self) -> bool:
        return len(self.all) >= self.capacity

    def of_token(self, token: str) -> Participant | None:
        """The participant a token belongs to; None for any other string (no error says which part was wrong)."""
        if not isinstance(token, str) or not TOKEN.match(token):
            return None
        return self.by_hash.get(sha256(token))

    def add(self) -> tuple[str, Participant] | None:
        """A new participant and their token (in memory: ``save`` makes it durable), or None when full."""
        if self.full:
            return None
        token = secrets.token_urlsafe(TOKEN_BYTES)
        index = len(self.all)
        p = Participant(index, f"p{index:03d}", sha256(token), now())
        self.all.append(p)
        self.by_hash[p.token_sha256] = p
        return token, p

    def snapshot(self) -> dict[str, Any]:
        """What ``save`` writes, taken on the event loop (the write runs later, in the disk thread)."""
        return {"participants": [asdict(p) for p in self.all]}

    def save(self, snapshot: dict[str, Any]) -> None:
        atomic_write_json(self.path, snapshot)
