"""The pydantic models of the service's bodies, built from the typed requests (:mod:`app.requests`):
they type the fields only (the bounds are checked once, by the request's ``validated``), and their
JSON Schema is the contract's (:mod:`.schemas`)."""

import json

from throwing.situation import MAX_TOML_BYTES

from ..requests import PlanRequest, MotionRequest
from .schemas import plan_schema, simulate_schema, situation_property


def _strict_number(value):
    """JSON numbers only: true/false are no numbers (pydantic would read them as 1 / 0), nor are
    strings ("1.0": pydantic's lax mode would parse it)."""
    if isinstance(value, bool):
        raise ValueError(f"must be a number, got {str(value).lower()}")
    if isinstance(value, (str, bytes, bytearray)):
        raise ValueError("must be a number, got a string")
    return value


def pydantic_model(cls, name, schema=None):
    """A pydantic model of request class `cls` for FastAPI: types only (the bounds are checked once,
    by ``cls.validated``, and answered as 422 naming the field); its JSON Schema (the OpenAPI
    page's) is `schema` (default ``cls.json_schema()``): the contract, bounds and rules included."""
    from typing import Annotated, Any, Literal, Optional, Union

    from pydantic import BeforeValidator, Field, StrictBool

    # Numbers: strict JSON numbers; true/false: only JSON's true and false (pydantic's lax mode reads 1, "yes", ...)
    types = {"int": Annotated[int, BeforeValidator(_strict_number)],
             "float": Annotated[float, BeforeValidator(_strict_number)], "bool": StrictBool, "str": str}
    fields = {}
    for fname, (p, default) in cls.params().items():
        if p.kind == "choice":
            t = Literal[p.choices]
        elif p.kind == "any":
            t = Union[dict, str, list, None] if fname in ("situation",) else Any
        else:
            t = types[p.kind]
        if p.optional or default is None:
            t = Optional[t]
        fields[fname] = (t, Field(default, description=p.doc))
    return _model(name, cls.__doc__, schema if schema is not None else cls.json_schema(), **fields)


def _model(name, doc, schema, **fields):
    """A pydantic model (unknown keys refused) whose JSON Schema is `schema` (its title `name`)."""
    from pydantic import ConfigDict, create_model

    def stated(js, _cls=None):
        js.clear()
        js.update(json.loads(json.dumps(schema)))
        js["title"] = name

    return create_model(name, __config__=ConfigDict(extra="forbid", title=name, json_schema_extra=stated),
                        __doc__=doc, **fields)


def export_situation_model():
    """The model of a ``POST /export/situation`` body: a situation (object or built-in name)."""
    from typing import Union

    from pydantic import Field

    return _model(
        "ExportSituationRequest", "``POST /export/situation``: a situation to write as a TOML file.",
        {"type": "object", "additionalProperties": False, "required": ["situation"],
         "properties": {"situation": situation_property("the situation (object or built-in name)")}},
        situation=(Union[dict, str, list, None], Field(...)))


def import_situation_model():
    """The model of a ``POST /import/situation`` body: a situation TOML file's text."""
    from pydantic import Field

    return _model(
        "ImportSituationRequest", "``POST /import/situation``: a situation TOML file's text.",
        {"type": "object", "additionalProperties": False, "required": ["toml"],
         "properties": {"toml": {"type": "string", "maxLength": MAX_TOML_BYTES,
                                 "description": "the text of a situation's TOML file (at most 64 KiB of UTF-8)"}}},
        toml=(object, Field(...)))


def plan_model(default_family=None):
    """The model of a ``POST /plan`` body (:class:`app.requests.PlanRequest`); `default_family`: the
    family of the service's default generator (:func:`.schemas.plan_schema`)."""
    return pydantic_model(PlanRequest, "PlanRequest", plan_schema(default_family))


def simulate_model():
    """The model of a ``POST /simulate`` (and ``/export/motion``) body (:class:`app.requests.MotionRequest`)."""
    return pydantic_model(MotionRequest, "SimulateRequest", simulate_schema())
