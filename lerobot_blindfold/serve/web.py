"""The HTTP side of the server: its routes (Starlette), who may open what, and the headers every response gets.

Endpoints (no other exists; none takes a path or file name from the client):

    GET  /join/<recruit token>   the study's landing page    POST: enrol, then 303 to /p/<participant token>
                                 (only when the study's ``recruitment_link`` is on; otherwise a 404)
    GET  /i/<invitation token>   a personal invitation's landing page    POST: enrol with it (once), then 303
    GET  /p/<participant token>  the participant's page      WS /ws/<participant token>: the game (game.py)
    GET  /organiser              progress, success, exploration per condition, the datasets (organiser token)
    GET  /organiser/progress.json   POST /organiser/flush   POST /organiser/invitations: new personal
                                 invitations, as CSV, a printable page or JSON (organiser token:
                                 ``Authorization: Bearer`` or ``?token=``)
    GET  /static/participant.js, /static/style.css

Only a POST enrols: GET (and HEAD, which Starlette answers from the GET route) shows the landing page, so a
link preview or a mail scanner takes no place. A wrong or unknown token is a 404 (the organiser's pages: 401),
the same answer whatever part of it was wrong.
"""

from __future__ import annotations

import csv
import io
import re
from typing import TYPE_CHECKING, Any
from urllib.parse import parse_qs, urlsplit

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
from starlette.routing import Route, WebSocketRoute
from starlette.websockets import WebSocket

from . import pages
from .organiser import progress
from .participants import Invitation, InvitationError, same_secret

if TYPE_CHECKING:
    from .game import StudyHost

CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' blob:; connect-src 'self' "
       "ws://{host} wss://{host}; form-action 'self'; frame-ancestors 'none'; base-uri 'none'")
SECURITY_HEADERS = [
    (b"referrer-policy", b"no-referrer"),  # tokens live in the addresses: never hand them to another site
    (b"x-content-type-options", b"nosniff"),
    (b"cache-control", b"no-store"),
]
COOKIE = "bf_participant"  # set on enrolment: the same browser coming back to the link gets its own page again
CLOSE_REFUSED = 4403  # closing before accept makes the handshake an HTTP 403


def make_app(server: StudyHost) -> Any:
    """The ASGI app of ``server``: the routes below, wrapped in the security headers."""
    study, people = server.study, server.participants

    def organiser_ok(request: Request) -> bool:
        auth = request.headers.get("authorization", "")
        given = auth[7:] if auth.lower().startswith("bearer ") else request.query_params.get("token", "")
        return same_secret(given, people.organiser_token)

    async def home(request: Request) -> Response:
        return HTMLResponse(pages.message_page(study.name, "Please open the link you were given to take part."))

    def back_to_own_page(request: Request, invitation: Invitation | None = None) -> Response | None:
        """A browser that joined already goes back to its own page (for an invitation: if it joined with that
        one; another person's invitation on a shared computer enrols that person)."""
        token = request.cookies.get(COOKIE, "")
        p = people.of_token(token)
        if p is None or (invitation is not None and p.invitation != invitation.id):
            return None
        return RedirectResponse(f"/p/{token}", status_code=303)

    def enrolled(token: str) -> Response:
        response = RedirectResponse(f"/p/{token}", status_code=303)
        response.set_cookie(COOKIE, token, max_age=180 * 24 * 3600, path="/", httponly=True, samesite="lax")
        return response

    def shared_link_ok(request: Request) -> bool:
        return study.recruitment_link and same_secret(request.path_params["token"], people.join_token)

    async def join_page(request: Request) -> Response:  # GET, HEAD: never enrols
        if not shared_link_ok(request):
            return _not_found()
        return back_to_own_page(request) or HTMLResponse(
            pages.join_page(study, request.url.path, people.full), status_code=410 if people.full else 200)

    async def join(request: Request) -> Response:  # POST
        if not shared_link_ok(request):
            return _not_found()
        if (back := back_to_own_page(request)) is not None:  # joined already: no second place
            return back
        token = await server.enrol()
        return enrolled(token) if token is not None else HTMLResponse(pages.join_page(study, "", True), 410)

    def invitation_or_answer(request: Request) -> tuple[Invitation | None, Response | None]:
        inv = people.invitation_of(request.path_params["token"])
        if inv is None:
            return None, _not_found()
        if (back := back_to_own_page(request, inv)) is not None:
            return None, back
        if inv.id in people.used():
            return None, _invitation_used(study.name)
        return inv, None

    async def invitation_page(request: Request) -> Response:  # GET, HEAD: never enrols
        inv, answer = invitation_or_answer(request)
        return answer or HTMLResponse(pages.join_page(study, request.url.path, False))

    async def invitation(request: Request) -> Response:  # POST
        inv, answer = invitation_or_answer(request)
        if answer is not None:
            return answer
        token = await server.enrol(inv)
        return enrolled(token) if token is not None else _invitation_used(study.name)

    async def participant(request: Request) -> Response:
        if people.of_token(request.path_params["token"]) is None:
            return _not_found()
        return HTMLResponse(pages.participant_page(study))

    async def organiser(request: Request) -> Response:
        if not organiser_ok(request):
            return _unauthorised()
        join_url = f"{request.base_url}join/{people.join_token}" if study.recruitment_link else None
        return HTMLResponse(pages.organiser_page(progress(server), people.organiser_token, join_url))

    async def organiser_invitations(request: Request) -> Response:
        if not organiser_ok(request):
            return _unauthorised()
        as_json = "json" in request.headers.get("accept", "")
        try:
            form = await _form(request)
            labels, kind = invitation_request(form, as_json)
            issued = await server.issue_invitations(labels)
        except InvitationError as err:
            if as_json:
                return JSONResponse({"error": str(err)}, status_code=400)
            return HTMLResponse(pages.message_page("Invitations", str(err)), status_code=400)
        base = str(request.base_url).rstrip("/")
        rows = [{"invitation": inv.id, "label": inv.label or "", "link": f"{base}/i/{token}"} for token, inv in issued]
        if kind == "json":
            return JSONResponse({"invitations": rows})
        if kind == "html":
            return HTMLResponse(pages.invitations_page(study.name, rows))
        name = f"{study.name}-invitations-{rows[0]['invitation']}-{rows[-1]['invitation']}.csv"
        return Response(_csv(rows), media_type="text/csv; charset=utf-8",
                        headers={"content-disposition": f'attachment; filename="{name}"'})

    async def organiser_json(request: Request) -> Response:
        if not organiser_ok(request):
            return _unauthorised()
        return JSONResponse(progress(server))

    async def organiser_flush(request: Request) -> Response:
        if not organiser_ok(request):
            return _unauthorised()
        added = await server.flush_soon()
        if "json" in request.headers.get("accept", ""):
            return JSONResponse({"appended": added})
        return RedirectResponse(f"/organiser?token={people.organiser_token}", status_code=303)

    async def websocket(ws: WebSocket) -> None:
        p = people.of_token(ws.path_params.get("token", ""))
        if p is None or not _same_origin(ws):
            await ws.close(code=CLOSE_REFUSED)
            return
        await ws.accept()
        await server.game.connection(ws, p)

    def static(name: str) -> Any:
        kind, data = pages.ASSETS[name]

        async def serve(request: Request) -> Response:
            return Response(data, media_type=kind)

        return serve

    routes = [
        Route("/", home),
        Route("/join/{token}", join_page, methods=["GET"]),  # Starlette adds HEAD to a GET route
        Route("/join/{token}", join, methods=["POST"]),  # the one method that takes a place
        Route("/i/{token}", invitation_page, methods=["GET"]),
        Route("/i/{token}", invitation, methods=["POST"]),
        Route("/p/{token}", participant),
        Route("/organiser", organiser),
        Route("/organiser/progress.json", organiser_json),
        Route("/organiser/flush", organiser_flush, methods=["POST"]),
        Route("/organiser/invitations", organiser_invitations, methods=["POST"]),
        *(Route(f"/static/{name}", static(name)) for name in pages.ASSETS),
        WebSocketRoute("/ws/{token}", websocket),
    ]
    return SecurityHeaders(Starlette(routes=routes))


INVITATION_FORMATS = ("csv", "html", "json")
MAX_FORM_BYTES = 1 << 20  # 10,000 labels of 64 characters fit; a form this server gets is never bigger


async def _form(request: Request) -> dict[str, str]:
    """An HTML form's fields (``application/x-www-form-urlencoded``), first value of each, read up to
    ``MAX_FORM_BYTES`` (python-multipart, which Starlette's own ``request.form()`` needs, is not a dependency)."""
    body = b""
    async for chunk in request.stream():
        body += chunk
        if len(body) > MAX_FORM_BYTES:
            raise InvitationError(f"the form is over {MAX_FORM_BYTES} bytes; ask for fewer invitations at once")
    try:
        fields = parse_qs(body.decode("utf-8"), keep_blank_values=True, max_num_fields=8)
    except (UnicodeDecodeError, ValueError) as err:
        raise InvitationError(f"the form could not be read ({str(err)[:80]}); send count=<n> or labels=<one per "
                              "line> as application/x-www-form-urlencoded") from None
    return {k: v[0] for k, v in fields.items()}


def invitation_request(form: dict[str, str], as_json: bool) -> tuple[list[str | None], str]:
    """(labels, format) of an organiser's request for invitations: ``labels`` (one per line: one invitation
    each) or ``count`` (that many unlabelled ones), and ``format`` (csv, html, json)."""
    kind = form.get("format", "").strip() or ("json" if as_json else "csv")
    if kind not in INVITATION_FORMATS:
        raise InvitationError(f"format={kind[:20]!r} is not valid; choose one of {list(INVITATION_FORMATS)}")
    labels = [line.strip() for line in form.get("labels", "").splitlines() if line.strip()]
    count = form.get("count", "").strip()
    if labels:
        if count and count != str(len(labels)):
            raise InvitationError(f"count={count[:20]!r} but {len(labels)} labels were given; give one or the other")
        return labels, kind
    if not count.isdigit() or not 1 <= int(count) <= 10_000:
        raise InvitationError(f"count={count[:20]!r} must be a number of invitations in 1..10000 (or give labels, "
                              "one per line)")
    return [None] * int(count), kind


def _csv(rows: list[dict[str, str]]) -> str:
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=["invitation", "label", "link"], lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return out.getvalue()


def _invitation_used(title: str) -> Response:
    return HTMLResponse(pages.message_page(title, "This invitation has been used. If you joined with it, open the "
                                           "page you got then (in the same browser, this link takes you back)."),
                        status_code=410)


def _not_found() -> Response:
    return HTMLResponse(pages.message_page("Not found", "There is nothing here."), status_code=404)


def _unauthorised() -> Response:
    return HTMLResponse(pages.message_page("Organiser", "This page needs the organiser's token."), status_code=401,
                        headers={"www-authenticate": "Bearer"})


def _same_origin(ws: WebSocket) -> bool:
    """A browser's websocket must come from a page of this server (no other site may drive a participant's game
    with a token it learnt); clients that send no Origin (scripts, the load benchmark) pass."""
    origin = ws.headers.get("origin")
    return origin is None or urlsplit(origin).netloc == ws.headers.get("host")


class SecurityHeaders:
    """Adds the security headers to every HTTP response (a pure ASGI wrapper: websockets pass untouched)."""

    def __init__(self, app: Any) -> None:
        self.app = app

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)

        host = dict(scope.get("headers", [])).get(b"host", b"").decode("latin-1")
        # The page's own websocket, by name: not every browser counts ws:// to the same host as 'self'.
        csp = CSP.format(host=host if re.fullmatch(r"[A-Za-z0-9.:\[\]-]{1,255}", host) else "none.invalid")

        async def with_headers(message: dict) -> None:
            if message["type"] == "http.response.start":
                headers = [*message.get("headers", []), *SECURITY_HEADERS, (b"content-security-policy", csp.encode())]
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, with_headers)
