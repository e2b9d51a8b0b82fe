"""What a job may ask of each `tune` command: its options (a whitelist), its input files and where its outputs go.

A job is the real command line: ``tune <command> <file options> <options> <outputs> -- <inputs>``,
run as a subprocess with the job's ``inputs/`` directory as its working directory (the ``--``: an
upload named ``--nonlinear`` is a file name, never an option). Its inputs are checked here, before
it is queued, by the same parts the CLI uses: typer's own parser (the options' types, in
:func:`tuner.cli.usage_error`'s words), the command's own range checks and the same readers (rig,
spec, gain file), so a bad input is a 422 with the CLI's one line. A run log, which may be tens of
MB, is only streamed to disk here: the command reads it in the worker, and a bad one fails the job
with the CLI's line (exit code 2), as does what the command checks later, in its body.

An option of a command is passed on by name: a new option of `tune design` (``--front N``) needs one
entry in :data:`COMMANDS`, nothing else.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from plant.errors import InputError

__all__ = [
    "COMMANDS", "FIELDS", "FLAG", "MAX_NAME", "NAME", "TOGGLE", "VALUE", "CommandSpec", "Prepared", "Slot", "Upload",
    "check_name", "prepare", "safe_name",
]  # fmt: skip

VALUE, FLAG, TOGGLE, NAME = "value", "flag", "toggle", "name"
"""Option kinds: ``--opt VALUE``; ``--opt`` when true; ``--opt``/``--no-opt``; a file name written into the job's out/."""

MAX_NAME = 255
"""Longest file name [bytes, UTF-8] an upload or an output may have: what a Linux file system holds."""
FIELDS = ("rig", "spec", "gains", "log", "validate")
"""Every file field of a job's form, whichever command it is."""

OUT = "../out"
"""The job's output directory, relative to its working directory (``inputs/``): the CLI's own --out layout."""


@dataclass(frozen=True)
class Slot:
    """An input file of a command: the form field it is uploaded as and where it goes on the command line."""

    field: str
    option: str | None
    """The option that takes its path (``--rig``), or None for the command's positional argument."""
    many: bool = False
    required: bool = False
    reader: str = ""
    """Which reader checks it: rig, spec, gains or log."""


@dataclass(frozen=True)
class CommandSpec:
    """One command a job may run."""

    name: str
    options: Mapping[str, str]
    slots: tuple[Slot, ...] = ()
    outputs: Callable[[dict[str, Any]], list[str]] = field(default=lambda params: [])
    """The output arguments, from the parsed options: always inside :data:`OUT`."""
    names: Mapping[str, tuple[str, str]] = field(default_factory=dict)
    """Of each :data:`NAME` option: the suffix its file must have and what such a file is (``(".toml", "a rig file")``)."""


def _design_out(params: dict[str, Any]) -> list[str]:
    return ["--out", OUT]


def _excite_out(params: dict[str, Any]) -> list[str]:
    return ["--out", f"{OUT}/excite-{params['axis']}-{params['signal']}.csv"]


def _autotune_out(params: dict[str, Any]) -> list[str]:
    return ["--sim", "--out", OUT]  # a job's rig is the simulator: --port (a real rig) is never a job's


def _identify_out(params: dict[str, Any]) -> list[str]:
    stem = Path(str(params["log"])).stem.lstrip(".") or "log"  # a hidden plot would never be served
    return ["--plot", f"{OUT}/{stem}-{params['axis']}-fit.png"]


_RIG = Slot("rig", "--rig", reader="rig")
_SPEC = Slot("spec", "--spec", reader="spec")
_GAINS = Slot("gains", None, many=True, required=True, reader="gains")

COMMANDS: dict[str, CommandSpec] = {
    "design": CommandSpec(
        "design",
        {"rig": VALUE, "axis": VALUE, "controller": VALUE, "seed": VALUE, "nominal": FLAG, "force": FLAG,
         "settling": VALUE, "objective": VALUE, "front": VALUE},
        (_RIG, _SPEC),
        _design_out,
    ),
    "evaluate": CommandSpec("evaluate", {"rig": VALUE}, (_GAINS, _RIG, _SPEC)),
    "sweep": CommandSpec(
        "sweep",
        {"rig": VALUE, "samples": VALUE, "spread": VALUE, "distribution": VALUE, "seed": VALUE, "nonlinear": FLAG,
         "noise": FLAG, "coupled": FLAG, "samples-csv": TOGGLE, "threshold": VALUE, "force": FLAG},
        (_GAINS, _RIG, _SPEC),
        _design_out,
    ),
    "identify": CommandSpec(
        "identify",
        {"rig": VALUE, "axis": VALUE, "order": VALUE, "input": VALUE, "output": VALUE, "delay": VALUE,
         "k-sigma": VALUE, "min-spread": VALUE, "force": FLAG, "write": NAME},
        (Slot("log", None, required=True, reader="log"), Slot("validate", "--validate", reader="log"), _RIG),
        _identify_out,
        {"write": (".toml", "a rig file name (the identified rig, TOML)")},
    ),
    "autotune": CommandSpec(
        "autotune",
        {"rig": VALUE, "axis": VALUE, "controller": VALUE, "seed": VALUE, "effort": VALUE, "noise": TOGGLE, "force": FLAG},
        (_RIG, _SPEC),
        _autotune_out,
    ),
    "excite": CommandSpec(
        "excite",
        {"rig": VALUE, "axis": VALUE, "signal": VALUE, "amplitude": VALUE, "duration": VALUE, "hold": VALUE, "seed": VALUE},
        (_RIG,),
        _excite_out,
    ),
}
"""The commands a job may run, with the options passed on to each (by the CLI's long name, without ``--``)."""


@dataclass(frozen=True)
class Prepared:
    """A checked job: the command line to run and the key of its inputs."""

    command: str
    argv: list[str]
    """``[command, ...]`` as `tune` takes it, paths relative to the job's ``inputs/``."""
    options: dict[str, Any]
    inputs: dict[str, str]
    """Input file name -> sha256."""
    key: str


@dataclass(frozen=True)
class Upload:
    """An uploaded file, already on disk: its form field, the name it was sent as, where it is, its sha256."""

    field: str
    original: str
    path: Path
    sha256: str


def check_name(where: str, name: str) -> None:
    """Refuse (InputError) a file name longer than :data:`MAX_NAME` bytes, which no file system here could hold."""
    if len(name.encode("utf-8", errors="surrogatepass")) > MAX_NAME:
        raise InputError(where, "file name", name[:40] + "...", f"a file name of at most {MAX_NAME} bytes")


def safe_name(name: str, fallback: str) -> str:
    """A plain file name for an upload: its base name, with anything but letters, digits, ``.``, ``_``, ``-`` replaced,
    and no leading ``-`` (a file name that reads as an option)."""
    base = re.sub(r"[^A-Za-z0-9._-]", "_", name.replace("\\", "/").rsplit("/", 1)[-1])
    base = re.sub(r"^-+", lambda m: "_" * len(m.group()), base)
    return base if base.strip("._") else fallback


def prepare(
    command: str, options: Mapping[str, Any], uploads: list[Upload], inputs_dir: Path, version: str,
    max_output: int | None = None,
) -> Prepared:  # fmt: skip
    """Check a job's inputs as the CLI would (its files already in ``inputs_dir``); :class:`InputError` if one is bad.

    ``max_output`` [bytes] is what the service lets a job write: a sweep whose samples.csv must be larger is refused.

    The key is the sha256 of the quadtune version, the command, its options as typer parsed them
    (defaults included, so ``{}`` and ``{"seed": 0}`` are one job) and the name and sha256 of each
    input file; ``--force`` is not part of it.
    """
    spec = COMMANDS[command]
    opts = {name.replace("_", "-"): value for name, value in options.items()}
    for name, value in opts.items():
        if name not in spec.options:
            raise InputError("option", f"--{name}", value, f"one of the options a tune {command} job takes: "
                             + ", ".join(f"--{o}" for o in spec.options))
        if not isinstance(value, str | int | float | bool) or (isinstance(value, float) and not math.isfinite(value)):
            raise InputError("option", f"--{name}", value, "a string, finite number or true/false")
        if isinstance(value, str) and "\x00" in value:  # no command line can carry it: the job would fail in its task
            raise InputError("option", f"--{name}", value.replace("\x00", "\\0"), "text without a NUL character")
        if isinstance(value, str) and len(value) > 1000:
            raise InputError("option", f"--{name}", value[:40] + "...", "a value of at most 1000 characters")
    slots = {s.field: s for s in spec.slots}
    by_field: dict[str, list[Upload]] = {}
    for upload in uploads:
        if upload.field not in slots:
            raise InputError("upload", upload.field, upload.original, f"a file field of tune {command}: "
                             + (", ".join(slots) or "none"))  # fmt: skip
        by_field.setdefault(upload.field, []).append(upload)
    for field_name, sent in by_field.items():
        if len(sent) > 1 and not slots[field_name].many:
            raise InputError("upload", field_name, f"{len(sent)} files", "one file")
    if "rig" in opts and by_field.get("rig"):
        raise InputError("option", "--rig", opts["rig"], "either an embedded rig name or an uploaded rig file, not both")
    if "rig" in opts and not re.fullmatch(r"[A-Za-z0-9_-]+", str(opts["rig"])):
        raise InputError("option", "--rig", opts["rig"], "an embedded rig name (paper); upload a rig file as the field rig")

    positional: list[str] = []
    file_args: list[str] = []
    for slot in spec.slots:
        sent = by_field.get(slot.field, [])
        if slot.required and not sent:
            wanted = "one or more files" if slot.many else "a file"
            raise InputError("upload", slot.field, "none", f"{wanted} (tune {command} needs it)")
        for upload in sent:
            (positional if slot.option is None else file_args).extend(
                [upload.path.name] if slot.option is None else [slot.option, upload.path.name])

    option_args: list[str] = []
    for name in sorted(opts):
        value, kind = opts[name], spec.options[name]
        if kind in (FLAG, TOGGLE):
            if not isinstance(value, bool):
                raise InputError("option", f"--{name}", value, "true or false")
            if value or kind == TOGGLE:
                option_args.append(f"--{name}" if value else f"--no-{name}")
        elif kind == NAME:
            suffix, what = spec.names[name]
            plain = safe_name(str(value), name)
            check_name("option", plain)
            if not plain.endswith(suffix) or plain == suffix:
                raise InputError("option", f"--{name}", value, f"{what} ending in {suffix}")
            if plain.startswith("."):  # a hidden file is never an artifact: the job would be done without it
                raise InputError("option", f"--{name}", value, f"{what} not starting with '.' (a hidden file is not served)")
            option_args += [f"--{name}", f"{OUT}/{plain}"]
        else:
            option_args += [f"--{name}", str(value).lower() if isinstance(value, bool) else str(value)]

    params = _parse([command, *file_args, *option_args, "--", *positional])
    for name, value in params.items():  # "nan" and "inf" parse as floats: no option of a job means them
        if isinstance(value, float) and not math.isfinite(value):
            raise InputError("option", f"--{name.replace('_', '-')}", value, "a finite number")
    _check_ranges(command, params)
    if command == "sweep" and params["samples_csv"] is not False and max_output is not None:
        from tuner.sweep.run import SAMPLES_CSV_LIMIT  # what the command writes unasked (samples-csv not given)

        limit = max_output if params["samples_csv"] else min(max_output, SAMPLES_CSV_LIMIT)
        _check_samples_csv(params["samples"], len(by_field.get("gains", [])), limit)
    _read(spec, by_field, params, inputs_dir)
    outputs = spec.outputs(params)
    for arg in outputs:
        check_name("output", Path(arg).name)
    # --force only lets the command replace its own earlier outputs (a job's are always new) or go past a warning: the
    # same inputs with or without it are one job
    canonical = {k: (str(v) if isinstance(v, Path) else v) for k, v in sorted(params.items()) if k != "force"}
    hashes = {u.path.name: u.sha256 for u in uploads}
    key = hashlib.sha256(
        json.dumps({"version": version, "command": command, "options": canonical, "inputs": hashes}, sort_keys=True,
                   default=str).encode()
    ).hexdigest()
    argv = [command, *file_args, *option_args, *outputs, "--", *positional]
    return Prepared(command, argv, dict(opts), hashes, key)


def _parse(argv: list[str]) -> dict[str, Any]:
    """The options as `tune` parses them (types converted, defaults filled); a usage error in the CLI's one line."""
    import typer.main
    from typer._click.exceptions import ClickException

    from tuner.cli import app, usage_error

    group = typer.main.get_command(app)
    command = group.commands[argv[0]]  # type: ignore[attr-defined]
    try:
        with command.make_context(f"tune {argv[0]}", list(argv[1:])) as ctx:
            return dict(ctx.params)
    except ClickException as exc:
        raise _UsageError(usage_error(exc)) from None


class _UsageError(InputError):
    """A usage error of typer's, already in one line."""

    def __init__(self, line: str) -> None:
        Exception.__init__(self, line)
        self.line = line

    def __str__(self) -> str:
        return self.line


def _check_ranges(command: str, p: dict[str, Any]) -> None:
    """The range checks the command runs in its body before any work (``--seed -1``), run here by the same functions:
    a 422 with the CLI's line instead of a failed job. Checks that need the rig or the spec stay in the command."""
    if command == "design":
        from tuner.cli.design import check_options

        check_options(p["axis"], p["controller"], p["seed"], p["objective"], p["front"], p["settling"])
    elif command == "sweep":
        from tuner.sweep.run import SweepOptions, _check_options, parse_spread

        _check_options(SweepOptions(
            samples=p["samples"], spread=parse_spread(p["spread"]), distribution=p["distribution"], seed=p["seed"],
            nonlinear=p["nonlinear"], threshold=0.99 if p["threshold"] is None else p["threshold"], coupled=p["coupled"],
        ))  # fmt: skip
    elif command == "excite":
        from tuner.cli.excite import check_options as check_excite

        check_excite(p["seed"], p["duration"], axis=p["axis"], signal=p["signal"], amplitude=p["amplitude"])
    elif command == "autotune":
        from tuner.cli.autotune import check_options as check_autotune

        check_autotune(p["axis"], p["effort"], p["seed"], p["controller"])
    elif command == "identify":
        from plant.identify import check_order
        from plant.rig import AXES
        from tuner.identify.identification import check_spread_options

        if p["axis"] not in AXES:  # before the fit plot's name is built from it
            raise InputError("option", "--axis", p["axis"], "one of " + ", ".join(AXES))
        if p["order"] is not None:
            check_order(p["order"])
        check_spread_options(p["k_sigma"], p["min_spread"])


SAMPLE_ROW = 64
"""Fewest bytes a row of samples.csv takes [bytes] (its 23 fields; a real row is some 150)."""


def _check_samples_csv(samples: int, designs: int, max_output: int) -> None:
    """Refuse a sweep whose samples.csv (a row per scenario and design) cannot fit in ``max_output`` [bytes]."""
    if samples * max(designs, 1) * SAMPLE_ROW > max_output:
        most = max_output // (SAMPLE_ROW * max(designs, 1))
        raise InputError("option", "--samples", samples, f"at most {most} scenarios with samples.csv for {designs} design(s) "
                         f"(a row is over {SAMPLE_ROW} bytes and a job may write {max_output}: tune serve --max-output), "
                         "or samples-csv false")  # fmt: skip


def _read(spec: CommandSpec, by_field: dict[str, list[Upload]], params: dict[str, Any], inputs_dir: Path) -> None:
    """Read the rig, spec and gain files with the readers the CLI uses (a run log is the command's to read, in the
    worker); the message names the file as the job will (its base name)."""
    from plant.rig import Rig, load_rig
    from tuner.gainfile import load_gain_file
    from tuner.judge.spec import load_spec

    readers: dict[str, Callable[[Path], object]] = {"rig": load_rig, "spec": load_spec, "gains": load_gain_file}
    try:
        rig: Rig | None = None
        if "rig" in params and not by_field.get("rig"):
            try:
                rig = load_rig(str(params["rig"]))
            except InputError:  # the CLI's line offers a path, which a job never takes
                raise InputError("option", "--rig", params["rig"], "an embedded rig name (paper); upload a rig file as "
                                 "the field rig") from None  # fmt: skip
        for slot in spec.slots:
            for upload in by_field.get(slot.field, []):
                if slot.reader in readers:
                    read = readers[slot.reader](upload.path)
                    rig = read if isinstance(read, Rig) else rig
        if spec.name == "excite" and rig is not None:  # the checks of the rig's own numbers: its sample time
            from tuner.identify.excitation_profile import check_hold

            check_hold(params["hold"], params["signal"], params["duration"], rig.sample_time)
    except InputError as exc:
        raise _UsageError(str(exc).replace(f"{inputs_dir}/", "")) from None
