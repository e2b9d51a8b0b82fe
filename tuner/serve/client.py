"""The client of `tune serve`: a `tune` command line sent to a running service, its results downloaded as the CLI writes them.

``tune submit --server URL design --axis pitch --out my-gains`` is ``tune design --axis pitch --out
my-gains`` run by the service: the same options, the input files uploaded (a ``--rig`` that is a
file, ``--spec``, gain files, run logs), progress on stderr, the command's own output on stdout,
the files in the same ``--out`` layout (a directory replaced whole, as the CLI does it) and the same
exit code.
"""

from __future__ import annotations

import json
import re
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from plant.errors import InputError
from tuner.serve.commands import COMMANDS, FLAG, NAME, OUT, TOGGLE

__all__ = ["Request", "ServiceError", "local_paths", "parse_command_line", "progress_key", "run_remote"]

POLL = 0.5
"""Seconds between polls of the job's state."""


class ServiceError(Exception):
    """The service refused or failed: its one line, and the exit code the CLI would give."""

    def __init__(self, line: str, code: int = 2) -> None:
        super().__init__(line)
        self.code = code


@dataclass
class Request:
    """A command line split into what is sent (options, files) and where the results go locally."""

    command: str
    options: dict[str, Any] = field(default_factory=dict)
    files: list[tuple[str, Path]] = field(default_factory=list)
    """(form field, local path) of each upload."""
    out: Path | None = None
    """Where the outputs go: the --out directory (design, sweep) or file (excite)."""
    write: Path | None = None
    plot: Path | None = None
    force: bool = False


_FILE_OPTIONS = {"--spec": "spec", "--validate": "validate"}
_LOCAL = ("--out", "--plot")


def parse_command_line(command: str, args: list[str]) -> Request:
    """Split ``tune <command> args`` as the service takes it; an option it does not take is the CLI's one line."""
    from tuner.cli.common import expand_gain_paths

    if command not in COMMANDS:
        raise InputError("argument", "COMMAND", command, "one of " + ", ".join(COMMANDS))
    kinds = COMMANDS[command].options
    request = Request(command)
    positional: list[str] = []
    i = 0
    while i < len(args):
        arg = args[i]
        name, eq, inline = arg.partition("=")
        if not arg.startswith("--"):
            positional.append(arg)
            i += 1
            continue
        bare = name[2:]
        kind = kinds.get(bare) or (TOGGLE if bare.startswith("no-") and kinds.get(bare[3:]) == TOGGLE else None)
        takes_value = name in _FILE_OPTIONS or name in _LOCAL or name == "--rig" or kind not in (FLAG, TOGGLE, None)
        if takes_value and not eq:
            if i + 1 >= len(args):
                raise InputError("option", name, None, "a value")
            inline, i = args[i + 1], i + 1
        i += 1
        if name in _FILE_OPTIONS:
            request.files.append((_FILE_OPTIONS[name], Path(inline)))
        elif name == "--rig" and (Path(inline).is_file() or inline.endswith(".toml")):
            request.files.append(("rig", Path(inline)))
        elif name == "--out":
            request.out = Path(inline)
        elif name == "--plot" and command == "identify":
            request.plot = Path(inline)
        elif name == "--force":
            request.force = True
            if "force" in kinds:
                request.options["force"] = True
        elif kind == NAME:
            request.write = Path(inline)
            request.options[bare] = Path(inline).name
        elif kind == FLAG:
            request.options[bare] = True
        elif kind == TOGGLE:
            request.options[bare.removeprefix("no-")] = not bare.startswith("no-")
        elif kind is not None:
            request.options[bare] = inline
        else:
            raise InputError("option", name, inline or None, f"an option a tune {command} job takes: "
                             + ", ".join(f"--{o}" for o in (*kinds, "out")))  # fmt: skip
    if command in ("evaluate", "sweep"):
        request.files += [("gains", p) for p in expand_gain_paths([Path(p) for p in positional])] if positional else []
    elif command == "identify" and positional:
        request.files.append(("log", Path(positional[0])))
        positional = positional[1:]
    if positional and command not in ("evaluate", "sweep"):
        raise InputError("argument", "(extra)", positional[0], f"no further argument for tune {command}")
    if command in ("design", "sweep") and request.out is None:
        request.out = Path("gains" if command == "design" else "sweep")
    return request


def run_remote(request: Request, server: str, token: str | None = None, *, say: Callable[[str], None] | None = None,
               wait: bool = True) -> tuple[dict[str, Any], str, str]:  # fmt: skip
    """Submit ``request``, follow it to its end and write its files; returns the job, its stdout and its stderr.

    The local outputs are checked before the job is sent (a previous set needs ``--force``, as the CLI).
    """
    import httpx

    say = say or (lambda line: print(line, file=sys.stderr))
    target = _local_target(request)
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    with httpx.Client(base_url=server.rstrip("/"), headers=headers, timeout=60.0) as http:
        uploads = [(fieldname, (path.name, _read(path))) for fieldname, path in request.files]
        form: list[tuple[str, Any]] = [("options", (None, json.dumps(request.options))), *uploads]  # always multipart
        try:
            reply = http.post(f"/api/jobs/{request.command}", files=form)
        except httpx.HTTPError as exc:
            raise ServiceError(f"{server}: (connection): expected a running tune serve ({exc})") from None
        _check(reply)
        job = reply.json()["job"]
        say(f"tune: job {job['id']} on {server}" + (" (answered from the store)" if reply.status_code == 200 else ""))
        if not wait:
            return job, "", ""
        try:
            job = _follow(http, job, server, say)
        except KeyboardInterrupt:
            http.post(f"/api/jobs/{job['id']}/cancel")
            raise
        try:
            stdout = local_paths(http.get(f"/api/jobs/{job['id']}/log/stdout").text, request)
            stderr = local_paths(http.get(f"/api/jobs/{job['id']}/log/stderr").text, request)
            if job["state"] == "done":
                _download(http, job["id"], request, target)
        except httpx.HTTPError as exc:
            raise _lost(server, job, exc) from None
        return job, stdout, stderr


def _lost(server: str, job: dict[str, Any], exc: Exception) -> ServiceError:
    """The one line for a server that went away while a job was followed: the job lives on in its store."""
    return ServiceError(
        f"{server}: (connection): expected the server to stay up while job {job['id']} runs ({exc}); the job is kept "
        f"in its store and re-queued when it starts again: GET {server.rstrip('/')}/api/jobs/{job['id']}"
    )


def _follow(http: Any, job: dict[str, Any], server: str, say: Callable[[str], None]) -> dict[str, Any]:
    """Poll ``job`` until it ends, saying each new state or progress; a lost server is one line (:func:`_lost`)."""
    import httpx

    shown = ""
    interactive = sys.stdout.isatty() and sys.stderr.isatty()
    try:
        while job["state"] in ("queued", "running"):
            time.sleep(POLL)
            job = _check(http.get(f"/api/jobs/{job['id']}")).json()
            line = f"{job['state']}: {job['progress']}" if job["progress"] else job["state"]
            if progress_key(line, interactive) != progress_key(shown, interactive):
                say(f"tune: {line}")
                shown = line
    except httpx.HTTPError as exc:
        raise _lost(server, job, exc) from None
    return job


def progress_key(line: str, interactive: bool) -> str:
    """What must change for a progress line to be printed again: the whole line on a terminal; off one (a log, a
    pipe), the line without its clock readings (``0:00:04``), which change every second while nothing else does."""
    return line if interactive else re.sub(r"\b\d+:\d{2}(?::\d{2})?\b", "", line)


def local_paths(text: str, request: Request) -> str:
    """The command's output with the job's own output paths (``../out/...``) put as the user named them."""
    if request.command in ("design", "sweep") and request.out is not None:
        return text.replace(f"{OUT}/", f"{request.out}/").replace(OUT, str(request.out))
    if request.command == "excite" and request.out is not None:
        return re.sub(rf"{re.escape(OUT)}/excite-\S+\.csv", str(request.out), text)
    if request.command == "identify":
        if request.write is not None:
            text = text.replace(f"{OUT}/{request.write.name}", str(request.write))
        if request.plot is not None:
            text = re.sub(rf"{re.escape(OUT)}/\S+-fit\.png", str(request.plot), text)
    return text.replace(f"{OUT}/", "")


def _read(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise InputError(str(path), "(file)", (exc.strerror or "unreadable").lower(), "a readable file") from None


def _check(reply: Any) -> Any:
    if reply.status_code >= 400:
        try:
            detail = reply.json().get("detail", reply.text)
        except ValueError:
            detail = reply.text
        raise ServiceError(str(detail), 2 if reply.status_code in (401, 404, 413, 422) else 1)
    return reply


def _local_target(request: Request) -> Any:
    """The CLI's own output check, before any work: a directory replaced whole, or a file written whole."""
    from tuner.outputs import DirectoryOutput, FileOutput

    if request.command == "design":
        from tuner.design.job import is_design_output

        return DirectoryOutput(request.out or Path("gains"), force=request.force, ours=is_design_output, command="tune design")
    if request.command == "sweep":
        from tuner.sweep.run import is_sweep_output

        return DirectoryOutput(request.out or Path("sweep"), force=request.force, ours=is_sweep_output, command="tune sweep")
    if request.command == "excite" and request.out is not None:
        return FileOutput(request.out, force=request.force)
    if request.command == "identify":
        # the fit plot is checked before the job too: a file the user has there is replaced only with --force
        log = next((path for field, path in request.files if field == "log"), None)
        axis = request.options.get("axis")
        if request.plot is not None or (log is not None and isinstance(axis, str)):
            plot = request.plot or log.with_name(f"{log.stem}-{axis}-fit.png")  # type: ignore[union-attr]
            FileOutput(plot, force=request.force)
        if request.write is not None:
            return FileOutput(request.write, force=request.force)
    return None


def _download(http: Any, job_id: str, request: Request, target: Any) -> None:
    from tuner.outputs import DirectoryOutput, FileOutput

    listing = _check(http.get(f"/api/jobs/{job_id}/artifacts")).json()
    files = {a["path"]: _check(http.get(a["url"])).content for a in listing}
    if isinstance(target, DirectoryOutput):
        with target.staged() as partial:
            for name, data in files.items():
                (partial / name).parent.mkdir(parents=True, exist_ok=True)
                (partial / name).write_bytes(data)
        return
    for name, data in files.items():
        if request.command == "excite":
            path = request.out or Path(name)
        elif request.command == "identify" and name.endswith("-fit.png"):
            log = next(p for f, p in request.files if f == "log")
            path = request.plot or log.with_name(name)
        elif request.command == "identify" and request.write is not None and name == request.write.name:
            path = request.write
        else:
            path = Path(name)
        # nothing local is replaced without --force, a fit plot included: the service's plot is not of this log's path
        output = target if isinstance(target, FileOutput) and path == getattr(target, "target", None) else FileOutput(
            path, force=request.force)  # fmt: skip
        with output.staged() as partial:
            partial.write_bytes(data)
