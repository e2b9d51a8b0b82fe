"""`tune submit`: a command line run by a running `tune serve`, its files downloaded as the command writes them."""

from __future__ import annotations

import signal
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
from serving import free_port, run_main, start_server

from support import REPO


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    where = tmp_path_factory.mktemp("serve")
    port = free_port()
    proc = start_server(where / "store", port, "--workers", "2", log=where / "serve.log")
    yield f"http://127.0.0.1:{port}"
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()


def test_submit_excite_writes_what_tune_excite_writes(server: str, tmp_path: Path) -> None:
    args = ("excite", "--axis", "yaw", "--signal", "chirp", "--duration", "4")
    code, out, err = run_main("submit", "--server", server, *args, "--out", "remote.csv", cwd=tmp_path)
    assert code == 0, err
    assert "wrote remote.csv" in out and "../out" not in out
    assert run_main(*args, "--out", "local.csv", cwd=tmp_path)[0] == 0
    assert (tmp_path / "remote.csv").read_bytes() == (tmp_path / "local.csv").read_bytes()
    code, _, err = run_main("submit", "--server", server, *args, "--out", "remote.csv", cwd=tmp_path)
    assert code == 2 and "pass --force to overwrite" in err  # as tune excite: checked before the job is sent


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
