"""``throwing generators``: the shipped generators (:data:`training.generators.SHIPPED`), which one is
the default, and where their files are; ``--names`` for scripts (the Makefile's loops)."""

from __future__ import annotations

from dataclasses import dataclass

from throwing.contract import Request, param


@dataclass(frozen=True)
class GeneratorsRequest(Request):
    """List the shipped generators: name, family, whether it is the default, its folder."""

    names: bool = param(False, "only the names, on one line (the default one among them)", "bool", group="only")
    default: bool = param(False, "only the default generator's name", "bool", group="only")


def _family(folder) -> str | None:
    """The family a shipped run's config.json names (a run without one is the paper's cWGAN-GP; None
    where the file cannot be read)."""
    import json

    from training.generators.registry import UNNAMED_FAMILY

    try:
        config = json.loads((folder / "config.json").read_text())
    except (OSError, ValueError):
        return None
    family = config.get("family", UNNAMED_FAMILY) if isinstance(config, dict) else None
    return family if isinstance(family, str) else None


def run(req: GeneratorsRequest) -> dict:
    from training.generators.checkpoints import DEFAULT_NAME, SHIPPED, shipped_names

    present = shipped_names()
    rows = [{"name": n, "family": _family(SHIPPED[n]), "default": n == DEFAULT_NAME, "folder": str(SHIPPED[n])}
            for n in present]
    return {"default": DEFAULT_NAME, "generators": rows, "only": "names" if req.names else
            "default" if req.default else None}


def show(result: dict, as_json: bool) -> str:
    from throwing.fileio import json_text

    if result["only"] == "default":
        return json_text(result["default"]) if as_json else result["default"]
    if result["only"] == "names":
        names = [r["name"] for r in result["generators"]]
        return json_text(names) if as_json else " ".join(names)
    if as_json:
        return json_text(result["generators"])
    width = max([len(r["name"]) for r in result["generators"]] + [4])
    return "\n".join(f"{r['name']:<{width}}  {r['family'] or '?':<10}  {'default' if r['default'] else '':<7}  "
                     f"{r['folder']}" for r in result["generators"])


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "generators", GeneratorsRequest, run, show,
                       help="list the shipped generators and the default one")
