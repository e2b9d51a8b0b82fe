"""`tune serve`: controller tuning as a service, the `tune` commands as jobs behind an HTTP API and a web page."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer


def command(
    host: Annotated[str, typer.Option(help="Address to bind; off loopback, writes need --token.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="TCP port.")] = 8765,
    data: Annotated[Path, typer.Option(help="Directory of the job store (jobs.sqlite) and the jobs' files.")] = Path("serve"),
    scheduler: Annotated[
        str | None,
        typer.Option(help="dask.distributed scheduler address (tcp://host:8786); default a LocalCluster of this machine."),
    ] = None,
    workers: Annotated[
        int | None, typer.Option(help="Jobs run at once by the LocalCluster; default the machine's cores.")
    ] = None,
    token: Annotated[
        str | None,
        typer.Option(
            envvar="QUADTUNE_TOKEN",
            help="Bearer token every request under /api and /metrics must carry, reads too; writes off loopback need one.",
        ),
    ] = None,
    max_upload: Annotated[int, typer.Option(help="Largest request body [bytes]; a larger upload gets 413.")] = 32 * 2**20,
    allow_host: Annotated[
        list[str] | None,
        typer.Option(help="A DNS name clients reach the server by (repeatable); other Host headers get 400."),
    ] = None,
    max_queue: Annotated[int, typer.Option(help="Most jobs waiting at once; one more gets 429.")] = 100,
    max_uploads: Annotated[int, typer.Option(help="Most uploads (bodies over 64 kB) received at once; one more gets 429.")] = 8,
    body_timeout: Annotated[
        float, typer.Option(help="Seconds a request body may take, plus 1 s per 64 kB received; past it 408.")
    ] = 30.0,
    max_output: Annotated[int, typer.Option(help="Most bytes a job may write; past it the job is stopped and failed.")] = 2
    * 2**30,
    max_wall_time: Annotated[float, typer.Option(help="Longest a job may run [s]; past it it is stopped and failed.")] = 3600.0,
    keep_days: Annotated[
        float | None, typer.Option(help="Delete finished jobs (and their files) this many days after they ended.")
    ] = None,
    head_timeout: Annotated[
        float, typer.Option(help="Seconds a request head may take; past it 408 and the connection is closed.")
    ] = 10.0,
    max_connections: Annotated[
        int | None,
        typer.Option(help="Most connections held at once; default 1000 (fewer if the descriptor limit is low)."),
    ] = None,
    max_connections_per_client: Annotated[
        int, typer.Option(help="Most connections held at once from one client address.")
    ] = 64,
) -> None:
    """Serve the API (/api, schema at /openapi.json) and the web page (/) until Ctrl-C; jobs persist in --data."""
    import uvicorn

    from plant.errors import InputError
    from tuner.cli.common import check_output_directory
    from tuner.serve.app import Settings, create_app, is_loopback
    from tuner.serve.connections import protocol
    from tuner.serve.guard import SECURITY_HEADERS
    from tuner.serve.lock import lock_data
    from tuner.serve.worker import Limits

    if not 0 < port < 65536:
        raise InputError("option", "--port", port, "a TCP port in 1..65535")
    if workers is not None and workers < 1:
        raise InputError("option", "--workers", workers, "at least 1")
    if max_upload < 1:
        raise InputError("option", "--max-upload", max_upload, "a size in bytes >= 1")
    if token is not None and len(token) < 16:
        raise InputError("option", "--token", "(hidden)", "at least 16 characters")
    for name, value, least in (("--max-queue", max_queue, 1), ("--max-uploads", max_uploads, 1),
                               ("--max-output", max_output, 1)):  # fmt: skip
        if value < least:
            raise InputError("option", name, value, f"at least {least}")
    if not (max_wall_time > 0 and max_wall_time < float("inf")):
        raise InputError("option", "--max-wall-time", max_wall_time, "a time in s, > 0")
    if not (body_timeout > 0 and body_timeout < float("inf")):
        raise InputError("option", "--body-timeout", body_timeout, "a time in s, > 0")
    if keep_days is not None and not (keep_days > 0 and keep_days < float("inf")):
        raise InputError("option", "--keep-days", keep_days, "a number of days, > 0")
    if not (head_timeout > 0 and head_timeout < float("inf")):
        raise InputError("option", "--head-timeout", head_timeout, "a time in s, > 0")
    limits = connection_limits(head_timeout, max_connections, max_connections_per_client)
    for name in allow_host or []:
        if not name or any(c in name for c in "/ :@"):
            raise InputError("option", "--allow-host", name, "a host name (no scheme, port or path)")
    check_output_directory(data)
    _check_port_free(host, port)  # before the banner: a busy port is the one line, not a banner and then a failure
    lock = lock_data(data)  # one server per store, held until this process exits
    if not is_loopback(host) and token is None:
        print(f"tune: warning: bound to {host} without --token: every write (submit, cancel, delete) is refused with 401",
              file=sys.stderr)  # fmt: skip
    shown = f"[{host}]" if ":" in host else host
    banner = f"tune serve: http://{shown}:{port}/ (API /api, schema /openapi.json; jobs in {data}/)"
    settings = Settings(
        data=data, host=host, token=token, scheduler=scheduler, workers=workers, max_upload=max_upload,
        allow_hosts=tuple(allow_host or ()), max_queue=max_queue, max_uploads=max_uploads, body_timeout=body_timeout,
        limits=Limits(wall_time=max_wall_time, output=max_output), keep_days=keep_days, lock=lock,
    )  # fmt: skip
    config = uvicorn.Config(create_app(settings), host=host, port=port, log_level="warning",
                            http=protocol(limits, SECURITY_HEADERS))  # fmt: skip
    _serve(config, banner)


def _serve(config: Any, banner: str) -> None:
    """uvicorn's server, printing the banner once its port accepts connections (after the cluster has started)."""
    import uvicorn

    class Server(uvicorn.Server):
        async def startup(self, sockets: list[Any] | None = None) -> None:
            await super().startup(sockets)
            if self.started:
                print(banner, file=sys.stderr, flush=True)

    server = Server(config)
    server.run()
    if not server.started:  # as uvicorn.run: the app's start-up failed (its error is on stderr)
        raise SystemExit(3)


def connection_limits(head_timeout: float, total: int | None, per_client: int) -> Any:
    """The connection limits of ``tune serve`` (a :class:`tuner.serve.connections.ConnectionLimits`), the process's
    descriptor limit raised to its hard limit if need be; a total the limit cannot hold is an InputError."""
    import resource

    from plant.errors import InputError
    from tuner.serve.connections import MAX_CONNECTIONS, ConnectionLimits

    reserve = 256  # the store, the uploads, the dask cluster's sockets and pipes
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    wanted = (total or MAX_CONNECTIONS) + reserve
    if soft != resource.RLIM_INFINITY and soft < wanted:
        soft = wanted if hard == resource.RLIM_INFINITY else min(wanted, hard)
        resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))
    room = max(soft - reserve, 1) if soft != resource.RLIM_INFINITY else MAX_CONNECTIONS
    if total is not None and not 1 <= total <= room:
        raise InputError("option", "--max-connections", total,
                         f"from 1 to {room} (the process may open {soft} files, {reserve} kept for the service)")  # fmt: skip
    if per_client < 1:
        raise InputError("option", "--max-connections-per-client", per_client, "at least 1")
    return ConnectionLimits(head_timeout, total or min(MAX_CONNECTIONS, room), per_client)


def _check_port_free(host: str, port: int) -> None:
    """Refuse (InputError) a ``port`` that another process listens on at ``host``, as uvicorn would when it binds.

    The probe binds with SO_REUSEADDR, as uvicorn does, so a port a finished server left in TIME_WAIT is free.
    """
    import socket

    from plant.errors import InputError

    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except socket.gaierror as exc:
        raise InputError("option", "--host", host, f"an address this machine can bind ({exc.strerror})") from None
    family, kind, proto, _, address = infos[0]
    with socket.socket(family, kind, proto) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(address)
        except OSError as exc:
            raise InputError(
                "option", "--port", port, f"a free TCP port on {host} ({exc.strerror}: another server listens there?)"
            ) from None
