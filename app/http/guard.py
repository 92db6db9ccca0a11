"""The service's outer ASGI layer (:class:`Guard`): Host names, body size and time, requests in
flight, HEAD, and the client's going away; it answers before FastAPI sees a request."""

import asyncio
import json

from ..echo import json_bytes, short

#: Largest request body [bytes]; a larger one answers 413 before it is read. A situation's TOML is at
#: most 64 KiB (as JSON text, escaped, at most about 6 times that).
MAX_BODY_BYTES = 1024 * 1024
#: Requests the service works on at once (their bodies arrived: waiting or answering); beyond them 503.
MAX_IN_FLIGHT = 128
#: Bytes of request bodies still arriving that the service holds together; beyond them 503. With
#: MAX_CONNECTIONS stalled bodies of up to MAX_BODY_BYTES each this bounds their memory.
MAX_BUFFERED_BYTES = 64 * 1024 * 1024
#: Default seconds a client may take to send a request's headers, and again its body.
CLIENT_TIMEOUT = 10.0


def _host_of(headers) -> str | None:
    """The host name of a request's Host header (port and IPv6 brackets removed, lower case)."""
    value = next((v for k, v in headers if k == b"host"), None)
    if value is None:
        return None
    host = value.decode("latin-1").strip().lower()
    if host.startswith("["):
        return host[1:host.find("]")] if "]" in host else host
    name, _, port = host.rpartition(":")
    return (name if name and port.isdigit() else host).rstrip(".")


def norm_host(name: str) -> str:
    """A host name as the Host header's is compared: lower case, without IPv6 brackets or a final dot."""
    name = str(name).strip().lower()
    return (name[1:-1] if name.startswith("[") and name.endswith("]") else name).rstrip(".")


async def _reply(send, status, detail, retry_after=None, close=False):
    """One JSON answer {"detail": ...} straight from the ASGI layer (before the application)."""
    body = json_bytes(json.dumps({"detail": detail}, ensure_ascii=False))
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    if retry_after is not None:
        headers.append((b"retry-after", str(int(retry_after)).encode()))
    if close:
        headers.append((b"connection", b"close"))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body, "more_body": False})


class Guard:
    """The service's outer ASGI layer, before FastAPI sees a request:

    - Host: with `allowed_hosts` (``throwing serve`` gives its bound names), a request for another
      host name answers 400: a page on another site that rebinds its DNS name to 127.0.0.1 cannot
      talk to the service (``*`` allows any);
    - the body: at most `max_body` bytes (413 before it is read, by its Content-Length, or once the
      bytes pass it), all of it within `client_timeout` seconds (408); the bodies still arriving
      hold at most `max_buffered` bytes together (503 with Retry-After beyond);
    - then at most `max_in_flight` requests at once (503 with Retry-After beyond): a client that
      stalls in its body holds no place among them (300 stalled bodies held all 128 before);
    - HEAD is answered as GET without the body, wherever GET is served;
    - the client's going away sets ``scope["throwing.gone"]`` (an asyncio.Event) for the planner.
    """

    def __init__(self, app, allowed_hosts=None, max_body=MAX_BODY_BYTES, client_timeout=CLIENT_TIMEOUT,
                 max_in_flight=MAX_IN_FLIGHT, max_buffered=MAX_BUFFERED_BYTES):
        self.app = app
        self.allowed = None if allowed_hosts is None else {norm_host(h) for h in allowed_hosts}
        self.max_body, self.client_timeout, self.max_in_flight = int(max_body), float(client_timeout), int(max_in_flight)
        self.max_buffered = int(max_buffered)
        self.in_flight = 0
        self.buffered = 0  # bytes of bodies still arriving

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        refused = self._refusal(scope.get("headers") or [])
        if refused is not None:
            return await _reply(send, *refused, close=True)
        # the body first, outside the in-flight count: clients that stall half-way through theirs hold
        # no place of the requests being worked on, only their bytes, bounded together by max_buffered
        body = await self._body(receive, send)
        if body is None:
            return
        if self.in_flight >= self.max_in_flight:
            return await _reply(send, 503, f"busy: {self.in_flight} requests in progress; retry shortly", retry_after=1)
        self.in_flight += 1
        try:
            return await self._forward(scope, receive, send, body)
        finally:
            self.in_flight -= 1

    def _refusal(self, headers):
        """(status, detail) of a request refused by its headers alone (its Host, its Content-Length), or None."""
        if self.allowed is not None and "*" not in self.allowed:
            host = _host_of(headers)
            if host not in self.allowed:
                shown = "no Host header" if host is None else f"Host {short(host, 60)!r}"
                return 400, (f"{shown} is not a name this service answers to ({', '.join(sorted(self.allowed))}); "
                             "start it with --allow-host NAME to add one")
        length = next((v for k, v in headers if k == b"content-length"), None)
        if length is not None and length.strip().isdigit() and int(length) > self.max_body:
            return 413, self._too_large(int(length))
        return None

    async def _body(self, receive, send) -> bytes | None:
        """The request's whole body, or None where it was answered (too large, too many bytes arriving,
        too slow) or the client went away."""
        chunks, size = [], 0
        try:
            async with asyncio.timeout(self.client_timeout):
                while True:
                    message = await receive()
                    if message["type"] == "http.disconnect":
                        return None
                    chunk = message.get("body", b"")
                    size += len(chunk)
                    if size > self.max_body:
                        return await _reply(send, 413, self._too_large(None), close=True)
                    if self.buffered + len(chunk) > self.max_buffered:
                        return await _reply(send, 503, f"busy: {self.buffered:,} bytes of request bodies are "
                                                       "arriving; retry shortly", retry_after=1, close=True)
                    self.buffered += len(chunk)
                    chunks.append(chunk)
                    if not message.get("more_body", False):
                        return b"".join(chunks)
        except TimeoutError:
            return await _reply(send, 408, f"the request's body did not arrive within {self.client_timeout:g} s",
                                close=True)
        finally:
            self.buffered -= sum(len(c) for c in chunks)

    async def _forward(self, scope, receive, send, body: bytes):
        """Hand the request to the application with its body replayed; ``scope["throwing.gone"]`` is set
        once the client goes away; HEAD as GET without the body."""
        gone = asyncio.Event()
        watch = asyncio.ensure_future(_watch_disconnect(receive, gone))
        try:
            scope = dict(scope)
            scope["throwing.gone"] = gone
            if scope["method"] == "HEAD":
                scope["method"] = "GET"
                return await self.app(scope, _replay(body, gone), _without_body(send))
            return await self.app(scope, _replay(body, gone), send)
        finally:
            watch.cancel()

    def _too_large(self, length) -> str:
        what = f"the body is {length:,} bytes" if length is not None else "the body is larger"
        return f"{what}; this service takes at most {self.max_body:,} bytes ({self.max_body / 2**20:g} MiB)"


async def _watch_disconnect(receive, gone: asyncio.Event):
    """Set `gone` once the client goes away (after the body, only http.disconnect comes)."""
    while (await receive())["type"] != "http.disconnect":
        pass
    gone.set()


def _replay(body: bytes, gone: asyncio.Event):
    """An ASGI receive that gives the application `body` whole, then http.disconnect once `gone` is set."""
    replayed = False

    async def replay():
        nonlocal replayed
        if not replayed:
            replayed = True
            return {"type": "http.request", "body": body, "more_body": False}
        await gone.wait()
        return {"type": "http.disconnect"}
    return replay


def _without_body(send):
    """An ASGI send that passes a GET's status and headers (its length too), and no body: HEAD's answer."""

    async def send_head(message):
        if message["type"] == "http.response.body":
            if message.get("more_body", False):
                return
            message = {"type": "http.response.body", "body": b"", "more_body": False}
        await send(message)
    return send_head
