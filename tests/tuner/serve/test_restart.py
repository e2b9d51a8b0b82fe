"""A server killed by its PID mid-job: restarted, it re-queues the job it was running, and keeps everything it had finished.

A server stopped by SIGTERM mid-job puts the job back in the queue (run again at its next start), not
cancelled: a shutdown is not the user's cancel; and that run does not count toward the job's 3 runs.
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
from pathlib import Path

import httpx
from serving import free_port, start_server, wait_for


def test_a_killed_server_re_queues_its_running_job_and_loses_nothing(tmp_path: Path) -> None:
    data, port = tmp_path / "store", free_port()
    log = tmp_path / "serve.log"
    server = start_server(data, port, "--workers", "1", log=log)
    try:
        http = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0)
        excite = {"options": (None, json.dumps({"axis": "pitch", "duration": 2}))}
        done = http.post("/api/jobs/excite", files=excite).json()["job"]
        finished = wait_for(http, done["id"])
        assert finished["state"] == "done"
        profile = http.get(f"/api/jobs/{done['id']}/artifacts/excite-pitch-prbs.csv").content
        options = {"axis": "pitch", "controller": "lqr", "seed": 11}
        running = http.post("/api/jobs/design", files={"options": (None, json.dumps(options))}).json()["job"]
        wait_for(http, running["id"], ("running",))
        os.kill(server.pid, signal.SIGKILL)  # no shutdown of any kind: as a crash or a lost machine
        server.wait(timeout=30)
    finally:
        if server.poll() is None:
            server.kill()

    with sqlite3.connect(data / "jobs.sqlite") as db:  # the store as the crash left it
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert db.execute("SELECT state FROM jobs WHERE id = ?", (running["id"],)).fetchone()[0] == "running"

    server = start_server(data, port, "--workers", "1", log=log)
    try:
        http = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0)
        job = http.get(f"/api/jobs/{running['id']}").json()
        assert job["state"] in ("queued", "running") and job["note"].startswith("re-queued: the server stopped"), job
        again = wait_for(http, running["id"], ("running", "done"))
        assert again["attempts"] == 2  # it runs again
        kept = http.get(f"/api/jobs/{done['id']}").json()
        assert kept["state"] == "done" and kept["finished"] == finished["finished"]
        assert http.get(f"/api/jobs/{done['id']}/artifacts/excite-pitch-prbs.csv").content == profile
        resubmitted = http.post("/api/jobs/design", files={"options": (None, json.dumps(options))})
        assert resubmitted.status_code == 200 and resubmitted.json()["job"]["id"] == running["id"]  # same inputs, same job
        server.send_signal(signal.SIGTERM)
        assert server.wait(timeout=60) in (0, 143), log.read_text()
    finally:
        if server.poll() is None:
            server.kill()
    with sqlite3.connect(data / "jobs.sqlite") as db:
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        state, attempts = db.execute("SELECT state, attempts FROM jobs WHERE id = ?", (running["id"],)).fetchone()
    # queued by the graceful stop, its run there not counted (the killed one was); done if it finished before the stop
    assert (state, attempts) in (("queued", 1), ("done", 2)), (state, attempts)
