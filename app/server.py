"""``throwing serve``'s server: the address checked and bound before anything loads, uvicorn with a
deadline for a request's head and a bound on connections, stopped by SIGHUP as by SIGTERM and
SIGINT, and the application of :func:`app.service.create_app` on it."""

import threading
from pathlib import Path

from throwing.errors import UserError

from .http.guard import CLIENT_TIMEOUT, norm_host
from .pool import TIME_LIMIT

#: Open connections the server keeps; one more is closed at once.
MAX_CONNECTIONS = 1000
#: Largest request head (request line and headers) [bytes] (h11's bound).
MAX_HEADER_BYTES = 16 * 1024
#: The plans' archive of `throwing serve` without --archive (relative to where it runs; its folder is made).
DEFAULT_ARCHIVE = "out/archive.sqlite"
#: The Host names a service answers by default (besides its --host and --allow-host names).
LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")


def _http_protocol(client_timeout=CLIENT_TIMEOUT, max_connections=MAX_CONNECTIONS):
    """uvicorn's h11 protocol with a deadline for a request's head: a connection that has not sent
    a whole request line and headers within `client_timeout` seconds of its opening (or of the last
    answer) is closed (uvicorn waits for ever: 600 half-sent requests were never timed out);
    beyond `max_connections` open connections a new one is closed at once."""
    from uvicorn.protocols.http.h11_impl import H11Protocol

    class Protocol(H11Protocol):
        _head_timer = None

        def connection_made(self, transport):
            super().connection_made(transport)
            if len(self.connections) > max_connections:
                transport.close()
                return
            self._arm()

        def _arm(self):
            self._disarm()
            self._head_timer = self.loop.call_later(client_timeout, self._head_timeout)

        def _disarm(self):
            if self._head_timer is not None:
                self._head_timer.cancel()
                self._head_timer = None

        def _head_timeout(self):
            self._head_timer = None
            waiting = self.cycle is None or self.cycle.response_complete  # no request in progress
            if waiting and not self.transport.is_closing():
                self.transport.close()

        def handle_events(self):
            before = self.cycle
            super().handle_events()
            if self.cycle is not before:  # a request's head is in: the application has it now
                self._disarm()

        def on_response_complete(self):
            super().on_response_complete()
            if not self.transport.is_closing() and (self.cycle is None or self.cycle.response_complete):
                self._arm()

        def connection_lost(self, exc):
            self._disarm()
            super().connection_lost(exc)

    return Protocol


def allowed_hosts_of(host: str, extra=()) -> list[str]:
    """The Host names ``throwing serve --host HOST --allow-host ...`` answers to: the loopback
    names, its own host, and each --allow-host."""
    names = list(LOCAL_HOSTS) + [host] + list(extra or ())
    return sorted({norm_host(n) for n in names if n})



def serve(host="127.0.0.1", port=8000, allow_host=(), checkpoint=None, workers=2, queue=16, threads=False,
          archive=DEFAULT_ARCHIVE, time_limit=TIME_LIMIT, client_timeout=CLIENT_TIMEOUT, parent_pid=None):
    """Serve the planning service and the studio on (`host`, `port`) until stopped (SIGINT, SIGTERM,
    SIGHUP). `allow_host`: more Host names it answers to; `archive`: the plans' archive ("none": keep
    none); `parent_pid`: a process it dies with (``throwing load``'s server). The bounds of the
    numbers are the request's (``app.commands.serve.ServeRequest``); the names are checked here."""
    try:
        import fastapi  # noqa: F401
        import uvicorn
    except ImportError:
        raise UserError("throwing serve needs the optional packages fastapi and uvicorn "
                        "(pip install 'throwing-cgan[serve]')") from None
    if parent_pid is not None:  # `throwing load`'s server: it dies with its parent
        from throwing.environment import die_with_parent

        die_with_parent(parent_pid)
    _check_names(checkpoint, allow_host)
    sock = bind_socket(host, port)  # before the generator loads: a bad address fails at once
    app = None
    try:
        from app.service import create_app
        import torch

        torch.set_num_threads(1)  # searches run in parallel threads; torch's own would only compete
        archive = _open_archive(archive)
        hosts = allowed_hosts_of(host, allow_host)
        app = create_app(checkpoint, workers, queue, time_limit, processes=not threads,
                         archive=archive, allowed_hosts=hosts, client_timeout=client_timeout)
        _announce(app, host, sock.getsockname()[1], hosts, allow_host)  # the port bound (--port 0: a free one)
        config = uvicorn.Config(app, log_level="warning", http=_http_protocol(client_timeout),
                                h11_max_incomplete_event_size=MAX_HEADER_BYTES, timeout_keep_alive=5)
        _server_class(uvicorn)(config).run(sockets=[sock])
    finally:
        sock.close()
        if app is not None:
            app.state.planner.close()


def _check_names(checkpoint, allow_host):
    """UserError naming the flag where --checkpoint is no shipped generator or an --allow-host no host name."""
    from training.generators import shipped_names

    if checkpoint is not None and checkpoint not in shipped_names():
        raise UserError(f"--checkpoint {checkpoint} is not a shipped generator ({', '.join(shipped_names())})")
    for name in allow_host or ():
        if not name.strip() or any(c in name for c in " /\\?#@"):
            raise UserError(f"--allow-host {name!r} is not a host name")


def _open_archive(archive):
    """The plans' archive to keep (None for "none"), checked before the generator loads: a file that is
    no archive, a path that cannot be written, or a stored plan the planner would read that does not
    hold up (text in its target, a cut motion), fails in one line. The default's folder is made, as
    --out-dir defaults are."""
    default_archive = archive == DEFAULT_ARCHIVE
    archive = None if archive.lower() == "none" else archive
    if archive is not None:
        from throwing import fileio

        if default_archive:
            Path(DEFAULT_ARCHIVE).parent.mkdir(parents=True, exist_ok=True)
        fileio.check_output(archive, what="--archive")
        from search.plan_store import PlanStore

        with PlanStore(archive) as store:
            # the plans the workers' planners read, checked here: a bad row is this one line, not a
            # traceback from every worker's start-up
            store.motions(clean_only=True)
    return archive


def _announce(app, host, port, hosts, allow_host):
    """Print where the studio is served, and, bound to every address without --allow-host, which names it answers."""
    shown = f"[{host}]" if ":" in host else host
    print(f"throwing serve: generator {app.state.planner.info['generator']}; studio at http://{shown}:{port}/ "
          f"(API docs /docs); Ctrl-C stops", flush=True)
    if host in ("0.0.0.0", "::", "") and not allow_host:
        print(f"throwing serve: it answers only requests for {', '.join(hosts)}; add the names clients use "
              "with --allow-host NAME", flush=True)


def _server_class(uvicorn):
    """uvicorn's Server, stopped by SIGHUP (a closed terminal) as gracefully as by SIGTERM and SIGINT.

    uvicorn captures only SIGINT and SIGTERM while it serves; a SIGHUP reached app.cli's handler
    instead, whose KeyboardInterrupt broke into the event loop (tracebacks of uvicorn's tasks). Here
    SIGHUP is captured with them: the server shuts down, and afterwards uvicorn raises the captured
    signal again under the handler of before, so the command ends as after a SIGTERM (app.cli:
    "interrupted", exit status 130)."""
    import contextlib
    import signal

    class Server(uvicorn.Server):
        @contextlib.contextmanager
        def capture_signals(self):
            hup = getattr(signal, "SIGHUP", None)
            with super().capture_signals():  # its exit re-raises the captured signals, SIGHUP among them
                if hup is None or threading.current_thread() is not threading.main_thread():
                    yield
                    return
                before = signal.signal(hup, self.handle_exit)
                try:
                    yield
                finally:
                    signal.signal(hup, before)

    return Server


def bind_socket(host: str, port: int):
    """A TCP socket bound to (host, port) for uvicorn to serve on: UserError naming ``--host`` where the
    host does not resolve, ``--port`` where the address cannot be bound (in use, not this machine's, no
    permission), instead of uvicorn's own error after the generator has loaded. The first address the
    host resolves to is bound (as uvicorn binds a single address)."""
    import socket

    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, proto=socket.IPPROTO_TCP)
    except (socket.gaierror, UnicodeError, ValueError) as e:
        raise UserError(f"--host {host!r} does not resolve ({getattr(e, 'strerror', None) or e})") from None
    family, kind, proto, _, addr = infos[0]
    sock = socket.socket(family, kind, proto)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as uvicorn: a restart may rebind at once
        sock.bind(addr)
    except OSError as e:
        sock.close()
        raise UserError(f"--port {port}: cannot listen on {host}:{port} ({e.strerror or e})") from None
    return sock
