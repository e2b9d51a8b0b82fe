"""Benchmark: `tune serve` under load, and the API's own overhead per job against running the command directly.

- direct: ``tune evaluate tuner/examples/paper-lqr-ff-pitch.json`` as a subprocess, one at a time;
  median wall time of ``--repeats`` runs (interpreter start, imports, numba cache load, the judge).
- one job: the same evaluate submitted to a `tune serve` (a subprocess, LocalCluster of
  ``--workers``), one at a time, each ``fresh`` (never answered from the store); median time from
  the POST to the job seen done by a client polling every 0.1 s. Its overhead is that minus direct.
- load: ``--evaluates`` evaluate jobs and ``--designs`` designs (``--axis pitch --controller lqr``,
  seeds 0..N-1) submitted at once from as many threads; every job must end done, with its exit
  code (0: the paper's LQR-FF passes, as its Table 3 found) and its files; the wall time of the
  whole load, and the latency of ``GET /api/jobs/<id>`` while it runs (median, 95th percentile).

Run: ``python benchmarks/serve.py`` (defaults: 50 evaluates, 5 designs, 5 repeats). The last line is
``serve: <N> jobs done of <N>, overhead <S> s per job``.
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.remove(os.path.dirname(os.path.abspath(__file__)))  # benchmarks/runtime.py would shadow the runtime package

import argparse
import concurrent.futures
import json
import signal
import socket
import statistics
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx

REPO = Path(__file__).resolve().parents[1]
GAIN_FILE = REPO / "tuner" / "examples" / "paper-lqr-ff-pitch.json"


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _direct(repeats: int) -> list[float]:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "tuner", "evaluate", str(GAIN_FILE)], capture_output=True, text=True)
        times.append(time.perf_counter() - start)
        assert proc.returncode == 0, proc.stderr
    return times


def _submit(http: httpx.Client, command: str, options: dict[str, Any], gains: bool) -> str:
    files: list[tuple[str, Any]] = [("options", (None, json.dumps(options))), ("fresh", (None, "true"))]  # multipart
    if gains:
        files.append(("gains", (GAIN_FILE.name, GAIN_FILE.read_bytes())))
    reply = http.post(f"/api/jobs/{command}", files=files)
    assert reply.status_code == 201, reply.text
    return str(reply.json()["job"]["id"])


def _wait(http: httpx.Client, job_id: str, latencies: list[float], every: float) -> dict[str, Any]:
    while True:
        start = time.perf_counter()
        job: dict[str, Any] = http.get(f"/api/jobs/{job_id}").json()
        latencies.append(time.perf_counter() - start)
        if job["state"] in ("done", "failed", "cancelled"):
            return job
        time.sleep(every)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--evaluates", type=int, default=50)
    parser.add_argument("--designs", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--log", type=Path, default=Path(tempfile.gettempdir()) / "quadtune-serve-bench.log",
                        help="where the server's own log goes")  # fmt: skip
    args = parser.parse_args()

    direct = _direct(args.repeats)
    with tempfile.TemporaryDirectory() as tmp:
        port = _port()
        log = open(args.log, "wb")  # noqa: SIM115
        server = subprocess.Popen([sys.executable, "-m", "tuner", "serve", "--data", f"{tmp}/store", "--port", str(port),
                                   "--workers", str(args.workers)], stdout=log, stderr=log)  # fmt: skip
        try:
            http = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60.0)
            for _ in range(300):
                try:
                    if http.get("/api/health").status_code == 200:
                        break
                except httpx.HTTPError:
                    time.sleep(0.3)
            single, inner = [], []
            for _ in range(args.repeats):
                start = time.perf_counter()
                job = _wait(http, _submit(http, "evaluate", {}, gains=True), [], 0.1)
                single.append(time.perf_counter() - start)
                inner.append(job["wall_time"])
                assert job["state"] == "done" and job["exit_code"] == 0, job

            latencies: list[float] = []
            lock = threading.Lock()

            def one(kind: str, k: int) -> dict[str, Any]:
                local: list[float] = []
                with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60.0) as c:
                    if kind == "evaluate":
                        job_id = _submit(c, "evaluate", {}, gains=True)
                    else:
                        job_id = _submit(c, "design", {"axis": "pitch", "controller": "lqr", "seed": k}, gains=False)
                    job = _wait(c, job_id, local, 1.0)
                    job["n_artifacts"] = len(c.get(f"/api/jobs/{job_id}/artifacts").json())
                with lock:
                    latencies.extend(local)
                return job

            start = time.perf_counter()
            plan = [("evaluate", k) for k in range(args.evaluates)] + [("design", k) for k in range(args.designs)]
            with concurrent.futures.ThreadPoolExecutor(max_workers=len(plan)) as pool:
                jobs = list(pool.map(lambda p: one(*p), plan))
            load_wall = time.perf_counter() - start
            health = http.get("/api/health").json()
        finally:
            server.send_signal(signal.SIGTERM)
            server.wait(timeout=120)
            log.close()

    evaluates = [j for j in jobs if j["command"] == "evaluate"]
    designs = [j for j in jobs if j["command"] == "design"]
    ok_e = sum(j["state"] == "done" and j["exit_code"] == 0 for j in evaluates)
    ok_d = sum(j["state"] == "done" and j["exit_code"] == 0 and j["n_artifacts"] == 4 for j in designs)
    ids = {j["id"] for j in jobs}
    lat = sorted(latencies)
    med = statistics.median
    load = os.getloadavg()[0]
    print(f"machine: {os.cpu_count()} cores, load average {load:.1f} at the end; LocalCluster of {args.workers} workers")
    spread = f"{min(direct):.2f}-{max(direct):.2f}"
    print(f"direct `tune evaluate` (subprocess): median {med(direct):.2f} s of {args.repeats} ({spread})")
    print(f"one evaluate job via the API, POST to seen done: median {med(single):.2f} s; the command inside the job "
          f"(worker subprocess) {med(inner):.2f} s")  # fmt: skip
    print(f"API overhead per job: {med(single) - med(direct):+.2f} s ({med(single) / med(direct):.2f}x the direct run)")
    print(f"load: {len(evaluates)} evaluates + {len(designs)} designs at once: wall {load_wall:.0f} s; "
          f"{ok_e}/{len(evaluates)} evaluates and {ok_d}/{len(designs)} designs done with their files; "
          f"{len(ids)} distinct jobs; "
          f"store counts {health['jobs']}")  # fmt: skip
    p95 = lat[int(0.95 * (len(lat) - 1))]
    print(f"GET /api/jobs/<id> during the load: median {1000 * med(lat):.0f} ms, p95 {1000 * p95:.0f} ms over {len(lat)} polls")
    print(f"serve: {ok_e + ok_d} jobs done of {len(jobs)}, overhead {med(single) - med(direct):.2f} s per job")


if __name__ == "__main__":
    main()
