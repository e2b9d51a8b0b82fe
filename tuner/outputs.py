"""Outputs written whole or not at all: staged beside their target and renamed into place once complete.

A reader of a target sees the old content or the new, never a mix or a half-written file:

- a **file** (:class:`FileOutput`) is written to a hidden ``.NAME.XXXXXXXX.partial.SUFFIX`` in the
  same directory (the suffix kept, so that writers that go by it, such as matplotlib, still work)
  and renamed over ``NAME`` when complete (``os.replace``, atomic on one file system);
- a **directory** of outputs (:class:`DirectoryOutput`, `tune design --out`, `tune sweep --out`) is
  written whole into a hidden sibling ``.NAME.XXXXXXXX.partial``; when it is complete the old
  directory, if any, is renamed aside, the new one renamed to ``NAME``, and the old one removed.
  SIGINT and SIGTERM are held back for those renames so that an interrupt cannot land between them.
  A directory is replaced whole, so it may hold only what its command writes: anything else in it
  is refused before any work, ``--force`` or not (nothing a user put there is deleted).

Whatever fails or is interrupted before the rename removes its staging copy and leaves the target
as it was. A process killed outright (SIGKILL, power loss) can leave a hidden ``*.partial`` beside
the target, never a partial file under the target's name.

Every output a command declares is kept in a ledger with what became of it, so that an interrupted
command says in one line what it kept (:func:`interrupted_line`, printed by ``tune``'s ``main``).
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import stat
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from plant.errors import InputError

__all__ = ["DirectoryOutput", "Entry", "FileOutput", "declare", "interrupted_line", "note", "reset"]


# ---------------------------------------------------------------------- the ledger


@dataclass
class Entry:
    """One declared output: where it goes (as the user named it) and what became of it."""

    shown: str
    directory: bool
    existed: bool  #: there was something under the target's name when it was declared
    written: bool = False  #: the new content is in place

    def sentence(self) -> str:
        """What an interrupted command says about this output."""
        name = self.shown.rstrip("/") + "/" if self.directory else self.shown
        if self.written:
            return f"wrote {name}"
        if self.directory:
            return f"{name} still holds the previous set" if self.existed else f"{name} not created"
        return f"{name} kept as it was" if self.existed else f"{name} not written"


_ledger: list[Entry | str] = []
_staging: set[Path] = set()
"""Directories being written by :meth:`DirectoryOutput.staged`: their directory's entry speaks for the files in them."""


def declare(target: Path, *, directory: bool = False) -> Entry:
    """Record an output the running command is going to write; the caller sets ``written`` once it is in place."""
    entry = Entry(str(target), directory, os.path.lexists(target))
    _ledger.append(entry)
    return entry


def note(text: str) -> None:
    """Record a fact an interrupted command should report, e.g. that the rig was stopped safely."""
    _ledger.append(text)


def reset() -> None:
    """Forget every declared output and note (a new command starts)."""
    _ledger.clear()


def interrupted_line() -> str:
    """One line saying what an interrupted command kept.

    Example: ``interrupted: nothing written; gains/ still holds the previous set``.
    """
    parts = [e if isinstance(e, str) else e.sentence() for e in _ledger]
    if not any(isinstance(e, Entry) and e.written for e in _ledger):
        parts.insert(0, "nothing written")
    return "interrupted: " + "; ".join(dict.fromkeys(parts))  # a target declared twice is said once


# ---------------------------------------------------------------------- files


class FileOutput:
    """One output file, replaced only once its new content is complete.

    Refuses (:class:`InputError`) when ``target`` is a directory, exists and ``force`` is not set,
    is not a regular file (a device, pipe or socket is not replaced), or (unless ``make_parents``)
    its directory does not exist. A symbolic link is followed: the file it names is replaced.
    ``flag`` names the option that allows replacing, for the message.
    """

    def __init__(self, target: Path, *, force: bool, flag: str = "--force", make_parents: bool = False) -> None:
        self.target = target
        where = str(target)
        if target.is_dir():
            raise InputError(where, "(file)", where, "a file to write, not a directory")
        if target.exists() and not force:
            raise InputError(where, "(file)", where, f"a path that does not exist yet (pass {flag} to overwrite)")
        if target.exists() and not target.is_file():
            raise InputError(where, "(file)", where, "a regular file to replace (not a device, pipe or socket)")
        if not make_parents and not target.absolute().parent.is_dir():
            raise InputError(where, "(file)", where, "a path in an existing directory")
        # a file of a set being staged is the set's business: the ledger says what became of the directory
        parent = target.absolute().parent.resolve()
        inside_set = any(p in _staging for p in (parent, *parent.parents))
        self.entry = Entry(where, False, False) if inside_set else declare(target)

    @contextlib.contextmanager
    def staged(self) -> Iterator[Path]:
        """A fresh path beside the target for the block to write; it takes the target's name when the block ends without error."""
        real = self.target.resolve()
        real.parent.mkdir(parents=True, exist_ok=True)
        partial = _fresh_name(real)
        try:
            yield partial
            if real.exists():
                os.chmod(partial, stat.S_IMODE(real.stat().st_mode))  # the replacement keeps the file's permissions
            with _signals_held():
                os.replace(partial, real)
                self.entry.written = True
        finally:
            with contextlib.suppress(FileNotFoundError):
                partial.unlink()

    def write_text(self, text: str) -> Path:
        """Write ``text`` whole; the target (as given)."""
        with self.staged() as partial:
            partial.write_text(text)
        return self.target


def _fresh_name(real: Path) -> Path:
    """A hidden name beside ``real`` that nothing has; not created, so that writers that refuse an existing file work."""
    while True:
        partial = real.with_name(f".{real.stem}.{secrets.token_hex(4)}.partial{real.suffix}")
        if not os.path.lexists(partial):
            return partial


# ---------------------------------------------------------------------- directories


class DirectoryOutput:
    """A directory of outputs, replaced whole: the old set stays until the new one is complete.

    Refused (:class:`InputError`, before any work): a target that is not a directory; the current
    directory or one of its parents (it would be renamed from under the shell); a directory holding
    anything ``ours`` does not recognise as a file this command writes (it would be deleted with
    the old set); a directory holding a previous set when ``force`` is not set. An empty directory
    is replaced without ``force``: nothing is lost. A symbolic link is followed: the directory it
    names is replaced and the link kept.

    Parameters
    ----------
    target : the output directory, as the user named it
    force : replace a previous set
    ours : whether a file name is one this command writes (checked on every entry of the target)
    command : the command's name for messages, e.g. ``"tune design"``
    """

    def __init__(self, target: Path, *, force: bool, ours: Callable[[str], bool], command: str) -> None:
        self.target = target
        where = str(target)
        if os.path.lexists(target) and not target.is_dir():
            raise InputError(where, "(directory)", where, "a directory for the outputs, or a path not yet there")
        real = target.resolve()
        if real == Path.cwd().resolve() or real in Path.cwd().resolve().parents:
            expected = f"a directory other than the current one or its parents ({command} replaces it whole)"
            raise InputError(where, "(directory)", where, expected)
        if target.is_dir():
            entries = sorted(target.iterdir())
            foreign = _foreign(target, ours)
            if foreign is not None:
                raise InputError(
                    str(foreign), "(file)", str(foreign),
                    f"only files {command} writes in its output directory, which it replaces whole "
                    "(move this one away, or choose another directory)",
                )  # fmt: skip
            if entries and not force:
                held = f"{len(entries)} file{'s' if len(entries) > 1 else ''} of an earlier {command}, e.g. {entries[0].name}"
                expected = f"a directory without earlier output (it holds {held}; pass --force to replace the set)"
                raise InputError(where, "(directory)", where, expected)
        self._ours, self._command = ours, command
        self.entry = declare(target, directory=True)

    @contextlib.contextmanager
    def staged(self) -> Iterator[Path]:
        """A fresh directory beside the target to write the whole set into; it replaces the target when the block ends.

        Parent directories created for it are removed again if the block fails and they are still empty.
        """
        real = self.target.resolve()
        created = [p for p in (real.parent, *real.parent.parents) if not p.exists()]
        real.parent.mkdir(parents=True, exist_ok=True)
        partial = _reserve_directory(real)
        _staging.add(partial)
        try:
            if real.is_dir():
                os.chmod(partial, stat.S_IMODE(real.stat().st_mode))
            yield partial
            self._swap(partial, real)
        finally:
            _staging.discard(partial)
            if partial.exists():
                shutil.rmtree(partial, ignore_errors=True)
                for p in created:  # innermost first
                    with contextlib.suppress(OSError):
                        p.rmdir()

    def _swap(self, partial: Path, real: Path) -> None:
        """Put ``partial`` in ``real``'s place with renames; the old set is removed only once the new one is there."""
        with _signals_held():
            old = None
            self._refuse_foreign(partial, real)
            if real.is_dir():
                old = real.with_name(f".{real.name}.{secrets.token_hex(4)}.old")
                os.rename(real, old)
            try:
                os.rename(partial, real)
            except BaseException:
                if old is not None:
                    os.rename(old, real)  # put the old set back: the target is never left missing
                raise
            self.entry.written = True
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)


    def _refuse_foreign(self, partial: Path, real: Path) -> None:
        """Check the target again just before the swap: a file put there during the run is the user's, not ours.

        The target is then left as it is, and the new set is kept beside it under a visible name
        that the message gives, so that neither the user's file nor the run's work is lost.
        """
        if not real.is_dir():
            return
        foreign = _foreign(real, self._ours)
        if foreign is None:
            return
        kept = real.with_name(f"{real.name}.new-{secrets.token_hex(3)}")
        os.rename(partial, kept)
        raise InputError(
            str(foreign), "(file)", str(foreign),
            f"only files {self._command} writes in its output directory (this one appeared during the run; "
            f"{self.target} was left as it was, and the new set is in {kept})",
        )  # fmt: skip


def _foreign(directory: Path, ours: Callable[[str], bool]) -> Path | None:
    """The first entry under ``directory`` that ``ours`` does not claim, or None.

    ``ours`` sees each name relative to ``directory``; a sub-directory's ends in ``/`` (``front/``), and its
    entries are checked in turn (a directory a command does not write, such as a user's, is foreign whole).
    """
    pending = [directory]
    while pending:
        here = pending.pop(0)
        for p in sorted(here.iterdir()):
            rel = p.relative_to(directory).as_posix()
            if p.is_dir() and not p.is_symlink() and ours(rel + "/"):
                pending.append(p)
            elif p.is_dir() or not ours(rel):
                return p
    return None


def _reserve_directory(real: Path) -> Path:
    """Create an empty, hidden, uniquely named directory beside ``real`` (mode 0777 less the umask)."""
    while True:
        partial = real.with_name(f".{real.name}.{secrets.token_hex(4)}.partial")
        try:
            partial.mkdir()
        except FileExistsError:
            continue
        return partial


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back for the block (delivered after it): a rename pair is not split by an interrupt."""
    held = {signal.SIGINT, signal.SIGTERM}
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)
