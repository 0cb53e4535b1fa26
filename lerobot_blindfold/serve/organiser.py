"""What the organiser sees: progress per participant and condition, expert success, the exploration metrics of
``metrics.py`` per condition, and where each dataset is (``pages.organiser_page`` draws it, ``/organiser/
progress.json`` serves it as JSON).

Coverage and visitation entropy are ``metrics.visitation`` of the cells each episode's agent stood on, computed
by the server's player as the episode is played (``lerobot-blindfold-metrics`` gets the same numbers offline by
replaying the recorded actions). Exploration is averaged over kept episodes, success over every attempt.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

import numpy as np

from .assignment import condition_order
from .study import dataset_key

if TYPE_CHECKING:
    from .game import StudyHost


def _mean_std(rows: list[dict[str, Any]], field: str) -> list[float] | None:
    values = [float(r[field]) for r in rows if field in r]
    return [float(np.mean(values)), float(np.std(values))] if values else None


def _success(rows: list[dict[str, Any]]) -> float | None:
    return float(np.mean([r["success"] for r in rows])) if rows else None


def progress(server: StudyHost) -> dict[str, Any]:
    study, datasets = server.study, server.datasets
    per_participant = []
    for p in server.participants.all:
        s = server.session(p)
        per = {}
        for k in study.dataset_keys():
            names = [ep.name for ep in s.plan if ep.dataset == k]
            rows = [datasets.rows[k][n] for n in names if n in datasets.rows[k]]
            per[k] = {"done": len(rows), "planned": len(names), "success": _success(rows)}
        per_participant.append({
            "pid": p.pid, "index": p.index, "label": p.label, "invitation": p.invitation,
            "consented": p.consent is not None, "connected": s.ws is not None,
            "order": [c.name for c in condition_order(study, p.index)], "datasets": per, **s.progress()})
    per_condition = []
    for g in study.games:
        for c in study.conditions:
            k = dataset_key(g.game, c.name)
            rows = list(datasets.rows[k].values())
            kept = [r for r in rows if r["kept"]]
            lat = [r["latency_ms"]["p99"] for r in kept if (r.get("latency_ms") or {}).get("p99") is not None]
            per_condition.append({
                "game": g.game, "condition": c.name, "masked": c.masked,
                "blindfold": json.dumps(c.blindfold, sort_keys=True), "planned": server.planned[k],
                "episodes": len(kept), "success": _success(rows), "steps": _mean_std(kept, "length"),
                "coverage": _mean_std(kept, "coverage"), "entropy": _mean_std(kept, "entropy"),
                "latency_p99_ms": float(np.max(lat)) if lat else None, **datasets.summary(k)})
    people = server.participants
    used = {inv: q.pid for inv, q in people.used().items()}
    invitations = [{"invitation": i.id, "label": i.label, "issued_at": i.issued_at, "used_by": used.get(i.id)}
                   for i in people.invitations]  # never a link: only its hash is kept
    return {"study": study.name, "invitations": invitations,
            "participants": {"joined": len(people.all), "capacity": study.participants,
                             "invitations": len(people.invitations), "invitations_used": len(people.used()),
                             "free_places": people.free_places, "recruitment_link": study.recruitment_link},
            "per_participant": per_participant, "per_condition": per_condition}
