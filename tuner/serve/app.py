"""The HTTP API of `tune serve` (FastAPI): jobs, their progress and artifacts, and the web page that uses them.

Routes under ``/api`` are the whole interface; the page in ``web/`` calls them with ``fetch`` like
any other client, and ``/openapi.json`` describes them. Bad input is a 422 whose ``detail`` is the
CLI's one line; nothing a client sends produces a traceback in a response.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import os
import re
import secrets
import shutil
from collections.abc import AsyncIterator, Awaitable, Callable, MutableMapping
from contextlib import asynccontextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

from fastapi import Depends, FastAPI, File, Form, HTTPException, Request, UploadFile
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, PlainTextResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.concurrency import run_in_threadpool

from plant.errors import InputError
from tuner.gainfile import VERSION
from tuner.serve.commands import COMMANDS, prepare
from tuner.serve.runner import Runner, job_dir
from tuner.serve.store import STATES, Job, JobStore
from tuner.serve.worker import dask_distributed

__all__ = ["MAX_UPLOAD", "Settings", "create_app", "is_loopback"]

MAX_UPLOAD = 32 * 2**20
"""Largest request body [bytes] by default: a run log of an hour at 100 Hz is some 30 MB."""
MAX_PAGE = 1000
"""Most jobs one page of ``GET /api/jobs`` holds."""
WEB = Path(__file__).parent / "web"
_JOB_ID = re.compile(r"\d{8}-\d{6}-[0-9a-f]{8}")
log = logging.getLogger("quadtune.serve")

Scalar = Any


@dataclass(frozen=True)
class Settings:
    """How the service runs: where its store is, the address it is bound to, who may write."""

    data: Path
    host: str = "127.0.0.1"
    token: str | None = None
    """Bearer token for every write (submit, cancel); required on a non-loopback bind, where writes without it get 401."""
    scheduler: str | None = None
    """A dask.distributed scheduler address; None starts a LocalCluster of this machine's cores."""
    workers: int | None = None
    """Workers of the LocalCluster (default: the machine's cores)."""
    max_upload: int = MAX_UPLOAD


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address (127.0.0.0/8, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def create_app(settings: Settings) -> FastAPI:
    """The service's app; its lifespan starts the dask client (and LocalCluster), re-queues what a restart interrupted."""
    state: dict[str, Any] = {}

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        settings.data.mkdir(parents=True, exist_ok=True)
        store = JobStore(settings.data / "jobs.sqlite")
        cluster, client = await run_in_threadpool(_connect, settings)
        runner = Runner(store, settings.data, client)
        for job in store.recover():  # what was queued or running when the server stopped
            runner.submit(job, job.argv)
        state.update(store=store, runner=runner, client=client)
        try:
            yield
        finally:
            runner.close()  # no result is filed from here on: a job the stop interrupts stays running in the store
            await run_in_threadpool(_disconnect, cluster, client)
            store.interrupt()  # a graceful stop: those go back to the queue, not counted as an attempt
            store.close()

    app = FastAPI(
        title="quadtune service",
        version=VERSION,
        description="Controller tuning as a service: the `tune` commands as jobs, their progress and their files.",
        lifespan=lifespan,
    )
    app.add_middleware(_BodyLimit, limit=settings.max_upload)  # type: ignore[arg-type]

    def store() -> JobStore:
        return state["store"]  # type: ignore[no-any-return]

    def write_access(request: Request) -> None:
        """Writes need the token when one is set, and always off loopback (no token set: no writes there)."""
        if settings.token is None and is_loopback(settings.host):
            return
        scheme, _, credentials = request.headers.get("authorization", "").strip().partition(" ")
        given = credentials.strip() if scheme.lower() == "bearer" else ""  # the scheme is case-insensitive (RFC 7235)
        if settings.token is None or not secrets.compare_digest(given.encode(), settings.token.encode()):
            raise HTTPException(401, "a write needs 'Authorization: Bearer <token>' (tune serve --token)",
                                headers={"WWW-Authenticate": "Bearer"})  # fmt: skip

    @app.exception_handler(InputError)
    async def _bad_input(request: Request, exc: InputError) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=422)

    @app.exception_handler(RequestValidationError)
    async def _bad_request(request: Request, exc: RequestValidationError) -> JSONResponse:
        first = exc.errors()[0] if exc.errors() else {}
        where = ".".join(str(p) for p in first.get("loc", ()))
        return JSONResponse({"detail": f"request: {where}: {first.get('msg', 'invalid')}"}, status_code=422)

    @app.get("/api/health")
    def health() -> dict[str, Any]:
        """The service's version, its job counts by state and its dask workers."""
        client = state["client"]
        return {
            "version": VERSION, "jobs": store().counts(), "workers": len(client.scheduler_info()["workers"]),
            "scheduler": client.scheduler.address, "token_required": settings.token is not None or not is_loopback(settings.host),
        }  # fmt: skip

    @app.get("/api/commands")
    def commands() -> dict[str, Any]:
        """For each command a job may run: its options (name -> value, flag, toggle or name) and its file fields."""
        return {
            name: {"options": dict(c.options), "files": {s.field: {"many": s.many, "required": s.required} for s in c.slots}}
            for name, c in COMMANDS.items()
        }

    @app.get("/api/jobs")
    def list_jobs(limit: int = 100, before: float | None = None, state: str | None = None) -> list[dict[str, Any]]:
        """The newest jobs first; page with ``before`` = the ``created`` of the last one shown."""
        if state is not None and state not in STATES:
            raise InputError("query", "state", state, "one of " + ", ".join(STATES))
        if not 0 <= limit <= MAX_PAGE:
            raise InputError("query", "limit", limit, f"a number of jobs from 0 to {MAX_PAGE}")
        return [j.public() for j in store().page(limit=limit, before=before, state=state)] if limit else []

    @app.post("/api/jobs/{command}", status_code=201, dependencies=[Depends(write_access)])
    def submit(
        command: str,
        response: Response,
        options: Annotated[str, Form(description="JSON object: option name (the CLI's, without --) -> value")] = "{}",
        fresh: Annotated[bool, Form(description="Run again even if a job with the same inputs is done")] = False,
        from_job: Annotated[str | None, Form(description="Take the gain files from this job (its recommended.txt)")] = None,
        rig: Annotated[UploadFile | None, File()] = None,
        spec: Annotated[UploadFile | None, File()] = None,
        gains: Annotated[list[UploadFile] | None, File()] = None,
        log: Annotated[UploadFile | None, File(description="run log (identify)")] = None,
        second_log: Annotated[UploadFile | None, File(alias="validate", description="second run log (--validate)")] = None,
    ) -> dict[str, Any]:
        """Queue a job running ``tune <command>``; a job with the same inputs queued, running or done answers instead (200)."""
        if command not in COMMANDS:
            raise HTTPException(404, f"no command {command!r}: one of {', '.join(COMMANDS)}")
        try:
            opts = json.loads(options)
        except json.JSONDecodeError as exc:
            raise InputError("request", "options", options[:80], f"a JSON object of options ({exc.msg})") from None
        if not isinstance(opts, dict):
            raise InputError("request", "options", options[:80], "a JSON object of options")
        files = {name: [(u.filename or name, u.file.read()) for u in uploads] for name, uploads in
                 (("rig", [rig] if rig else []), ("spec", [spec] if spec else []), ("gains", gains or []),
                  ("log", [log] if log else []), ("validate", [second_log] if second_log else [])) if uploads}  # fmt: skip
        if from_job is not None:
            files["gains"] = [*files.get("gains", []), *_gain_files_of(settings.data, store(), from_job)]
        staging = settings.data / "jobs" / f".staging-{secrets.token_hex(8)}"
        try:
            prepared = prepare(command, opts, files, staging, VERSION)
            found = None if fresh else store().find(prepared.key)
            if found is not None:
                response.status_code = 200
                return {"job": found.public(), "cached": True}
            job = store().create(command, prepared.options, prepared.argv, prepared.inputs, prepared.key)
            job_dir(settings.data, job.id).mkdir(parents=True)
            os.replace(staging, job_dir(settings.data, job.id) / "inputs")
        finally:
            shutil.rmtree(staging, ignore_errors=True)
        state["runner"].submit(job, job.argv)
        return {"job": job.public(), "cached": False}

    @app.get("/api/jobs/{job_id}")
    def get_job(job_id: str) -> dict[str, Any]:
        """A job: its state, progress, timings, exit code and error line."""
        return _job(store(), job_id).public()

    @app.post("/api/jobs/{job_id}/cancel", dependencies=[Depends(write_access)])
    def cancel(job_id: str) -> dict[str, Any]:
        """Cancel a queued job, or stop a running one (its command gets SIGTERM); a finished job is left as it is."""
        _job(store(), job_id)
        job: Job = state["runner"].cancel(job_id)
        return job.public()

    @app.get("/api/jobs/{job_id}/artifacts")
    def artifacts(job_id: str) -> list[dict[str, Any]]:
        """The files the job's command wrote (its --out layout), once the job is done."""
        _job(store(), job_id)
        out = job_dir(settings.data, job_id) / "out"
        if not out.is_dir():
            return []
        names = [p.relative_to(out) for p in sorted(out.rglob("*")) if p.is_file() and not _hidden(p.relative_to(out))]
        return [{"path": str(n), "size": (out / n).stat().st_size, "url": f"/api/jobs/{job_id}/artifacts/{n}"} for n in names]

    @app.get("/api/jobs/{job_id}/artifacts/{path:path}")
    def artifact(job_id: str, path: str) -> FileResponse:
        """One file the job wrote; a name outside the job's out/ is a 404."""
        _job(store(), job_id)
        out = (job_dir(settings.data, job_id) / "out").resolve()
        if "\x00" in path:  # no file name holds a NUL (the file system would refuse it with a ValueError: a 500)
            raise HTTPException(404, f"job {job_id} has no artifact {path!r}")
        target = (out / path).resolve()
        if not target.is_relative_to(out) or _hidden(target.relative_to(out)) or not target.is_file():
            raise HTTPException(404, f"job {job_id} has no artifact {path!r}")
        return FileResponse(target)

    @app.get("/api/jobs/{job_id}/log/{stream}", response_class=PlainTextResponse)
    def job_log(job_id: str, stream: str) -> str:
        """What the command printed: ``stdout`` (its tables) or ``stderr`` (warnings, its error line)."""
        _job(store(), job_id)
        if stream not in ("stdout", "stderr"):
            raise HTTPException(404, "a log is stdout or stderr")
        path = job_dir(settings.data, job_id) / "out" / f".{stream}.txt"
        return path.read_text() if path.is_file() else ""

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(WEB / "index.html")

    app.mount("/static", StaticFiles(directory=WEB), name="static")
    return app


def _job(store: JobStore, job_id: str) -> Job:
    job = store.get(job_id) if _JOB_ID.fullmatch(job_id) else None
    if job is None:
        raise HTTPException(404, f"no job {job_id!r}")
    return job


def _hidden(relative: Path) -> bool:
    return any(part.startswith(".") for part in relative.parts)


def _gain_files_of(data: Path, store: JobStore, job_id: str) -> list[tuple[str, bytes]]:
    """The gain files job ``job_id`` wrote: those its recommended.txt names, else all of them."""
    job = store.get(job_id) if _JOB_ID.fullmatch(job_id) else None
    if job is None or job.state != "done":
        raise InputError("request", "from_job", job_id, "a done job that wrote gain files")
    out = job_dir(data, job_id) / "out"
    listed = out / "recommended.txt"
    if listed.is_file():
        names = [ln.strip() for ln in listed.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    else:
        names = sorted(p.name for p in out.glob("*.json") if p.name != "summary.json")
    if not names:
        raise InputError("request", "from_job", job_id, "a done job that wrote gain files")
    return [(n, (out / n).read_bytes()) for n in names if (out / n).resolve().is_relative_to(out.resolve())]


def _connect(settings: Settings) -> tuple[Any, Any]:
    dd = dask_distributed()
    if settings.scheduler is not None:
        return None, dd.Client(settings.scheduler)
    cluster = dd.LocalCluster(
        n_workers=settings.workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
        dashboard_address=None, silence_logs=logging.WARNING,
    )  # fmt: skip
    return cluster, dd.Client(cluster)


def _disconnect(cluster: Any, client: Any) -> None:
    client.close()
    if cluster is not None:
        cluster.close()


class _TooLarge(BaseException):
    """A body over the limit: a BaseException, which FastAPI's body parsing (any Exception: a 400) lets through."""


class _BodyLimit:
    """A request body over ``limit`` bytes is a 413, whether its Content-Length says so or its stream shows it."""

    def __init__(self, app: Callable[..., Awaitable[None]], limit: int) -> None:
        self.app, self.limit = app, limit

    async def __call__(self, scope: MutableMapping[str, Any], receive: Callable[[], Awaitable[Any]],
                       send: Callable[[Any], Awaitable[None]]) -> None:  # fmt: skip
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        length = dict(scope["headers"]).get(b"content-length")
        if length is not None and length.isdigit() and int(length) > self.limit:
            await self._refuse(send)
            return
        seen = 0
        started = False

        async def counted() -> Any:
            nonlocal seen
            message = await receive()
            seen += len(message.get("body", b""))
            if seen > self.limit:
                raise _TooLarge
            return message

        async def watched(message: Any) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, counted, watched)
        except _TooLarge:
            if not started:
                await self._refuse(send)

    async def _refuse(self, send: Callable[[Any], Awaitable[None]]) -> None:
        body = json.dumps({"detail": f"request body over the service's limit of {self.limit} bytes"}).encode()
        await send({"type": "http.response.start", "status": 413, "headers": [(b"content-type", b"application/json")]})
        await send({"type": "http.response.body", "body": body})
