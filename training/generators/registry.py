"""The registry of generator families: a checkpoint's ``family`` field -> its loader, imported on
first use (Gymnasium's entry points), and the checks of family names and entry points."""

from __future__ import annotations

from throwing.errors import UserError

#: The registry of families: the ``family`` field of a checkpoint -> its loader, ``"module:function"``,
#: imported on first use (Gymnasium's entry points). A loader is called as
#: ``loader(obj, path, device, spec, name=..., refine_steps=..., temperature=...)`` with a checked
#: checkpoint dict (:func:`~training.generators.checkpoints.load_checkpoint_dict`) and returns a
#: generator (:class:`~training.generators.base.GeneratorLike`). Add a family with :func:`register_family`.
FAMILIES = {"cwgan-gp": "training.cgan:from_checkpoint", "flow": "training.flow:from_checkpoint",
            "corrected": "training.corrector:from_checkpoint", "surrogate": "training.surrogate:from_checkpoint"}
#: The families whose latent space is the motion's own dimension (a flow, or layers on one).
FLOW_FAMILIES = ("flow", "corrected", "surrogate")
#: The family of a checkpoint that names none (the first checkpoints were all cWGAN-GPs).
UNNAMED_FAMILY = "cwgan-gp"

#: A family's name: letters, digits, '.', '_' and '-', starting with a letter or digit (at most 64).
_FAMILY_NAME = r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}"
#: An entry point: a dotted module path of identifiers, a colon, an identifier.
_ENTRY_POINT = r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*"


def _shown(value) -> str:
    """How a refused argument appears in its message: a string's repr, else its type's name."""
    return repr(value) if isinstance(value, str) else type(value).__name__


def _check_family_name(family, what="family") -> str:
    import re

    if not isinstance(family, str) or not re.fullmatch(_FAMILY_NAME, family, re.ASCII):
        raise UserError(f"{what} must be a name of letters, digits, '.', '_' or '-' (at most 64), "
                        f"got {_shown(family)[:80]}")
    return family


def register_family(family: str, entry_point: str):
    """Register a generator family: checkpoints whose ``family`` field is `family` load through
    `entry_point` (``"module:function"``, see :data:`FAMILIES`). UserError (a
    ValueError) naming the argument where `family` is not a name (letters, digits, '.', '_', '-') or
    `entry_point` is not a dotted module path, a colon and an identifier; nothing is imported here."""
    import re

    _check_family_name(family)
    if not isinstance(entry_point, str) or not re.fullmatch(_ENTRY_POINT, entry_point, re.ASCII):
        raise UserError(f"entry point must look like 'module:function' (a dotted module path, a colon, "
                        f"a name), got {_shown(entry_point)[:80]}")
    FAMILIES[family] = entry_point


def family_module(family: str) -> str:
    """The module of a registered family (it also defines the family's ``CONFIGS`` and ``train``)."""
    return FAMILIES[family].partition(":")[0]


def family_loader(family: str):
    """The loader function of a registered family (imported now); UserError for an unknown family."""
    import importlib

    if not isinstance(family, str) or family not in FAMILIES:
        shown = family if isinstance(family, str) else type(family).__name__
        raise UserError(f"unknown generator family '{str(shown)[:60]}' (known: {', '.join(FAMILIES)})")
    entry = FAMILIES[family]
    module, _, attr = entry.partition(":")
    where = f"generator family '{family}': its entry point '{entry}'"
    try:
        loader = getattr(importlib.import_module(module), attr)
    except ModuleNotFoundError as e:
        raise UserError(f"{where} names a module that cannot be imported (no module named {e.name!r})") from None
    except AttributeError:
        raise UserError(f"{where} names nothing: module {module} has no attribute '{attr}'") from None
    except Exception as e:  # noqa: BLE001 -- the family's module failed to import
        why = (str(e).splitlines() or [""])[0][:160]
        raise UserError(f"{where}: importing {module} failed ({e.__class__.__name__}: {why})") from None
    if not callable(loader):
        raise UserError(f"{where} is not callable ({type(loader).__name__})")
    return loader


def check_families(families) -> list:
    """The ``families`` argument: None (every registered one), one family's name or a list of them;
    UserError naming ``families`` otherwise."""
    if families is None:
        return list(FAMILIES)
    if isinstance(families, str):
        families = [families]
    elif not isinstance(families, (list, tuple, set, frozenset)):
        raise UserError(f"families must be a family's name or a list of them, got {type(families).__name__}")
    return [_check_family_name(f, "families") for f in families]


def checkpoint_family(obj: dict, path, allowed) -> str:
    """The family of checkpoint dict `obj` read from `path` (:data:`UNNAMED_FAMILY` where it names
    none): a registered one, among `allowed` (a list of names); UserError otherwise."""
    family = obj.get("family", UNNAMED_FAMILY)
    if not isinstance(family, str) or family not in FAMILIES:
        raise UserError(f"checkpoint {path} has unknown family '{str(family)[:60]}' (known: {', '.join(FAMILIES)})")
    if family not in allowed:
        raise UserError(f"checkpoint {path} has family '{family}' (allowed here: {', '.join(allowed)})")
    return family
