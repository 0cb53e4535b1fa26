"""The server's HTML: the participant's page (a shell the script fills), the join page and the organiser's page.

Every value that goes into a page is escaped; pages load no inline script (the CSP forbids it), so the
participant's script reads its token from the page's own address.
"""

from __future__ import annotations

from html import escape
from pathlib import Path
from typing import Any

STATIC_DIR = Path(__file__).parent / "static"
# Fixed names -> (content type, bytes), read once: no path from a request ever reaches the file system.
ASSETS: dict[str, tuple[str, bytes]] = {
    "participant.js": ("text/javascript; charset=utf-8", (STATIC_DIR / "participant.js").read_bytes()),
    "style.css": ("text/css; charset=utf-8", (STATIC_DIR / "style.css").read_bytes()),
}


def _page(title: str, body: str, script: str | None = None) -> str:
    tag = f'<script src="/static/{script}" defer></script>' if script else ""
    return (f'<!doctype html><html lang="en"><head><meta charset="utf-8"><title>{escape(title)}</title>'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">'
            f'<link rel="stylesheet" href="/static/style.css">{tag}</head><body>{body}</body></html>')


def _paragraphs(text: str) -> str:
    return "".join(f"<p>{escape(p)}</p>" for p in text.split("\n\n") if p.strip())


def participant_page(study: Any) -> str:
    body = f"""
<main>
 <h1>{escape(study.name)}</h1>
 <section id="consent" hidden>
  <h2>Instructions</h2>{_paragraphs(study.instructions)}
  <h2>Consent <small>(version {escape(study.consent_version)})</small></h2>{_paragraphs(study.consent_text)}
  <label><input type="checkbox" id="agree"> I have read the above and agree to take part.</label>
  <p><button id="consent-button" disabled>Start</button></p>
 </section>
 <section id="game" hidden>
  <div id="status">connecting&hellip;</div>
  <progress id="progress" value="0" max="1"></progress>
  <div id="stage">
   <canvas id="view" width="512" height="512" aria-label="game view"></canvas>
   <div id="card" hidden><p id="card-text"></p><p id="card-hint"></p><button id="next-button">Start level</button></div>
  </div>
  <p id="keys"></p>
  <p id="message" role="status"></p>
 </section>
 <section id="finished" hidden><h2>Thank you!</h2><p>You have played every level of this study. You may close
  this page.</p></section>
 <p id="code">participant code <span id="pid"></span></p>
</main>"""
    return _page(study.name, body, "participant.js")


def join_page(study: Any, post_url: str, full: bool) -> str:
    if full:
        return _page(study.name, f"<main><h1>{escape(study.name)}</h1><p>This study has all the participants it "
                                 "needs. Thank you for your interest.</p></main>")
    return _page(study.name, f"""<main><h1>{escape(study.name)}</h1>{_paragraphs(study.instructions)}
<form method="post" action="{escape(post_url)}"><button>Take part</button></form></main>""")


def message_page(title: str, text: str) -> str:
    return _page(title, f"<main><h1>{escape(title)}</h1><p>{escape(text)}</p></main>")


def _mean_std(pair: list[float] | None, digits: int) -> str:
    return "&ndash;" if pair is None else f"{pair[0]:.{digits}f} &plusmn; {pair[1]:.{digits}f}"


def _pct(x: float | None) -> str:
    return "&ndash;" if x is None else f"{x:.0%}"


def invitations_page(title: str, rows: list[dict[str, str]]) -> str:
    """New personal invitations, to print or copy: shown this once (only a hash of each link is kept)."""
    items = "".join(f"<tr><td>{escape(r['invitation'])}</td><td>{escape(r['label'])}</td>"
                    f"<td><code>{escape(r['link'])}</code></td></tr>" for r in rows)
    return _page(f"{title}: invitations", f"""<main class="wide"><h1>{escape(title)}: {len(rows)} invitations</h1>
<p>Each link enrols one person, once. They are shown only now: the server keeps a hash of each, not the link.
Print or save this page before you leave it.</p>
<table><tr><th>invitation</th><th>label</th><th>link</th></tr>{items}</table></main>""")


def _recruitment(people: dict[str, Any], invitations: list[dict[str, Any]], join_url: str | None, token: str) -> str:
    """The organiser's recruitment section: the shared link (or that it is off), the personal invitations
    issued (id, label, who joined with each; their links were shown once, when issued) and a form for more."""
    issued = "".join(f"<tr><td>{escape(i['invitation'])}</td><td>{escape(i['label'] or '')}</td>"
                     f"<td>{escape(i['issued_at'])}</td><td>{escape(i['used_by'] or 'not yet')}</td></tr>"
                     for i in invitations)
    listed = (f"<details><summary>The {len(invitations)} invitations issued</summary><table><tr><th>invitation</th>"
              f"<th>label</th><th>issued</th><th>joined as</th></tr>{issued}</table></details>" if invitations else "")
    shared = (f"Shared recruitment link (anyone with it can join, into the free places): <code>{escape(join_url)}"
              "</code>" if join_url else "The shared recruitment link is off (<code>recruitment_link: false</code>): "
              "only personal invitations enrol.")
    return f"""<p>{people['joined']} of {people['capacity']} participants joined; {people['invitations']}
personal invitations issued, {people['invitations_used']} used; {people['free_places']} places free.</p>
<p>{shared}</p>{listed}
<form method="post" action="/organiser/invitations?token={escape(token)}"><p>Personal invitations, one
single-use link per person: <label>how many <input name="count" type="number" min="1" size="5"></label>
or one label per line (an external ID, such as a panel's participant ID):</p>
<p><textarea name="labels" rows="3" cols="40"></textarea></p>
<p><label>as <select name="format"><option value="csv">a CSV file</option><option value="html">a page to
print</option></select></label> <button>Issue invitations</button></p></form>"""


def organiser_page(progress: dict[str, Any], token: str, join_url: str | None) -> str:
    keys = [c["dataset"] for c in progress["per_condition"]]
    head = "".join(f"<th>{escape(k)}</th>" for k in keys)
    rows = []
    for p in progress["per_participant"]:
        cells = "".join(
            f"<td>{d['done']}/{d['planned']}<br><small>success {_pct(d['success'])}</small></td>"
            for d in (p["datasets"][k] for k in keys))
        rows.append(f"<tr><td>{escape(p['pid'])}</td><td>{escape(p['label'] or p['invitation'] or '')}</td>"
                    f"<td>{'yes' if p['consented'] else 'no'}</td>"
                    f"<td>{escape(' → '.join(p['order']))}</td><td>{p['done']}/{p['total']}</td>{cells}"
                    f"<td>{'online' if p['connected'] else ''}</td></tr>")
    conds = []
    for c in progress["per_condition"]:
        lat = "&ndash;" if c["latency_p99_ms"] is None else f"{c['latency_p99_ms']:.0f}"
        conds.append(
            f"<tr><td>{escape(c['dataset'])}</td><td>{escape(c['blindfold'])}</td><td>{c['episodes']}/{c['planned']}"
            f"</td><td>{c['not_kept']}</td><td>{_pct(c['success'])}</td><td>{_mean_std(c['steps'], 1)}</td>"
            f"<td>{_mean_std(c['coverage'], 3)}</td><td>{_mean_std(c['entropy'], 2)}</td>"
            f"<td>{lat}</td>"
            f"<td>{c['in_dataset']} (+{c['journaled']} journaled)</td>"
            f"<td><code>LeRobotDataset({escape(repr(c['repo_id']))}, root={escape(repr(c['root']))})</code></td></tr>")
    roots = " ".join(escape(c["root"]) for c in progress["per_condition"])
    body = f"""<main class="wide">
<h1>{escape(progress['study'])}: organiser</h1>
{_recruitment(progress['participants'], progress['invitations'], join_url, token)}
<h2>Per condition</h2>
<table><tr><th>dataset</th><th>blindfold</th><th>kept / planned</th><th>not kept</th><th>success</th>
<th>steps</th><th>coverage</th><th>entropy (bits)</th><th>p99 latency (ms)</th><th>in the dataset</th>
<th>load it</th></tr>{''.join(conds)}</table>
<form method="post" action="/organiser/flush?token={escape(token)}"><button>Write journaled episodes into the datasets now</button></form>
<p>Exploration over kept episodes (coverage and visitation entropy as <code>lerobot-blindfold-metrics</code>
computes them); success over every attempt. Offline: <code>lerobot-blindfold-metrics {roots}</code></p>
<h2>Per participant</h2>
<table><tr><th>participant</th><th>invitation</th><th>consent</th><th>order</th><th>progress</th>{head}<th></th></tr>
{''.join(rows)}</table></main>"""
    return _page(f"{progress['study']}: organiser", body)
