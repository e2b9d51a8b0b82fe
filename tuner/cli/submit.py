"""`tune submit`: run a `tune` command on a running `tune serve` and download its results as the command writes them."""

from __future__ import annotations

import sys
from typing import Annotated

import typer


def command(
    command: Annotated[str, typer.Argument(metavar="COMMAND", help="design, evaluate, sweep, identify or excite.")],
    args: Annotated[
        list[str] | None, typer.Argument(metavar="ARGS", help="The command's own arguments and options, as for tune COMMAND.")
    ] = None,
    server: Annotated[str, typer.Option(help="The service's URL.")] = "http://127.0.0.1:8765",
    token: Annotated[
        str | None, typer.Option(envvar="QUADTUNE_TOKEN", help="Bearer token of the service (tune serve --token).")
    ] = None,
    wait: Annotated[bool, typer.Option("--wait/--no-wait", help="Follow the job and download its files, or queue it.")] = True,
) -> None:
    """tune submit design --axis pitch --out my-gains: as tune design, run by the service; same files, same exit code.

    Put the command's options after COMMAND (a -- before them keeps them
    apart from submit's own). Exit codes are the command's: 0, 1 (a design
    or file fails), 2 (bad input, the service's one line), 130 (cancelled).
    """
    from tuner.serve.client import ServiceError, parse_command_line, run_remote

    request = parse_command_line(command, list(args or []))
    try:
        job, stdout, stderr = run_remote(request, server, token, wait=wait)
    except ServiceError as exc:
        print(f"tune: error: {exc}", file=sys.stderr)
        raise typer.Exit(exc.code) from None
    sys.stdout.write(stdout)
    if job["state"] != "done":
        sys.stderr.write("".join(ln + "\n" for ln in stderr.splitlines() if not ln.startswith("tune: error: ")))
    else:
        sys.stderr.write(stderr)
    if job["state"] in ("queued", "running"):  # --no-wait: the id on stdout, for a script to follow it
        print(job["id"])
        return
    if job["state"] == "failed":
        print(f"tune: error: {job['error']}", file=sys.stderr)
        raise typer.Exit(2 if job["exit_code"] == 2 else 1)
    if job["state"] == "cancelled":
        print(f"tune: job {job['id']} was cancelled", file=sys.stderr)
        raise typer.Exit(130)
    raise typer.Exit(job["exit_code"] or 0)
