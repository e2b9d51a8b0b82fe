"""`tune submit`: a command line run by a running `tune serve`, its files downloaded as the command writes them."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from serving import run_main, serving

from support import REPO


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    with serving(tmp_path_factory.mktemp("serve"), workers=2) as url:
        yield url


def test_submit_excite_writes_what_tune_excite_writes(server: str, tmp_path: Path) -> None:
    args = ("excite", "--axis", "yaw", "--signal", "chirp", "--duration", "4")
    code, out, err = run_main("submit", "--server", server, *args, "--out", "remote.csv", cwd=tmp_path)
    assert code == 0, err
    assert "wrote remote.csv" in out and "../out" not in out
    assert run_main(*args, "--out", "local.csv", cwd=tmp_path)[0] == 0
    assert (tmp_path / "remote.csv").read_bytes() == (tmp_path / "local.csv").read_bytes()
    code, _, err = run_main("submit", "--server", server, *args, "--out", "remote.csv", cwd=tmp_path)
    assert code == 2 and "pass --force to overwrite" in err  # as tune excite: checked before the job is sent


def test_submit_no_wait_prints_the_job_id_on_stdout(server: str, tmp_path: Path) -> None:
    args = ("excite", "--axis", "roll", "--duration", "3", "--seed", "5")
    code, out, err = run_main("submit", "--server", server, "--no-wait", *args, "--out", "x.csv", cwd=tmp_path)
    assert code == 0, err
    (job_id,) = out.splitlines()
    assert f"tune: job {job_id} on {server}" in err
    assert httpx.get(f"{server}/api/jobs/{job_id}").json()["id"] == job_id


def test_submit_evaluate_gives_the_commands_exit_code(server: str) -> None:
    passing, failing = REPO / "tuner/examples/paper-lqr-ff-pitch.json", REPO / "tuner/examples/paper-pid-pitch.json"
    code, out, _ = run_main("submit", "--server", server, "evaluate", str(passing))
    assert code == 0 and "paper-lqr-ff-pitch.json" in out
    assert run_main("submit", "--server", server, "evaluate", str(failing))[0] == 1  # Table 3: the paper's PID fails


def test_submit_bad_input_is_the_clis_line_and_exit_2(server: str, tmp_path: Path) -> None:
    code, _, err = run_main("submit", "--server", server, "design", "--axis", "pitch", "--seed", "-1", cwd=tmp_path)
    assert code == 2
    local = run_main("design", "--axis", "pitch", "--seed", "-1", cwd=tmp_path)
    assert err.splitlines()[-1] == local[2].strip()
    code, _, err = run_main("submit", "--server", server, "design", "--frnt", "3", cwd=tmp_path)
    assert code == 2 and err.startswith("tune: error: option: --frnt") and len(err.splitlines()) == 1


def test_submit_identify_does_not_replace_a_users_file_at_the_fit_plots_path(server: str, tmp_path: Path) -> None:
    # a new user's trial: `tune submit identify` replaced their own notes, saved where the fit plot goes, without --force
    (tmp_path / "run.csv").write_text("t,u_pitch,pitch\n0.0,0.0,0.0\n")
    mine = tmp_path / "run-pitch-fit.png"
    mine.write_text("MY OWN NOTES")
    code, _, err = run_main("submit", "--server", server, "identify", "run.csv", "--axis", "pitch", cwd=tmp_path)
    assert code == 2 and "run-pitch-fit.png" in err and "pass --force to overwrite" in err, err
    assert mine.read_text() == "MY OWN NOTES"  # refused before the job was sent
