"""``throwing config``: the task specification (:data:`throwing.spec.DEFAULT_SPEC`), with its reach,
sample count and fingerprint."""

from __future__ import annotations

from dataclasses import dataclass

from throwing.contract import Request, out_param


@dataclass(frozen=True)
class ConfigRequest(Request):
    """Print the task specification (SI units, radians)."""

    primitives: str | None = out_param("also draw the spec's S-curve primitives and their velocities (the paper's "
                                       "figure) to this PNG", required=False, metavar="PNG")

    def check(self):
        if self.primitives is not None and not self.primitives.lower().endswith(".png"):
            self.fail("primitives", f"{self.primitives} must end in .png")


def run(req: ConfigRequest) -> dict:
    from throwing.spec import DEFAULT_SPEC

    d = DEFAULT_SPEC.to_dict()
    d["reach"] = DEFAULT_SPEC.reach
    d["n_samples"] = DEFAULT_SPEC.n_samples
    d["fingerprint"] = DEFAULT_SPEC.fingerprint()
    if req.primitives is not None:
        from throwing import fileio, primitives

        primitives.plot(fileio.check_output(req.primitives, what="--primitives"), DEFAULT_SPEC)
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
