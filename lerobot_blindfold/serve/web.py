"""The HTTP side of the server: its routes (Starlette), who may open what, and the headers every response gets.

Endpoints (no other exists; none takes a path or file name from the client):

    GET  /join/<recruit token>   the study's landing page    POST: enrol, then 303 to /p/<participant token>
    GET  /p/<participant token>  the participant's page      WS /ws/<participant token>: the game (game.py)
    GET  /organiser              progress, success, exploration per condition, the datasets (organiser token)
    GET  /organiser/progress.json   POST /organiser/flush   (organiser token: ``Authorization: Bearer``
                                 or ``?token=``)
    GET  /static/participant.js, /static/style.css

A wrong or unknown token is a 404 (the organiser's pages: 401), the same answer whatever part of it was wrong.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
from starlette.routing import Route, WebSocketRoute
from starlette.websockets import WebSocket

from . import pages
from .organiser import progress
from .participants import same_secret

if TYPE_CHECKING:
    from .game import StudyHost

CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' blob:; connect-src 'self' "
       "ws://{host} wss://{host}; form-action 'self'; frame-ancestors 'none'; base-uri 'none'")
SECURITY_HEADERS = [
    (b"referrer-policy", b"no-referrer"),  # tokens live in the addresses: never hand them to another site
    (b"x-content-type-options", b"nosniff"),
    (b"cache-control", b"no-store"),
]
COOKIE = "bf_participant"  # set on /join only: the same browser coming back to the link gets its own page again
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

    async def join(request: Request) -> Response:
        if not same_secret(request.path_params["token"], people.join_token):
            return _not_found()
        if people.of_token(request.cookies.get(COOKIE, "")) is not None:  # joined already: no second place
            return RedirectResponse(f"/p/{request.cookies[COOKIE]}", status_code=303)
        if request.method == "GET":  # a link preview or a prefetch must not take a place in the study
            return HTMLResponse(pages.join_page(study, request.url.path, people.full),
                                status_code=410 if people.full else 200)
        token = await server.enrol()
        if token is None:
            return HTMLResponse(pages.join_page(study, "", True), status_code=410)
        response = RedirectResponse(f"/p/{token}", status_code=303)
        response.set_cookie(COOKIE, token, max_age=180 * 24 * 3600, path="/join", httponly=True, samesite="lax")
        return response

    async def participant(request: Request) -> Response:
        if people.of_token(request.path_params["token"]) is None:
            return _not_found()
        return HTMLResponse(pages.participant_page(study))

    async def organiser(request: Request) -> Response:
        if not organiser_ok(request):
            return _unauthorised()
        join_url = f"{request.base_url}join/{people.join_token}"
        return HTMLResponse(pages.organiser_page(progress(server), people.organiser_token, join_url))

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
        Route("/join/{token}", join, methods=["GET", "POST"]),
        Route("/p/{token}", participant),
        Route("/organiser", organiser),
        Route("/organiser/progress.json", organiser_json),
        Route("/organiser/flush", organiser_flush, methods=["POST"]),
        *(Route(f"/static/{name}", static(name)) for name in pages.ASSETS),
        WebSocketRoute("/ws/{token}", websocket),
    ]
    return SecurityHeaders(Starlette(routes=routes))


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
