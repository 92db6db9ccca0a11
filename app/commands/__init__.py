"""Commands declared as typed requests: one module per command, each with a ``Request`` per action
(fields declared with :func:`throwing.contract.param`), a call into the library returning a result,
and a ``show(result, json)``. :func:`add_request_parser` builds a command's flags from its request, so
its ``--help`` and its checks come from that one declaration.
"""

from __future__ import annotations


def add_request_parser(sub, name, request_cls, call, show, help, description=None, positional=()):
    """A subparser `name` whose flags are `request_cls`'s fields (:func:`throwing.contract.add_arguments`)
    plus ``--json``; running it validates the request, calls ``call(request)`` and prints
    ``show(result, json)``. ``call`` may return (result, exit status)."""
    from throwing.contract import add_arguments

    p = sub.add_parser(name, help=help, description=description or request_cls.__doc__)
    for field_name in positional:
        spec, default = request_cls.params()[field_name]
        p.add_argument(field_name, nargs="?" if default is not None else None, default=default, help=spec.doc)
    add_arguments(p, request_cls, skip=positional)
    p.add_argument("--json", action="store_true", help="print the result as JSON")

    def run(args):
        req = request_cls.from_args(args).validated()
        out = call(req)
        result, status = out if isinstance(out, tuple) else (out, 0)
        text = show(result, args.json)
        if text:
            print(text)
        return status

    p.set_defaults(func=run)
    return p
