"""`throwing load` (`make load`): concurrent clients against a local planning service.

Starts ``throwing serve`` on a free loopback port (nothing else is reachable), then:

1. **warm l1**: CLIENTS clients, each sending PLANS ``/plan`` requests for situation l1 at 1.0 m
   (a new seed each), keep-alive connections;
2. **mixed**: the same clients, PLANS requests each, cycling over the built-in and the coverage
   battery's situations at their targets.

For each phase: p50 / p99 / max latency, throughput, errors (any answer but 200), and the
server's resident memory (RSS, from /proc) before and after. Bounded: at most ``--max-seconds``
per phase, after which the clients stop and the figures say how many plans were sent.
Goals on the 2-core reference machine (issue 21): warm l1 with 8 clients p50 <= 100 ms,
p99 <= 500 ms, no errors, RSS flat.

Then three hostile phases (issue 30; ``--no-hostile`` leaves them out), each with the server's
peak RSS sampled every 0.1 s:

3. **big bodies**: 6 clients at once each try to send a 100 MB ``/plan`` body, half with a
   Content-Length, half chunked without one: every one must be answered 413;
4. **slow clients**: 600 connections send half a request (a head without its end, or a head and a
   tenth of its body) and stall, while one client plans and asks ``/health``: the plans must be
   answered, and the server must close every stalled connection within its ``--client-timeout``;
5. **flood**: 256 clients send 4 ``/plan`` requests each at once on new connections: every answer is
   a 200 or a 503 with Retry-After (never a 500, never a dropped connection).

Memory bound (docs/reliability.md): over the hostile phases the peak RSS of the server and its
workers stays within :data:`HOSTILE_RSS_HEADROOM_MB` of its RSS before them. Afterwards a plan
must be answered 200 and ``/health`` must say ok.
"""

from __future__ import annotations

import http.client
import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from throwing.errors import UserError

GOAL_P50_MS = 100.0
GOAL_P99_MS = 500.0
#: RSS growth over a phase that still counts as flat.
RSS_FLAT_FRACTION = 0.10
#: The hostile phases' sizes (issue 30).
BIG_BODIES, BIG_BODY_MB = 6, 100
SLOW_CLIENTS = 600
FLOOD_CLIENTS, FLOOD_EACH = 256, 4
#: The documented memory bound: the hostile phases' peak RSS (server and workers) at most this much
#: above the RSS before them [MB].
HOSTILE_RSS_HEADROOM_MB = 512.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            pass
    return out


def rss_mb(pid: int) -> float | None:
    """Resident memory [MB] of a process and all its descendants (the server and its search
    workers), from /proc; None where /proc is not there."""
    total, todo, seen = 0.0, [pid], set()
    while todo:
        p = todo.pop()
        if p in seen:
            continue
        seen.add(p)
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1]) / 1024
        except OSError:
            if p == pid:
                return None
        todo += _children(p)
    return total


class Server:
    """``throwing serve`` in a child process on 127.0.0.1 (a context manager). Its plans' archive is
    a fresh one in a temporary folder, removed on exit: a measurement neither reads earlier plans
    nor leaves its own behind."""

    def __init__(self, workers=2, queue=64, checkpoint=None, threads=False, client_timeout=None):
        import tempfile

        self.port = _free_port()
        self.tmp = tempfile.TemporaryDirectory(prefix="throwing-serve-")
        args = [sys.executable, "-m", "throwing", "serve", "--port", str(self.port), "--workers", str(workers),
                "--queue", str(queue), "--archive", os.path.join(self.tmp.name, "archive.sqlite"),
                "--parent-pid", str(os.getpid())]  # it dies with this process, even by kill -9
        if client_timeout is not None:
            args += ["--client-timeout", str(client_timeout)]
        if checkpoint:
            args += ["--checkpoint", checkpoint]
        if threads:
            args.append("--threads")
        self.args = args

    def __enter__(self):
        import tempfile

        env = dict(os.environ, THROWING_THREADS="1")
        # its output goes to a file, not a pipe nobody reads (a full pipe would stall the server)
        self.log = tempfile.TemporaryFile("w+")
        self.proc = subprocess.Popen(self.args, env=env, stdout=self.log, stderr=subprocess.STDOUT, text=True)
        deadline = time.time() + 180
        while time.time() < deadline:
            if self.proc.poll() is not None:
                self.log.seek(0)
                text = self.log.read()[-400:]
                self._close()
                raise UserError("throwing serve exited: " + text)
            try:
                status, _ = request(self.port, "GET", "/health", None, timeout=2)
                if status == 200:
                    return self
            except OSError:
                time.sleep(0.2)
        self.proc.kill()
        self.proc.wait()
        self._close()
        raise UserError("throwing serve did not answer within 180 s")

    def __exit__(self, *exc):
        self.proc.terminate()
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._close()

    def _close(self):
        """The server's log and its temporary archive folder, once it has stopped."""
        self.log.close()
        self.tmp.cleanup()


def request(port, method, path, body, timeout=60, conn=None):
    """(status, parsed JSON) of one request (on `conn` where given: keep-alive)."""
    own = conn is None
    conn = conn or http.client.HTTPConnection("127.0.0.1", port, timeout=timeout)
    try:
        data = None if body is None else json.dumps(body)
        conn.request(method, path, body=data, headers={"Content-Type": "application/json"} if data else {})
        r = conn.getresponse()
        payload = r.read()
        return r.status, (json.loads(payload) if payload else None)
    finally:
        if own:
            conn.close()


def phase(port, bodies_of_client, clients, max_seconds, pid=None) -> dict:
    """Run `clients` threads; client i sends bodies_of_client(i) in order. Latency per request [ms]."""
    latencies, errors, sent = [], [], [0]
    lock = threading.Lock()
    stop_at = time.perf_counter() + max_seconds
    rss0 = rss_mb(pid) if pid else None

    def client(i):
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=120)
        try:
            for body in bodies_of_client(i):
                if time.perf_counter() > stop_at:
                    return
                t0 = time.perf_counter()
                try:
                    status, _ = request(port, "POST", "/plan", body, conn=conn)
                except OSError as e:
                    status = f"{e.__class__.__name__}"
                    conn.close()
                    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=120)
                ms = (time.perf_counter() - t0) * 1000
                with lock:
                    sent[0] += 1
                    latencies.append(ms)
                    if status != 200:
                        errors.append(status)
        finally:
            conn.close()

    t0 = time.perf_counter()
    threads = [threading.Thread(target=client, args=(i,)) for i in range(clients)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    wall = time.perf_counter() - t0
    rss1 = rss_mb(pid) if pid else None
    lat = np.asarray(latencies) if latencies else np.zeros(1)
    return {"clients": clients, "plans": sent[0], "seconds": round(wall, 2),
            "throughput_per_s": round(sent[0] / wall, 2) if wall else None,
            "p50_ms": round(float(np.percentile(lat, 50)), 1), "p99_ms": round(float(np.percentile(lat, 99)), 1),
            "max_ms": round(float(lat.max()), 1), "errors": len(errors), "error_kinds": sorted(set(map(str, errors)))[:5],
            "rss_mb_before": rss0, "rss_mb_after": rss1,
            "rss_flat": None if not (rss0 and rss1) else bool(rss1 <= rss0 * (1 + RSS_FLAT_FRACTION)),
            "timed_out": time.perf_counter() > stop_at}


class RssPeak:
    """The peak resident memory [MB] of a process and its descendants, sampled every `every` s in a
    thread while the context is open (``.peak``; None where /proc is not there)."""

    def __init__(self, pid, every=0.1):
        self.pid, self.every, self.peak = pid, float(every), None
        self._stop = threading.Event()

    def _sample(self):
        while True:
            now = rss_mb(self.pid)
            if now is not None:
                self.peak = now if self.peak is None else max(self.peak, now)
            if self._stop.wait(self.every):
                return

    def __enter__(self):
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()


def _status_line(sock, timeout) -> int | str:
    """The HTTP status of the answer waiting on `sock`, or the name of what happened instead."""
    sock.settimeout(timeout)
    data = b""
    try:
        while b"\r\n" not in data:
            got = sock.recv(4096)
            if not got:
                return "closed" if not data else "truncated"
            data += got
    except TimeoutError:
        return "no answer"
    except OSError as e:
        return e.__class__.__name__
    parts = data.split(b"\r\n", 1)[0].split()
    return int(parts[1]) if len(parts) > 1 and parts[1].isdigit() else "garbled"


def _answered(sock) -> bool:
    import select

    return bool(select.select([sock], [], [], 0)[0])


def big_bodies(port, pid, clients=BIG_BODIES, mb=BIG_BODY_MB) -> dict:
    """`clients` at once each try to send an `mb` MB /plan body (a description that long); even ones
    declare their Content-Length, odd ones send it chunked without one. Each stops once the server
    answers. Every answer must be 413."""
    total = int(mb * (1 << 20))
    prefix, suffix = b'{"situation": "l1", "target": 1.0, "description": "', b'"}'
    block = b"x" * (1 << 20)
    results = [None] * clients

    def one(i):
        chunked = i % 2 == 1
        t0 = time.perf_counter()
        sent = 0
        with socket.create_connection(("127.0.0.1", port), timeout=60) as sock:
            head = f"POST /plan HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\n"
            head += "Transfer-Encoding: chunked\r\n\r\n" if chunked else \
                f"Content-Length: {len(prefix) + total + len(suffix)}\r\n\r\n"

            def put(data):
                sock.sendall(b"%x\r\n%s\r\n" % (len(data), data) if chunked else data)

            try:
                sock.sendall(head.encode())
                put(prefix)
                while sent < total and not _answered(sock):
                    put(block)
                    sent += len(block)
                if not _answered(sock):
                    put(suffix)
                    if chunked:
                        sock.sendall(b"0\r\n\r\n")
            except OSError:
                pass  # the server answered and closed while the body was still coming
            status = _status_line(sock, 30)
        results[i] = {"chunked": chunked, "status": status, "mb_sent": round(sent / (1 << 20), 1),
                      "seconds": round(time.perf_counter() - t0, 2)}

    with RssPeak(pid) as peak:
        rss0 = rss_mb(pid)
        threads = [threading.Thread(target=one, args=(i,)) for i in range(clients)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
    statuses = [r["status"] for r in results]
    return {"clients": clients, "body_mb": mb, "statuses": _counts(statuses),
            "mb_sent_max": max(r["mb_sent"] for r in results), "rss_mb_before": rss0, "rss_mb_peak": peak.peak,
            "ok": all(s == 413 for s in statuses)}


def _counts(values) -> dict:
    import collections

    return {str(k): v for k, v in sorted(collections.Counter(map(str, values)).items())}


def slow_clients(port, pid, client_timeout, clients=SLOW_CLIENTS) -> dict:
    """`clients` connections each send half a request and stall: even ones a head without its end,
    odd ones a whole head and a tenth of the body it announces. Meanwhile one client plans l1 and
    asks /health. The server must answer it, and close every stalled connection within
    `client_timeout` (and a second's slack)."""
    socks = []
    with RssPeak(pid) as peak:
        rss0 = rss_mb(pid)
        t0 = time.perf_counter()
        for i in range(clients):
            sock = socket.create_connection(("127.0.0.1", port), timeout=10)
            if i % 2 == 0:
                sock.sendall(f"POST /plan HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Le".encode())
            else:
                sock.sendall(f"POST /plan HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\n"
                             f"Content-Length: 1000\r\n\r\n{{\"situation\": \"l1\", ".encode())
            socks.append(sock)
        opened = time.perf_counter() - t0
        plans, health, errors, k = [], [], [], 0
        while time.perf_counter() - t0 < client_timeout + 1.0:
            t1 = time.perf_counter()
            status, _ = request(port, "GET", "/health", None, timeout=30)
            health.append((time.perf_counter() - t1) * 1000)
            t1 = time.perf_counter()
            status_p, _ = request(port, "POST", "/plan", {"situation": "l1", "target": 1.0, "seed": k}, timeout=60)
            plans.append((time.perf_counter() - t1) * 1000)
            errors += [s for s in (status, status_p) if s != 200]
            k += 1
        deadline = t0 + opened + client_timeout + 5.0
        ends = []
        for sock in socks:  # what each stalled connection saw: an answer (408) or the server closing it
            ends.append(_status_line(sock, max(deadline - time.perf_counter(), 0.01)))
            sock.close()
    closed = sum(e in ("closed", 408) for e in ends)
    return {"clients": clients, "client_timeout_s": client_timeout, "seconds_to_open": round(opened, 2),
            "stalled_ends": _counts(ends), "closed_by_server": closed,
            "plans_meanwhile": len(plans), "plan_p50_ms": round(float(np.median(plans)), 1) if plans else None,
            "health_max_ms": round(max(health), 1) if health else None, "errors": len(errors),
            "rss_mb_before": rss0, "rss_mb_peak": peak.peak,
            "ok": bool(closed == clients and not errors and plans)}


def flood(port, pid, clients=FLOOD_CLIENTS, each=FLOOD_EACH) -> dict:
    """`clients` threads each send `each` /plan requests for l1 at once, a new connection each. Every
    answer must be 200, or 503 with Retry-After."""
    got, lock = [], threading.Lock()
    go = threading.Event()

    def one(i):
        go.wait()
        for k in range(each):
            conn = http.client.HTTPConnection("127.0.0.1", port, timeout=120)
            try:
                conn.request("POST", "/plan", body=json.dumps({"situation": "l1", "target": 1.0, "seed": i * each + k}),
                             headers={"Content-Type": "application/json"})
                r = conn.getresponse()
                r.read()
                s = r.status if r.status != 503 or r.getheader("Retry-After") else "503 without Retry-After"
            except OSError as e:
                s = e.__class__.__name__
            finally:
                conn.close()
            with lock:
                got.append(s)

    with RssPeak(pid) as peak:
        rss0 = rss_mb(pid)
        threads = [threading.Thread(target=one, args=(i,)) for i in range(clients)]
        for th in threads:
            th.start()
        t0 = time.perf_counter()
        go.set()
        for th in threads:
            th.join()
        wall = time.perf_counter() - t0
    return {"clients": clients, "requests": len(got), "seconds": round(wall, 2), "statuses": _counts(got),
            "rss_mb_before": rss0, "rss_mb_peak": peak.peak, "ok": all(s in (200, 503) for s in got)}


def hostile(port, pid, client_timeout, sizes=None) -> dict:
    """The three hostile phases, then one plan and /health: their results, the peak RSS over them
    and whether it stayed within :data:`HOSTILE_RSS_HEADROOM_MB` of the RSS before them."""
    sizes = sizes or {}
    rss0 = rss_mb(pid)
    out = {"big_bodies": big_bodies(port, pid, **sizes.get("big_bodies", {})),
           "slow_clients": slow_clients(port, pid, client_timeout, **sizes.get("slow_clients", {})),
           "flood": flood(port, pid, **sizes.get("flood", {}))}
    peaks = [r["rss_mb_peak"] for r in out.values() if r["rss_mb_peak"] is not None]
    status, answer = request(port, "POST", "/plan", {"situation": "l1", "target": 1.0, "seed": 1}, timeout=120)
    h_status, health = request(port, "GET", "/health", None)
    out["after"] = {"plan_status": status, "plan_solved": bool(answer and answer.get("solved")),
                    "health": (health or {}).get("status")}
    out["memory"] = {"rss_mb_before": rss0, "rss_mb_peak": max(peaks) if peaks else None,
                     "headroom_mb": HOSTILE_RSS_HEADROOM_MB,
                     "within_bound": None if not (rss0 and peaks) else bool(max(peaks) <= rss0 + HOSTILE_RSS_HEADROOM_MB)}
    out["ok"] = bool(all(out[k]["ok"] for k in ("big_bodies", "slow_clients", "flood"))
                     and status == 200 and out["after"]["plan_solved"] and out["after"]["health"] == "ok"
                     and out["memory"]["within_bound"] is not False)
    return out


def mixed_cases():
    """(situation name, target) of the built-ins and the coverage battery (their own targets)."""
    from throwing.situation import battery_names, builtin_names, load

    cases = []
    for name in builtin_names() + battery_names():
        s = load(name)
        targets = s.targets or ((s.default_target,) if s.default_target else (0.9, 1.1, 1.3))
        cases += [(name, float(t)) for t in targets]
    return cases


def run(clients=8, plans=200, max_seconds=300.0, workers=2, mixed=True, trajectories=True, checkpoint=None,
        threads=False, hostile_phases=True, client_timeout=None, sizes=None) -> dict:
    """The phases' results (:func:`phase`, then :func:`hostile` unless `hostile_phases` is False;
    `sizes`: keyword arguments of each hostile phase, smaller ones for tests)."""
    if client_timeout is None:
        from app.service import CLIENT_TIMEOUT as client_timeout
    out = {"clients": clients, "plans_per_client": plans, "server_workers": workers, "cpus": os.cpu_count(),
           "checkpoint": checkpoint, "threads": threads, "goals": {"p50_ms": GOAL_P50_MS, "p99_ms": GOAL_P99_MS}}
    with Server(workers=workers, queue=max(64, 2 * clients), checkpoint=checkpoint, threads=threads,
                client_timeout=client_timeout) as srv:
        pid = srv.proc.pid
        # warm-up: one plan per client (not counted)
        phase(srv.port, lambda i: [{"situation": "l1", "target": 1.0, "seed": 10_000 + i}], clients, 60, None)
        l1 = lambda i: ({"situation": "l1", "target": 1.0, "seed": i * plans + k, "trajectories": trajectories}
                        for k in range(plans))
        out["warm_l1"] = phase(srv.port, l1, clients, max_seconds, pid)
        w = out["warm_l1"]
        w["meets_goal"] = bool(w["p50_ms"] <= GOAL_P50_MS and w["p99_ms"] <= GOAL_P99_MS and w["errors"] == 0)
        if mixed:
            cases = mixed_cases()

            def mix(i):
                for k in range(plans):
                    s, t = cases[(i * plans + k) % len(cases)]
                    yield {"situation": s, "target": t, "seed": k, "trajectories": trajectories}

            out["mixed"] = phase(srv.port, mix, clients, max_seconds, pid)
            out["mixed"]["cases"] = len(cases)
        if hostile_phases:
            out["hostile"] = hostile(srv.port, pid, client_timeout, sizes)
        status, health = request(srv.port, "GET", "/health", None)
        out["server"] = health
    return out


def table(res) -> str:
    lines = [f"planning service load: {res['clients']} clients x {res['plans_per_client']} plans, "
             f"{res['server_workers']} server {'threads' if res.get('threads') else 'processes'}, {res['cpus']} CPUs, "
             f"generator {res.get('server', {}).get('generator')}"]
    lines.append(f"{'phase':<10} {'plans':>6} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8} {'plans/s':>8} {'errors':>6} "
                 f"{'RSS MB before -> after':>24}")
    for key in ("warm_l1", "mixed"):
        if key not in res:
            continue
        r = res[key]
        rss = f"{r['rss_mb_before'] or 0:.0f} -> {r['rss_mb_after'] or 0:.0f}" + (
            "" if r["rss_flat"] is None else (" flat" if r["rss_flat"] else " GREW"))
        lines.append(f"{key:<10} {r['plans']:>6} {r['p50_ms']:>8.1f} {r['p99_ms']:>8.1f} {r['max_ms']:>8.1f} "
                     f"{r['throughput_per_s']:>8.1f} {r['errors']:>6} {rss:>24}"
                     + (" (stopped at --max-seconds)" if r["timed_out"] else ""))
    w = res["warm_l1"]
    lines.append(f"goal (warm l1): p50 <= {GOAL_P50_MS:g} ms, p99 <= {GOAL_P99_MS:g} ms, 0 errors: "
                 + ("met" if w["meets_goal"] else "NOT met"))
    if res.get("hostile"):
        lines += hostile_lines(res["hostile"])
    return "\n".join(lines)


def hostile_lines(h) -> list[str]:
    """The hostile phases' rows of the table (:func:`hostile`'s result)."""
    lines = []
    ok = lambda r: "ok" if r["ok"] else "FAILED"
    b, s, f, m = h["big_bodies"], h["slow_clients"], h["flood"], h["memory"]
    lines.append(f"{'hostile':<13} {'result':>7}  {'peak RSS MB':>11}  what")
    lines.append(f"{'big bodies':<13} {ok(b):>7}  {b['rss_mb_peak'] or 0:>11.0f}  {b['clients']} x {b['body_mb']:g} MB: "
                 f"answers {b['statuses']}, at most {b['mb_sent_max']:g} MB sent")
    lines.append(f"{'slow clients':<13} {ok(s):>7}  {s['rss_mb_peak'] or 0:>11.0f}  {s['clients']} stalled: "
                 f"{s['closed_by_server']} closed by the server within {s['client_timeout_s']:g} s; meanwhile "
                 f"{s['plans_meanwhile']} plans (p50 {s['plan_p50_ms']} ms), /health at most {s['health_max_ms']} ms")
    lines.append(f"{'flood':<13} {ok(f):>7}  {f['rss_mb_peak'] or 0:>11.0f}  {f['requests']} plans from {f['clients']} "
                 f"clients at once in {f['seconds']:g} s: answers {f['statuses']}")
    a = h["after"]
    lines.append(f"after: /plan {a['plan_status']} ({'solved' if a['plan_solved'] else 'not solved'}), /health "
                 f"{a['health']}; memory: peak {m['rss_mb_peak'] or 0:.0f} MB against {m['rss_mb_before'] or 0:.0f} "
                 f"MB before, bound +{m['headroom_mb']:g} MB: "
                 + ("n/a" if m["within_bound"] is None else "within" if m["within_bound"] else "EXCEEDED"))
    return lines
