"""The service's API against the real app, a real dask LocalCluster and the real `tune` commands (httpx)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from serving import cli_error, run_main, wait_for

from support import REPO
from tuner.serve.app import Settings, create_app

EXAMPLES = REPO / "tuner" / "examples"


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    """The app on a LocalCluster of two workers (its lifespan starts and stops the cluster)."""
    app = create_app(Settings(data=tmp_path_factory.mktemp("serve"), workers=2))
    with TestClient(app, base_url="http://127.0.0.1:8765") as c:
        yield c


def submit(client: TestClient, command: str, options: dict[str, Any] | None = None, **fields: Any) -> Any:
    """A multipart form, as curl -F and the page send it."""
    files: list[tuple[str, Any]] = [("options", (None, json.dumps(options or {})))]
    for name, value in fields.items():
        if name in ("fresh", "from_job"):
            files.append((name, (None, str(value).lower() if isinstance(value, bool) else value)))
        else:
            files += [(name, (p.name, p.read_bytes())) for p in (value if isinstance(value, list) else [value])]
    return client.post(f"/api/jobs/{command}", files=files)


def test_an_excite_job_writes_the_file_tune_excite_writes(client: TestClient, tmp_path: Path) -> None:
    reply = submit(client, "excite", {"axis": "pitch", "signal": "prbs", "duration": 5, "seed": 3})
    assert reply.status_code == 201, reply.text
    job = wait_for(client, reply.json()["job"]["id"])
    assert job["state"] == "done" and job["exit_code"] == 0, job
    assert job["started"] >= job["created"] and job["finished"] >= job["started"]
    (artifact,) = client.get(f"/api/jobs/{job['id']}/artifacts").json()
    assert artifact["path"] == "excite-pitch-prbs.csv"  # the CLI's default name
    code, _, err = run_main("excite", "--axis", "pitch", "--signal", "prbs", "--duration", "5", "--seed", "3", cwd=tmp_path)
    assert code == 0, err
    assert client.get(artifact["url"]).content == (tmp_path / "excite-pitch-prbs.csv").read_bytes()
    assert "wrote" in client.get(f"/api/jobs/{job['id']}/log/stdout").text


def test_identical_inputs_are_answered_from_the_store(client: TestClient) -> None:
    first = submit(client, "excite", {"axis": "yaw", "duration": 2})
    assert first.status_code == 201
    same = submit(client, "excite", {"duration": 2, "axis": "yaw", "seed": 0, "signal": "prbs"})  # the defaults, spelled out
    assert same.status_code == 200 and same.json()["cached"] and same.json()["job"]["id"] == first.json()["job"]["id"]
    again = submit(client, "excite", {"axis": "yaw", "duration": 2}, fresh=True)
    assert again.status_code == 201 and again.json()["job"]["id"] != first.json()["job"]["id"]
    other = submit(client, "excite", {"axis": "yaw", "duration": 2, "seed": 1})
    assert other.status_code == 201 and other.json()["job"]["key"] != first.json()["job"]["key"]
    for reply in (first, again, other):
        assert wait_for(client, reply.json()["job"]["id"])["state"] == "done"


def test_evaluate_of_the_papers_designs_says_what_table_3_found(client: TestClient) -> None:
    """The paper's PID and LQR fail the spec (Table 3: overshoot, settling on the rig): exit 1, a done job, as `tune evaluate`."""
    paths = sorted(EXAMPLES.glob("paper-*-pitch.json"))
    job = wait_for(client, submit(client, "evaluate", gains=paths).json()["job"]["id"])
    assert job["state"] == "done" and job["exit_code"] == 1, job
    table = client.get(f"/api/jobs/{job['id']}/log/stdout").text
    code, direct, _ = run_main("evaluate", *map(str, paths))
    assert code == 1
    for p in paths:
        assert p.name in table
    # the table's figures are the CLI's, whatever the width: compare the numbers of each file's row
    def numbers(text: str, name: str) -> list[str]:
        row = next(line for line in text.splitlines() if name in line)
        return [w for w in row.replace("│", " ").split() if any(ch.isdigit() for ch in w) and name not in w]
    for p in paths:
        assert numbers(table, p.name) == numbers(direct, p.name)


def test_ten_concurrent_jobs_all_end_done_with_their_own_result(client: TestClient) -> None:
    """A small load (benchmarks/serve.py runs 50 evaluates and 5 designs): ten jobs at once, nothing lost or mixed up."""
    ids = [submit(client, "excite", {"axis": "roll", "duration": 1, "seed": 100 + k}).json()["job"]["id"] for k in range(10)]
    assert len(set(ids)) == 10
    jobs = [wait_for(client, i) for i in ids]
    assert [j["state"] for j in jobs] == ["done"] * 10
    profiles = {client.get(f"/api/jobs/{i}/artifacts/excite-roll-prbs.csv").content for i in ids}
    assert len(profiles) == 10  # ten seeds, ten different PRBS
    listed = {j["id"] for j in client.get("/api/jobs?limit=1000").json()}
    assert set(ids) <= listed
    assert client.get("/api/health").json()["jobs"]["done"] >= 10


def test_bad_input_is_a_422_with_the_clis_line(client: TestClient, tmp_path: Path) -> None:
    bad_seed = submit(client, "design", {"seed": "abc"})
    assert bad_seed.status_code == 422
    assert bad_seed.json()["detail"].split(" (see")[0] == cli_error("design", "--seed", "abc").split(" (see")[0]
    rig = tmp_path / "my-rig.toml"
    rig.write_text('name = "x"\nsample_time = 0.01\nu_max = 50.0\n[params]\ninertia = -1.0\n')
    bad_rig = submit(client, "design", {"axis": "pitch"}, rig=rig)
    assert bad_rig.status_code == 422
    assert bad_rig.json()["detail"] == cli_error("design", "--axis", "pitch", "--rig", "my-rig.toml", cwd=tmp_path)
    unknown = submit(client, "design", {"frnot": 3})
    assert unknown.status_code == 422 and unknown.json()["detail"].startswith("option: --frnot = 3: expected one of")
    log = tmp_path / "run.csv"
    log.write_text("t,u_pitch\n0,1\n")
    bad_log = submit(client, "identify", {"axis": "pitch"}, log=log)  # a run log is read by the command, in the worker
    assert bad_log.status_code == 201
    failed = wait_for(client, bad_log.json()["job"]["id"])
    assert failed["state"] == "failed" and failed["exit_code"] == 2
    assert failed["error"] == cli_error("identify", "run.csv", "--axis", "pitch", cwd=tmp_path)
    for reply in (bad_seed, bad_rig, unknown, client.post("/api/jobs/design", files={"options": (None, "{not json")})):
        assert reply.status_code == 422 and "Traceback" not in reply.text
    assert client.post("/api/jobs/deploy").status_code == 404  # no command that moves a rig


def test_a_check_of_the_commands_body_fails_the_job_with_its_line(client: TestClient, tmp_path: Path) -> None:
    """--axis is checked before the job is queued (a 422, the CLI's line); --settling below the minimum-time bound
    needs the rig, so `tune design` checks it in its body: the job fails (not a 500) with the CLI's line."""
    early = submit(client, "design", {"axis": "pitchh"})
    assert early.status_code == 422 and early.json()["detail"] == cli_error("design", "--axis", "pitchh", cwd=tmp_path)
    job = wait_for(client, submit(client, "design", {"axis": "pitch", "settling": 0.05}).json()["job"]["id"])
    assert job["state"] == "failed" and job["exit_code"] == 2
    local = cli_error("design", "--axis", "pitch", "--settling", "0.05", "--out", str(tmp_path / "never"))
    assert job["error"] == local


def test_cancel_stops_a_running_design(client: TestClient) -> None:
    job_id = submit(client, "design", {"axis": "pitch", "controller": "pid", "seed": 7}).json()["job"]["id"]
    wait_for(client, job_id, ("running",))
    assert client.post(f"/api/jobs/{job_id}/cancel").status_code == 200
    job = wait_for(client, job_id, timeout=60.0)
    assert job["state"] == "cancelled", job
    assert client.get(f"/api/jobs/{job_id}/artifacts").json() == []  # tune design writes nothing when interrupted
    again = submit(client, "design", {"axis": "pitch", "controller": "pid", "seed": 7})
    assert again.status_code == 201  # a cancelled job is not answered from the store
    assert client.post(f"/api/jobs/{again.json()['job']['id']}/cancel").json()["state"] in ("cancelled", "running")


def test_the_openapi_schema_lists_the_routes(client: TestClient) -> None:
    paths = client.get("/openapi.json").json()["paths"]
    assert {"/api/jobs", "/api/jobs/{command}", "/api/jobs/{job_id}", "/api/jobs/{job_id}/cancel",
            "/api/jobs/{job_id}/artifacts/{path}"} <= set(paths)  # fmt: skip
    assert client.get("/").status_code == 200 and "<script" in client.get("/").text


def test_a_sweep_job_gives_the_yield_tune_sweep_gives(client: TestClient, tmp_path: Path) -> None:
    path = EXAMPLES / "paper-lqr-ff-pitch.json"
    options = {"samples": 200, "seed": 5, "samples-csv": False}
    job = wait_for(client, submit(client, "sweep", options, gains=[path]).json()["job"]["id"])
    assert job["state"] == "done", job
    names = {a["path"] for a in client.get(f"/api/jobs/{job['id']}/artifacts").json()}
    assert "summary.json" in names and "samples.csv" not in names and any(n.endswith(".png") for n in names)
    served = client.get(f"/api/jobs/{job['id']}/artifacts/summary.json").json()
    out = str(tmp_path / "s")
    code, _, err = run_main("sweep", str(path), "--samples", "200", "--seed", "5", "--no-samples-csv", "--out", out)
    assert code == job["exit_code"], err
    direct = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert [d["yield"] for d in served["designs"]] == [d["yield"] for d in direct["designs"]]
    assert served["designs"][0]["worst"] == direct["designs"][0]["worst"]
