"""``throwing model``: write (or ``--check``) the MuJoCo model files models/*.xml from the task spec
(:func:`throwing.model.write_model_files`, :func:`throwing.model.check_model_files`); ``make model``
runs both.
"""

from __future__ import annotations

from dataclasses import dataclass

from throwing.contract import Request, param


@dataclass(frozen=True)
class ModelRequest(Request):
    """Write (or --check) models/*.xml from the task spec."""

    check_only: bool = param(False, "only check; exit 1 if they differ", "bool", flag="--check")
    dir: str | None = param(None, "the folder of the model files (default: models/ of the checkout)", "str",
                            optional=True)


def run(req: ModelRequest):
    """Write the files, or check them: (result, 1) where a file differs (each named on stderr)."""
    import sys

    from throwing import model
    from throwing.spec import DEFAULT_SPEC

    folder = str(model.MODELS_DIR) if req.dir is None else req.dir
    if req.check_only:
        from pathlib import Path

        from throwing.errors import UserError

        if not Path(folder).is_dir():  # nothing to compare with: bad input, not "every file differs"
            raise UserError(f"--dir {folder} is not a folder")
        bad = model.check_model_files(DEFAULT_SPEC, folder)
        for b in bad:
            print(f"{b} differs from the task specification", file=sys.stderr)
        return {"dir": folder, "check": True, "differ": bad}, 1 if bad else 0
    model.write_model_files(DEFAULT_SPEC, folder)
    files = [f"{folder}/{name}" for name in (model.ARM_FILE, model.SERVO_ARM_FILE, model.SCENE_FILE)]
    return {"dir": folder, "check": False, "written": files}


def show(result, as_json) -> str:
    from throwing.fileio import json_text

    if as_json:
        return json_text(result)
    if result["check"]:
        return ""
    *first, last = result["written"]
    return f"wrote {', '.join(first)} and {last}"


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "model", ModelRequest, run, show, help="write (or --check) models/*.xml from the task spec")
