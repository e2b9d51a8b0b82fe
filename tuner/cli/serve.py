"""`tune serve`: controller tuning as a service, the `tune` commands as jobs behind an HTTP API and a web page."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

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
        typer.Option(envvar="QUADTUNE_TOKEN", help="Bearer token each write (submit, cancel) must carry; required off loopback."),
    ] = None,
    max_upload: Annotated[int, typer.Option(help="Largest request body [bytes]; a larger upload gets 413.")] = 32 * 2**20,
) -> None:
    """Serve the API (/api, schema at /openapi.json) and the web page (/) until Ctrl-C; jobs persist in --data."""
    import uvicorn

    from plant.errors import InputError
    from tuner.cli.common import check_output_directory
    from tuner.serve.app import Settings, create_app, is_loopback

    if not 0 < port < 65536:
        raise InputError("option", "--port", port, "a TCP port in 1..65535")
    if workers is not None and workers < 1:
        raise InputError("option", "--workers", workers, "at least 1")
    if max_upload < 1:
        raise InputError("option", "--max-upload", max_upload, "a size in bytes >= 1")
    if token is not None and len(token) < 16:
        raise InputError("option", "--token", "(hidden)", "at least 16 characters")
    check_output_directory(data)
    _check_port_free(host, port)  # before the banner: a busy port is the one line, not a banner and then a failure
    if not is_loopback(host) and token is None:
        print(f"tune: warning: bound to {host} without --token: every write (submit, cancel) is refused with 401",
              file=sys.stderr)  # fmt: skip
    print(f"tune serve: http://{host}:{port}/ (API /api, schema /openapi.json; jobs in {data}/)", file=sys.stderr, flush=True)
    settings = Settings(data=data, host=host, token=token, scheduler=scheduler, workers=workers, max_upload=max_upload)
    uvicorn.run(create_app(settings), host=host, port=port, log_level="warning")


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
