"""The service's leftovers from a new user's trial, each on the real app (a real dask LocalCluster) or a real store.

- a graceful stop (SIGTERM) does not count toward the 3-run limit (a job that kills its server does);
- range errors (``--seed -1``) are a 422 with the CLI's own line, before any job is queued;
- ``?limit=0`` is an empty page; the ``Bearer`` scheme is case-insensitive (RFC 7235 section 2.1);
- ``--force`` is not part of the store key;
- a busy port is the one line before any banner;
- off a terminal, ``tune submit`` prints a progress line when it changes, not when only its clock does.
"""

from __future__ import annotations

import json
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from serving import cli_error

from support import REPO, run_tune
from tuner.serve.app import Settings, create_app
from tuner.serve.client import progress_key
from tuner.serve.store import MAX_ATTEMPTS, JobStore

TOKEN = "s3cret-token-of-the-lab"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture(scope="module")
def public(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    settings = Settings(data=tmp_path_factory.mktemp("serve"), host="0.0.0.0", token=TOKEN, workers=1)
    with TestClient(create_app(settings), base_url="http://192.0.2.10:8765") as c:
        yield c


def _post(client: TestClient, command: str, options: dict[str, object], auth: str = f"Bearer {TOKEN}", **files: Path):
    uploads = [(name, (p.name, p.read_bytes())) for name, p in files.items()]
    return client.post(f"/api/jobs/{command}", files=[("options", (None, json.dumps(options))), *uploads],
                       headers={"Authorization": auth})  # fmt: skip


def test_graceful_stops_do_not_use_up_a_jobs_runs(tmp_path: Path) -> None:
    store = JobStore(tmp_path / "jobs.sqlite")
    job, _ = store.create("design", {}, ["design"], {}, "k")
    for _ in range(MAX_ATTEMPTS + 1):  # started, then the server stopped by SIGTERM, more times than the limit
        assert store.start(job.id)
        assert store.interrupt() == 1
    after = store.get(job.id)
    assert after is not None and after.state == "queued" and after.attempts == 0
    assert "not counted" in after.note
    (requeued,) = store.recover()  # the next start: still queued, not failed
    assert requeued.id == job.id and requeued.state == "queued"
    for _ in range(MAX_ATTEMPTS):  # runs that kill their server (no graceful stop) still count
        store.start(job.id)
        store.recover()
    final = store.get(job.id)
    assert final is not None and final.state == "failed"


@pytest.mark.parametrize(
    ("command", "options", "cli"),
    [
        ("design", {"axis": "pitch", "seed": -1}, ("design", "--axis", "pitch", "--seed", "-1")),
        ("design", {"front": 1}, ("design", "--front", "1")),
        ("excite", {"axis": "pitch", "seed": -1}, ("excite", "--axis", "pitch", "--seed", "-1")),
        ("excite", {"axis": "pitch", "duration": 0}, ("excite", "--axis", "pitch", "--duration", "0")),
        ("sweep", {"seed": -1}, ("sweep", str(REPO / "tuner/examples/paper-pi-yaw.json"), "--seed", "-1")),
        ("sweep", {"threshold": 2}, ("sweep", str(REPO / "tuner/examples/paper-pi-yaw.json"), "--threshold", "2")),
    ],
)
def test_a_range_error_is_a_422_with_the_clis_line_and_no_job(
    public: TestClient, tmp_path: Path, command: str, options: dict[str, object], cli: tuple[str, ...]
) -> None:
    before = public.get("/api/health", headers=AUTH).json()["jobs"]
    files = {"gains": REPO / "tuner/examples/paper-pi-yaw.json"} if command == "sweep" else {}
    reply = _post(public, command, options, **files)
    assert reply.status_code == 422, reply.text
    assert reply.json()["detail"] == cli_error(*cli, cwd=tmp_path).replace(str(REPO / "tuner/examples") + "/", "")
    assert public.get("/api/health", headers=AUTH).json()["jobs"] == before  # nothing queued


def test_limit_0_is_an_empty_page_and_a_negative_one_is_422(public: TestClient) -> None:
    assert _post(public, "excite", {"axis": "yaw", "duration": 1}).status_code in (200, 201)
    assert public.get("/api/jobs?limit=0", headers=AUTH).json() == []
    assert len(public.get("/api/jobs?limit=1", headers=AUTH).json()) == 1
    bad = public.get("/api/jobs?limit=-1", headers=AUTH)
    assert bad.status_code == 422 and bad.json()["detail"] == "query: limit = -1: expected a number of jobs from 0 to 1000"


def test_the_bearer_scheme_is_case_insensitive(public: TestClient) -> None:
    for scheme in ("bearer", "BEARER", "Bearer"):
        reply = _post(public, "excite", {"axis": "roll", "duration": 1}, auth=f"{scheme} {TOKEN}")
        assert reply.status_code in (200, 201), (scheme, reply.text)
    assert _post(public, "excite", {"axis": "roll", "duration": 1}, auth=f"bearer {TOKEN}x").status_code == 401
    assert _post(public, "excite", {"axis": "roll", "duration": 1}, auth=f"Basic {TOKEN}").status_code == 401


def test_force_is_not_part_of_the_store_key(public: TestClient) -> None:
    gains = REPO / "tuner/examples/paper-pi-yaw.json"
    first = _post(public, "sweep", {"samples": 64}, gains=gains)
    assert first.status_code == 201, first.text
    forced = _post(public, "sweep", {"samples": 64, "force": True}, gains=gains)
    assert forced.status_code == 200 and forced.json()["cached"], forced.text
    assert forced.json()["job"]["id"] == first.json()["job"]["id"]


def test_a_busy_port_is_one_line_before_any_banner(tmp_path: Path) -> None:
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        port = holder.getsockname()[1]
        run = run_tune("serve", "--port", str(port), "--data", str(tmp_path / "store"), cwd=tmp_path)
    assert run.returncode == 2, run.stderr
    (line,) = run.stderr.splitlines()
    assert line.startswith(f"tune: error: option: --port = {port}: expected a free TCP port on 127.0.0.1")
    assert "http://" not in run.stderr and run.stdout == ""


def test_off_a_terminal_a_progress_line_is_printed_when_it_changes_not_its_clock() -> None:
    a, b = "running: tuning pitch pid 1/3 0:00:04", "running: tuning pitch pid 1/3 0:00:05"
    assert progress_key(a, False) == progress_key(b, False)
    assert progress_key(a, False) != progress_key("running: tuning pitch pid 2/3 0:00:06", False)
    assert progress_key(a, True) != progress_key(b, True)  # a terminal sees the clock run
