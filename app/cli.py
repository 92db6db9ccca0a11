"""The `throwing` command line: one console script with a subcommand per stage.

Every subcommand prints a one-line error and exits with status 2 on bad input.
Each command is one module of :mod:`app.commands`: its typed request(s), a call into the library and
a ``show(result, json)``; the module's ``register(subparsers)`` builds its flags from the request
(:func:`app.commands.add_request_parser`). Nothing below ``app/`` knows the command line.
"""

from __future__ import annotations

import argparse
import re
import errno
import importlib
import os
import signal
import sys

from throwing.errors import UserError

#: Every command: (its module in app/commands, whose ``register(subparsers)`` adds it, its one-line help). A command
#: imports only its own module (``throwing --help`` and a cold ``throwing config`` import no
#: simulator, torch or pycma); the help here is the listing's, held equal to each module's own
#: by tests/test_cli_core.py::test_command_table_matches_the_modules.
COMMANDS = {
    "config": ("app.commands.config", "print the task specification"),
    "simulate": ("app.commands.simulate", "simulate motions from an .npz file"),
    "data": ("app.commands.data", "generate a levelled training dataset"),
    "bench": ("app.commands.bench", "measure throughput of each stage against baselines"),
    "train": ("app.commands.train", "train a generator (cWGAN-GP or conditional flow)"),
    "losses": ("app.commands.losses", "the training-losses figure of runs, from their TensorBoard files"),
    "generate": ("app.commands.generate", "generate motions with a trained generator"),
    "generators": ("app.commands.generators", "list the shipped generators and the default one"),
    "sensitivity": ("app.commands.sensitivity", "how precise a generator must be, and how closely one follows its target"),
    "evaluate": ("app.commands.evaluate", "evaluate a generator (the paper's accuracy figure)"),
    "coverage": ("app.commands.coverage", "the coverage battery: generators vs the data, situation by situation"),
    "ablation": ("app.commands.ablation", "the paper's cWGAN-GP losses alone, one open choice changed per variant"),
    "sweep": ("app.commands.sweep", "the geometry / weight-range measurement behind the spec's defaults"),
    "situations": ("app.commands.situations", "list the built-in situations"),
    "search": ("app.commands.search", "CMA-ES search for a motion that satisfies a situation"),
    "search-battery": ("app.commands.search_battery", "the default latent search on every battery cell, many seeds"),
    "suite": ("app.commands.suite", "every search method on every battery cell, counted in simulated motions"),
    "clutter": ("app.commands.clutter", "the clutter battery: witness counts, certificates, pictures"),
    "robot-experiments": ("app.commands.robot_experiments",
                          "the paper's real-robot Tables III and IV on the servo robot -> reports/ROBOT.md"),
    "compare": ("app.commands.compare", "cross-validate the analytic backend against MuJoCo"),
    "render": ("app.commands.render", "render a throw to PNG / MP4 / GIF (off-screen)"),
    "view": ("app.commands.view", "replay a throw in MuJoCo's interactive viewer (needs a display)"),
    "robot": ("app.commands.robot", "measure the servo robot against the ideal one and the analytic rule"),
    "model": ("app.commands.model", "write (or --check) models/*.xml from the task spec"),
    "demo": ("app.commands.demo", "run the main job end to end on the shipped generator"),
    "report": ("app.commands.report", "assemble reports/REPORT.md from the stage outputs"),
    "diversity-sheet": ("app.commands.report", "render several latent samples for one target"),
    "archive": ("app.commands.archive", "the planner's archive of plans: list, export, prune, seed"),
    "rooms": ("app.commands.rooms", "random rooms: draw, certify, list the splits, the simulators' gap"),
    "serve": ("app.commands.serve", "the planning service (HTTP JSON API) and the studio in the browser"),
    "load": ("app.commands.load", "concurrent clients against a local planning service (latency, errors, memory)"),
}
#: The modules contributing commands, in the listing's order.
COMMAND_MODULES = tuple(dict.fromkeys(module for module, _ in COMMANDS.values()))


class _Parser(argparse.ArgumentParser):
    #: What argparse takes for a negative number rather than an option: its own forms, and e-notation
    #: (``--behind-x-min -1e-1``; argparse's pattern knows only ``-1`` and ``-.5``).
    NEGATIVE_NUMBER = re.compile(r"^-\d+$|^-\d*\.\d+$|^-(\d+\.?\d*|\.\d+)[eE][-+]?\d+$")

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self._negative_number_matcher = self.NEGATIVE_NUMBER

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
RENDERING_COMMANDS = frozenset({"render", "view", "demo", "report", "diversity-sheet", "clutter",
                                "robot-experiments"})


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


def _name(args) -> str:
    """The command as its error lines name it: with its action (``rooms draw``), as argparse's own do."""
    action = getattr(args, "action", None)
    return f"{args.command} {action}" if isinstance(action, str) else args.command


def _flags(args) -> dict:
    """{field: flag} of the command's request (an error raised deep in the library names the field)."""
    from throwing.contract import flag_of

    cls = getattr(args, "request_class", None)
    return {} if cls is None else {name: flag_of(name, p) for name, (p, _) in cls.params().items()}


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

        message = e.for_cli(_flags(args)) if isinstance(e, FieldError) else str(e)
        # one line, whatever it quotes (a path with a newline in it)
        message = message.replace("\r", "\\r").replace("\n", "\\n")
        print(f"throwing {_name(args)}: error: {message}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        if main_thread:  # the clean-up is done; a further Ctrl-C while this line prints is not an error
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        print(f"throwing {_name(args)}: interrupted", file=sys.stderr)
        return 130
    except OSError as e:
        if isinstance(e, BrokenPipeError):
            return _broken_pipe()
        if e.errno in PATH_ERRORS:  # a path the system cannot take (too long, a loop of links), wherever it is used
            name = str(e.filename or "")
            shown = (name[:60] + "...") if len(name) > 60 else name
            print(f"throwing {_name(args)}: error: {e.strerror}: {shown!r}", file=sys.stderr)
            return 2
        if e.errno not in WRITE_ERRORS:
            raise
        # a full disk or a dead terminal under stdout (`> /dev/full`): files are written atomically, so
        # nothing partial is left; say so in one line
        print(f"throwing {_name(args)}: error: cannot write its output ({e.strerror})", file=sys.stderr)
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
