"""The ASGI app: the drawing page at ``/`` and the JSON API it uses (FastAPI, served by uvicorn).

=========================  ==================================================================
``GET  /``                 the page (HTML, JS and CSS from ``static/``, nothing from the network)
``GET  /api/info``         categories the classifier knows, limits, robot mode
``POST /api/classify``     ``{"drawing": ...}`` -> ``{"guesses": [{"category", "probability"}, ...]}``
``POST /api/redraw``       ``{"drawing": ...}`` -> waypoints, similarities, guesses, canvas PNGs
``POST /api/execute``      ``{"drawing": ...}`` -> 202 ``{"job": id}``: TEO executes the agent's redraw
``GET  /api/jobs/{id}``    status, stage, progress, error, metrics and links to the job's files
``GET  /api/jobs/{id}/files/{name}``  one of the files that job wrote (only those)
=========================  ==================================================================

Every error is JSON ``{"error": "<what is wrong>"}`` with a 4xx status (5xx for the server's own
faults); no request can stop the server.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterator
from contextlib import asynccontextmanager, contextmanager
from pathlib import Path
from typing import Any

import torch
import uvicorn
from fastapi import FastAPI, Request
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from hydra import compose
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig
from starlette.exceptions import HTTPException

from torchrl_sketch.config import compose_config, group_options, validate
from torchrl_sketch.runs import repo_path
from torchrl_sketch.serve.jobs import QueueFull, RobotJobs
from torchrl_sketch.serve.schema import DrawingLimits, DrawingRequest, ExecuteRequest, ValidationError, describe_errors
from torchrl_sketch.serve.sketcher import BatchWorker, Busy, Redraw, Sketcher, png_base64
from torchrl_sketch.training.lookahead import planned_moves

log = logging.getLogger(__name__)

STATIC_DIR = Path(__file__).parent / "static"


class ApiError(Exception):
    """A request the API answers with ``status`` and ``{"error": message}``."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status, self.message = status, message


def execute_config(jobs: DictConfig, robot: str | None = None, arm: str | None = None) -> DictConfig:
    """The ``conf/execute.yaml`` robot jobs run with: ``robot=<jobs.robot> arm=<jobs.arm>`` plus ``jobs.overrides``.

    Composed with the running Hydra app's search path under ``python -m torchrl_sketch.serve``, else
    from ``conf/`` (tests, notebooks).
    """
    overrides = [f"robot={robot or jobs.robot}", f"arm={arm or jobs.arm}", *jobs.overrides]
    if GlobalHydra.instance().is_initialized():
        return validate(compose(config_name="execute", overrides=overrides))
    return compose_config("execute", overrides)


def create_app(cfg: DictConfig, run_dir: Path) -> FastAPI:
    """The app for ``conf/serve.yaml``'s ``cfg``; robot jobs write into ``run_dir/jobs``.

    Loads the agent and the classifier and composes the robot jobs' config here, so a missing
    checkpoint or a bad override fails before the server listens.
    """
    torch.set_num_threads(cfg.threads)
    limits = DrawingLimits(**cfg.limits)
    sketcher = Sketcher(
        repo_path(cfg.checkpoint), repo_path(cfg.classifier.checkpoint), cfg.max_moves, cfg.guesses, cfg.device, cfg.bf16,
        lookahead_candidates=cfg.lookahead_candidates, lookahead_moves=cfg.lookahead_moves,
    )
    def timing(batching: DictConfig) -> tuple:
        return batching.max_batch, batching.quiet_ms / 1e3, batching.max_wait_ms / 1e3, batching.max_pending

    redraws = BatchWorker(sketcher.redraw, *timing(cfg.batching.redraw), "redraw")
    classifications = BatchWorker(sketcher.classify, *timing(cfg.batching.classify), "classify")
    jobs = RobotJobs(execute_config(cfg.jobs), Path(run_dir) / "jobs", cfg.jobs.max_jobs, cfg.jobs.timeout_s, cfg.jobs.keep)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        redraws.start()
        classifications.start()
        jobs.start()
        warm_up = DrawingRequest.model_validate({"drawing": [[[0, 10, 20], [0, 15, 0]]]}, context={"limits": limits}).to_drawing()
        redraws.run_now([warm_up])  # first-call costs (allocations, kernels) before the first person
        log.info("ready: %d categories, %d moves per redraw, robot jobs with robot=%s arm=%s", len(sketcher.categories), sketcher.max_moves,
                 cfg.jobs.robot, cfg.jobs.arm)
        yield
        jobs.stop()
        await redraws.stop()
        await classifications.stop()

    app = FastAPI(title="Sketch with TEO", lifespan=lifespan, docs_url=None, redoc_url=None)
    app.state.sketcher, app.state.redraws, app.state.jobs = sketcher, redraws, jobs

    @app.exception_handler(ApiError)
    async def api_error(request: Request, error: ApiError) -> JSONResponse:
        return JSONResponse({"error": error.message}, status_code=error.status)

    @app.exception_handler(HTTPException)
    async def http_error(request: Request, error: HTTPException) -> JSONResponse:
        return JSONResponse({"error": str(error.detail)}, status_code=error.status_code, headers=error.headers)

    @app.exception_handler(Exception)
    async def server_error(request: Request, error: Exception) -> JSONResponse:
        log.exception("%s %s", request.method, request.url.path)
        return JSONResponse({"error": f"internal error: {type(error).__name__}: {error}"}, status_code=500)

    async def read_drawing(request: Request, model: type[DrawingRequest] = DrawingRequest) -> DrawingRequest:
        """The request's drawing, validated; the body is read only up to ``limits.max_body_bytes``."""
        declared = request.headers.get("content-length", "")
        too_large = ApiError(413, f"the request body is larger than {limits.max_body_bytes} bytes (limits.max_body_bytes)")
        if declared.isdigit() and int(declared) > limits.max_body_bytes:
            raise too_large
        body = bytearray()
        async for chunk in request.stream():
            body += chunk
            if len(body) > limits.max_body_bytes:
                raise too_large
        try:
            return model.model_validate_json(bytes(body), context={"limits": limits})
        except ValidationError as error:
            malformed, message = describe_errors(error)
            raise ApiError(400 if malformed else 422, message) from None

    async def run(worker: BatchWorker, item):
        try:
            return await worker.submit(item)
        except Busy as error:
            raise ApiError(503, str(error)) from None

    @app.get("/", include_in_schema=False)
    async def page() -> FileResponse:
        return FileResponse(STATIC_DIR / "index.html")

    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")

    @app.get("/api/info")
    async def info() -> dict[str, Any]:
        return {
            "categories": sketcher.categories,
            "canvas_size": sketcher.canvas_size,
            "max_moves": sketcher.max_moves,
            "lookahead": {
                "candidates": sketcher.lookahead_candidates,
                "moves": planned_moves(sketcher.lookahead_candidates, sketcher.lookahead_moves),
            },
            "limits": {name: getattr(limits, name) for name in ("max_body_bytes", "max_strokes", "max_points", "max_abs_coordinate")},
            "robot": cfg.jobs.robot,
            "arm": cfg.jobs.arm,
            "robots": robots,
            "arms": arms,
        }

    @app.post("/api/classify")
    async def classify(request: Request) -> dict[str, Any]:
        drawing = (await read_drawing(request)).to_drawing()
        return {"guesses": await run(classifications, drawing)}

    @app.post("/api/redraw")
    async def redraw(request: Request) -> dict[str, Any]:
        redrawn: Redraw = await run(redraws, (await read_drawing(request)).to_drawing())
        return {
            "waypoints": redrawn.waypoints.tolist(),
            "canvas_size": sketcher.canvas_size,
            "similarity": redrawn.similarity,
            "mse_similarity": redrawn.mse_similarity,
            "blank_mse_similarity": redrawn.blank_mse_similarity,
            "guesses": redrawn.guesses,
            "agent_guesses": redrawn.agent_guesses,
            "canvas_png": png_base64(redrawn.canvas),
            "reference_png": png_base64(redrawn.reference),
        }

    robots, arms = group_options("robot"), group_options("arm")
    job_configs: dict[tuple[str, str], DictConfig] = {(cfg.jobs.robot, cfg.jobs.arm): jobs.execute_config}

    def job_config(request: ExecuteRequest) -> DictConfig:
        """The execute config of a request's ``robot`` (backend) and ``arm``, each defaulting to the server's."""
        robot, arm = request.robot or cfg.jobs.robot, request.arm or cfg.jobs.arm
        for key, value, allowed in (("robot", robot, robots), ("arm", arm, arms)):
            if value not in allowed:
                raise ApiError(422, f"{key}={value!r}: expected one of {', '.join(allowed)}")
        if (robot, arm) not in job_configs:
            job_configs[robot, arm] = execute_config(cfg.jobs, robot, arm)
        return job_configs[robot, arm]

    @app.post("/api/execute", status_code=202)
    async def execute(request: Request) -> dict[str, Any]:
        body = await read_drawing(request, ExecuteRequest)
        config = job_config(body)
        redrawn: Redraw = await run(redraws, body.to_drawing())
        try:
            job = jobs.submit(redrawn.waypoints, sketcher.canvas_size, [[list(xs), list(ys)] for xs, ys in body.drawing],
                              config)
        except QueueFull as error:
            raise ApiError(429, str(error)) from None
        return {"job": job.id, "status_url": f"/api/jobs/{job.id}"}

    @app.get("/api/jobs/{job_id}")
    async def job_status(job_id: str) -> dict[str, Any]:
        job = jobs.get(job_id)
        if job is None:
            raise ApiError(404, f"no robot job {job_id!r} (jobs are named by POST /api/execute)")
        return job.describe(f"/api/jobs/{job.id}/files/{{name}}")

    @app.get("/api/jobs/{job_id}/files/{name}")
    async def job_file(job_id: str, name: str) -> FileResponse:
        job = jobs.get(job_id)
        if job is None:
            raise ApiError(404, f"no robot job {job_id!r}")
        if name not in job.files:
            listed = ", ".join(sorted(job.files)) or "none yet"
            raise ApiError(404, f"robot job {job_id} has no file {name!r}; its files: {listed}")
        return FileResponse(job.files[name])

    return app


@contextmanager
def serve_in_background(app: FastAPI, host: str = "127.0.0.1", port: int = 0) -> Iterator[str]:
    """Serve ``app`` with uvicorn on a background thread (tests, notebooks); yields its base URL.

    ``port=0`` takes a free port. The app's start-up (models, warm-up) is done when this yields.
    """
    server = uvicorn.Server(uvicorn.Config(app, host=host, port=port, log_level="warning", log_config=None))
    thread = threading.Thread(target=server.run, name="uvicorn", daemon=True)
    thread.start()
    while not server.started:
        if not thread.is_alive():
            raise RuntimeError("the server stopped during start-up (see the log above)")
        time.sleep(0.05)
    bound_port = server.servers[0].sockets[0].getsockname()[1]
    try:
        yield f"http://{host}:{bound_port}"
    finally:
        server.should_exit = True
        thread.join(timeout=30)
