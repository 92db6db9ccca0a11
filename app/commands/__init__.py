"""Commands declared as typed requests: one module per command, each with a ``Request`` per action
(fields declared with :func:`throwing.contract.param`), a call into the library returning a result,
and a ``show(result, json)``. :func:`add_request_parser` builds a command's flags from its request, so
its ``--help`` and its checks come from that one declaration.

The command line is the only place that knows argparse: the library below ``app/`` raises
:class:`throwing.contract.FieldError` naming a field, and :func:`add_arguments` turns each declaration
into a flag whose type runs the same check (a bad value is a one-line usage error naming the flag).
"""

from __future__ import annotations

import argparse

from throwing.contract import FieldError, Request, check_value, element_of, flag_of
from throwing.errors import UserError


def arg_type(name, convert, kind, check):
    """argparse type: convert(text) (ValueError -> "must be KIND"), then check(value) (a UserError
    about "it" -> its message without "it ")."""

    def parse(text):
        try:
            if not text.isascii():  # int() and float() read other scripts' digits ('١' is 1)
                raise ValueError(text)
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {kind}, got '{text}'") from None
        try:
            return check(value)
        except UserError as e:
            raise argparse.ArgumentTypeError(str(e).removeprefix("it ")) from None

    parse.__name__ = name
    return parse


def _cli_check(name, p, value):
    try:
        return check_value(name, p, value)
    except FieldError as e:
        raise UserError("it " + e.problem) from None


def add_arguments(parser, cls: type[Request], skip=(), help_overrides=None):
    """One argument per command-line field of request class `cls`, typed and documented by its
    declaration: a flag (``--name-with-dashes`` or the declared ``flag``), or a positional argument;
    a list for ``nargs`` (``"append"``: a flag given once per value); mutually exclusive with the
    fields of the same ``group``. A field without a default that is not optional is required."""
    help_overrides = help_overrides or {}
    groups = {}
    for name, (p, default) in cls.params().items():
        if not p.cli or name in skip:
            continue
        doc = help_overrides.get(name, p.doc)
        target = parser
        if p.group is not None:
            if p.group not in groups:
                groups[p.group] = parser.add_mutually_exclusive_group()
            target = groups[p.group]
        flag = flag_of(name, p)
        if p.kind == "bool":
            if default is True:  # a true default is switched off by --no-NAME
                target.add_argument(flag if flag.startswith("--no-") else "--no-" + flag[2:], dest=name,
                                    action="store_false", help=doc)
            else:
                target.add_argument(flag, dest=name, action="store_true", help=doc)
            continue
        shown = "" if default is None or default == [] or default == () else f" (default {_shown(default)})"
        kw = {"default": default, "help": doc + shown}
        if p.metavar:
            kw["metavar"] = p.metavar
        if p.nargs == "append":  # a repeatable flag (--run A --run B): a list, as for nargs
            kw["action"] = "append"
        elif p.nargs is not None:
            kw["nargs"] = p.nargs
        one = element_of(p)
        if p.kind in ("int", "float"):
            convert = int if p.kind == "int" else float
            kind = "an integer" if p.kind == "int" else "a number"
            kw["type"] = arg_type(p.kind, convert, kind, lambda v, _n=name, _p=one: _cli_check(_n, _p, v))
        elif p.kind == "choice":
            kw["choices"] = p.choices
        if p.positional:
            if p.nargs is None and (default is not None or p.optional):
                kw["nargs"] = "?"
            target.add_argument(name, **kw)
        else:
            kw["dest"] = name
            kw["required"] = default is None and not p.optional
            target.add_argument(flag, **kw)


def _shown(default):
    return " ".join(map(str, default)) if isinstance(default, (list, tuple)) else default


def add_request_parser(sub, name, request_cls, call, show, help, description=None, help_overrides=None):
    """A subparser `name` whose arguments are `request_cls`'s fields (:func:`add_arguments`; a field
    declared ``positional`` is an argument by position) plus ``--json``; running it validates the
    request, calls ``call(request)`` and prints ``show(result, json)``. ``call`` may return (result,
    exit status)."""
    p = sub.add_parser(name, help=help, description=description or request_cls.__doc__)
    add_arguments(p, request_cls, help_overrides=help_overrides)
    if "json" not in request_cls.params():
        p.add_argument("--json", action="store_true", help="print the result as JSON")

    def run(args):
        req = request_cls.from_args(args).validated()
        out = call(req)
        result, status = out if isinstance(out, tuple) else (out, 0)
        text = show(result, args.json)
        if text:
            print(text)
        return status

    # the --help test (tests/test_commands.py) reads these
    p.set_defaults(func=run, request_class=request_cls, help_overrides=dict(help_overrides or {}))
    return p


def add_action_parsers(sub, name, help, doc, actions):
    """A command `name` of several actions (``throwing archive list``): `actions` are (action, request
    class, call, show, help) as :func:`add_request_parser` takes them; the command's description is
    the first paragraph of `doc` and the list of its actions."""
    p = sub.add_parser(name, help=help, description=doc.split("\n\n")[0] + " Actions: "
                       + ", ".join(a[0] for a in actions) + ".")
    parsers = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    for action, request_cls, call, show, action_help in actions:
        add_request_parser(parsers, action, request_cls, call, show, help=action_help)
    return p
