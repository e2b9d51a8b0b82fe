"""The HTTP API of `tune serve` (FastAPI): jobs, their progress, results and artifacts, and the web page that uses them.

Routes under ``/api`` are the whole interface; the page in ``web/`` calls them with ``fetch`` like
any other client, and ``/openapi.json`` describes them (no Swagger page: it would load its script
from a CDN). Bad input is a 4xx whose ``detail`` is one line (the CLI's, for a command's options
and files); nothing a client sends produces a traceback in a response. Who may call what is
:mod:`tuner.serve.guard`'s.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import secrets
import shutil
import sys
import threading
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fastapi import Depends, FastAPI, HTTPException, Request, Response
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, PlainTextResponse
from fastapi.staticfiles import StaticFiles
from python_multipart.multipart import parse_options_header
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile

from plant.errors import InputError
from tuner.gainfile import VERSION
from tuner.serve.commands import COMMANDS, FIELDS, MAX_NAME, Upload, check_name, prepare, safe_name
from tuner.serve.guard import SECURITY_HEADERS, Guard, allowed_hosts, check_token, check_write_origin, is_loopback
from tuner.serve.lock import DataLock, lock_data
from tuner.serve.metrics import metrics_text
from tuner.serve.results import RESULTS
from tuner.serve.runner import Runner, job_dir
from tuner.serve.store import ACTIVE, STATES, Job, JobStore, QueueFull
from tuner.serve.worker import STDERR, STDOUT, Limits, dask_distributed

__all__ = ["MAX_UPLOAD", "Settings", "create_app", "is_loopback"]

MAX_UPLOAD = 32 * 2**20
"""Largest request body [bytes] by default: a run log of an hour at 100 Hz is some 30 MB."""
MAX_SMALL = 4 * 2**20
"""Largest rig, spec or gain file [bytes]: these are read in the request (a run log is read by the command)."""
MAX_PAGE = 1000
"""Most jobs one page of ``GET /api/jobs`` holds."""
CHUNK = 2**20
"""Bytes copied at a time from an upload to the job's directory."""
RETENTION_EVERY = 600.0
"""Seconds between two passes of the retention (``--keep-days``)."""
WEB = Path(__file__).parent / "web"
TEXT_FIELDS = ("options", "fresh", "from_job")
"""The form's text fields; its file fields are :data:`tuner.serve.commands.FIELDS`."""
ARTIFACT_TYPES = {".png": "image/png", ".json": "application/json", ".csv": "text/plain; charset=utf-8",
                  ".txt": "text/plain; charset=utf-8", ".md": "text/plain; charset=utf-8",
                  ".toml": "text/plain; charset=utf-8"}  # fmt: skip
"""The types an artifact is served as, by suffix (anything else: application/octet-stream); always as an attachment."""
ARTIFACT_CSP = "sandbox; default-src 'none'; img-src 'self'; style-src 'unsafe-inline'"
log = logging.getLogger("quadtune.serve")


@dataclass(frozen=True)
class Settings:
    """How the service runs: where its store is, the address it is bound to, who may call it, what a job may use."""

    data: Path
    host: str = "127.0.0.1"
    token: str | None = None
    """Bearer token of every route under /api (reads too) when set; required for writes on a non-loopback bind."""
    scheduler: str | None = None
    """A dask.distributed scheduler address; None starts a LocalCluster of this machine's cores."""
    workers: int | None = None
    """Workers of the LocalCluster (default: the machine's cores)."""
    max_upload: int = MAX_UPLOAD
    allow_hosts: tuple[str, ...] = ()
    """DNS names the server answers to besides localhost (and, on a wildcard bind, this machine's name)."""
    max_queue: int = 100
    """Most jobs waiting at once; one more is a 429."""
    max_uploads: int = 8
    """Most uploads (bodies over :data:`tuner.serve.guard.SMALL_BODY`) received at once; one more is a 429."""
    body_timeout: float = 30.0
    """[s] A request body must be in by then, plus 1 s per :data:`tuner.serve.guard.BODY_RATE` bytes received; else a 408."""
    limits: Limits = field(default_factory=Limits)
    keep_days: float | None = None
    """Finished jobs older than this are deleted (None: kept for ever)."""
    lock: DataLock | None = None
    """The data directory's lock, when the caller took it already (`tune serve` does, before its banner)."""


def create_app(settings: Settings) -> FastAPI:
    """The service's app; its lifespan locks the data directory, starts the dask client (and LocalCluster) and re-queues
    what a restart interrupted."""
    state: dict[str, Any] = {}

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        lock = settings.lock or lock_data(settings.data)
        store = JobStore(settings.data / "jobs.sqlite")
        cluster, client = await run_in_threadpool(_connect, settings)
        app.state.scheduler = client.scheduler.address  # for the operator (stderr), never in a response
        if cluster is not None:
            shown = f"tune serve: dask LocalCluster at {app.state.scheduler} (loopback, its HTTP pages off)"
            print(shown, file=sys.stderr, flush=True)
        runner = Runner(store, settings.data, client, settings.limits)
        for job in store.recover():  # what was queued or running when the server stopped
            runner.submit(job, job.argv)
        stop = threading.Event()
        retention = threading.Thread(target=_retain, args=(settings, store, stop), name="quadtune-retention", daemon=True)
        retention.start()
        state.update(store=store, runner=runner, client=client)
        try:
            yield
        finally:
            stop.set()
            runner.close()  # no result is filed from here on: a job the stop interrupts stays running in the store
            await run_in_threadpool(_disconnect, cluster, client)
            store.interrupt()  # a graceful stop: those go back to the queue, not counted as an attempt
            store.close()
            retention.join(timeout=5.0)
            if settings.lock is None:
                lock.release()

    app = FastAPI(
        title="quadtune service", version=VERSION, lifespan=lifespan, docs_url=None, redoc_url=None,
        description="Controller tuning as a service: the `tune` commands as jobs, their progress, results and files.",
    )  # fmt: skip
    app.add_middleware(Guard, bound=settings.host, names=allowed_hosts(settings.host, settings.allow_hosts),  # type: ignore[arg-type]
                       limit=settings.max_upload, uploads=settings.max_uploads, body_timeout=settings.body_timeout,
                       token=settings.token)  # fmt: skip
    writes_need_token = settings.token is not None or not is_loopback(settings.host)

    def store() -> JobStore:
        return state["store"]  # type: ignore[no-any-return]

    def read_access(request: Request) -> None:
        """Every read needs the token when one is set."""
        if settings.token is not None:
            check_token(request, settings.token)

    def write_access(request: Request) -> None:
        """A write comes from this service's page or a client that is no browser, and carries the token when needed."""
        check_write_origin(request, settings.token)
        if writes_need_token:
            check_token(request, settings.token)

    @app.exception_handler(InputError)
    async def _bad_input(request: Request, exc: InputError) -> JSONResponse:
        return JSONResponse({"detail": _encodable(str(exc))}, status_code=422)

    @app.exception_handler(RequestValidationError)
    async def _bad_request(request: Request, exc: RequestValidationError) -> JSONResponse:
        first = exc.errors()[0] if exc.errors() else {}
        where = ".".join(str(p) for p in first.get("loc", ()))
        return JSONResponse({"detail": _encodable(f"request: {where}: {first.get('msg', 'invalid')}")}, status_code=422)

    @app.exception_handler(Exception)
    async def _internal(request: Request, exc: Exception) -> JSONResponse:
        """A bug's 500: one line, the traceback on the server's stderr, and the headers of every response (Starlette
        sends it from outside the Guard); uvicorn closes the connection after it, which ``Connection: close`` says."""
        headers = {k.decode(): v.decode() for k, v in SECURITY_HEADERS} | {"Connection": "close"}
        if request.url.path.startswith("/api/") or request.url.path == "/metrics":  # as the Guard marks a 200 there
            headers |= {"Cache-Control": "no-store", "Vary": "Authorization"}
        return JSONResponse({"detail": "internal error of the service (its traceback is on the server's stderr)"},
                            status_code=500, headers=headers)  # fmt: skip

    reads = [Depends(read_access)]

    @app.get("/api/health", dependencies=reads)
    def health() -> dict[str, Any]:
        """The service's version, its job counts by state and its number of dask workers (not the scheduler's address:
        the scheduler takes any client, so its address is the operator's, printed on stderr)."""
        client = state["client"]
        return {
            "version": VERSION, "jobs": store().counts(), "workers": len(client.scheduler_info()["workers"]),
            "token_required": writes_need_token,
            "max_queue": settings.max_queue, "keep_days": settings.keep_days,
        }  # fmt: skip

    @app.get("/api/commands", dependencies=reads)
    def commands() -> dict[str, Any]:
        """For each command a job may run: its options (name -> value, flag, toggle or name) and its file fields."""
        return {
            name: {"options": dict(c.options), "files": {s.field: {"many": s.many, "required": s.required} for s in c.slots}}
            for name, c in COMMANDS.items()
        }

    @app.get("/api/jobs", dependencies=reads)
    def list_jobs(limit: int = 100, before: float | None = None, state: str | None = None) -> list[dict[str, Any]]:
        """The newest jobs first; page with ``before`` = the ``created`` of the last one shown."""
        if state is not None and state not in STATES:
            raise InputError("query", "state", state, "one of " + ", ".join(STATES))
        if not 0 <= limit <= MAX_PAGE:
            raise InputError("query", "limit", limit, f"a number of jobs from 0 to {MAX_PAGE}")
        return [j.public() for j in store().page(limit=limit, before=before, state=state)] if limit else []

    @app.post("/api/jobs/{command}", status_code=201, dependencies=[Depends(write_access)],
              openapi_extra={"requestBody": {"content": {"multipart/form-data": {"schema": {"type": "object", "properties": {
                  "options": {"type": "string", "description": "JSON object: option name (the CLI's, without --) -> value"},
                  "fresh": {"type": "boolean"}, "from_job": {"type": "string"},
                  **{f: {"type": "string", "format": "binary"} for f in FIELDS}}}}}}})  # fmt: skip
    async def submit(command: str, request: Request, response: Response) -> dict[str, Any]:
        """Queue a job running ``tune <command>``; a job with the same inputs queued, running or done answers instead (200).

        The body is a multipart form (anything else: 415) of the text fields ``options`` (JSON), ``fresh``,
        ``from_job`` and the file fields ``rig``, ``spec``, ``gains`` (one or more), ``log``, ``validate``; any other
        field, or a field twice that is not ``gains``, is a 422.
        """
        if command not in COMMANDS:
            raise HTTPException(404, f"no command {command!r}: one of {', '.join(COMMANDS)}")
        kind = request.headers.get("content-type", "").split(";", 1)[0].strip().lower()
        if kind != "multipart/form-data":
            raise HTTPException(415, f"a job is a multipart/form-data body (curl -F), not {kind or 'no content type'}")
        staging = settings.data / "jobs" / f".staging-{secrets.token_hex(8)}"
        close = _CloseDelimiter(request.headers["content-type"])
        try:
            async with Request(request.scope, close.watch(request.receive)).form(max_files=64, max_fields=16) as form:
                if not close.seen:  # python-multipart drops a part cut off before its boundary: the rest is another job
                    raise InputError("request", "body", f"{close.received} bytes", "a multipart body ending with its "
                                     "closing boundary (--BOUNDARY--): was the upload cut off?")  # fmt: skip
                texts, sent = _fields(form)
                uploads = await run_in_threadpool(_stream, sent, staging)
            if "options" not in texts:  # a form without it is not the default job: it is a form that lost its field
                raise InputError("request", "options", None, "a JSON object of options (send {} for the defaults)")
            opts = _options(texts["options"])
            fresh = _flag("fresh", texts.get("fresh", "false"))
            parent = texts.get("from_job")
            if parent is not None:
                uploads += await run_in_threadpool(_gain_files_of, settings.data, store(), parent, staging, len(uploads))
            prepared = await run_in_threadpool(prepare, command, opts, uploads, staging, VERSION, settings.limits.output)
            try:
                job, created = store().create(command, prepared.options, prepared.argv, prepared.inputs, prepared.key,
                                              fresh=fresh, parent=parent, max_queue=settings.max_queue)  # fmt: skip
            except QueueFull as full:
                raise HTTPException(429, f"the queue holds {full.args[0]} jobs, the service's limit (tune serve --max-queue): "
                                    "try again when some have run", headers={"Retry-After": "30"}) from None  # fmt: skip
            if not created:
                response.status_code = 200
                return {"job": job.public(), "cached": True}
            job_dir(settings.data, job.id).mkdir(parents=True)
            os.replace(staging, job_dir(settings.data, job.id) / "inputs")
        finally:
            shutil.rmtree(staging, ignore_errors=True)
        state["runner"].submit(job, job.argv)
        return {"job": job.public(), "cached": False}

    @app.get("/api/jobs/{job_id}", dependencies=reads)
    def get_job(job_id: str) -> dict[str, Any]:
        """A job: its state, progress, timings, exit code and error line; its results as data once it is done (for a
        design, each gain file's verdict, binding requirement, worst metrics, margins, gains and step response, and the
        recommendation; for a sweep, each design's yield and worst case); the jobs made from it (its sweeps)."""
        job = _job(store(), job_id)
        where = job_dir(settings.data, job_id)
        results: dict[str, Any] = {}
        if job.state in ("done", "failed") and (where / RESULTS).is_file():
            results = json.loads((where / RESULTS).read_text())
        children = [{"id": c.id, "command": c.command, "state": c.state} for c in store().children(job_id)]
        return job.public() | {"results": results, "children": children}

    @app.post("/api/jobs/{job_id}/cancel", dependencies=[Depends(write_access)])
    def cancel(job_id: str) -> dict[str, Any]:
        """Cancel a queued job, or stop a running one (its command gets SIGTERM); a finished job is a 409."""
        if (found := _job(store(), job_id)).state not in ACTIVE:
            raise HTTPException(409, f"job {job_id} is {found.state}: only a queued or running job can be cancelled")
        job: Job = state["runner"].cancel(job_id)
        return job.public()

    @app.delete("/api/jobs/{job_id}", dependencies=[Depends(write_access)])
    def delete(job_id: str) -> dict[str, Any]:
        """Delete a finished job and its files (a queued or running one is a 409: cancel it first)."""
        job = _job(store(), job_id)
        if job.state in ACTIVE or not store().delete(job_id):
            raise HTTPException(409, f"job {job_id} is {job.state}: cancel it first")
        shutil.rmtree(job_dir(settings.data, job_id), ignore_errors=True)
        return {"deleted": job_id}

    @app.get("/api/jobs/{job_id}/artifacts", dependencies=reads)
    def artifacts(job_id: str) -> list[dict[str, Any]]:
        """The files the job's command wrote (its --out layout), once the job is done."""
        _job(store(), job_id)
        out = job_dir(settings.data, job_id) / "out"
        if not out.is_dir():
            return []
        names = [p.relative_to(out) for p in sorted(out.rglob("*")) if p.is_file() and not _hidden(p.relative_to(out))]
        return [{"path": str(n), "size": (out / n).stat().st_size, "url": f"/api/jobs/{job_id}/artifacts/{n}"} for n in names]

    @app.get("/api/jobs/{job_id}/artifacts/{path:path}", dependencies=reads)
    def artifact(job_id: str, path: str) -> FileResponse:
        """One file the job wrote, as an attachment of an allowed type in a sandbox; a name outside the job's out/ is 404."""
        _job(store(), job_id)
        out = (job_dir(settings.data, job_id) / "out").resolve()
        missing = HTTPException(404, f"job {job_id} has no artifact {path[:300]!r}")
        if "\x00" in path or any(len(part.encode()) > MAX_NAME for part in path.split("/")):
            raise missing  # no file name holds a NUL or more than 255 bytes (the file system would raise: a 500)
        try:
            target = (out / path).resolve()
            if not target.is_relative_to(out) or _hidden(target.relative_to(out)) or not target.is_file():
                raise missing
        except OSError:
            raise missing from None
        return FileResponse(target, media_type=ARTIFACT_TYPES.get(target.suffix.lower(), "application/octet-stream"),
                            filename=target.name, content_disposition_type="attachment",
                            headers={"Content-Security-Policy": ARTIFACT_CSP})  # fmt: skip

    @app.get("/api/jobs/{job_id}/log/{stream}", dependencies=reads, response_model=None)
    def job_log(job_id: str, stream: str) -> FileResponse | PlainTextResponse:
        """What the command printed: ``stdout`` (its tables) or ``stderr`` (warnings, its error line), as plain text."""
        _job(store(), job_id)
        if stream not in ("stdout", "stderr"):
            raise HTTPException(404, "a log is stdout or stderr")
        where = job_dir(settings.data, job_id)
        path = where / (STDOUT if stream == "stdout" else STDERR)
        if not path.is_file():
            path = where / "out" / f".{stream}.txt"  # where a store of an earlier version kept it
        if not path.is_file():
            return PlainTextResponse("")
        return FileResponse(path, media_type="text/plain; charset=utf-8", headers={"Content-Security-Policy": ARTIFACT_CSP})

    @app.get("/metrics", dependencies=reads, response_class=PlainTextResponse)
    def metrics() -> str:
        """Prometheus text: jobs by state (the queue depth), run time by command and state, failures by command."""
        return metrics_text(store())

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(WEB / "index.html")

    app.mount("/static", StaticFiles(directory=WEB), name="static")
    return app


class _CloseDelimiter:
    """Whether a multipart body's closing delimiter (``CRLF--boundary--``, RFC 2046 section 5.1.1) went by in its stream.

    python-multipart stops at the end of the stream whatever state it is in, and Starlette keeps the parts it finished:
    a body cut off in a part would be the form without that part.
    """

    def __init__(self, content_type: str) -> None:
        _, params = parse_options_header(content_type)
        self.mark = b"\r\n--" + params.get(b"boundary", b"") + b"--"
        self.tail, self.seen, self.received = b"\r\n", False, 0  # the delimiter may open the body (an empty form)

    def watch(self, receive: Callable[[], Awaitable[Any]]) -> Callable[[], Awaitable[Any]]:
        async def watched() -> Any:
            message = await receive()
            chunk = message.get("body", b"")
            self.received += len(chunk)
            if not self.seen and chunk:
                window = self.tail + chunk
                self.seen = self.mark in window
                self.tail = window[-(len(self.mark) - 1) :]
            return message

        return watched


def _fields(form: Any) -> tuple[dict[str, str], list[tuple[str, UploadFile]]]:
    """The form's text fields and file uploads; any other field, a text as a file or a field twice is a 422."""
    texts: dict[str, str] = {}
    files: list[tuple[str, UploadFile]] = []
    for name, value in form.multi_items():
        if name in TEXT_FIELDS:
            if not isinstance(value, str):
                raise InputError("request", name, getattr(value, "filename", "(a file)"), "a text field, not a file")
            if name in texts:
                raise InputError("request", name, value[:80], "the field once")
            texts[name] = value
        elif name in FIELDS:
            if isinstance(value, str):
                raise InputError("upload", name, value[:80], "a file (curl -F 'NAME=@path'), not a text field")
            if name != "gains" and any(n == name for n, _ in files):
                raise InputError("upload", name, value.filename or "(unnamed)", "one file")
            files.append((name, value))
        else:
            raise InputError("request", str(name)[:80], "", "one of the fields " + ", ".join((*TEXT_FIELDS, *FIELDS)))
    return texts, files


class _Twice(ValueError):
    """A JSON object with a key twice (RFC 8259 leaves which one counts to the parser: the job would not say)."""


def _once(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    seen: dict[str, Any] = {}
    for key, value in pairs:
        if key in seen:
            raise _Twice(key)
        seen[key] = value
    return seen


def _encodable(text: str) -> str:
    """``text`` with any lone surrogate (``"\\ud800"`` in a JSON key) escaped: a response body is UTF-8."""
    return text.encode("utf-8", "backslashreplace").decode("utf-8")


class _Huge(str):
    """An integer of the options longer than Python converts (``sys.get_int_max_str_digits``): kept as its digits."""

    __slots__ = ()

    def __repr__(self) -> str:
        return f"{self[:6]}...{self[-4:]} ({len(self.lstrip('-'))} digits)"


def _integer(digits: str) -> int | _Huge:
    return _Huge(digits) if len(digits.lstrip("-")) > sys.get_int_max_str_digits() > 0 else int(digits)


def _options(text: str) -> dict[str, Any]:
    try:
        opts = json.loads(text, object_pairs_hook=_once, parse_int=_integer)
    except _Twice as twice:
        what = f"a JSON object of options, each once ({twice.args[0]!r} twice)"
        raise InputError("request", "options", text[:80], what) from None
    except json.JSONDecodeError as exc:
        raise InputError("request", "options", text[:80], f"a JSON object of options ({exc.msg})") from None
    except RecursionError:  # [[[[... deeper than the parser goes
        raise InputError("request", "options", text[:80], "a JSON object of options (flat: name -> value)") from None
    if not isinstance(opts, dict):
        raise InputError("request", "options", text[:80], "a JSON object of options")
    for name, value in opts.items():
        _check_utf8(name, value)
        if isinstance(value, _Huge):
            raise InputError("option", f"--{name}", value, f"an integer of at most {sys.get_int_max_str_digits()} digits "
                             "(the option's own range is far smaller)")  # fmt: skip
    return opts


def _check_utf8(name: str, value: Any) -> None:
    """A 422 naming option ``name`` if any text in ``value`` (or a key or text anywhere inside it) is no UTF-8 (a lone
    surrogate, ``"\\ud800"`` in JSON): the job would be stored and then break every listing of the jobs. (A name that is
    no UTF-8 is no option's: the commands' check of the names refuses it.)"""
    todo = [value]
    while todo:
        item = todo.pop()
        if isinstance(item, dict):
            todo += [*item.keys(), *item.values()]
        elif isinstance(item, list):
            todo += item
        elif isinstance(item, str):
            try:
                item.encode("utf-8")
            except UnicodeEncodeError:
                expected = "text of valid UTF-8 (no lone surrogate such as \\ud800)"
                raise InputError("option", f"--{name}", value, expected) from None


def _flag(name: str, text: str) -> bool:
    if text.lower() not in ("true", "false", "1", "0"):
        raise InputError("request", name, text[:80], "true or false")
    return text.lower() in ("true", "1")


def _stream(sent: list[tuple[str, UploadFile]], staging: Path) -> list[Upload]:
    """Copy each upload to ``staging`` under a plain name, a chunk at a time, hashing it on the way."""
    staging.mkdir(parents=True, exist_ok=True)
    uploads: list[Upload] = []
    for field_name, upload in sent:
        original = upload.filename or field_name
        check_name(f"upload {field_name}", original)
        name = safe_name(original, f"{field_name}.upload")
        while (staging / name).exists():
            name = f"{len(uploads)}-{name}"
        digest, size = hashlib.sha256(), 0
        with open(staging / name, "wb") as sink:
            upload.file.seek(0)
            while chunk := upload.file.read(CHUNK):
                digest.update(chunk)
                sink.write(chunk)
                size += len(chunk)
                if field_name not in ("log", "validate") and size > MAX_SMALL:
                    raise HTTPException(413, f"upload {field_name}: {original[:80]} is over {MAX_SMALL} bytes "
                                        "(a rig, spec or gain file is a few kB)")  # fmt: skip
        uploads.append(Upload(field_name, original, staging / name, digest.hexdigest()))
    return uploads


def _job(store: JobStore, job_id: str) -> Job:
    job = store.get(job_id) if _is_job_id(job_id) else None
    if job is None:
        raise HTTPException(404, f"no job {job_id[:80]!r}")
    return job


def _is_job_id(text: str) -> bool:
    import re

    return re.fullmatch(r"\d{8}-\d{6}-[0-9a-f]{8}", text) is not None


def _hidden(relative: Path) -> bool:
    return any(part.startswith(".") for part in relative.parts)


def _gain_files_of(data: Path, store: JobStore, job_id: str, staging: Path, taken: int) -> list[Upload]:
    """The gain files job ``job_id`` wrote (those its recommended.txt names, else all), copied into ``staging``."""
    job = store.get(job_id) if _is_job_id(job_id) else None
    if job is None or job.state != "done":
        raise InputError("request", "from_job", job_id[:80], "a done job that wrote gain files")
    out = (job_dir(data, job_id) / "out").resolve()
    listed = out / "recommended.txt"
    if listed.is_file():
        names = [ln.strip() for ln in listed.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    else:
        names = sorted(p.name for p in out.glob("*.json") if p.name != "summary.json")
    files = [out / n for n in names if (out / n).resolve().is_relative_to(out) and (out / n).is_file()]
    if not files:
        raise InputError("request", "from_job", job_id, "a done job that wrote gain files")
    staging.mkdir(parents=True, exist_ok=True)
    uploads: list[Upload] = []
    for path in files:
        name = safe_name(path.name, "gains.upload")
        while (staging / name).exists():
            name = f"{taken + len(uploads)}-{name}"
        shutil.copyfile(path, staging / name)
        uploads.append(Upload("gains", path.name, staging / name, hashlib.sha256((staging / name).read_bytes()).hexdigest()))
    return uploads


def _retain(settings: Settings, store: JobStore, stop: threading.Event) -> None:
    """Delete the finished jobs older than ``settings.keep_days``, at start and every :data:`RETENTION_EVERY` s."""
    while settings.keep_days is not None and not stop.is_set():
        for job_id in store.finished_before(time.time() - settings.keep_days * 86400.0):
            if store.delete(job_id):
                shutil.rmtree(job_dir(settings.data, job_id), ignore_errors=True)
        stop.wait(RETENTION_EVERY)


def _connect(settings: Settings) -> tuple[Any, Any]:
    dd = dask_distributed()
    if settings.scheduler is not None:
        return None, dd.Client(settings.scheduler)
    import dask

    # dashboard_address=None leaves the bokeh dashboard out, but distributed starts an HTTP server on the scheduler
    # (:8787) and on each worker all the same, whose routes (info pages, JSON, Prometheus) show any caller the jobs'
    # tasks, logs and paths: no routes, so each answers only 404 (the nannies hand this config to their workers)
    with dask.config.set({"distributed.scheduler.http.routes": [], "distributed.worker.http.routes": []}):
        cluster = dd.LocalCluster(
            n_workers=settings.workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
            dashboard_address=None, worker_dashboard_address=None, silence_logs=logging.WARNING, host="127.0.0.1",
        )  # fmt: skip
    return cluster, dd.Client(cluster)


def _disconnect(cluster: Any, client: Any) -> None:
    client.close()
    if cluster is not None:
        cluster.close()
