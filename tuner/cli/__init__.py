"""The `tune` command line: the composition root. Bad input is one line on stderr and exit code 2."""

from __future__ import annotations

import errno
import os
import signal
import sys
from typing import NoReturn

# quadtune's linear algebra is on 3x3 to 10x10 matrices: OpenBLAS worker threads only add overhead
# (10-70x on small expm/solve calls on a busy 2-core machine). Set before numpy loads; a user's
# own setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import typer
from typer._click.exceptions import BadParameter, ClickException, MissingParameter, NoArgsIsHelpError

from plant.errors import InputError
from tuner import outputs
from tuner.cli import autotune, deploy, design, evaluate, excite, export, identify, serve, submit, sweep, virtual_rig
from tuner.cli.help import Command, metavar

__all__ = ["SUMMARIES", "app", "main", "usage_error"]

HELP = (
    "quadtune: tune, sweep, deploy and identify 3-DoF quadcopter attitude controllers. "
    "Bad input is one line on stderr and exit code 2."
)
"""What `tune --help` says of the tool (the module docstring is for the code's readers)."""

# rich_markup_mode=None: plain-text help, so that the units in brackets in the help strings are not taken for markup
# max_content_width: the help fills COLUMNS (click stops at 80 by default), so a wide terminal shows each summary on one line
app = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False, help=HELP, rich_markup_mode=None,
                  context_settings={"max_content_width": 400})  # fmt: skip


@app.callback()
def _root() -> None:
    """quadtune: tune, sweep, deploy and identify 3-DoF quadcopter attitude controllers."""


SUMMARIES = {
    "autotune": "One axis from the rig file's model to verified gains in closed loop: hold, excite, identify, design, verify.",
    "deploy": "Run gain files at 100 Hz on the simulator or on the rig over serial, each judged afresh before it is armed.",
    "design": "Tune controllers for each axis robustly; write gain files, summary.md, plots and the recommendation.",
    "evaluate": "Score gain files on the rig's model and uncertainty set, beside the paper's measured Table 3.",
    "excite": "Write an open-loop excitation profile (PRBS, chirp, multistep) for system identification.",
    "export": "Export a gain file as python-control objects, a MATLAB .mat, JSON matrices or a C header.",
    "identify": "Identify transfer-function models and their uncertainty from run logs; write them into a rig file.",
    "serve": "Serve the commands as jobs over HTTP, with a job store, live progress and a web page.",
    "submit": "Run a command (design, evaluate, sweep, excite, identify, autotune) as a job of a tune serve service.",
    "sweep": "Monte Carlo robustness sweep of gain files: yield, per-requirement yield, worst cases, plots.",
    "virtual-rig": "Simulate the rig on a pseudo-terminal, speaking the wire protocol, for tune deploy --port.",
}
"""Each command's one-line summary in `tune --help`: what the command is (its docstring says what it does)."""

_MODULES = {"autotune": autotune, "deploy": deploy, "design": design, "evaluate": evaluate, "excite": excite, "export": export,
            "identify": identify, "serve": serve, "submit": submit, "sweep": sweep, "virtual-rig": virtual_rig}  # fmt: skip
for _name, _module in _MODULES.items():
    _extra = {"allow_extra_args": True, "ignore_unknown_options": True} if _name == "submit" else None
    app.command(_name, cls=Command, short_help=SUMMARIES[_name], context_settings=_extra)(_module.command)


def _compile_note(command: list[str]) -> None:
    """One line on stderr when a command that runs the compiled kernels starts with an empty kernel cache; on a terminal
    only, as the progress bars (a piped or logged run's stderr holds its errors alone)."""
    import tuner

    asked = bool(command) and command[0] in ("design", "sweep", "evaluate", "identify", "serve") and "--help" not in sys.argv
    if asked and sys.stderr.isatty() and tuner.cold_cache():
        print(
            "tune: compiling the numerical kernels for this machine (first run after an install or an update; "
            "cached for the next runs; `make` builds the cache at install)",
            file=sys.stderr,
        )


def main() -> None:
    """Entry point of the ``tune`` console script: every mistake is one line on stderr and exit code 2.

    typer runs without its standalone mode so that its usage errors (a missing or unparsable
    option) reach here and are printed in the same one-line form as an :class:`InputError`,
    instead of its multi-line box. A file the system refuses (permissions, a read-only place, a
    directory where a file goes) is a one-line error too. ``--help`` and ``typer.Exit`` codes pass
    through.

    Ctrl-C, and SIGTERM (a `kill`, a service manager, a closed session), interrupt every command the
    same way: its outputs are left whole (:mod:`tuner.outputs`), `tune deploy` stops the rig safely,
    and one line says what was kept; exit 130 (SIGINT) or 143 (SIGTERM), 128 + the signal's number.
    """
    outputs.reset()
    signal.signal(signal.SIGTERM, _as_interrupt)
    _compile_note(sys.argv[1:2])
    try:
        code = app(standalone_mode=False)
        if code == _INTERRUPTED:  # typer turns KeyboardInterrupt into this exit code
            raise KeyboardInterrupt
    except KeyboardInterrupt:
        print(f"tune: {outputs.interrupted_line()}", file=sys.stderr)
        sys.exit(128 + _signal_received)
    except InputError as exc:
        _fail(str(exc))
    except NoArgsIsHelpError as exc:  # `tune` alone: typer has printed the help already
        sys.exit(exc.exit_code)
    except ClickException as exc:
        _fail(usage_error(exc), exc.exit_code)
    except typer.Abort:  # end of input at a prompt
        _fail("aborted", 1)
    except OSError as exc:
        expected = _FILE_ERRORS.get(exc.errno or 0)
        if exc.filename is None or expected is None:
            raise  # not a path the user named and can fix (a lost connection, a fork that failed): a real fault
        where = str(exc.filename)
        _fail(str(InputError(where, "(file)", where, f"{expected} ({exc.strerror})")))
    sys.exit(code if isinstance(code, int) else 0)


_INTERRUPTED = 128 + signal.SIGINT
_signal_received: int = signal.SIGINT
"""The signal that interrupted the command: SIGINT unless the SIGTERM handler saw one."""


def _as_interrupt(signum: int, frame: object) -> None:
    """SIGTERM raises KeyboardInterrupt, as Ctrl-C does: outputs are cleaned up and a rig is stopped safely.

    Python's default for SIGTERM would end the process at once, with a deploy's last motor command
    still applied and a staging directory left behind.
    """
    global _signal_received
    _signal_received = signum
    raise KeyboardInterrupt


_FILE_ERRORS = {
    errno.EACCES: "a path tune may read or write",
    errno.EPERM: "a path tune may read or write",
    errno.EROFS: "a path on a writable file system",
    errno.EISDIR: "a file, not a directory",
    errno.ENOTDIR: "a path whose parents are directories",
    errno.ENOENT: "an existing path",
    errno.EEXIST: "a path that does not exist yet",
    errno.ENOSPC: "a file system with space for the output",
    errno.ENAMETOOLONG: "a shorter path",
}
"""The file errors a user causes and can fix, by errno, with what was expected instead."""


def _fail(message: str, code: int = 2) -> NoReturn:
    print(f"tune: error: {message}", file=sys.stderr)
    sys.exit(code)


def usage_error(exc: ClickException) -> str:
    """One line for a usage error of typer's, in :class:`InputError`'s words where it concerns one parameter.

    Example: ``option: --seed = 'abc': expected a valid integer, unable to parse string as an integer``.
    """
    ctx = getattr(exc, "ctx", None)
    see = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
    param = exc.param if isinstance(exc, BadParameter) else None
    if param is None:
        return _one_line(exc.format_message()) + see
    name = param.opts[0] if param.param_type_name == "option" else metavar(param)
    if isinstance(exc, MissingParameter):
        help_text = (getattr(param, "help", None) or "a value").rstrip(".")
        return str(InputError("option", name, None, _one_line(help_text[:1].lower() + help_text[1:]) + see))
    errors = getattr(exc.__cause__, "errors", None)  # typer converts values with pydantic, whose error holds the input
    if callable(errors) and errors():
        first = errors()[0]
        expected = str(first.get("msg", exc.message)).removeprefix("Input should be ")
        return str(InputError("option", name, first.get("input"), _one_line(expected) + see))
    return f"option: {name}: {_one_line(exc.message)}{see}"


def _one_line(text: str) -> str:
    return " ".join(text.split())
