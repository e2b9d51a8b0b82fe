"""A real `tune serve` on loopback: one server per store, a bounded server under big uploads, the Host on a real socket.

- a second server on the same ``--data`` exits 2 with one line before it starts anything, and the
  first's jobs are untouched (its running job keeps running, its done job keeps its files);
- eight 26 MB run logs uploaded at once keep the server process under 500 MB (its peak resident
  set, ``VmHWM`` from /proc, read after every upload has been answered): uploads go to disk, the
  logs are read by the command in the worker;
- ``Host: attacker.example`` gets 400 from the real server.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from serving import free_port, start_server, stop_server, wait_for

UPLOADS = 8
LOG_BYTES = 26 * 10**6
RSS_LIMIT = 500 * 2**20


@pytest.fixture
def server(tmp_path: Path) -> Iterator[tuple[subprocess.Popen[bytes], str, Path]]:
    data, port = tmp_path / "store", free_port()
    proc = start_server(data, port, "--workers", "1", log=tmp_path / "serve.log")
    try:
        yield proc, f"http://127.0.0.1:{port}", data
    finally:
        stop_server(proc)


def _form(options: dict[str, Any], *files: tuple[str, str, bytes]) -> list[tuple[str, Any]]:
    return [("options", (None, json.dumps(options))), *((f, (n, b)) for f, n, b in files)]


def test_a_second_server_on_the_same_data_exits_2_and_the_first_keeps_its_jobs(
    server: tuple[subprocess.Popen[bytes], str, Path], tmp_path: Path
) -> None:
    _, url, data = server
    http = httpx.Client(base_url=url, timeout=60.0)
    done = wait_for(http, http.post("/api/jobs/excite", files=_form({"axis": "pitch", "duration": 2})).json()["job"]["id"])
    assert done["state"] == "done"
    profile = http.get(f"/api/jobs/{done['id']}/artifacts/excite-pitch-prbs.csv").content
    running = http.post("/api/jobs/design", files=_form({"axis": "pitch", "controller": "pid", "seed": 5})).json()["job"]
    running = wait_for(http, running["id"], ("running",))

    second = subprocess.run([sys.executable, "-m", "tuner", "serve", "--data", str(data), "--port", str(free_port())],
                            capture_output=True, text=True, timeout=120)  # fmt: skip
    assert second.returncode == 2, second.stderr
    (line,) = second.stderr.splitlines()
    assert line.startswith(f"tune: error: option: --data = '{data}': expected a data directory no other tune serve uses")
    assert "http://" not in second.stderr and second.stdout == ""

    now = http.get(f"/api/jobs/{running['id']}").json()
    assert now["state"] == "running" and now["attempts"] == running["attempts"] and now["note"] == ""
    kept = http.get(f"/api/jobs/{done['id']}").json()
    assert kept["state"] == "done" and kept["finished"] == done["finished"]
    assert http.get(f"/api/jobs/{done['id']}/artifacts/excite-pitch-prbs.csv").content == profile
    http.post(f"/api/jobs/{running['id']}/cancel")
    assert wait_for(http, running["id"], timeout=120)["state"] == "cancelled"


def test_eight_concurrent_26_mb_uploads_keep_the_server_under_500_mb(
    server: tuple[subprocess.Popen[bytes], str, Path],
) -> None:
    proc, url, _ = server
    body = b"t,u_pitch,pitch\n" + b"0.01,1.25,0.003\n" * (LOG_BYTES // 16)
    before = _status(proc.pid)
    replies: list[httpx.Response] = []

    def upload(k: int) -> None:
        log = f"# run {k}\n".encode() + body  # eight different logs: eight jobs, not one answered from the store
        with httpx.Client(base_url=url, timeout=600.0) as c:
            replies.append(c.post("/api/jobs/identify", files=_form({"axis": "pitch"}, ("log", f"run-{k}.csv", log))))

    threads = [threading.Thread(target=upload, args=(k,)) for k in range(UPLOADS)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    after = _status(proc.pid)
    print(f"server RSS before {before['VmRSS'] / 2**20:.0f} MiB, peak after {UPLOADS} x {LOG_BYTES / 1e6:.0f} MB uploads "
          f"{after['VmHWM'] / 2**20:.0f} MiB")  # fmt: skip
    assert sorted(r.status_code for r in replies) == [201] * UPLOADS, [r.text[:200] for r in replies]
    assert after["VmHWM"] < RSS_LIMIT, after
    http = httpx.Client(base_url=url, timeout=60.0)
    for r in replies:
        job = r.json()["job"]
        assert job["inputs"] and all(len(h) == 64 for h in job["inputs"].values())
        http.post(f"/api/jobs/{job['id']}/cancel")
    for r in replies:
        assert wait_for(http, r.json()["job"]["id"], timeout=300)["state"] in ("cancelled", "failed", "done")


def test_a_rebinding_host_is_refused_by_the_real_server(server: tuple[subprocess.Popen[bytes], str, Path]) -> None:
    _, url, _ = server
    assert httpx.get(url + "/api/jobs", headers={"Host": "attacker.example"}).status_code == 400
    assert httpx.get(url + "/api/jobs", headers={"Host": "attacker.example:" + url.rsplit(":", 1)[1]}).status_code == 400
    assert httpx.get(url + "/api/jobs").status_code == 200


def _status(pid: int) -> dict[str, int]:
    """VmRSS and VmHWM (peak resident set) of ``pid`` [bytes], from /proc/PID/status."""
    fields = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            fields[key] = int(value.split()[0]) * 1024
    return fields
