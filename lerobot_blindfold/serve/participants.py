"""Who takes part: pseudonymous participants, their join tokens (only a SHA-256 of each is stored), their consent,
the organiser's personal invitations (single-use links, stored hashed too) and the study's two secrets (the
organiser's token, the shared recruitment link's).

On disk, in the study folder: ``secrets.json`` (0600), ``participants.json`` and ``invitations.json``, each
written whole under a temporary name and renamed. A participant is ``p000``, ``p001``, ... in the order they
joined; nothing else about them is kept but the invitation they came with and its label (an external ID such
as a panel's participant ID, when the organiser gave one). An invitation is used once the participant it
enrolled is in ``participants.json``: that file alone says which are used, so no crash can use one twice.
Places are held for the invitations not used yet: the shared link enrols only into the places left over.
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
LABEL = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.@+-]{0,63}$")  # no spaces, no leading = + - @ (a spreadsheet formula)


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
    invitation: str | None = None
    """The id of the personal invitation they joined with; None: the shared recruitment link."""
    label: str | None = None
    """That invitation's label (an external ID, such as a panel's participant ID), if the organiser gave one."""


@dataclass
class Invitation:
    """A personal, single-use link to join the study (``/i/<token>``); only a hash of its token is kept."""

    id: str
    """``i001``, ``i002``, ... in the order they were issued."""
    token_sha256: str
    issued_at: str
    label: str | None = None


class InvitationError(ValueError):
    """Invitations the organiser asked for that cannot be issued; the text says why and what would do."""


class Participants:
    """The study's participants and secrets, in memory, with the files they are saved to."""

    def __init__(self, folder: Path, capacity: int) -> None:
        self.folder, self.capacity = folder, capacity
        self.path = folder / "participants.json"
        self.invitations_path = folder / "invitations.json"
        self.all: list[Participant] = []
        self.by_hash: dict[str, Participant] = {}
        self.invitations: list[Invitation] = []
        self.invitation_by_hash: dict[str, Invitation] = {}
        self.secrets: dict[str, str] = {}

    def load(self) -> None:
        """Read (or, for a new study, make) the secrets, and read the participants who joined so far."""
        self.secrets = self._load_secrets()
        if self.path.exists():
            self.all = [Participant(**p) for p in json.loads(self.path.read_text())["participants"]]
        self.by_hash = {p.token_sha256: p for p in self.all}
        if self.invitations_path.exists():
            self.invitations = [Invitation(**i) for i in json.loads(self.invitations_path.read_text())["invitations"]]
        self.invitation_by_hash = {i.token_sha256: i for i in self.invitations}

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
    def outstanding(self) -> int:
        """Invitations issued and not used yet (each holds a place)."""
        return len(self.invitations) - len(self.used())

    @property
    def free_places(self) -> int:
        """Places the shared link may still fill: those neither taken nor held for an invitation."""
        return self.capacity - len(self.all) - self.outstanding

    @property
    def full(self) -> bool:
        """Whether the shared link has no place left to enrol into."""
        return self.free_places <= 0

    def used(self) -> dict[str, Participant]:
        """Invitation id -> the participant it enrolled."""
        return {p.invitation: p for p in self.all if p.invitation is not None}

    def of_token(self, token: str) -> Participant | None:
        """The participant a token belongs to; None for any other string (no error says which part was wrong)."""
        if not isinstance(token, str) or not TOKEN.match(token):
            return None
        return self.by_hash.get(sha256(token))

    def invitation_of(self, token: str) -> Invitation | None:
        """The invitation a token belongs to (used or not); None for any other string."""
        if not isinstance(token, str) or not TOKEN.match(token):
            return None
        return self.invitation_by_hash.get(sha256(token))

    def add(self, invitation: Invitation | None = None) -> tuple[str, Participant] | None:
        """A new participant and their token (in memory: ``save`` makes it durable), or None: no place left for
        the shared link, or ``invitation`` was used already."""
        if invitation is None and self.full:
            return None
        if invitation is not None and (invitation.id in self.used() or len(self.all) >= self.capacity):
            return None
        token = secrets.token_urlsafe(TOKEN_BYTES)
        index = len(self.all)
        p = Participant(index, f"p{index:03d}", sha256(token), now(), invitation=getattr(invitation, "id", None),
                        label=getattr(invitation, "label", None))
        self.all.append(p)
        self.by_hash[p.token_sha256] = p
        return token, p

    def issue(self, labels: list[str | None]) -> list[tuple[str, Invitation]]:
        """One new invitation per entry of ``labels`` (None: unlabelled), with their tokens (in memory:
        ``save_invitations`` makes them durable); InvitationError, with nothing issued, when they cannot be."""
        if not labels:
            raise InvitationError("no invitations asked for; give a number (count) or one label per line")
        if len(labels) > self.free_places:
            raise InvitationError(f"{len(labels)} invitations asked for, but the study has {self.free_places} free "
                                  f"places (participants={self.capacity}, {len(self.all)} joined, "
                                  f"{self.outstanding} invitations not used yet)")
        given = [x for x in labels if x is not None]
        for label in given:
            if not LABEL.match(label):
                raise InvitationError(f"label {label[:70]!r} is not valid: 1-64 letters, digits and _ . @ + -, "
                                      "starting with a letter or digit")
        taken = {i.label for i in self.invitations if i.label is not None}
        twice = sorted({x for x in given if given.count(x) > 1 or x in taken})
        if twice:
            raise InvitationError(f"label(s) {twice[:5]} given more than once (or issued already); each person "
                                  "gets one invitation")
        out = []
        for label in labels:
            token = secrets.token_urlsafe(TOKEN_BYTES)
            inv = Invitation(f"i{len(self.invitations) + 1:03d}", sha256(token), now(), label)
            self.invitations.append(inv)
            self.invitation_by_hash[inv.token_sha256] = inv
            out.append((token, inv))
        return out

    def invitations_snapshot(self) -> dict[str, Any]:
        return {"invitations": [asdict(i) for i in self.invitations]}

    def save_invitations(self, snapshot: dict[str, Any]) -> None:
        atomic_write_json(self.invitations_path, snapshot)

    def snapshot(self) -> dict[str, Any]:
        """What ``save`` writes, taken on the event loop (the write runs later, in the disk thread)."""
        return {"participants": [asdict(p) for p in self.all]}

    def save(self, snapshot: dict[str, Any]) -> None:
        atomic_write_json(self.path, snapshot)
