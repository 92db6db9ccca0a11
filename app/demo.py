"""`throwing demo`: the main job end to end, on the shipped generator (:mod:`app.commands.demo`).

The paper's latent search for its situations l1 and l2 with the default generator (the one
the coverage battery chose; docs/generators.md, "One default"), target 1.0 m, exactly as
`throwing search --situation l1 --target 1.0 --method cma` runs it, verification of the found throws on
MuJoCo, snapshot sheets and videos of both, a small backend comparison, and a summary table
with the paths of everything written. Each step is the public command a user would run, so the
demo doubles as a walkthrough (`--dry-run` prints them; summary.json lists them).
"""

from __future__ import annotations

import io
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

from throwing import fileio
from throwing.errors import UserError
from throwing.spec import DEFAULT_SPEC


#: The paper's two situations, searched with the default generator and the search's defaults.
SEARCHES = ("l1", "l2")


def _run(cmd, log, dry_run, commands):
    """Run one `throwing ...` command, noted in `commands`; returns (exit status, stdout)."""
    line = "throwing " + " ".join(shlex.quote(str(c)) for c in cmd)
    commands.append(line)
    # the commands are a dry run's output (stdout); a real run's progress, so stdout stays its summary
    print(f"$ {line}", file=sys.stdout if dry_run else sys.stderr, flush=True)
    if dry_run:
        return 0, "{}"
    t0 = time.perf_counter()
    from throwing.environment import exec_dies_with_parent

    # each step dies with the demo (kill -9 of the demo left its step running under PID 1)
    proc = subprocess.run([sys.executable, "-m", "throwing", *map(str, cmd)], capture_output=True, text=True,
                          preexec_fn=exec_dies_with_parent)
    log.write(f"$ {line}\n{proc.stderr}\n")
    print(f"  ({time.perf_counter() - t0:.1f} s, exit {proc.returncode})", file=sys.stderr, flush=True)
    if proc.returncode not in (0, 1):
        raise UserError(f"step failed: {line}: {proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else ''}")
    return proc.returncode, proc.stdout


def run(out_dir="out/demo", target=1.0, seed=0, n_compare=200, video=True, dry_run=False,
        robot="ideal") -> dict:
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out-dir {out} exists and is not a directory")
    existing = next(p for p in [out, *out.parents] if os.path.lexists(p) or p == Path(p.anchor or "."))
    if existing != out and not existing.is_dir():  # a file where a folder of the path must be
        raise UserError(f"--out-dir {out}: {existing} is not a directory")
    if out.parent.is_dir() or out.is_dir():
        fileio.check_output_dir(out, what="--out-dir", names=("demo.log", "summary.json"))
    lo, hi = DEFAULT_SPEC.target_range  # the shipped generators' range: refused before any folder is made
    if not lo <= target <= hi:
        raise UserError(f"--target {target} m is outside the range the shipped generators were trained on "
                        f"[{lo}, {hi}] m")
    if dry_run:  # print the commands only: no folder, no log
        return _steps(out, target, seed, n_compare, video, True, robot, io.StringIO())
    missing = [p for p in [out, *out.parents] if not os.path.lexists(p)]
    made = missing[-1] if missing else None  # the topmost folder this demo makes
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"--out-dir {out} cannot be made: {e.strerror}") from None
    try:
        with open(out / "demo.log", "w") as log:
            return _steps(out, target, seed, n_compare, video, False, robot, log)
    except BaseException:
        if made is not None:  # a failed or interrupted demo leaves no folder of its own behind
            shutil.rmtree(made, ignore_errors=True)
        raise


def run_quietly(out_dir="out/demo", **kw) -> dict:
    """A dry run of :func:`run` that prints nothing (its summary lists the commands)."""
    import contextlib

    with contextlib.redirect_stdout(io.StringIO()):
        return run(out_dir, dry_run=True, **kw)


def _steps(out, target, seed, n_compare, video, dry_run, robot, log) -> dict:
    rows, files, commands = [], [], []
    for sit in SEARCHES:
        motion = out / f"{sit}.npz"
        _, stdout = _run(["search", "--situation", sit, "--target", target, "--seed", seed, "--method", "cma",
                          "--out", motion, "--plot", out / f"{sit}_convergence.png", "--json",
                          "--robot", robot], log, dry_run, commands)
        res = json.loads(stdout)
        files += [motion, out / f"{sit}_convergence.png"]
        for ext in ("png", "mp4") if video else ("png",):
            path = out / f"{sit}.{ext}"
            _run(["render", motion, "--backend", "both", "--out", path, "--robot", robot], log, dry_run, commands)
            files.append(path)
        rows.append({"situation": sit, "generator": res.get("generator", "-"), **{k: res.get(k) for k in (
            "solved", "objective", "updates", "seconds", "landing_x_analytic", "landing_x_mujoco",
            "valid", "valid_other_backend")}})
    _, stdout = _run(["compare", "--n", n_compare, "--seed", seed, "--out-dir", out / "compare", "--json",
                      "--robot", robot], log, dry_run, commands)
    cmp = json.loads(stdout)
    files += [out / "compare" / "compare.png", out / "compare" / "compare.json"]
    summary = {"target": target, "seed": seed, "searches": rows, "compare": {k: cmp.get(k) for k in (
        "n", "released_both", "landing_abs_diff_median", "landing_abs_diff_p90", "valid_agree")},
        "files": [str(f) for f in files], "commands": commands}
    if not dry_run:
        fileio.save_json(out / "summary.json", summary)
    return summary


def _cm(x):
    return "-" if x is None else f"{100 * x:.1f} cm"


def format_summary(s) -> str:
    lines = [f"Latent search with the default generator, target {s['target']:.2f} m, seed {s['seed']}:",
             f"{'situation':<10} {'generator':<10} {'solved':<7} {'objective':>9} {'updates':>8} {'seconds':>8} "
             f"{'landing (analytic)':>19} {'landing (MuJoCo)':>17}"]
    for r in s["searches"]:
        la, lm = r["landing_x_analytic"], r["landing_x_mujoco"]
        obj = "inf" if r["objective"] is None else f"{r['objective']:.4g}"
        lines.append(f"{r['situation']:<10} {r['generator']:<10} {str(r['solved']):<7} {obj:>9} "
                     f"{r['updates'] or 0:>8} "
                     f"{r['seconds'] or 0:>8.3f} {'-' if la is None else f'{la:.3f} m':>19} "
                     f"{'-' if lm is None else f'{lm:.3f} m':>17}")
    c = s["compare"]
    if c.get("n"):
        lines.append(f"Backends on {c['n']} fresh valid throws: released in both {c['released_both']:.3f}, "
                     f"|landing difference| median {_cm(c['landing_abs_diff_median'])}, "
                     f"p90 {_cm(c['landing_abs_diff_p90'])}")
    lines.append("Files written:")
    lines += [f"  {f}" for f in s["files"]]
    return "\n".join(lines)
