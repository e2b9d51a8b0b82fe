"""Outputs written whole or not at all (tuner.outputs): per file, per directory, and under a real SIGINT.

The interrupt tests run the helper in a child process that sends itself SIGINT in the middle of a
set, so the signal lands at a known point; what is on disk afterwards is then checked from outside.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from plant.errors import InputError
from tuner import outputs
from tuner.outputs import DirectoryOutput, FileOutput

ROOT = Path(__file__).resolve().parents[2]


def _txt(name: str) -> bool:
    return name.endswith(".txt")


def _old_set(directory: Path) -> dict[str, bytes]:
    directory.mkdir(parents=True)
    (directory / "a.txt").write_text("old a")
    (directory / "b.txt").write_text("old b")
    (directory / "gone.txt").write_text("old only")
    return _contents(directory)


def _contents(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir()) if p.is_file()}


def _child(script: str, *args: str | Path) -> subprocess.CompletedProcess[str]:
    code = "import os, signal, sys, time\nfrom pathlib import Path\nfrom tuner import outputs\n" + textwrap.dedent(script)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True, env=env, timeout=60, check=False
    )


def test_a_directory_is_replaced_whole_only_when_the_new_set_is_complete(tmp_path: Path) -> None:
    out = tmp_path / "out"
    _old_set(out)
    mode = out.stat().st_mode
    target = DirectoryOutput(out, force=True, ours=_txt, command="test")
    with target.staged() as stage:
        assert stage.parent == tmp_path and stage.name.startswith(".out.") and stage.name.endswith(".partial")
        (stage / "a.txt").write_text("new a")
        assert (out / "a.txt").read_text() == "old a"  # the old set untouched while the new one is written
    assert _contents(out) == {"a.txt": b"new a"}  # the new set alone: nothing of the old one left beside it
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"] and out.stat().st_mode == mode
    assert target.entry.written


def test_a_failure_while_writing_leaves_the_old_set_and_nothing_beside_it(tmp_path: Path) -> None:
    out = tmp_path / "out"
    before = _old_set(out)
    target = DirectoryOutput(out, force=True, ours=_txt, command="test")
    with pytest.raises(RuntimeError), target.staged() as stage:
        (stage / "a.txt").write_text("new a")
        raise RuntimeError("the plot failed")
    assert _contents(out) == before and sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    assert outputs.interrupted_line().endswith(f"{out}/ still holds the previous set")


def test_a_new_directory_and_its_parents_are_created_only_when_complete(tmp_path: Path) -> None:
    out = tmp_path / "a" / "b" / "out"
    target = DirectoryOutput(out, force=False, ours=_txt, command="test")
    with pytest.raises(RuntimeError), target.staged() as stage:
        (stage / "a.txt").write_text("new")
        raise RuntimeError
    assert list(tmp_path.iterdir()) == []  # the parents made for it went with it
    with DirectoryOutput(out, force=False, ours=_txt, command="test").staged() as stage:
        (stage / "a.txt").write_text("new")
    assert _contents(out) == {"a.txt": b"new"}


def test_a_symbolic_link_to_the_directory_is_kept_and_its_target_replaced(tmp_path: Path) -> None:
    real = tmp_path / "real"
    _old_set(real)
    (tmp_path / "link").symlink_to(real)
    with DirectoryOutput(tmp_path / "link", force=True, ours=_txt, command="test").staged() as stage:
        (stage / "a.txt").write_text("new")
    assert (tmp_path / "link").is_symlink() and _contents(real) == {"a.txt": b"new"}


@pytest.mark.parametrize(
    ("extra", "says"),
    [
        (
            "notes.md",
            "notes.md: expected only files test writes in its output directory, which it replaces whole",
        ),
        ("sub/", "sub: expected only files test writes"),
    ],
)
def test_a_directory_holding_anything_else_is_refused_even_with_force(tmp_path: Path, extra: str, says: str) -> None:
    out = tmp_path / "out"
    before = _old_set(out)
    p = out / extra.rstrip("/")
    p.mkdir() if extra.endswith("/") else p.write_text("mine")
    for force in (False, True):
        with pytest.raises(InputError) as err:
            DirectoryOutput(out, force=force, ours=_txt, command="test")
        assert str(err.value).startswith(f"{out}/" + says.format(p=p))
    assert {k: v for k, v in _contents(out).items() if k != p.name} == before and p.exists()


def test_a_previous_set_needs_force_but_an_empty_directory_does_not(tmp_path: Path) -> None:
    out = tmp_path / "out"
    _old_set(out)
    with pytest.raises(InputError) as err:
        DirectoryOutput(out, force=False, ours=_txt, command="test")
    # the message names the directory the user gave, not one file in it
    held = len(list(out.iterdir()))
    says = f"{out}: (directory) = '{out}': expected a directory without earlier output (it holds {held} files"
    assert str(err.value).startswith(says)
    assert "a.txt" in str(err.value) and str(err.value).endswith("pass --force to replace the set)")
    empty = tmp_path / "empty"
    empty.mkdir()
    with DirectoryOutput(empty, force=False, ours=_txt, command="test").staged() as stage:
        (stage / "a.txt").write_text("new")
    assert _contents(empty) == {"a.txt": b"new"}


def test_the_current_directory_and_its_parents_are_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    for out in (Path("."), here, tmp_path, Path("..")):
        with pytest.raises(InputError, match="a directory other than the current one or its parents"):
            DirectoryOutput(out, force=True, ours=_txt, command="test")


def test_a_file_is_replaced_whole_keeping_its_permissions(tmp_path: Path) -> None:
    path = tmp_path / "fit.png"
    path.write_text("old")
    path.chmod(0o640)
    output = FileOutput(path, force=True)
    with pytest.raises(RuntimeError), output.staged() as partial:
        partial.write_text("half")
        assert partial.suffix == ".png" and partial.parent == tmp_path  # writers that go by the suffix still work
        raise RuntimeError
    assert path.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["fit.png"]
    output.write_text("new")
    assert path.read_text() == "new" and path.stat().st_mode & 0o777 == 0o640
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fit.png"]


@pytest.mark.parametrize(
    ("make", "force", "says"),
    [
        ("file", False, "expected a path that does not exist yet (pass --force to overwrite)"),
        ("dir", True, "expected a file to write, not a directory"),
        ("fifo", True, "expected a regular file to replace (not a device, pipe or socket)"),
        ("no-parent", True, "expected a path in an existing directory"),
    ],
)
def test_a_file_output_is_refused_before_any_work(tmp_path: Path, make: str, force: bool, says: str) -> None:
    path = tmp_path / "x.csv"
    if make == "file":
        path.write_text("mine")
    elif make == "dir":
        path.mkdir()
    elif make == "fifo":
        os.mkfifo(path)
    else:
        path = tmp_path / "missing" / "x.csv"
    with pytest.raises(InputError, match=re.escape(says)):
        FileOutput(path, force=force)
    if make == "file":
        assert path.read_text() == "mine"


def test_sigint_in_the_middle_of_a_set_leaves_the_old_set(tmp_path: Path) -> None:
    out = tmp_path / "out"
    before = _old_set(out)
    done = _child(
        """
        target = outputs.DirectoryOutput(Path(sys.argv[1]), force=True, ours=lambda n: n.endswith(".txt"), command="t")
        try:
            with target.staged() as stage:
                (stage / "a.txt").write_text("new a")
                os.kill(os.getpid(), signal.SIGINT)  # a real Ctrl-C, half-way through the set
                time.sleep(5)
                (stage / "b.txt").write_text("new b")
        except KeyboardInterrupt:
            print(outputs.interrupted_line())
            sys.exit(130)
        """,
        out,
    )
    assert done.returncode == 130, done.stderr
    assert done.stdout.strip() == f"interrupted: nothing written; {out}/ still holds the previous set"
    assert _contents(out) == before and sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_sigint_in_the_middle_of_a_file_leaves_the_old_file(tmp_path: Path) -> None:
    path = tmp_path / "profile.csv"
    path.write_text("old\n")
    done = _child(
        """
        output = outputs.FileOutput(Path(sys.argv[1]), force=True)
        try:
            with output.staged() as partial, partial.open("w") as f:
                f.write("half of the new")
                f.flush()
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(5)
        except KeyboardInterrupt:
            print(outputs.interrupted_line())
            sys.exit(130)
        """,
        path,
    )
    assert done.returncode == 130, done.stderr
    assert done.stdout.strip() == f"interrupted: nothing written; {path} kept as it was"
    assert path.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == ["profile.csv"]


def test_a_sigint_while_signals_are_held_is_raised_when_the_block_ends(tmp_path: Path) -> None:
    # what keeps the two renames of the swap together: an interrupt then waits for them to finish
    done = _child(
        """
        from tuner.outputs import _signals_held
        try:
            with _signals_held():
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.2)
                print("held", flush=True)
            print("not reached")
        except KeyboardInterrupt:
            sys.exit(130)
        """
    )
    assert done.returncode == 130 and done.stdout == "held\n", done.stdout + done.stderr


def test_an_interrupted_line_names_what_was_written_and_what_was_kept(tmp_path: Path) -> None:
    outputs.reset()
    (tmp_path / "old.toml").write_text("x")
    rig = FileOutput(tmp_path / "old.toml", force=True)
    png = FileOutput(tmp_path / "fit.png", force=False)
    rig.write_text("new")
    outputs.note("the rig was stopped safely")
    assert outputs.interrupted_line() == (
        f"interrupted: wrote {tmp_path / 'old.toml'}; {png.target} not written; the rig was stopped safely"
    )
    outputs.reset()
    assert outputs.interrupted_line() == "interrupted: nothing written"


def test_an_interrupt_inside_a_staged_set_speaks_of_the_set_not_of_its_files(tmp_path: Path) -> None:
    # found by a CI run: a Ctrl-C while design wrote a gain file into its staged set named the hidden file as "not written"
    outputs.reset()
    out = tmp_path / "gains"
    with DirectoryOutput(out, force=False, ours=_txt, command="test").staged() as partial:
        FileOutput(partial / "a.txt", force=False).write_text("half")
        line = outputs.interrupted_line()
    assert line == f"interrupted: nothing written; {out}/ not created", line
    outputs.reset()


def test_a_file_put_into_the_directory_during_the_run_is_kept_and_so_is_the_new_set(tmp_path: Path) -> None:
    out = tmp_path / "out"
    before = _old_set(out)
    with pytest.raises(InputError) as err, DirectoryOutput(out, force=True, ours=_txt, command="test").staged() as stage:
        (stage / "a.txt").write_text("new a")
        (out / "notes.md").write_text("the user's, written while the run went on")
    said = str(err.value)
    assert said.startswith(f"{out / 'notes.md'}: ") and "appeared during the run" in said
    assert _contents(out) == {**before, "notes.md": b"the user's, written while the run went on"}  # nothing replaced
    (kept,) = (p for p in tmp_path.iterdir() if p.name.startswith("out.new-"))
    assert str(kept) in said and (kept / "a.txt").read_text() == "new a"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no hidden staging left behind
