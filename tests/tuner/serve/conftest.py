"""Fixtures of the service tests that run one `tune serve` per module: the trial tests share it (duplicate D11)."""

from __future__ import annotations

from collections.abc import Iterator

import httpx
import pytest
from serving import Served, free_port, start_server, stop_server


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    """`tune serve` on loopback with one worker, stopped as a user stops it at the module's end."""
    where = tmp_path_factory.mktemp("serve")
    port = free_port()
    proc = start_server(where / "store", port, "--workers", "1", log=where / "serve.log")
    try:
        yield Served(f"http://127.0.0.1:{port}", where / "store", where / "serve.log")
    finally:
        stop_server(proc)


@pytest.fixture(scope="module")
def http(served: Served) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=served.url, timeout=60.0) as c:
        yield c
