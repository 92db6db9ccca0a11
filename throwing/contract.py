"""Typed requests: each operation is declared once, as a frozen dataclass with a doc and bounds per field.

A request class (:class:`Request` subclass) lists its fields with :func:`param`. From that one
declaration come

- the validation (:meth:`Request.validated`: types, bounds, choices, then the class's own
  cross-field :meth:`Request.check`), which raises :class:`FieldError` naming the *field*;
- the command line's flags (built in ``app.commands``), whose types run the same checks;
- the planning service's JSON models (``app.service``), whose OpenAPI page shows the same docs.

Errors name fields, not flags: the command line maps a field to its flag (``popsize`` ->
``--popsize``), the service to its JSON path (``body.popsize``). This is FastAPI's way (one
typed model per operation) and CleanRL's (one dataclass of arguments), without a third party
in the core: ``throwing`` imports nothing above numpy here.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field

from .errors import UserError, check_integer, check_number


class FieldError(UserError):
    """A request field with a bad value. ``field``: its name; ``problem``: what is wrong ("must be
    positive, got 0"; one starting with ``:`` follows the name directly); ``flag``: the command
    line's name of it, where the field has one. A problem names other fields in backquotes ("give
    `targets`"): the command line shows their flags (``--targets``), the library and the service the
    names as written."""

    def __init__(self, field_name: str, problem: str, flag: str | None = None):
        self.field, self.problem, self.flag = field_name, problem, flag
        super().__init__(_joined(field_name, problem))

    def __reduce__(self):  # crosses process boundaries intact (the service's search workers)
        return (FieldError, (self.field, self.problem, self.flag))

    def for_cli(self, flags: dict | None = None) -> str:
        """The message with the fields' flags: ``--popsize must be >= 2, got 1``. `flags`: {field: flag}
        of the command that raised it, where a flag is not ``--`` plus the name with dashes (the
        field ``budget`` of ``throwing search`` is ``--max-evaluations``)."""
        flags = flags or {}
        flag = lambda name: flags.get(name) or _flag(name)  # noqa: E731
        return _joined(self.flag or flag(self.field), _REFERENCE.sub(lambda m: flag(m[1]), self.problem))


#: A field named inside a FieldError's problem: `name`.
_REFERENCE = re.compile(r"`([a-z][a-z0-9_]*)`")


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _joined(name: str, problem: str) -> str:
    return f"{name}{'' if problem.startswith(':') else ' '}{problem}"


@dataclass(frozen=True)
class Param:
    """The declaration of one field (its dataclass metadata)."""

    doc: str
    kind: str
    """``int``, ``float``, ``bool``, ``str``, ``choice`` or ``any`` (checked by the class)."""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    choices: tuple = ()
    optional: bool = False
    """None is allowed (and means the documented default behaviour)."""
    flag: str | None = None
    """The command line's flag when it is not ``--`` plus the name with dashes."""
    cli: bool = True
    """Whether the command line has this field (the service may have more)."""
    metavar: str | tuple | None = None
    nargs: int | str | None = None
    """A list of values of ``kind``: ``"+"`` (one or more), ``"*"`` (any number) or a count."""
    positional: bool = False
    """On the command line, an argument by position rather than a flag."""
    group: str | None = None
    """On the command line, mutually exclusive with the other fields of the same group."""


def param(default, doc, kind, **kw):
    """A request field: ``popsize: int = param(64, "candidates per update", "int", lo=2)``."""
    return field(default=default, metadata={"param": Param(doc=doc, kind=kind, **kw)})


def as_field(name: str, check, value, *bounds):
    """``check(value, "it", *bounds)`` (a :mod:`throwing.errors` check), its UserError raised again as a
    FieldError naming `name`: a library function's argument checked with the request fields' rules."""
    try:
        return check(value, "it", *bounds)
    except UserError as e:
        raise FieldError(name, str(e).removeprefix("it ")) from None


def _problem(exc: UserError) -> str:
    return str(exc).removeprefix("it ")


def element_of(p: Param) -> Param:
    """The declaration of one element of a list field (`p` itself for a single value)."""
    return dataclasses.replace(p, nargs=None, optional=False) if p.nargs is not None else p


def check_value(name: str, p: Param, value):
    """`value` checked and converted by the declaration `p`; FieldError naming `name` otherwise.
    A list field (``nargs``) is checked element by element and comes back as a list."""
    if value is None:
        if p.optional:
            return None
        raise FieldError(name, "is required", p.flag)
    if p.nargs is not None:
        if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
            raise FieldError(name, f"must be a list, got {type(value).__name__}", p.flag)
        if isinstance(p.nargs, int) and len(value) != p.nargs:
            raise FieldError(name, f"must have {p.nargs} values, got {len(value)}", p.flag)
        if p.nargs == "+" and not value:
            raise FieldError(name, "must have at least one value", p.flag)
        one = element_of(p)
        return [check_value(name, one, v) for v in value]
    try:
        if p.kind == "int":
            return check_integer(value, "it", p.lo, p.hi)
        if p.kind == "float":
            return check_number(value, "it", p.lo, p.hi, p.lo_open)
    except UserError as e:
        raise FieldError(name, _problem(e), p.flag) from None
    if p.kind == "bool":
        if not isinstance(value, bool):
            raise FieldError(name, f"must be true or false, got {value!r}", p.flag)
        return value
    if p.kind in ("str", "choice"):
        if not isinstance(value, str):
            raise FieldError(name, f"must be a string, got {type(value).__name__}", p.flag)
        if p.kind == "choice" and value not in p.choices:
            raise FieldError(name, f"must be one of {', '.join(p.choices)}, got '{value}'", p.flag)
        return value
    return value


class Request:
    """Base of the typed requests (frozen dataclasses whose fields are :func:`param`)."""

    @classmethod
    def params(cls) -> dict:
        """{field name: (Param, default)} in declaration order."""
        return {f.name: (f.metadata["param"], f.default) for f in dataclasses.fields(cls) if "param" in f.metadata}

    def validated(self):
        """A copy with every field checked and converted, then :meth:`check`; FieldError otherwise."""
        values = {name: check_value(name, p, getattr(self, name)) for name, (p, _) in self.params().items()}
        out = dataclasses.replace(self, **values)
        out.check()
        return out

    def check(self):
        """Cross-field rules of the operation (raise FieldError); none by default."""

    def fail(self, name: str, problem: str):
        """Raise the FieldError of field `name` (on the command line: its flag, or a positional
        argument's metavar)."""
        p = self.params()[name][0]
        shown = p.metavar if p.positional and isinstance(p.metavar, str) else name.upper() if p.positional else None
        raise FieldError(name, problem, p.flag or shown)

    @classmethod
    def from_args(cls, args, **overrides):
        """The request of a command line's parsed namespace (built in ``app.commands``; plus
        `overrides`)."""
        values = {name: getattr(args, name) for name, (p, _) in cls.params().items() if p.cli}
        values.update(overrides)
        return cls(**values)

    def to_dict(self) -> dict:
        return {name: getattr(self, name) for name in self.params()}

    @classmethod
    def json_schema(cls) -> dict:
        """The JSON Schema (draft 2020-12, as OpenAPI 3.1 takes it) of a request body, from the
        declarations alone: each field's type, bounds, choices, whether null is allowed, its default
        and doc (:func:`param_schema`); ``required`` lists the fields :meth:`validated` refuses to
        miss (declared without a default and not optional); unknown keys are not allowed. ``any``
        fields are left open ({} with their doc) and the cross-field rules of :meth:`check` are not
        in it: the class's user states them (the planning service does, for its OpenAPI schema)."""
        props, required = {}, []
        for name, (p, default) in cls.params().items():
            props[name] = param_schema(p, default)
            if default is None and not p.optional:
                required.append(name)
        out = {"type": "object", "properties": props, "additionalProperties": False}
        if required:
            out["required"] = required
        return out


def param_schema(p: Param, default=None) -> dict:
    """The JSON Schema of one declared field: what :func:`check_value` takes. ``int`` is an integer,
    ``float`` a number, within ``lo`` / ``hi`` (``exclusiveMinimum`` where ``lo_open``); ``bool`` true
    or false; ``str`` a string; ``choice`` one of its strings; ``any`` is left open. An optional field
    also takes null (``anyOf`` the type and null). The doc is its ``description``; a default other
    than None its ``default``."""
    kinds = {"int": {"type": "integer"}, "float": {"type": "number"}, "bool": {"type": "boolean"},
             "str": {"type": "string"}, "any": {}}
    base = {"type": "string", "enum": list(p.choices)} if p.kind == "choice" else dict(kinds[p.kind])
    if p.kind in ("int", "float"):
        if p.lo is not None:
            base["exclusiveMinimum" if p.lo_open else "minimum"] = p.lo
        if p.hi is not None:
            base["maximum"] = p.hi
    if p.nargs is not None:
        base = {"type": "array", "items": base}
        if isinstance(p.nargs, int):
            base["minItems"] = base["maxItems"] = p.nargs
        elif p.nargs == "+":
            base["minItems"] = 1
    out = {"anyOf": [base, {"type": "null"}]} if p.optional and p.kind != "any" else base
    out["description"] = p.doc
    if default is not None:
        out["default"] = default
    elif p.optional:
        out["default"] = None
    return out


def flag_of(name: str, p: Param) -> str:
    return p.flag or "--" + name.replace("_", "-")


# ---------------------------------------------------------------------------- shared fields
# The fields several commands have, declared once; each command takes them with its own default or
# doc where it needs one. Their choices come from the modules that own them.
def backend_param(default: str = "analytic", both: bool = False, doc: str | None = None):
    """The simulator: one of :data:`throwing.backends.BACKENDS` (or ``both`` where a command runs each)."""
    from .backends import BACKENDS

    choices = (*BACKENDS, "both") if both else BACKENDS
    return param(default, doc or f"simulator: {' or '.join(choices)}", "choice", choices=choices)


def robot_param(doc: str | None = None):
    """The MuJoCo robot: one of :data:`throwing.backends.ROBOTS`."""
    from .backends import ROBOTS

    return param("ideal", doc or "MuJoCo robot: ideal (kinematic replay) or servo (a physical arm under "
                                 "computed-torque control with torque limits)", "choice", choices=ROBOTS)


def seed_param(doc: str = "seed", default: int = 0):
    """A seed: an integer from 0 to :data:`throwing.errors.SEED_MAX`."""
    from .errors import SEED_MAX

    return param(default, doc, "int", lo=0, hi=SEED_MAX)


def out_param(doc: str, required: bool = True, metavar: str | None = None, default=None):
    """An output path (the command checks it against its inputs with :func:`throwing.fileio.check_output`).
    Required: no default; otherwise None (or `default`) means none is written (or the default one)."""
    return param(default, doc, "str", optional=not required, metavar=metavar)


def checkpoint_param(doc: str = "generator: a shipped name or a RUN_DIR (default: the default generator)"):
    """A generator: a shipped name (:func:`training.generators.shipped_names`) or a run folder."""
    return param(None, doc, "str", optional=True, metavar="NAME|RUN_DIR")


def temperature_param(doc: str = "flow only: scale of the base sample instead of the checkpoint's own"):
    """A flow's sampling temperature (None: the checkpoint's own)."""
    from .errors import MAX_TEMPERATURE

    return param(None, doc, "float", lo=0, lo_open=True, hi=MAX_TEMPERATURE, optional=True)


def refine_steps_param(default: int = 0, doc: str = "beyond the paper: Gauss-Newton steps that move each "
                                                    "generated motion onto its target landing (0 = the paper)"):
    """Refinement steps of a generator's motions, 0 to :data:`throwing.errors.MAX_REFINE_STEPS`."""
    from .errors import MAX_REFINE_STEPS

    return param(default, doc, "int", lo=0, hi=MAX_REFINE_STEPS)


def workers_param(doc: str = "processes, 1 to 256 (default: the core count)", hi: int = 256):
    """Worker processes (None: the core count)."""
    return param(None, doc, "int", lo=1, hi=hi, optional=True)


def device_param(doc: str = "cpu (default) or cuda"):
    """A torch device."""
    return param("cpu", doc, "str")


def quiet_param(doc: str = "no progress bar"):
    return param(False, doc, "bool")


def situations_param():
    """The cells' situations: a folder of TOML files with a ``targets`` key, or a battery's name."""
    return param(None, "situation TOML files with a 'targets' key (default: the coverage battery; clutter: the "
                       "clutter battery, throwing/situations/clutter; rooms-dev, rooms-test: the certified random "
                       "rooms, 'throwing rooms list')", "str", optional=True,
                 metavar="DIR|battery|clutter|rooms-dev|rooms-test")


def targets_param(doc: str = "targets [m] for every situation (replace the files' own)"):
    """Targets that replace every situation file's own."""
    return param(None, doc, "float", optional=True, nargs="+", metavar="D")


def cells_param(doc: str = "only these cells: situation names or cell ids NAME@D (e.g. front_040@0.85)",
                metavar: str | None = None):
    """Only some cells of a battery: ids NAME@D or situation names (all their targets)."""
    return param(None, doc, "str", optional=True, nargs="+", metavar=metavar)
