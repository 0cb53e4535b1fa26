"""Personal invitations: the organiser issues one single-use link per person (optionally labelled with an
external ID), as JSON, a CSV file or a page to print; only a hash of each is stored; a HEAD or GET takes no
place; a used link enrols nobody else; places are held for the invitations not used yet; a study can turn the
shared recruitment link off; invitations survive a restart."""

from __future__ import annotations

import csv
import http.cookiejar
import io
import json
import secrets
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

from serve_helpers import enrol, make_study, status

from lerobot_blindfold.serve.server import ServerThread


def issue(srv, body: str, accept: str = "application/json") -> tuple[int, bytes, Any]:
    """POST /organiser/invitations as the organiser: (status, body, headers)."""
    req = urllib.request.Request(f"{srv.url}/organiser/invitations", method="POST", data=body.encode(), headers={
        "Authorization": f"Bearer {srv.server.participants.organiser_token}", "Accept": accept,
        "Content-Type": "application/x-www-form-urlencoded"})
    try:
        with urllib.request.urlopen(req) as r:
            return r.status, r.read(), r.headers
    except urllib.error.HTTPError as err:
        return err.code, err.read(), err.headers


def links(srv, body: str) -> list[dict]:
    code, data, _ = issue(srv, body)
    assert code == 200, data
    return json.loads(data)["invitations"]


def browser() -> urllib.request.OpenerDirector:
    """A browser of its own: a cookie jar, redirects followed."""
    return urllib.request.build_opener(urllib.request.HTTPCookieProcessor(http.cookiejar.CookieJar()))


def visit(opener, url: str, method: str = "GET") -> tuple[int, str]:
    """(status, final address) of ``url`` in ``opener``'s browser."""
    try:
        with opener.open(urllib.request.Request(url, method=method, data=b"" if method == "POST" else None)) as r:
            return r.status, r.geturl()
    except urllib.error.HTTPError as err:
        return err.code, url


def test_an_invitation_enrols_one_person_once_is_stored_hashed_and_holds_its_place(tmp_path: Path) -> None:
    with ServerThread(make_study(participants=3), tmp_path / "s") as srv:
        people = srv.server.participants
        rows = links(srv, "labels=PROLIFIC_A%0D%0APROLIFIC_B%0A")
        assert [(r["invitation"], r["label"]) for r in rows] == [("i001", "PROLIFIC_A"), ("i002", "PROLIFIC_B")]
        first, second = (r["link"] for r in rows)
        tokens = [link.rsplit("/", 1)[1] for link in (first, second)]
        for path in (srv.server.out).rglob("*"):  # stored hashed: no link is anywhere in the study folder
            if path.is_file():
                assert not any(t.encode() in path.read_bytes() for t in tokens), path
        assert len(json.loads((srv.server.out / "invitations.json").read_text())["invitations"]) == 2

        a, b = browser(), browser()
        assert visit(a, first, "HEAD")[0] == 200 and visit(a, first)[0] == 200  # a preview takes no place
        assert people.all == []
        code, page = visit(a, first, "POST")
        assert code == 200 and "/p/" in page
        assert [(p.pid, p.invitation, p.label) for p in people.all] == [("p000", "i001", "PROLIFIC_A")]
        stored = json.loads((srv.server.out / "participants.json").read_text())["participants"]
        assert stored[0]["invitation"] == "i001" and stored[0]["label"] == "PROLIFIC_A"
        assert visit(a, first) == (200, page)  # the same browser comes back to its own page
        for method in ("POST", "GET", "HEAD"):  # anyone else: used
            assert visit(b, first, method)[0] == 410, method
        assert len(people.all) == 1
        assert status(f"{srv.url}/i/{secrets.token_urlsafe(24)}", "POST", data=b"") == 404

        # 3 places, 1 joined, 1 held for the second invitation: the shared link fills the last free one only
        assert people.free_places == 1
        enrol(srv)
        join = f"{srv.url}/join/{people.join_token}"
        assert status(join, "POST", data=b"") == 410 and status(join) == 410
        code, page = visit(b, second, "POST")  # the invited person still has their place
        assert code == 200 and "/p/" in page and people.all[-1].label == "PROLIFIC_B"
        code, data, _ = issue(srv, "count=1")
        assert code == 400 and "0 free places" in json.loads(data)["error"]
        progress = json.loads(urllib.request.urlopen(urllib.request.Request(
            f"{srv.url}/organiser/progress.json",
            headers={"Authorization": f"Bearer {people.organiser_token}"})).read())
        assert progress["participants"] | {} == {"joined": 3, "capacity": 3, "invitations": 2,
                                                 "invitations_used": 2, "free_places": 0, "recruitment_link": True}
        assert [p["label"] for p in progress["per_participant"]] == ["PROLIFIC_A", None, "PROLIFIC_B"]
        assert [(i["invitation"], i["label"], i["used_by"]) for i in progress["invitations"]] == [
            ("i001", "PROLIFIC_A", "p000"), ("i002", "PROLIFIC_B", "p002")]
        page = urllib.request.urlopen(f"{srv.url}/organiser?token={people.organiser_token}").read().decode()
        assert "<td>i002</td><td>PROLIFIC_B</td>" in page and "<td>p002</td>" in page  # listed, who joined with it
        assert not any(t in page for t in tokens)  # the links themselves were shown once, when issued


def test_the_organiser_gets_them_as_a_csv_file_or_a_page_to_print_and_bad_requests_issue_nothing(tmp_path) -> None:
    with ServerThread(make_study(participants=10), tmp_path / "s") as srv:
        code, data, headers = issue(srv, "count=2", accept="text/html")
        assert code == 200 and headers["Content-Type"].startswith("text/csv")
        assert headers["Content-Disposition"] == 'attachment; filename="t-invitations-i001-i002.csv"'
        table = list(csv.DictReader(io.StringIO(data.decode())))
        assert [r["invitation"] for r in table] == ["i001", "i002"] and all("/i/" in r["link"] for r in table)
        code, data, headers = issue(srv, "labels=panel-7&format=html", accept="text/html")
        assert code == 200 and headers["Content-Type"].startswith("text/html")
        assert b"panel-7" in data and b"/i/" in data and b"shown only now" in data
        assert headers["Cache-Control"] == "no-store"  # not kept by a browser's or a proxy's cache
        for body, message in [
            ("count=0", "count='0' must be a number"), ("count=abc", "count='abc' must be a number"), ("", "count=''"),
            ("count=20", "20 invitations asked for, but the study has 7 free places"),
            ("labels=%3Dcmd()", "label '=cmd()' is not valid"), ("labels=a b", "label 'a b' is not valid"),
            ("labels=x%0Ax", "label(s) ['x'] given more than once"), ("labels=panel-7", "['panel-7'] given more"),
            ("labels=a%0Ab&count=3", "count='3' but 2 labels"), ("count=1&format=xml", "format='xml' is not valid"),
        ]:
            code, data, _ = issue(srv, body)
            assert code == 400 and message in json.loads(data)["error"], (body, data)
        assert [i.id for i in srv.server.participants.invitations] == ["i001", "i002", "i003"]  # nothing more
        page = urllib.request.urlopen(f"{srv.url}/organiser?token={srv.server.participants.organiser_token}").read()
        assert b'action="/organiser/invitations?token=' in page
        assert b"joined; 3\npersonal invitations issued, 0 used; 7 places free" in page


def test_a_study_without_the_shared_link_enrols_by_invitation_only(tmp_path: Path) -> None:
    with ServerThread(make_study(recruitment_link=False), tmp_path / "s") as srv:
        people = srv.server.participants
        join = f"{srv.url}/join/{people.join_token}"
        for method in ("GET", "HEAD", "POST"):
            assert status(join, method, data=b"" if method == "POST" else None) == 404, method  # as a wrong token
        assert people.all == []
        [row] = links(srv, "count=1")
        assert visit(browser(), row["link"], "POST")[0] == 200 and len(people.all) == 1
        page = urllib.request.urlopen(f"{srv.url}/organiser?token={people.organiser_token}").read().decode()
        assert "recruitment link is off" in page and people.join_token not in page


def test_invitations_survive_a_restart_and_a_used_one_stays_used(tmp_path: Path) -> None:
    with ServerThread(make_study(), tmp_path / "s") as srv:
        used, unused = (r["link"].rsplit("/", 1)[1] for r in links(srv, "count=2"))
        assert visit(browser(), f"{srv.url}/i/{used}", "POST")[0] == 200
    with ServerThread(make_study(), tmp_path / "s") as srv:
        assert status(f"{srv.url}/i/{used}", "POST", data=b"") == 410
        assert visit(browser(), f"{srv.url}/i/{unused}", "POST")[0] == 200
        assert [p.invitation for p in srv.server.participants.all] == ["i001", "i002"]
