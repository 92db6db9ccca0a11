"""Errors become answers at the edge, in one place (FastAPI's ``exception_handler``): a field's (422
naming it), the client's otherwise (422), a body that is not JSON (422), a full queue or workers
being replaced (503 with Retry-After), work whose client has gone, and an internal error (500, the
details only in the server's log). What an answer echoes is bounded and escaped."""

import functools
import math
import json
import logging

from throwing.contract import FieldError
from throwing.errors import UserError

from ..echo import json_bytes, short
from ..pool import Cancelled, Overloaded, Restarting
from .guard import MAX_BODY_BYTES

log = logging.getLogger("throwing.serve")

#: Errors a 422 answer lists at most (then one saying how many more).
MAX_ERRORS = 20


@functools.cache
def json_response_class():
    """FastAPI's JSON answer, except that a lone surrogate in a string goes out escaped."""
    from fastapi.responses import JSONResponse

    class SafeJSONResponse(JSONResponse):
        """FastAPI's JSON answer, except that a lone surrogate in a string goes out escaped (``\\ud800``)
        instead of failing the encoding (a 500)."""

        def render(self, content) -> bytes:
            return json_bytes(json.dumps(content, ensure_ascii=False, allow_nan=False, indent=None,
                                         separators=(",", ":")))

    return SafeJSONResponse


def _answer(status_code, content, headers=None):
    return json_response_class()(status_code=status_code, content=content, headers=headers)


def problem_responses(*codes) -> dict:
    """OpenAPI responses of the statuses an operation may answer besides 200 and 422."""
    docs = {400: "a Host header this service does not answer to", 408: "the body did not arrive in time",
            413: f"a body over {MAX_BODY_BYTES:,} bytes",
            500: "an internal error (the server logs it; the answer names only a reference)",
            503: "busy (a full queue, too many requests) or restarting its workers; retry after Retry-After seconds"}
    problem = {"application/json": {"schema": {"type": "object", "properties": {"detail": {"type": "string"}},
                                               "required": ["detail"]}}}
    out = {}
    for code in codes:
        out[code] = {"description": docs[code], "content": problem}
        if code == 503:
            out[code]["headers"] = {"Retry-After": {"schema": {"type": "integer"}, "description": "seconds"}}
    return out


def _echo(value):
    """An input as an error answer echoes it: itself where short, else a bounded summary."""
    if isinstance(value, str):
        return short(value, 200)
    if isinstance(value, (dict, list)):
        try:
            text = json.dumps(value, ensure_ascii=False, default=str)
        except (ValueError, RecursionError, TypeError):
            return f"<{type(value).__name__}>"
        if len(text) > 200:
            return f"<{'an object' if isinstance(value, dict) else 'a list'} of {len(value):,} items, " \
                   f"{len(text):,} characters of JSON>"
    return value


async def unprocessable(request, e: FieldError):
    """A field's error: 422 naming it (``loc``)."""
    return _answer(422, {"detail": [{"loc": ["body", e.field], "msg": short(e.problem), "type": "value_error"}]})


async def bad_input(request, e: UserError):
    """An error found during the work: still the client's (422)."""
    return _answer(422, {"detail": [{"loc": ["body"], "msg": short(e), "type": "value_error"}]})


async def http_error(request, e):
    """Starlette's HTTP errors as they are (bounded), except that a body that is not JSON answers 422 (as
    FastAPI answers malformed JSON), whatever broke the parser: bad UTF-8, nesting past the recursion
    limit, an integer of too many digits."""
    cause = e.__cause__
    if e.status_code == 400 and isinstance(cause, (ValueError, RecursionError)):
        why = "too deeply nested" if isinstance(cause, RecursionError) else str(cause).split(";")[0][:120]
        return _answer(422, {"detail": [{"loc": ["body"], "msg": f"JSON decode error: {why}", "type": "json_invalid"}]})
    return _answer(e.status_code, {"detail": short(e.detail)}, getattr(e, "headers", None))


def _bounded(err: dict) -> dict:
    """One of FastAPI's validation errors, its input echoed only as JSON can carry it, and briefly."""
    err = dict(err)
    if isinstance(err.get("input"), (bytes, bytearray)):
        err["input"] = bytes(err["input"][:200]).decode("utf-8", "replace")
        if err.get("loc") == ("body",) or list(err.get("loc", ())) == ["body"]:
            err["msg"] = "the body must be a JSON object (send Content-Type: application/json)"
    if "input" in err:
        err["input"] = _echo(err["input"])
    err["loc"] = [short(x, 100) if isinstance(x, str) else x for x in err.get("loc", ())]
    err["msg"] = short(err.get("msg", ""))
    if isinstance(err.get("ctx"), dict):
        err["ctx"] = {k: (short(v) if isinstance(v, (BaseException, str)) else v) for k, v in err["ctx"].items()}
    return err


async def invalid_body(request, e):
    """FastAPI's own answer (422), except that an input is echoed only as JSON can carry it, and briefly:
    a body that was not sent as JSON arrives as bytes (any Content-Type but application/json), which
    FastAPI's encoder would decode as UTF-8 and fail on (a 500); an error's context may hold an
    exception object; an unknown key's name and value may be as long as the body. At most
    :data:`MAX_ERRORS` are listed (95,000 unknown keys made a 9.4 MB answer in 11 s)."""
    from fastapi.encoders import jsonable_encoder

    every = e.errors()
    errors = [_bounded(err) for err in every[:MAX_ERRORS]]
    if len(every) > MAX_ERRORS:
        errors.append({"type": "too_many_errors", "loc": ["body"],
                       "msg": f"and {len(every) - MAX_ERRORS:,} more errors (the first {MAX_ERRORS} are listed)"})
    try:
        content = {"detail": _finite(jsonable_encoder(errors))}
    except Exception:  # noqa: BLE001 -- an input no encoder takes: the errors without their inputs
        content = {"detail": [{k: v for k, v in err.items() if k not in ("input", "ctx")} for err in errors]}
    return _answer(422, content)


def _finite(value):
    """`value` with every non-finite number written as text ("inf"): JSON has no infinity, and a number
    too big for a float (1e400) reaches the answer as one."""
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


async def busy(request, e: Overloaded):
    """A full queue: 503, retry in a second."""
    planner = request.app.state.planner
    return _answer(503, {"detail": f"busy: {planner.workers} searches running and {planner.queue} waiting; "
                                   "retry shortly"}, {"Retry-After": "1"})


async def restarting(request, e: Restarting):
    """The workers are being replaced: 503, retry once they have started."""
    why = f" ({e.problem})" if e.problem else ""
    return _answer(503, {"detail": f"restarting: a search worker stopped and new ones are starting{why}; "
                                   f"retry in {e.retry_after} s"}, {"Retry-After": str(e.retry_after)})


async def cancelled(request, e: Cancelled):
    """Work whose client has gone: nobody reads this answer."""
    return _answer(503, {"detail": f"cancelled: {e}"})


async def internal(request, exc: Exception):
    """Any other error: 500 naming a reference that the server's log holds with the details; the server
    stays up and nothing internal is echoed."""
    import secrets

    ref = secrets.token_hex(4)
    log.error("throwing serve: %s %s failed (reference %s)", request.method, request.url.path, ref, exc_info=exc)
    return _answer(500, {"detail": f"internal error (reference {ref}); the server's log has the details"})


def add_error_handlers(app):
    """Register the handlers of this module on `app` (its ``state.planner`` answers ``busy``)."""
    from fastapi.exceptions import RequestValidationError
    from starlette.exceptions import HTTPException

    for kind, handler in ((FieldError, unprocessable), (UserError, bad_input), (HTTPException, http_error),
                          (RequestValidationError, invalid_body), (Overloaded, busy), (Restarting, restarting),
                          (Cancelled, cancelled), (Exception, internal)):
        app.add_exception_handler(kind, handler)
