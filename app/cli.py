"""The `throwing` command line: one console script with a subcommand per stage.

Every subcommand prints a one-line error and exits with status 2 on bad input.
Subcommands live next to the code they drive; each module listed in
:data:`COMMAND_MODULES` has a ``register(subparsers)`` function.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import signal
import sys

import numpy as np

from throwing.backends import add_backend_argument, add_robot_argument
from throwing.errors import UserError, seed_arg
from throwing.spec import DEFAULT_SPEC

#: Every command: (the module whose ``register(subparsers)`` adds it, its one-line help). A command
#: imports only its own module (``throwing --help`` and a cold ``throwing config`` import no
#: simulator, torch or pycma); the help here is the listing's, held equal to each module's own
#: by tests/test_cli_core.py::test_command_table_matches_the_modules.
COMMANDS = {
    "config": ("app.cli", "print the task specification"),
    "simulate": ("app.cli", "simulate motions from an .npz file"),
    "data": ("training.dataset", "generate a levelled training dataset"),
    "bench": ("app.bench", "measure throughput of each stage against baselines"),
    "train": ("training.cli", "train a generator (cWGAN-GP or conditional flow)"),
    "losses": ("training.cli", "the training-losses figure of runs, from their TensorBoard files"),
    "generate": ("training.evaluation", "generate motions with a trained generator"),
    "evaluate": ("training.evaluation", "evaluate a generator (the paper's accuracy figure)"),
    "coverage": ("training.coverage", "the coverage battery: generators vs the data, situation by situation"),
    "ablation": ("training.ablation", "the paper's cWGAN-GP losses alone, one open choice changed per variant"),
    "situations": ("search.cli", "list the built-in situations"),
    "search": ("search.cli", "CMA-ES search for a motion that satisfies a situation"),
    "search-battery": ("search.battery", "the default latent search on every battery cell, many seeds"),
    "suite": ("search.suite", "every search method on every battery cell, counted in simulated motions"),
    "compare": ("throwing.compare", "cross-validate the analytic backend against MuJoCo"),
    "render": ("throwing.render", "render a throw to PNG / MP4 / GIF (off-screen)"),
    "view": ("throwing.view", "replay a throw in MuJoCo's interactive viewer (needs a display)"),
    "robot": ("throwing.robot", "measure the servo robot against the ideal one and the analytic rule"),
    "demo": ("app.demo", "run the main job end to end on the shipped generator"),
    "report": ("app.report", "assemble reports/REPORT.md from the stage outputs"),
    "diversity-sheet": ("app.report", "render several latent samples for one target"),
    "archive": ("app.commands.archive", "the planner's archive of plans: list, export, prune, seed"),
    "rooms": ("app.commands.rooms", "random rooms: draw, certify, list the splits, the simulators' gap"),
    "serve": ("app.service", "the planning service (HTTP JSON API) and the studio in the browser"),
    "load": ("app.load", "concurrent clients against a local planning service (latency, errors, memory)"),
}
#: The modules contributing commands, in the listing's order.
COMMAND_MODULES = tuple(dict.fromkeys(module for module, _ in COMMANDS.values()))


def _summary(result, backend):
    n = len(result["valid"])
    x = result["landing_x"]
    released = result["released"]
    return {
        "backend": backend,
        "n": n,
        "released": int(released.sum()),
        "valid": int(result["valid"].sum()),
        "valid_fraction": float(result["valid"].mean()) if n else 0.0,
        "landing_x_mean": float(np.nanmean(x)) if released.any() else None,
        "landing_x_min": float(np.nanmin(x)) if released.any() else None,
        "landing_x_max": float(np.nanmax(x)) if released.any() else None,
    }


def cmd_config(args):
    d = DEFAULT_SPEC.to_dict()
    d["reach"] = DEFAULT_SPEC.reach
    d["n_samples"] = DEFAULT_SPEC.n_samples
    d["fingerprint"] = DEFAULT_SPEC.fingerprint()
    if args.json:
        from throwing.fileio import json_text

        print(json_text(d))
    else:
        width = max(map(len, d))
        for k, v in d.items():
            print(f"{k:<{width}}  {v}")


def cmd_simulate(args):
    from throwing import fileio
    from throwing.backends import check_batch, check_robot_applies, get_backend

    check_robot_applies(args.backend, args.robot)
    simulate = get_backend(args.backend, args.robot)
    fileio.check_output(args.out, inputs=[args.motions])
    th, w, _ = fileio.load_motions(args.motions)
    if args.trials is not None:
        return _simulate_trials(args, th, w)
    check_batch(len(th), args.trajectories)
    result = simulate(th, w, DEFAULT_SPEC, trajectories=args.trajectories)
    meta = {"backend": args.backend, "robot": args.robot, "spec": DEFAULT_SPEC.to_dict(),
            "source": str(args.motions)}
    fileio.save_npz(args.out, meta=meta, **result)
    summary = _summary(result, args.backend)
    summary["out"] = str(args.out)
    if args.json:
        print(fileio.json_text(summary))
    else:
        print(f"{summary['n']} motions on {args.backend}: {summary['released']} released, "
              f"{summary['valid']} valid -> {args.out}")


def _simulate_trials(args, th, w):
    from throwing import fileio
    from throwing.robot import trials

    if args.backend != "mujoco":
        raise UserError("--trials needs --backend mujoco (the analytic backend has no variation)")
    if args.trials < 1:
        raise UserError(f"--trials must be at least 1, got {args.trials}")
    from throwing.backends import check_batch

    check_batch(len(th) * args.trials, what="simulating the trials of")
    r = trials(th, w, args.trials, seed=args.seed, robot=args.robot, spec=DEFAULT_SPEC)
    meta = {"backend": args.backend, "robot": args.robot, "trials": args.trials, "seed": args.seed,
            "spec": DEFAULT_SPEC.to_dict(), "source": str(args.motions)}
    fileio.save_npz(args.out, meta=meta, **r)
    rows = [{"index": i, "landing_x_mean": _num(r["landing_mean"][i]), "landing_x_std": _num(r["landing_std"][i]),
             "released_trials": int(r["released"][i].sum())} for i in range(len(th))]
    if args.json:
        print(fileio.json_text({"n": len(th), "trials": args.trials, "robot": args.robot, "seed": args.seed,
                                "out": str(args.out), "motions": rows}))
    else:
        for row in rows:
            m, s = row["landing_x_mean"], row["landing_x_std"]
            txt = "no throw" if m is None else f"{100 * m:.1f} +- {100 * s:.1f} cm"
            print(f"motion {row['index']}: {txt} ({row['released_trials']}/{args.trials} trials released)")
        print(f"-> {args.out}")


def _num(v):
    return float(v) if np.isfinite(v) else None


def register(sub):
    p = sub.add_parser("config", help="print the task specification",
                       description="Print the task specification (SI units, radians).")
    p.add_argument("--json", action="store_true", help="print as JSON")
    p.set_defaults(func=cmd_config)

    p = sub.add_parser("simulate", help="simulate motions from an .npz file",
                       description="Simulate the motions in MOTIONS.npz (theta_init (N, 3), weights "
                                   "(N, 3, J), radians) and write per-motion results.")
    p.add_argument("motions", help="input MOTIONS.npz")
    add_backend_argument(p)
    p.add_argument("--out", required=True, help="output RESULT.npz")
    p.add_argument("--trajectories", action="store_true", help="also store the full trajectories")
    add_robot_argument(p)
    p.add_argument("--trials", type=int, metavar="K",
                   help="run every motion K times with randomised ball, friction, start offset and "
                        "sensor noise (the spec's trial_* ranges); writes landing mean / std (MuJoCo only)")
    p.add_argument("--seed", type=seed_arg, default=0, help="seed of the trial variation (default 0)")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=cmd_simulate)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse's own usage errors)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(command=None):
    """The parser. With `command` (a name of :data:`COMMANDS`) only its module is imported and
    registered; the other commands are listed by name and help (enough for ``--help`` and for
    argparse's "invalid choice"). Without, every module registers (tests and docs use that)."""
    parser = _Parser(prog="throwing", description="Throwing robot cGAN: simulators, dataset, "
                     "training, latent search, planning service. Run 'throwing COMMAND --help' for details.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    modules = COMMAND_MODULES if command is None else (COMMANDS[command][0],) if command in COMMANDS else ()
    for name in modules:
        importlib.import_module(name).register(sub)
    for name, (_, help_text) in COMMANDS.items():  # the rest: listed, never parsed
        if name not in sub.choices:
            sub.add_parser(name, help=help_text, add_help=False)
    # the listing in the table's order, with the table's help
    order = list(COMMANDS)
    sub._choices_actions.sort(key=lambda a: order.index(a.dest) if a.dest in order else len(order))
    for action in sub._choices_actions:
        if action.dest in COMMANDS:
            action.help = COMMANDS[action.dest][1]
    return parser


#: The commands that draw through MuJoCo's OpenGL (the others never open a GL context).
RENDERING_COMMANDS = frozenset({"render", "view", "demo", "report", "diversity-sheet"})


def _gl_off_unless_rendering(command):
    """A command that never renders, where MUJOCO_GL was the package's default and MuJoCo is not
    loaded yet: MuJoCo imports without its OpenGL back end (PyOpenGL and OSMesa take 0.3 s)."""
    import throwing

    if command not in RENDERING_COMMANDS and throwing.GL_DEFAULTED and "mujoco" not in sys.modules:
        os.environ["MUJOCO_GL"] = "disable"


def _command_of(argv):
    """The first argument that is not an option: the command's name (or None)."""
    for a in argv:
        if not a.startswith("-"):
            return a
    return None


def _sigterm(signum, frame):
    """SIGTERM and SIGHUP clean up like Ctrl-C (no temporary file left, progress saved). The first one
    starts the clean-up; later ones are ignored, so that a second signal cannot interrupt the
    clean-up itself with a traceback."""
    for sig in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
        if sig is not None:
            signal.signal(sig, signal.SIG_IGN)
    raise KeyboardInterrupt


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_command_of(argv) or "")
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help (0) or a usage / argument-type error (2, one line already printed)
        return e.code if isinstance(e.code, int) else 2
    import threading

    main_thread = threading.current_thread() is threading.main_thread()
    # SIGTERM and SIGHUP (a closed terminal) clean up like Ctrl-C: progress saved, no partial file
    hangups = [sig for sig in (signal.SIGTERM, getattr(signal, "SIGHUP", None)) if sig is not None]
    old = {sig: signal.signal(sig, _sigterm) for sig in hangups} if main_thread else {}
    if main_thread:
        old[signal.SIGINT] = signal.getsignal(signal.SIGINT)  # restored below (the interrupt path ignores it)
    try:
        from throwing.environment import check_all

        check_all()  # a bad THROWING_* or MUJOCO_GL: one line, before any work
        _gl_off_unless_rendering(args.command)
        import numpy as np

        with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
            rc = args.func(args) or 0
        if sys.stdout is not None:  # None: started with stdout closed (`>&-`); print() writes nowhere
            sys.stdout.flush()  # a closed pipe shows here, inside the handler below, not at exit
        return rc
    except UserError as e:
        from throwing.contract import FieldError

        message = e.for_cli() if isinstance(e, FieldError) else str(e)
        # one line, whatever it quotes (a path with a newline in it)
        message = message.replace("\r", "\\r").replace("\n", "\\n")
        print(f"throwing {args.command}: error: {message}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        if main_thread:  # the clean-up is done; a further Ctrl-C while this line prints is not an error
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        print(f"throwing {args.command}: interrupted", file=sys.stderr)
        return 130
    except OSError as e:
        if isinstance(e, BrokenPipeError):
            return _broken_pipe()
        if e.errno in PATH_ERRORS:  # a path the system cannot take (too long, a loop of links), wherever it is used
            name = str(e.filename or "")
            shown = (name[:60] + "...") if len(name) > 60 else name
            print(f"throwing {args.command}: error: {e.strerror}: {shown!r}", file=sys.stderr)
            return 2
        if e.errno not in WRITE_ERRORS:
            raise
        # a full disk or a dead terminal under stdout (`> /dev/full`): files are written atomically, so
        # nothing partial is left; say so in one line
        print(f"throwing {args.command}: error: cannot write its output ({e.strerror})", file=sys.stderr)
        return 2
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


#: OSError numbers of a path the system refuses (answered in one line, exit 2).
PATH_ERRORS = {errno.ENAMETOOLONG, errno.ELOOP}
#: OSError numbers of a stream that cannot be written (answered in one line, exit 2).
WRITE_ERRORS = {errno.ENOSPC, errno.EIO, errno.EBADF, errno.EROFS, errno.EDQUOT, errno.EFBIG}


def _broken_pipe() -> int:
    """stdout closed by its reader (`throwing suite --list | head -1`): stop quietly, as Unix tools do
    (exit 141, as a shell reports SIGPIPE); later writes at exit go to /dev/null."""
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, sys.stdout.fileno())
        os.close(null)
    except OSError:
        pass
    return 141


if __name__ == "__main__":
    sys.exit(main())
