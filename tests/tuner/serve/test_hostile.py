"""The hostile trial of issue 22, request by request, on the real app (a real dask LocalCluster, the real commands).

Each case is one the trial found: a stored script, a cross-site write, a rebinding Host, wrong-shaped
requests that ran the wrong work, the five 500s, an argument injected by a file name, range errors
that became failed jobs, a dedup race; and the caps the service now has (queue, output, wall time).
"""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from serving import cli_error, wait_for

from support import REPO
from tuner.serve.app import Settings, create_app
from tuner.serve.store import JobStore
from tuner.serve.worker import Limits

ORIGIN = "http://127.0.0.1:8765"
PAYLOAD = '<img src=x onerror="document.title=\'xss\'"><script>document.title="xss"</script>'


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    """Loopback, no token, one worker; small caps so that each is reached by a small job."""
    settings = Settings(data=tmp_path_factory.mktemp("serve"), workers=1, max_queue=3,
                        limits=Limits(wall_time=600.0, output=40_000))  # fmt: skip
    with TestClient(create_app(settings), base_url=ORIGIN) as c:
        yield c


def form(options: dict[str, Any] | None = None, *files: tuple[str, str, bytes], **texts: str) -> list[tuple[str, Any]]:
    """A multipart form as curl -F sends it: the options, text fields, then (field, file name, bytes) uploads."""
    return [("options", (None, json.dumps(options or {}))), *((k, (None, v)) for k, v in texts.items()),
            *((f, (name, data)) for f, name, data in files)]  # fmt: skip


def rig_named(name: str) -> bytes:
    """The paper's rig file under another ``name``."""
    text = (REPO / "plant" / "rigs" / "paper.toml").read_text()
    return text.replace('name = "paper"', f"name = {json.dumps(name)}", 1).encode()


def test_write_and_every_output_name_are_the_commands_own_kinds(client: TestClient) -> None:
    log = ("log", "run.csv", b"t,u_pitch,pitch\n0.0,0.0,0.0\n")
    for name in ("report.html", "x.svg", ".toml", "rig.toml.html"):  # the stored XSS: identify --write report.html
        reply = client.post("/api/jobs/identify", files=form({"axis": "pitch", "write": name}, log))
        assert reply.status_code == 422 and "--write" in reply.json()["detail"] and ".toml" in reply.json()["detail"], name
    assert client.post("/api/jobs/identify", files=form({"axis": "x/../../a", "write": "r.toml"}, log)).status_code == 422
    for axis in ("../../../x", "pitch/../..", PAYLOAD):  # excite's output name is built from --axis: checked first
        reply = client.post("/api/jobs/excite", files=form({"axis": axis}))
        assert reply.status_code == 422 and reply.json()["detail"].startswith("option: --axis"), axis
    assert client.get("/api/health").json()["jobs"]["queued"] == 0


def test_an_artifact_is_an_attachment_of_an_allowed_type_in_a_sandbox(client: TestClient) -> None:
    reply = client.post("/api/jobs/excite", files=form({"axis": "pitch", "duration": 1, "seed": 41}))
    job = wait_for(client, reply.json()["job"]["id"])
    assert job["state"] == "done", job
    served = client.get(f"/api/jobs/{job['id']}/artifacts/excite-pitch-prbs.csv")
    assert served.status_code == 200
    assert served.headers["content-type"].startswith("text/plain")
    assert served.headers["content-disposition"].startswith("attachment")
    assert served.headers["x-content-type-options"] == "nosniff"
    assert served.headers["content-security-policy"].startswith("sandbox")
    page = client.get("/")
    assert "script-src 'self'" in page.headers["content-security-policy"] and page.headers["x-frame-options"] == "DENY"
    assert client.get("/docs").status_code == 404 and client.get("/redoc").status_code == 404  # no Swagger page from a CDN
    assert client.get("/openapi.json").status_code == 200


def test_a_cross_origin_write_is_refused_even_on_loopback(client: TestClient) -> None:
    before = client.get("/api/health").json()["jobs"]
    for headers in ({"Origin": "http://evil.example"}, {"Origin": "null"}, {"Sec-Fetch-Site": "cross-site"},
                    {"Sec-Fetch-Site": "same-site"}, {"Origin": "http://127.0.0.1:9999"}):  # fmt: skip
        reply = client.post("/api/jobs/excite", files=form({"axis": "yaw", "duration": 1}), headers=headers)
        assert reply.status_code == 403, (headers, reply.text)
        assert client.post("/api/jobs/20261221-000000-00000000/cancel", headers=headers).status_code == 403
        assert client.delete("/api/jobs/20261221-000000-00000000", headers=headers).status_code == 403
    assert client.get("/api/health").json()["jobs"] == before
    same = client.post("/api/jobs/excite", files=form({"axis": "yaw", "duration": 1}),
                       headers={"Origin": ORIGIN, "Sec-Fetch-Site": "same-origin"})  # fmt: skip
    assert same.status_code == 201, same.text  # the service's own page
    wait_for(client, same.json()["job"]["id"])


def test_a_host_the_server_is_not_bound_to_is_refused(client: TestClient) -> None:
    for host in ("attacker.example", "attacker.example:8765", "127.0.0.1.attacker.example", "192.0.2.7:8765", "",
                 "[::1]:8765"):  # fmt: skip
        reply = client.get("/api/jobs", headers={"Host": host})
        assert reply.status_code == 400 and "Host" in reply.json()["detail"], host
        assert client.post("/api/jobs/excite", files=form({"axis": "pitch"}), headers={"Host": host}).status_code == 400
    for host in ("127.0.0.1:8765", "localhost:8765", "127.0.0.1", "LOCALHOST"):
        assert client.get("/api/jobs?limit=1", headers={"Host": host}).status_code == 200, host


def test_wrong_shaped_requests_are_4xx_and_queue_nothing(client: TestClient) -> None:
    before = client.get("/api/health").json()["jobs"]
    as_json = client.post("/api/jobs/excite", json={"options": {"axis": "pitch"}})
    assert as_json.status_code == 415
    assert client.post("/api/jobs/excite", data={"options": json.dumps({"axis": "pitch"})}).status_code == 415
    assert client.post("/api/jobs/excite", content=b"axis=pitch", headers={"Content-Type": "text/plain"}).status_code == 415
    rig = rig_named("paper")
    cases = {
        "specs": form({"axis": "pitch"}, ("specs", "spec.toml", b"")),  # a misspelt file field
        "option": [("option", (None, json.dumps({"axis": "pitch"})))],  # a misspelt text field
        "two rigs": form({"axis": "pitch"}, ("rig", "a.toml", rig), ("rig", "b.toml", rig)),
        "two options": [("options", (None, "{}")), ("options", (None, "{}"))],
        "options as a file": [("options", ("o.json", b"{}"))],
        "rig as text": [("options", (None, "{}")), ("rig", (None, "paper"))],
        "fresh not a flag": form({"axis": "pitch"}, fresh="maybe"),
    }
    for what, fields in cases.items():
        command = "design" if "rig" in what or what == "specs" else "excite"
        reply = client.post(f"/api/jobs/{command}", files=fields)
        assert reply.status_code == 422, (what, reply.text)
        assert "Traceback" not in reply.text
    assert client.get("/api/health").json()["jobs"] == before


def test_the_five_500s_of_the_trial_are_4xx(client: TestClient) -> None:
    long = "a" * 300 + ".toml"
    reply = client.post("/api/jobs/design", files=form({"axis": "pitch"}, ("rig", long, rig_named("paper"))))
    assert reply.status_code == 422 and "255 bytes" in reply.json()["detail"], reply.text
    wide = "é" * 130 + ".json"  # 265 bytes in UTF-8, under 255 characters
    reply = client.post("/api/jobs/evaluate", files=form({}, ("gains", wide, b"{}")))
    assert reply.status_code == 422 and "255 bytes" in reply.json()["detail"], reply.text
    job = client.get("/api/jobs?limit=1&state=done").json()[0]
    for name in ("b" * 256, "b" * 256 + "/x", "x/" + "c" * 300, "d" * 4000):  # an artifact name component of 256+ bytes
        assert client.get(f"/api/jobs/{job['id']}/artifacts/{name}").status_code == 404, name[:20]


def test_an_upload_named_like_an_option_is_a_file_name(client: TestClient) -> None:
    gains = (REPO / "tuner/examples/paper-lqr-ff-pitch.json").read_bytes()
    reply = client.post("/api/jobs/evaluate", files=form({}, ("gains", "--nonlinear", gains)))
    assert reply.status_code == 201, reply.text
    job = reply.json()["job"]
    assert job["argv"][-2:] == ["--", "__nonlinear"]  # after --, and no leading dash: a file, never the flag
    done = wait_for(client, job["id"])
    assert done["state"] == "done" and done["exit_code"] == 0, done  # the paper's LQR-FF passes (tune evaluate)


@pytest.mark.parametrize(
    ("command", "options", "cli"),
    [
        ("design", {"axis": "pitch", "settling": -1}, ("design", "--axis", "pitch", "--settling", "-1")),
        ("design", {"axis": "pitch", "settling": "nan"}, ("design", "--axis", "pitch", "--settling", "nan")),
        ("excite", {"axis": "pitch", "amplitude": -1e308}, ("excite", "--axis", "pitch", "--amplitude", "-1e+308")),
        ("excite", {"axis": "pitchh"}, ("excite", "--axis", "pitchh")),
        ("excite", {"axis": "pitch", "signal": "sine"}, ("excite", "--axis", "pitch", "--signal", "sine")),
    ],
)
def test_a_range_needing_no_rig_is_checked_before_queueing(
    client: TestClient, tmp_path: Path, command: str, options: dict[str, Any], cli: tuple[str, ...]
) -> None:
    before = client.get("/api/health").json()["jobs"]
    reply = client.post(f"/api/jobs/{command}", files=form(options))
    assert reply.status_code == 422, reply.text
    if "nan" not in options.values():
        assert reply.json()["detail"] == cli_error(*cli, cwd=tmp_path)  # the CLI's own check, before any work
    assert client.get("/api/health").json()["jobs"] == before
    assert client.post(f"/api/jobs/{command}", files=form({**options, "seed": float("nan")} | {})).status_code == 422


def test_identical_submissions_in_a_burst_make_one_job(client: TestClient) -> None:
    replies: list[Any] = []

    def send() -> None:
        replies.append(client.post("/api/jobs/excite", files=form({"axis": "roll", "duration": 2, "seed": 77})))

    threads = [threading.Thread(target=send) for _ in range(8)]  # as many as the service receives at once
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(r.status_code for r in replies) == [200] * 7 + [201], [r.text for r in replies]
    assert len({r.json()["job"]["id"] for r in replies}) == 1
    wait_for(client, replies[0].json()["job"]["id"])


def test_an_output_over_the_cap_fails_the_job_and_is_not_kept(client: TestClient) -> None:
    reply = client.post("/api/jobs/excite", files=form({"axis": "yaw", "signal": "chirp", "duration": 600}))  # 1.1 MB
    job = wait_for(client, reply.json()["job"]["id"])
    assert job["state"] == "failed" and "output limit of 40000 bytes" in job["error"], job
    assert client.get(f"/api/jobs/{job['id']}/artifacts").json() == []


def test_a_sweep_whose_samples_csv_cannot_fit_the_output_cap_is_422(client: TestClient) -> None:
    gains = ("gains", "g.json", (REPO / "tuner/examples/paper-pi-yaw.json").read_bytes())
    reply = client.post("/api/jobs/sweep", files=form({"samples": 100_000_000}, gains))  # the trial's 18 GB samples.csv
    assert reply.status_code == 422 and reply.json()["detail"].startswith("option: --samples = 100000000: expected at most")
    # without samples.csv the sweep is bounded by its wall time, not its output
    assert client.post("/api/jobs/sweep", files=form({"samples": 8, "samples-csv": True}, gains)).status_code == 201


def test_the_queue_cap_is_a_429(client: TestClient) -> None:
    ids = []
    for seed in range(5):  # one worker, a queue of 3: a design runs, three wait, the next is refused
        reply = client.post("/api/jobs/design", files=form({"axis": "pitch", "controller": "pid", "seed": 900 + seed}))
        if reply.status_code == 429:
            assert "--max-queue" in reply.json()["detail"] and reply.headers["retry-after"]
            break
        assert reply.status_code == 201, reply.text
        ids.append(reply.json()["job"]["id"])
    else:
        raise AssertionError("five designs on one worker were all queued past a cap of 3")
    for job_id in ids:
        assert client.post(f"/api/jobs/{job_id}/cancel").status_code == 200
    for job_id in ids:
        assert wait_for(client, job_id, timeout=120)["state"] == "cancelled"


def test_delete_removes_a_finished_job_and_refuses_an_active_one(client: TestClient, tmp_path: Path) -> None:
    reply = client.post("/api/jobs/excite", files=form({"axis": "pitch", "duration": 1, "seed": 55}))
    job_id = reply.json()["job"]["id"]
    active = client.delete(f"/api/jobs/{job_id}")
    finished = wait_for(client, job_id)
    assert finished["state"] == "done"
    metrics = client.get("/metrics").text
    counts = client.get("/api/health").json()["jobs"]
    for state, n in counts.items():
        assert f'quadtune_jobs{{state="{state}"}} {n}\n' in metrics
    assert f"quadtune_queue_depth {counts['queued']}\n" in metrics
    done = [j for j in client.get("/api/jobs?limit=1000&state=done").json() if j["command"] == "excite"]
    assert f'quadtune_job_duration_seconds_count{{command="excite",state="done"}} {len(done)}\n' in metrics
    failed = [j for j in client.get("/api/jobs?limit=1000&state=failed").json() if j["command"] == "excite"]
    assert (f'quadtune_job_failures{{command="excite"}} {len(failed)}\n' in metrics) == bool(failed)

    assert active.status_code in (200, 409)  # 409 while it was queued or running
    if active.status_code == 409:
        assert client.delete(f"/api/jobs/{job_id}").status_code == 200
    assert client.get(f"/api/jobs/{job_id}").status_code == 404
    assert client.get(f"/api/jobs/{job_id}/artifacts").status_code == 404


def test_retention_lists_only_jobs_finished_before_the_cutoff(tmp_path: Path) -> None:
    store = JobStore(tmp_path / "jobs.sqlite")
    old, _ = store.create("excite", {}, ["excite"], {}, "a")
    new, _ = store.create("excite", {}, ["excite"], {}, "b")
    running, _ = store.create("excite", {}, ["excite"], {}, "c")
    for job in (old, new, running):
        store.start(job.id)
    store.finish(old.id, "done", exit_code=0)
    cutoff = store.get(old.id).finished + 1e-6  # type: ignore[union-attr]
    store.finish(new.id, "failed", exit_code=2)
    assert store.finished_before(cutoff) == [old.id]
    assert store.delete(old.id) and not store.delete(running.id)
    again, created = store.create("excite", {}, ["excite"], {}, "b")  # a failed job answers no submission
    assert created and again.id != new.id
