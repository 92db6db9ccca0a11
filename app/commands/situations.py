"""``throwing situations``: the built-in situations and the batteries' (name, description, keys)."""

from __future__ import annotations

from dataclasses import dataclass

from throwing.contract import Request


@dataclass(frozen=True)
class SituationsRequest(Request):
    """List the built-in situations and the coverage battery's (battery/NAME; name, description, keys)."""


def run(req: SituationsRequest) -> list:
    from throwing import situation as situations

    rows = []
    battery = situations.battery_names()
    clutter = situations.clutter_names()
    for name in situations.builtin_names() + battery + clutter:
        s = situations.load(name)
        keys = {k: v for k, v in s.to_dict().items() if k not in ("name", "description") and v is not None}
        rows.append({"name": name, "description": s.description, "keys": keys, "battery": name in battery,
                     "clutter": name in clutter, "path": str(situations.BUILTIN_DIR / f"{name}.toml")})
    return rows


def show(rows: list, as_json: bool) -> str:
    import dataclasses

    from throwing import situation as situations
    from throwing.fileio import json_text

    if as_json:
        return json_text(rows)
    lines = []
    for r in rows:
        tag = " [coverage battery]" if r["battery"] else (" [clutter battery]" if r["clutter"] else "")
        lines.append(f"{r['name']}{tag}: {r['description']}")
        lines.append("    " + ", ".join(f"{k} = {v}" for k, v in r["keys"].items()))
    lines.append("Use --situation NAME or --situation PATH.toml (keys: "
                 + ", ".join(f.name for f in dataclasses.fields(situations.Situation)) + ").")
    return "\n".join(lines)


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "situations", SituationsRequest, run, show, help="list the built-in situations")
