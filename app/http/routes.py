"""The service's routes, in groups that :func:`app.service.create_app` adds to its application in
order: the work on the planner's workers (``/plan``, ``/simulate``, ``/export/motion``), the
situations (``/export/situation``, ``/import/situation``, ``/situations``, ``/spec``), ``/health``,
the studio at ``/`` and ``/docs``.

Each group is declared on the application it is given, not on an ``APIRouter`` to include: FastAPI
0.168's ``include_router`` keeps an included router as one lazy entry of ``app.routes`` (and merges
its lifespan), where these routes stay plain entries of the application, as they always were."""

import dataclasses
from pathlib import Path

from throwing.contract import FieldError
from throwing.situation import MAX_TOML_BYTES

from ..answers import situations_list, spec_for_drawing
from ..echo import json_bytes
from ..requests import PlanRequest, MotionRequest, situation_from_toml, situation_of
from .errors import json_response_class, problem_responses
from .models import export_situation_model, import_situation_model, plan_model, simulate_model

STUDIO_DIR = Path(__file__).parent.with_name("studio")
#: The statuses a POST may answer besides 200 and 422, and a GET besides 200.
POST_PROBLEMS = (400, 408, 413, 500, 503)
#: A GET may carry a body too (the Guard bounds it: 408, 413) and meets the same in-flight limit (503).
GET_PROBLEMS = (400, 408, 413, 500, 503)


def add_work_routes(app, planner):
    """``POST /plan``, ``/simulate`` and ``/export/motion``: checked requests, answered by `planner`'s
    workers (:meth:`app.pool.Planner.submit`), never on the event loop."""
    from fastapi import Request as HTTPRequest
    from fastapi.responses import Response

    from throwing.fileio import json_text

    posts = problem_responses(*POST_PROBLEMS)
    PlanBody, SimulateBody = plan_model(planner.info.get("family")), simulate_model()

    async def answer(kind, req, request):
        # the project's one JSON writer (NaN and infinity as null), without FastAPI's per-value encoder
        out = await planner.submit(kind, req, request.scope.get("throwing.gone"))
        return Response(json_bytes(json_text(out, indent=None)), media_type="application/json")

    @app.post("/plan", summary="search a motion for a situation and a target", responses=posts)
    async def plan(body: PlanBody, request: HTTPRequest):  # type: ignore[valid-type]
        req = PlanRequest(**body.model_dump()).validated()
        # parsed here, once: a bad situation answers 422 before it queues, and the worker gets it parsed
        req = dataclasses.replace(req, situation=situation_of(req.situation))
        return await answer("plan", req, request)

    @app.post("/simulate", summary="simulate one motion", responses=posts)
    async def simulate(body: SimulateBody, request: HTTPRequest):  # type: ignore[valid-type]
        return await answer("simulate", MotionRequest(**body.model_dump()).validated(), request)

    binary = {200: {"description": "MOTION.npz", "content": {"application/octet-stream": {
        "schema": {"type": "string", "format": "binary"}}}}}

    @app.post("/export/motion", summary="a motion as MOTION.npz (what 'throwing render MOTION.npz' replays)",
              response_class=Response, responses={**binary, **posts})
    async def export_motion(body: SimulateBody, request: HTTPRequest):  # type: ignore[valid-type]
        req = MotionRequest(**body.model_dump()).validated()
        if req.situation is not None:  # parsed here: a bad one answers 422 before it queues
            req = dataclasses.replace(req, situation=situation_of(req.situation))
        # built on a worker, not the event loop
        data = await planner.submit("export", req, request.scope.get("throwing.gone"))
        return Response(data, media_type="application/octet-stream",
                        headers={"Content-Disposition": 'attachment; filename="motion.npz"'})


def add_situation_routes(app):
    """``POST /export/situation`` and ``/import/situation`` (a situation to and from its TOML file),
    ``GET /situations`` and ``/spec``; the plain functions run in the thread pool."""
    from fastapi.responses import PlainTextResponse

    posts, gets = problem_responses(*POST_PROBLEMS), problem_responses(*GET_PROBLEMS)
    ExportSituationBody, ImportSituationBody = export_situation_model(), import_situation_model()

    @app.post("/export/situation", summary="a situation as a TOML file", response_class=PlainTextResponse,
              responses=posts)
    def export_situation(body: ExportSituationBody):  # type: ignore[valid-type]  # plain def: the threadpool
        s = situation_of(body.situation)
        text = s.to_toml()
        size = len(text.encode("utf-8", "surrogatepass"))
        if size > MAX_TOML_BYTES:  # what /import/situation (and every situation file) takes: a round trip works
            raise FieldError("situation", f"its TOML file would be {size:,} bytes, more than a situation file may be "
                                          f"({MAX_TOML_BYTES // 1024} KiB); shorten its description")
        return PlainTextResponse(text, headers={"Content-Disposition": f'attachment; filename="{s.name}.toml"'})

    @app.post("/import/situation", summary="a situation TOML file's text -> its keys (checked)", responses=posts)
    def import_situation(body: ImportSituationBody):  # type: ignore[valid-type]  # plain def: the threadpool
        text = body.toml
        if not isinstance(text, str) or len(text) > MAX_TOML_BYTES:
            raise FieldError("toml", f"must be the text of a TOML file, at most {MAX_TOML_BYTES // 1024} KiB")
        return {"situation": situation_from_toml(text).to_toml_dict()}

    @app.get("/situations", summary="the built-in situations and the batteries", responses=gets)
    def situations():  # plain def: the threadpool (the first call reads every file)
        return situations_list()

    @app.get("/spec", summary="the task specification", responses=gets)
    async def spec():
        return spec_for_drawing()


def add_health_route(app, planner):
    """``GET /health``: `planner`'s state (:meth:`app.pool.Planner.health`); 503 unless ``ok``."""

    @app.get("/health", summary="the service's state: ok, restarting or degraded (503), and its workers",
             responses=problem_responses(*GET_PROBLEMS))
    async def health():
        h = planner.health()
        if h["status"] == "ok":
            return h
        return json_response_class()(status_code=503, content=h, headers={"Retry-After": str(planner.retry_after)})


def add_studio(app):
    """``GET /``: the studio (static files of ``app/studio``, no build step, no network)."""
    from fastapi.responses import FileResponse
    from fastapi.staticfiles import StaticFiles

    @app.get("/", include_in_schema=False)
    async def studio():
        return FileResponse(STUDIO_DIR / "index.html")

    app.mount("/studio", StaticFiles(directory=STUDIO_DIR), name="studio")


def swagger_assets() -> Path | None:
    """The folder of Swagger UI's files (the ``swagger-ui-bundle`` package, a dependency of the
    ``serve`` extra), or None where it is not installed."""
    try:
        import swagger_ui_bundle
    except ImportError:
        return None
    path = Path(swagger_ui_bundle.swagger_ui_path)
    return path if (path / "swagger-ui-bundle.js").is_file() else None


def add_api_docs(app):
    """``GET /docs``: the OpenAPI page, drawn by Swagger UI from files this service serves itself
    (``/docs-assets``), so that it works without a network. Without the bundle installed it falls back
    to FastAPI's page, which loads Swagger UI from a CDN."""
    from fastapi.openapi.docs import get_swagger_ui_html
    from fastapi.staticfiles import StaticFiles

    assets = swagger_assets()
    local = {}
    if assets is not None:
        app.mount("/docs-assets", StaticFiles(directory=assets), name="docs-assets")
        local = {"swagger_js_url": "/docs-assets/swagger-ui-bundle.js",
                 "swagger_css_url": "/docs-assets/swagger-ui.css",
                 "swagger_favicon_url": "/docs-assets/favicon-32x32.png"}

    @app.get("/docs", include_in_schema=False)
    async def api_docs():
        return get_swagger_ui_html(openapi_url="/openapi.json", title=f"{app.title} - API", **local)
