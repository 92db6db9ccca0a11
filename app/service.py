"""`throwing serve`: the planning service (an HTTP JSON API on FastAPI) and the studio.

The generator is loaded once; ``POST /plan`` answers a situation and a target with a motion,
its objective terms and the arm's and the ball's trajectories for drawing, in tens of
milliseconds. Endpoints (the OpenAPI page is ``/docs``, its JSON ``/openapi.json``):

- ``POST /plan``: :class:`PlanRequest` (the fields of ``throwing search``, one declaration:
  :class:`search.requests.SearchRequest`) -> the found motion, solved, objective and terms,
  landing, evaluations, seconds, trajectories; with ``verify`` the MuJoCo verdict.
- ``POST /simulate``: :class:`MotionRequest` -> landing, validity, trajectories (and the
  objective of a situation, if one is given).
- ``GET /situations``: the built-ins and both batteries, as bodies ``/plan`` takes.
- ``GET /spec``: the task specification (the studio draws the arm from it).
- ``GET /health``: the generator, the workers (how many are alive), the queue.
- ``GET /``: the studio (static files of ``app/studio``, no build step, no network).

Promises (docs/reliability.md, "Service";
tests/test_service.py, tests/test_service_hardening.py):

- searches run off the event loop on ``workers`` processes (or threads); at most ``queue`` more
  wait; a full queue answers 503 with ``Retry-After``; each request has a budget cap and a time
  limit; a worker that dies is replaced (503 with ``Retry-After`` meanwhile, ``/health`` says so),
  and every worker dies with the server;
- bounded memory: bodies of at most :data:`MAX_BODY_BYTES`, at most :data:`MAX_IN_FLIGHT`
  requests at once, slow clients cut off after ``--client-timeout`` seconds, work whose client
  has gone skipped or stopped;
- bad bodies answer 422 naming the field (``loc``), whatever they hold; the OpenAPI schema
  states the contract (:func:`situation_schema`, :func:`plan_schema`); the server stays up and
  never echoes an internal error;
- the server reads no path a client names: situations by body or by built-in name,
  generators by shipped name;
- it binds to 127.0.0.1 unless told otherwise and answers only the Host names it is told.
"""

__all__ = [
    "create_app", "serve", "Planner", "PlanRequest", "MotionRequest", "Guard",
    # the requests' rules, and the answers' contents
    "check_description", "check_situation_value", "situation_from_toml", "situation_of",
    "motion_npz", "situations_list", "spec_for_drawing", "trajectory",
    "plan_schema", "simulate_schema", "situation_schema", "SEMANTIC_RULES", "SITUATION_REF",
    "Cancelled", "Overloaded", "Restarting", "allowed_hosts_of", "bind_socket", "swagger_assets", "STUDIO_DIR",
    # the bounds
    "MAX_PLAN_EVALUATIONS", "MAX_PLAN_POPSIZE", "MAX_PLAN_RESTARTS", "MAX_MUJOCO_POPSIZE", "MIN_ACTION_SIGMA",
    "TIME_LIMIT", "FPS", "MAX_DRAWN_SECONDS", "MAX_BODY_BYTES", "MAX_DESCRIPTION", "MAX_IN_FLIGHT",
    "MAX_BUFFERED_BYTES", "MAX_CONNECTIONS", "MAX_HEADER_BYTES", "CLIENT_TIMEOUT", "DEFAULT_ARCHIVE", "HANG_GRACE",
    "MAX_ERRORS", "MAX_ECHO", "LOCAL_HOSTS",
]

# The composition root: each name above lives in the module of its job (app.requests, app.answers,
# app.pool, app.http.*, app.server) and is known by this module's name too (tests, app.load, docs).
from search.engine import MIN_ACTION_SIGMA

from .answers import FPS, MAX_DRAWN_SECONDS, motion_npz, situations_list, spec_for_drawing, trajectory
from .echo import MAX_ECHO
from .http.errors import MAX_ERRORS
from .http.guard import CLIENT_TIMEOUT, MAX_BODY_BYTES, MAX_BUFFERED_BYTES, MAX_IN_FLIGHT, Guard
from .http.routes import STUDIO_DIR, swagger_assets
from .http.schemas import SEMANTIC_RULES, SITUATION_REF, plan_schema, simulate_schema, situation_schema
from .pool import HANG_GRACE, TIME_LIMIT, Cancelled, Overloaded, Planner, Restarting
from .requests import (MAX_DESCRIPTION, MAX_MUJOCO_POPSIZE, MAX_PLAN_EVALUATIONS, MAX_PLAN_POPSIZE,
                       MAX_PLAN_RESTARTS, PlanRequest, MotionRequest, check_description, check_situation_value,
                       situation_from_toml, situation_of)
from .server import (DEFAULT_ARCHIVE, LOCAL_HOSTS, MAX_CONNECTIONS, MAX_HEADER_BYTES, allowed_hosts_of, bind_socket,
                     serve)
# private names that tests and docs/reliability.md reach by this module's name
from .answers import _read_situations, numpy_quiet as _numpy_quiet  # noqa: F401
from .http.models import pydantic_model as _pydantic_model  # noqa: F401
from .pool import _stopped  # noqa: F401


def create_app(checkpoint=None, workers=2, queue=16, time_limit=TIME_LIMIT, planner=None, processes=False,
               archive=None, allowed_hosts=None, client_timeout=CLIENT_TIMEOUT):
    """The FastAPI application (the generator is loaded here, once per worker). `allowed_hosts`: the
    Host names it answers (None: any, as in-process tests need; ``throwing serve`` gives its own)."""
    from fastapi import FastAPI

    from .http import routes
    from .http.errors import add_error_handlers, json_response_class

    owned = planner is None
    planner = planner or Planner(checkpoint, workers, queue, time_limit, processes=processes, archive=archive)
    app = FastAPI(title="throwing-cgan planning service", version="1", default_response_class=json_response_class(),
                  description=__doc__.split("\n\n")[1].replace("\n", " "), lifespan=_lifespan(planner, owned),
                  docs_url=None, redoc_url=None)  # /docs below, from local files
    app.state.planner = planner
    _with_situation_schema(app)
    add_error_handlers(app)
    routes.add_work_routes(app, planner)
    routes.add_situation_routes(app)
    routes.add_health_route(app, planner)
    routes.add_studio(app)
    routes.add_api_docs(app)
    app.add_middleware(Guard, allowed_hosts=allowed_hosts, client_timeout=client_timeout)
    return app


def _lifespan(planner, owned: bool):
    """The application's lifespan: on shutdown the planner closes, where the application made it (a
    planner handed in belongs to its caller: tests share one between apps)."""
    from contextlib import asynccontextmanager

    @asynccontextmanager
    async def lifespan(_app):
        yield
        if owned:
            planner.close()

    return lifespan


def _with_situation_schema(app):
    """`app`'s OpenAPI schema is FastAPI's, with the Situation object every body refers to."""
    base_openapi = app.openapi

    def openapi():
        if app.openapi_schema is None:
            base_openapi().setdefault("components", {}).setdefault("schemas", {})["Situation"] = situation_schema()
        return app.openapi_schema

    app.openapi = openapi
