"""The collection server's security points, each a request that must be refused: the organiser's pages need the
organiser's token; no endpoint serves a file, a raw frame or another participant's data, and no path comes from
a client; joining needs a POST (a HEAD takes no place) and a free place; malformed messages of any shape,
out-of-turn, oversized and flooding ones get an error (or, past the transport's limit, a close) and the session
survives; the server binds 127.0.0.1 unless told. Connections: ``test_serve_connections.py``; personal
invitations: ``test_serve_invitations.py``."""

from __future__ import annotations

import json
import time
import urllib.request
from pathlib import Path

import pytest
from serve_helpers import Client, enrol, make_study, status
from websockets.exceptions import ConnectionClosed, InvalidStatus

from lerobot_blindfold.serve.server import ServerThread


@pytest.fixture
def srv(tmp_path: Path):
    with ServerThread(make_study(), tmp_path / "study") as server:
        yield server


def test_the_organiser_pages_need_the_organiser_token(srv) -> None:
    good = srv.server.participants.organiser_token
    participant = enrol(srv)
    for path in ("/organiser", "/organiser/progress.json"):
        assert status(f"{srv.url}{path}") == 401
        assert status(f"{srv.url}{path}?token=wrong{good[5:]}") == 401
        assert status(f"{srv.url}{path}?token={participant}") == 401  # a participant's token is not the organiser's
        assert status(f"{srv.url}{path}", headers={"Authorization": "Bearer nope"}) == 401
        assert status(f"{srv.url}{path}?token={good}") == 200
        assert status(f"{srv.url}{path}", headers={"Authorization": f"Bearer {good}"}) == 200
    assert status(f"{srv.url}/organiser/flush", "POST") == 401
    assert status(f"{srv.url}/organiser/invitations", "POST", data=b"count=3") == 401
    assert status(f"{srv.url}/organiser/invitations?token={participant}", "POST", data=b"count=3") == 401
    assert srv.server.participants.invitations == []
    assert status(f"{srv.url}/organiser/flush?token={participant}", "POST") == 401
    assert status(f"{srv.url}/organiser/flush", "POST", {"Authorization": f"Bearer {good}",
                                                         "Accept": "application/json"}) == 200
    page = urllib.request.urlopen(f"{srv.url}/organiser?token={good}").read().decode()
    assert "maze_masked" in page and "LeRobotDataset" in page and "p000" in page


def test_no_endpoint_serves_files_raw_frames_or_another_participants_data(srv) -> None:
    token = enrol(srv)
    for path in ("/static/../study.json", "/static/%2e%2e/secrets.json", "/secrets.json", "/study.json",
                 "/participants.json", "/data/maze_masked/meta/info.json", "/static/server.py",
                 "/static/participant.js/..%2f..%2fserver.py", f"/p/{token}/../../secrets.json",
                 "/p/not-a-token", f"/p/{token[:-1]}x", "/join/wrong", f"/i/{token}", "/i/not-a-token", "/frames/0",
                 "/organiser/../secrets.json"):
        assert status(f"{srv.url}{path}") == 404, path
    assert status(f"{srv.url}/p/{token}") == 200
    js = urllib.request.urlopen(f"{srv.url}/static/participant.js")
    assert js.headers["Content-Security-Policy"].startswith("default-src 'none'")
    assert js.headers["Referrer-Policy"] == "no-referrer"
    routes = {getattr(r, "path", None) for r in srv.server.app().app.routes}
    assert routes == {"/", "/join/{token}", "/i/{token}", "/p/{token}", "/organiser", "/organiser/progress.json",
                      "/organiser/flush", "/organiser/invitations", "/static/participant.js", "/static/style.css",
                      "/ws/{token}"}
    for bad in ("not-a-token", token[:-1] + ("x" if token[-1] != "x" else "y")):
        with pytest.raises(InvalidStatus) as refused:
            Client(srv, bad)
        assert refused.value.response.status_code == 403
    with pytest.raises(InvalidStatus):  # another site's page may not drive a participant's game
        Client(srv, token, origin="http://evil.example")
    assert Client(srv, token, origin=f"http://127.0.0.1:{srv.port}").recv()["type"] == "hello"


def test_joining_needs_a_post_and_a_place(tmp_path: Path) -> None:
    with ServerThread(make_study(participants=1, levels="masked_first"), tmp_path / "s") as srv:
        join = f"{srv.url}/join/{srv.server.participants.join_token}"
        assert status(join) == 200 and status(join) == 200
        assert srv.server.participants.all == []  # a link preview (GET) takes no place
        assert status(join, "POST") == 200  # enrolled; followed the 303 to the participant's page
        assert len(srv.server.participants.all) == 1
        assert status(join, "POST") == 410 and status(join) == 410  # full
        assert status(f"{srv.url}/join/{'x' * 32}", "POST") == 404
        stored = json.loads((srv.server.out / "participants.json").read_text())["participants"]
        assert len(stored) == 1 and len(stored[0]["token_sha256"]) == 64  # only a hash of the token is kept


def test_malformed_and_out_of_turn_messages_get_an_error_and_the_session_survives(srv) -> None:
    c = Client(srv, enrol(srv))
    assert c.recv()["state"] == "consent"
    for msg, expect in [
        ('{"type": "move", "move": "up", "seq": 0}', "out of turn"),  # before consent
        ('{"type": "consent", "version": "v6"}', "consent version is 'v7'"),
        ("not json", "not JSON"), ("[1, 2]", "JSON object"), ('{"type": "fly"}', "unknown message type"),
        ('{"type": "consent"}', "needs field 'version'"), ('{"type": "consent", "version": 7}', "wrong type"),
        ('{"type": "next", "extra": 1}', "unknown field"),
    ]:
        c.ws.send(msg)
        assert expect in c.recv()["error"], msg
    c.ws.send(b"\x00\x01")
    assert "binary" in c.recv()["error"]
    c.send(type="consent", version="v7")
    assert c.recv()["state"] == "ready"
    c.send(type="next")
    header, _ = c.frame()
    seq = header["seq"]
    for msg, expect in [
        ({"type": "move", "move": "up", "seq": seq - 1}, "out of turn"),  # a key on a stale frame
        ({"type": "move", "move": "up_left", "seq": seq}, "not one of maze's"),
        ({"type": "move", "move": "up", "seq": True}, "wrong type"),
        ({"type": "move", "move": "up", "seq": seq, "lat": -3}, "'lat'=-3"),
        ({"type": "next"}, "out of turn"), ({"type": "ack", "seq": seq}, "out of turn"),
        ({"type": "consent", "version": "v7"}, "out of turn"),
    ]:
        c.send(**msg)
        assert expect in c.recv()["error"], msg
    c.ws.send('{"type": "move", "move": "up", "seq": %d, "lat": NaN}' % seq)
    assert "error" in c.recv()
    c.send(type="move", move="up", seq=seq)  # still playing the same episode, from the same frame
    header, _ = c.frame()
    assert header["step"] == 1


def test_a_move_refused_in_silence_is_still_answered_so_the_page_does_not_wait_for_ever(srv) -> None:
    """A page (or a bot) keeps one step in flight: a move the rate limit eats without a word (within a second
    of the refusal said) must still get an answer, or it waits for its frame for ever."""
    c = Client(srv, enrol(srv))
    header, _ = c.start()
    limit = srv.server.sessions[0].limit  # as a flood leaves it: empty, slow to refill, a refusal just said
    limit.tokens, limit.rate, limit.last_refusal = 0.0, 0.1, time.monotonic()
    c.send(type="move", move="up", seq=header["seq"])  # refused, in silence at first
    answer = c.recv(timeout=5)  # not a TimeoutError: the refusal is said once the second is over
    assert "too many" in answer["error"], answer
    limit.rate = 30.0
    time.sleep(1.0)  # the bucket refills: the page sends its key again and the game goes on
    c.send(type="move", move="up", seq=header["seq"])
    header, _ = c.frame()
    assert header["step"] == 1


def test_oversized_messages_and_floods_are_refused_and_the_session_survives(srv) -> None:
    token = enrol(srv)
    c = Client(srv, token)
    header, _ = c.start()
    c.ws.send(json.dumps({"type": "move", "move": "x" * 2000, "seq": header["seq"]}))
    assert "limit is 1024" in c.recv()["error"]
    for _ in range(200):  # a flood: answered with one error, not 200
        c.ws.send('{"type": "next"}')
    errors = []
    while True:
        try:
            errors.append(c.recv(timeout=2)["error"])  # the refusals eaten in silence are answered after 1 s
        except TimeoutError:
            break
    assert any("too many messages" in e for e in errors) and len(errors) < 100
    time.sleep(2.5)  # the bucket refills
    c.send(type="move", move="up", seq=header["seq"])
    header, _ = c.frame()
    assert header["step"] == 1
    c.ws.send("x" * 40_000)  # past the transport's limit: the connection is closed (1009), the session is not
    with pytest.raises(ConnectionClosed) as closed:
        c.recv()
    assert closed.value.rcvd.code == 1009  # "message too big", from the server
    c = Client(srv, token)
    assert c.recv()["state"] == "playing"
    assert c.frame()[0]["step"] == 1


def test_the_server_binds_this_machine_only_unless_told(srv) -> None:
    from lerobot_blindfold.serve.cli import _parser

    assert srv.sock.getsockname()[0] == "127.0.0.1"  # the socket itself, not just a default
    assert _parser().parse_args(["--out", "x"]).host == "127.0.0.1"  # the command (test_serve_restart runs it)


def test_a_participant_sees_only_their_own_game(srv) -> None:
    first, second = enrol(srv), enrol(srv)
    a = Client(srv, first)
    header, image = a.start()
    a.play(header, ["up"])
    b = Client(srv, second)
    hello = b.recv()
    assert (hello["pid"], hello["state"], hello["progress"]["done"]) == ("p001", "consent", 0)
    with pytest.raises(TimeoutError):  # nothing of the first participant's game follows
        b.recv(timeout=1)


def test_only_a_post_enrols_a_head_or_any_other_method_takes_no_place(tmp_path: Path) -> None:
    """Link previewers and mail scanners send HEAD: it must see the landing page, not take a place."""
    with ServerThread(make_study(participants=2), tmp_path / "s") as srv:
        join = f"{srv.url}/join/{srv.server.participants.join_token}"
        assert status(join, "HEAD") == 200 and status(join, "GET") == 200
        for method in ("OPTIONS", "PUT", "DELETE", "PATCH"):
            assert status(join, method, data=b"") == 405, method
        assert srv.server.participants.all == []
        assert not (srv.server.out / "participants.json").exists()  # nothing written either
        assert status(join, "POST", data=b"") == 200 and len(srv.server.participants.all) == 1


# Messages a stranger's script may send: each must get an error frame, and the session goes on.
NASTY = [
    '{"type": ["move"]}', '{"type": {}}', '{"type": null}', '{"type": 7}', '{"type": true}', "{}", '""', "null",
    '{"type": "move", "move": "up", "seq": %s, "lat": 1%s}' % ("{seq}", "0" * 400),  # a 400-digit latency
    '{"type": "move", "move": "up", "seq": 1%s}' % ("0" * 400), '{"type": "move", "move": "up", "seq": -1}',
    '{"type": "move", "move": "up", "seq": 1.0}', '{"type": "move", "move": ["up"], "seq": {seq}}',
    '{"type": "move", "move": {"up": 1}, "seq": {seq}}', '{"type": "move", "move": null, "seq": {seq}}',
    '{"type": "move", "move": "up", "seq": {seq}, "lat": 1e999}', '{"type": "move", "move": "up", "seq": {seq}, '
    '"lat": "5"}', '{"type": "move", "move": "up", "seq": {seq}, "lat": [5]}', '{"type": "redo", "seq": [1]}',
    '{"type": "consent", "version": ["v7"]}', '{"type": "consent", "version": {"v": 7}}',
    '{"type": "next", "%s": 1}' % ("k" * 300), "[" * 500 + "]" * 500, '{"type": "ack", "seq": 0, "lat": -1e308}',
    '{"type": "move", "move": "\\ud800", "seq": {seq}}',
]


def test_messages_of_any_shape_get_an_error_frame_and_the_connection_stays(srv) -> None:
    from lerobot_blindfold.serve.protocol import ProtocolError, parse

    c = Client(srv, enrol(srv))
    header, _ = c.start()
    for text in NASTY:
        text = text.replace("{seq}", str(header["seq"]))
        try:  # the parser itself: a message or a ProtocolError, never another exception
            parse(text)
        except ProtocolError:
            pass
        c.ws.send(text)
        answer = c.recv()
        assert isinstance(answer, dict) and answer["type"] == "error", (text[:60], answer)
    c.send(type="move", move="up", seq=header["seq"])  # the same connection, the same episode, the same frame
    header, _ = c.frame()
    assert header["step"] == 1


def test_the_parser_raises_nothing_but_a_protocol_error_for_any_value_of_any_field() -> None:
    from lerobot_blindfold.serve.protocol import SCHEMAS, ProtocolError, parse

    values = [None, True, False, 0, -1, 7, 10**400, -(10**400), 1.5, 1e308, "", "up", "x" * 50, [], ["up"], {},
              {"a": [1]}, [[[]]]]
    valid = {"move": "up", "seq": 1, "lat": 2.5, "version": "v7"}
    for kind in [*SCHEMAS, None, 3, ["move"], {"type": "move"}]:
        schema = SCHEMAS.get(kind, {}) if isinstance(kind, str) else {}
        for name in ["type", *schema]:
            for value in values:
                msg = {"type": kind, **{f: valid[f] for f in schema}, name: value}
                try:
                    parse(json.dumps(msg))
                except ProtocolError:
                    pass
