"""``throwing config``: the task specification (:data:`throwing.spec.DEFAULT_SPEC`), with its reach,
sample count and fingerprint."""

from __future__ import annotations

from dataclasses import dataclass

from throwing.contract import Request


@dataclass(frozen=True)
class ConfigRequest(Request):
    """Print the task specification (SI units, radians)."""


def run(req: ConfigRequest) -> dict:
    from throwing.spec import DEFAULT_SPEC

    d = DEFAULT_SPEC.to_dict()
    d["reach"] = DEFAULT_SPEC.reach
    d["n_samples"] = DEFAULT_SPEC.n_samples
    d["fingerprint"] = DEFAULT_SPEC.fingerprint()
    return d


def show(result: dict, as_json: bool) -> str:
    from throwing.fileio import json_text

    if as_json:
        return json_text(result)
    width = max(map(len, result))
    return "\n".join(f"{k:<{width}}  {v}" for k, v in result.items())


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "config", ConfigRequest, run, show, help="print the task specification")
