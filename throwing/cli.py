"""The `throwing` command line: one console script with a subcommand per stage.

Every subcommand prints a one-line error and exits with status 2 on bad input.
Subcommands live next to the code they drive; each module listed in
:data:`COMMAND_MODULES` has a ``register(subparsers)`` function.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

import numpy as np

from .errors import UserError
from .spec import DEFAULT_SPEC

#: Modules contributing subcommands (each defines ``register(subparsers)``).
COMMAND_MODULES = (
    "throwing.cli",
    "training.dataset",
    "throwing.bench",
    "training.cli",
    "training.evaluation",
    "training.coverage",
    "search.cli",
    "search.battery",
    "search.suite",
    "throwing.compare",
    "throwing.render",
    "throwing.demo",
    "throwing.report",
)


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
        print(json.dumps(d, indent=2))
    else:
        width = max(map(len, d))
        for k, v in d.items():
            print(f"{k:<{width}}  {v}")


def cmd_simulate(args):
    from . import fileio
    from .backends import get_backend

    simulate = get_backend(args.backend)
    fileio.check_writable(args.out)
    th, w, _ = fileio.load_motions(args.motions)
    result = simulate(th, w, DEFAULT_SPEC, trajectories=args.trajectories)
    meta = {"backend": args.backend, "spec": DEFAULT_SPEC.to_dict(), "source": str(args.motions)}
    fileio.save_npz(args.out, meta=meta, **result)
    summary = _summary(result, args.backend)
    summary["out"] = str(args.out)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"{summary['n']} motions on {args.backend}: {summary['released']} released, "
              f"{summary['valid']} valid -> {args.out}")


def register(sub):
    p = sub.add_parser("config", help="print the task specification",
                       description="Print the task specification (SI units, radians).")
    p.add_argument("--json", action="store_true", help="print as JSON")
    p.set_defaults(func=cmd_config)

    p = sub.add_parser("simulate", help="simulate motions from an .npz file",
                       description="Simulate the motions in MOTIONS.npz (theta_init (N, 3), weights "
                                   "(N, 3, J), radians) and write per-motion results.")
    p.add_argument("motions", help="input MOTIONS.npz")
    p.add_argument("--backend", default="analytic", help="analytic (default) or mujoco")
    p.add_argument("--out", required=True, help="output RESULT.npz")
    p.add_argument("--trajectories", action="store_true", help="also store the full trajectories")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=cmd_simulate)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse's own usage errors)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser():
    parser = _Parser(prog="throwing", description="Throwing robot cGAN: simulators, dataset, "
                     "training, latent search. Run 'throwing COMMAND --help' for details.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args) or 0
    except UserError as e:
        print(f"throwing {args.command}: error: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print(f"throwing {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
