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

    def __init__(self, workers=2, queue=64, checkpoint=None, threads=False):
        import tempfile

        self.port = _free_port()
        self.tmp = tempfile.TemporaryDirectory(prefix="throwing-serve-")
        args = [sys.executable, "-m", "throwing", "serve", "--port", str(self.port), "--workers", str(workers),
                "--queue", str(queue), "--archive", os.path.join(self.tmp.name, "archive.sqlite")]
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
                self.log.close()
                self.tmp.cleanup()
                raise UserError("throwing serve exited: " + text)
            try:
                status, _ = request(self.port, "GET", "/health", None, timeout=2)
                if status == 200:
                    return self
            except OSError:
                time.sleep(0.2)
        self.proc.kill()
        self.log.close()
        self.tmp.cleanup()
        raise UserError("throwing serve did not answer within 180 s")

    def __exit__(self, *exc):
        self.proc.terminate()
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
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
        threads=False) -> dict:
    out = {"clients": clients, "plans_per_client": plans, "server_workers": workers, "cpus": os.cpu_count(),
           "checkpoint": checkpoint, "threads": threads, "goals": {"p50_ms": GOAL_P50_MS, "p99_ms": GOAL_P99_MS}}
    with Server(workers=workers, queue=max(64, 2 * clients), checkpoint=checkpoint, threads=threads) as srv:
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
    return "\n".join(lines)


def cmd_load(args):
    from throwing import fileio

    if args.out:
        fileio.check_output(args.out, what="--out")
    res = run(args.clients, args.plans, args.max_seconds, args.workers, mixed=not args.l1_only,
              checkpoint=args.checkpoint, threads=args.threads)
    if args.out:
        fileio.save_json(args.out, res)
    print(fileio.json_text(res) if args.json else table(res))
    return 0 if res["warm_l1"]["errors"] == 0 and res.get("mixed", {}).get("errors", 0) == 0 else 1


def register(sub):
    from throwing.errors import integer, positive_float

    p = sub.add_parser("load", help="concurrent clients against a local planning service (latency, errors, memory)",
                       description="Start 'throwing serve' on a free loopback port, then run two phases of "
                                   "CLIENTS concurrent clients x PLANS /plan requests each: situation l1 at 1.0 m "
                                   "(a new seed each), then the built-ins and the coverage battery at their "
                                   "targets. Prints p50 / p99 / max latency, throughput, errors and the server's "
                                   "memory (with its workers) before and after each phase. Exit 1 on any error answer.")
    p.add_argument("--clients", type=integer(1, 256), default=8, help="concurrent clients (default 8)")
    p.add_argument("--plans", type=integer(1, 100_000), default=200, help="plans per client and phase (default 200)")
    p.add_argument("--workers", type=integer(1, 64), default=2, help="the server's search workers (default 2)")
    p.add_argument("--max-seconds", type=positive_float, default=300.0, help="most seconds per phase (default 300)")
    p.add_argument("--l1-only", action="store_true", help="only the warm l1 phase")
    p.add_argument("--checkpoint", default=None, help="the server's generator (a shipped name; default: the default)")
    p.add_argument("--threads", action="store_true", help="the server's searches in threads, not processes")
    p.add_argument("--out", default=None, help="also write the JSON here")
    p.add_argument("--json", action="store_true", help="print JSON instead of the table")
    p.set_defaults(func=cmd_load)
