"""The contract as JSON Schema: the OpenAPI page's ``Situation``, ``/plan`` and ``/simulate`` bodies,
with the bounds and the cross-field rules the typed requests check (:mod:`app.requests`)."""

from search.engine import BYTES_PER_CANDIDATE, MIN_ACTION_SIGMA
from search.planner import SETTINGS as PLANNER_SETTINGS
from throwing.errors import UserError

from ..requests import (MAX_DESCRIPTION, MAX_MUJOCO_POPSIZE, MAX_PLAN_EVALUATIONS, MAX_PLAN_POPSIZE,
                        MAX_PLAN_RESTARTS, PlanRequest, MotionRequest)

#: What JSON Schema cannot state, and the service still refuses with 422 naming the field: the
#: OpenAPI schema lists them (a request valid by the schema may still be refused for one of these).
SEMANTIC_RULES = (
    "a situation's box has x and z increasing, its top above the floor and the shoulder (0, 0.9) m outside it by more than the link radius (0.015 m); "
    "a basket's walls leave room for the ball; the room is not impossible on its face (walls crossing, a "
    "floor or ceiling the arm cannot clear, speed limits too low) nor a basket under a box or above the ceiling",
    "the target's landing window is not wholly under solids; without a target, the basket's centre (the "
    "default target) lies in the target range",
    "budget (or max_updates x popsize when budget is absent) is at most "
    f"{MAX_PLAN_EVALUATIONS:,} evaluations; for method cma it holds at least one population (popsize "
    "candidates of 1 + 2 x refine_steps simulated motions each in the latent space), for method gradient the "
    "first population (64) and one gradient step (popsize x (1 + 2 x refine_steps)); the planner (method plan) "
    "answers with less: with an archived throw that solves the room, or else the archived throw closest to "
    "solving it",
    "the largest population the search may reach (popsize, doubled at each IPOP restart, which the planner "
    f"allows up to {PLANNER_SETTINGS.restarts} times within a phase, and never beyond the budget) fits in the server's free memory at "
    f"{BYTES_PER_CANDIDATE // 1024} KiB per candidate",
    "a TOML text (/import/situation) parses as a situation's keys, in at most 64 KiB of UTF-8, and a situation "
    "exported as TOML (/export/situation) fits in 64 KiB",
)


def _shipped_families() -> dict:
    """{shipped generator name: its family}, from each checkpoint's config.json (nothing loaded)."""
    from throwing import fileio
    from training.generators import SHIPPED, shipped_names

    out = {}
    for name in shipped_names():
        try:
            config = fileio.load_json(SHIPPED[name] / "config.json", "checkpoint config")
            out[name] = config.get("family") if isinstance(config, dict) else None
        except UserError:
            out[name] = None
    return out


def _names(with_basket=None) -> list[str]:
    """The built-in names (all; or only those with / without a basket)."""
    from throwing.situation import load, named

    return [n for n in named() if with_basket is None or (load(n).basket is not None) == with_basket]


def situation_schema() -> dict:
    """The JSON Schema of a situation object (the ``Situation`` component of the OpenAPI schema):
    every field of :class:`throwing.situation.Situation` with its type and the bounds
    :func:`throwing.situation.from_dict` checks one key at a time (the workspace, and what one number
    alone makes impossible: a wall beyond the elbow's reach, a box or basket thinner than allowed).
    The rules between numbers (:data:`SEMANTIC_RULES`) are in its description."""
    from throwing.situation import MAX_BOXES, MAX_LANDING_TOLERANCE, MAX_TARGETS, MIN_SOLID_SIZE, TARGET_ROLES, WORKSPACE
    from throwing.spec import DEFAULT_SPEC as spec

    num = {"type": "number"}
    w, thin = WORKSPACE, MIN_SOLID_SIZE  # every coordinate within the workspace; a solid at least `thin` thick

    def coord(lo=-w, hi=w, lo_open=False, hi_open=False):
        """A coordinate [m] in [lo, hi] (the workspace, narrowed where one number alone can be refused)."""
        return {"type": "number", "exclusiveMinimum" if lo_open else "minimum": lo,
                "exclusiveMaximum" if hi_open else "maximum": hi}

    def pair(first=None, second=None, doc=None):
        out = {"type": "array", "prefixItems": [first or num, second or num], "items": num,
               "minItems": 2, "maxItems": 2}
        return {**out, "description": doc} if doc else out

    box = {"type": "object", "additionalProperties": False, "required": ["x", "z"],
           "properties": {"x": pair(coord(hi=w - thin), coord(lo=-w + thin),
                                    doc=f"[x0, x1] m, increasing by at least {thin:g} m"),
                          "z": pair(coord(hi=w - thin), coord(lo=0, lo_open=True),
                                    doc=f"[z0, z1] m, increasing by at least {thin:g} m, z1 above the floor")}}
    room = spec.basket_wall + 2 * spec.ball_radius  # the walls' centres are further apart than this
    basket = {"type": "object", "additionalProperties": False, "required": ["x", "height"],
              "properties": {"x": pair(coord(lo=spec.basket_wall / 2, lo_open=True, hi=w - room, hi_open=True),
                                       coord(lo=spec.basket_wall / 2 + room, lo_open=True),
                                       doc=f"its walls' centres [m], the near one in front of the shoulder, "
                                           f"more than {room:g} m apart"),
                             "height": coord(lo=thin)}}
    l1, shoulder = spec.link_lengths[0], spec.shoulder_height  # what the elbow reaches (impossibility)
    lo, hi = spec.target_range
    props = {
        "name": {"type": "string", "minLength": 1, "maxLength": 64, "pattern": r"^[A-Za-z0-9_+\-][A-Za-z0-9_.+\-]*$",
                 "description": "1-64 letters, digits and _-.+, not starting with '.'"},
        "description": {"type": "string", "maxLength": MAX_DESCRIPTION, "description": "one line for humans"},
        "joint_angle_weight": {"type": "number", "minimum": 0},
        "velocity_max": {"type": "array", "items": {"type": "number", "exclusiveMinimum": 0}, "minItems": 3,
                         "maxItems": 3, "description": "joint speed limits [rad/s]"},
        "floor_min_height": coord(hi=min(w, shoulder + l1)), "behind_x_min": coord(hi=min(w, l1)),
        "front_x_max": coord(lo=max(-w, -l1)),
        "landing_tolerance": {"type": "number", "minimum": 0, "maximum": MAX_LANDING_TOLERANCE},
        "target_role": {"type": "string", "enum": list(TARGET_ROLES)},
        "targets": {"type": "array", "items": {"type": "number", "minimum": lo, "maximum": hi}, "minItems": 1,
                    "maxItems": MAX_TARGETS},
        "box": {"anyOf": [{"type": "array", "items": box, "maxItems": MAX_BOXES}, box],
                "description": f"solid boxes (a list of at most {MAX_BOXES}, or one)"},
        "ceiling_z": coord(lo=shoulder + spec.link_radius, lo_open=True),  # above the arm's base
        "basket": basket,
    }
    return {"title": "Situation", "type": "object", "additionalProperties": False, "properties": props,
            "description": "A situation's keys (a TOML file's, as throwing search reads them); every key optional. "
                           "Beyond this schema: " + "; ".join(SEMANTIC_RULES[:1]) + ".",
            "not": {"required": ["basket", "landing_tolerance"]},  # a basket replaces the tolerance
            "allOf": [_when("target_role", {"const": "condition"},  # the paper's objective: no landing window
                            {"not": {"anyOf": [{"required": ["landing_tolerance"]}, {"required": ["basket"]}]}})]}


SITUATION_REF = {"$ref": "#/components/schemas/Situation"}


def _when(field, value, then) -> dict:
    """JSON Schema: where `field` is present and matches `value`, the object matches `then`."""
    return {"if": {"properties": {field: value}, "required": [field]}, "then": then}


def _situation_of_kind(with_basket, nullable=False) -> dict:
    """A situation with (without) a basket: a built-in name of that kind, or an object with (without) one."""
    names = _names(with_basket)
    obj = {"type": "object", "required": ["basket"]} if with_basket else {"type": "object",
                                                                           "not": {"required": ["basket"]}}
    kinds = ([{"type": "string", "enum": names}] if names else []) + [obj]
    return {"anyOf": kinds + ([{"type": "null"}] if nullable else [])}


def _situation_without_window() -> dict:
    """A situation that states no landing window (no basket, no landing_tolerance): what a request's
    ``target_role: condition`` takes (:func:`search.engine.with_target_role`)."""
    from throwing.situation import load, named

    names = [n for n in named() if load(n).basket is None and load(n).landing_tolerance is None]
    stated = lambda key: {"required": [key], "properties": {key: {"not": {"type": "null"}}}}  # noqa: E731
    obj = {"type": "object", "not": {"anyOf": [stated("basket"), stated("landing_tolerance")]}}
    return {"anyOf": ([{"type": "string", "enum": names}] if names else []) + [obj]}


def situation_property(doc, nullable=False) -> dict:
    """A body's ``situation``: a built-in name or a Situation object (or null, where `nullable`)."""
    kinds = [{"type": "string", "enum": _names(), "description": "a built-in situation (GET /situations)"},
             SITUATION_REF] + ([{"type": "null"}] if nullable else [])
    return {"anyOf": kinds, "description": doc}


def plan_schema(default_family=None) -> dict:
    """The JSON Schema of a /plan body: :meth:`SearchRequest.json_schema` with the service's limits
    (:class:`PlanRequest`) and the cross-field rules of :meth:`PlanRequest.check`;
    `default_family`: the family of the service's default generator (a temperature needs a flow)."""
    from throwing.spec import DEFAULT_SPEC
    from training.generators import FLOW_FAMILIES

    schema = PlanRequest.json_schema()
    props = schema["properties"]
    lo, hi = DEFAULT_SPEC.target_range  # every shipped generator's range too (a test holds them equal)
    props["situation"] = situation_property(props["situation"]["description"])
    props["target"]["anyOf"][0].update(minimum=lo, maximum=hi)
    props["popsize"]["maximum"] = MAX_PLAN_POPSIZE
    props["restarts"]["maximum"] = MAX_PLAN_RESTARTS
    props["budget"]["anyOf"][0]["maximum"] = MAX_PLAN_EVALUATIONS
    sigma = props["action_sigma"]["anyOf"][0]
    sigma.pop("exclusiveMinimum", None)
    sigma["minimum"] = MIN_ACTION_SIGMA
    families = _shipped_families()
    props["checkpoint"]["anyOf"][0]["enum"] = list(families)
    flows = [n for n, f in families.items() if f in FLOW_FAMILIES]
    number, null = {"type": "number"}, {"type": "null"}
    flow_checkpoint = {"anyOf": [{"enum": flows}] + ([null] if default_family in FLOW_FAMILIES else [])}
    # The rules of PlanRequest.check as few alternatives as say them (each if/then doubles the cases a
    # generator of examples has to canonicalize):
    rules = [
        # the action space: no generator, so no checkpoint or temperature, and no gradient method
        _when("space", {"const": "action"}, {"properties": {"checkpoint": null, "temperature": null,
                                                            "method": {"enum": ["plan", "cma"]}}}),
        # action_sigma and action_start are method cma's in the action space
        _when("action_sigma", number, {"properties": {"method": {"const": "cma"}, "space": {"const": "action"}},
                                       "required": ["method", "space"]}),
        _when("action_start", {"const": "zero"}, {"properties": {"method": {"const": "cma"},
                                                                 "space": {"const": "action"}},
                                                  "required": ["method", "space"]}),
        # a temperature is a flow's (the base distribution's scale)
        _when("temperature", number, {"properties": {"checkpoint": flow_checkpoint}} if default_family in FLOW_FAMILIES
              else {"properties": {"checkpoint": {"enum": flows}}, "required": ["checkpoint"]}),
        # the robot is MuJoCo's, and a MuJoCo population is bounded
        {"anyOf": [{"properties": {"backend": {"const": "mujoco"}, "popsize": {"maximum": MAX_MUJOCO_POPSIZE}},
                    "required": ["backend"]},
                   {"properties": {"backend": {"const": "analytic"}, "robot": {"const": "ideal"}}}]},
        # the target: absent, the basket's centre (a situation with a basket); "condition" has no window (no basket)
        {"anyOf": [{"properties": {"target": number, "target_role": {"anyOf": [null, {"const": "window"}]}},
                    "required": ["target"]},
                   {"properties": {"target": number, "target_role": {"const": "condition"},
                                   "situation": _situation_without_window()}, "required": ["target", "target_role"]},
                   {"properties": {"target": null, "target_role": {"anyOf": [null, {"const": "window"}]},
                                   "situation": _situation_of_kind(True)}}]},
    ]
    schema["required"] = ["situation"]
    schema["allOf"] = rules
    schema["description"] = (PlanRequest.__doc__ or "").split("\n\n")[0].replace("\n", " ").replace("    ", "") + \
        " Beyond this schema (422 naming the field): " + "; ".join(SEMANTIC_RULES[:3]) + "."
    return schema


def simulate_schema() -> dict:
    """The JSON Schema of a /simulate (and /export/motion) body."""
    from throwing.spec import DEFAULT_SPEC as spec

    schema = MotionRequest.json_schema()
    props = schema["properties"]
    num = {"type": "number"}
    props["theta_init"] = {"type": "array", "items": num, "minItems": spec.n_joints, "maxItems": spec.n_joints,
                           "description": props["theta_init"]["description"]}
    row = {"type": "array", "items": num, "minItems": spec.n_primitives, "maxItems": spec.n_primitives}
    props["weights"] = {"type": "array", "items": row, "minItems": spec.n_joints, "maxItems": spec.n_joints,
                        "description": props["weights"]["description"]}
    props["situation"] = situation_property(props["situation"]["description"], nullable=True)
    schema["allOf"] = [
        _when("robot", {"const": "servo"}, {"properties": {"backend": {"const": "mujoco"}}, "required": ["backend"]}),
        # a situation without a target: the basket's centre
        {"if": {"properties": {"target": {"type": "null"}, "situation": {"not": {"type": "null"}}},
                "required": ["situation"]},
         "then": {"properties": {"situation": _situation_of_kind(True, nullable=True)}}},
    ]
    return schema
