"""The identified rig file of `tune identify --write`: the base rig file with the identified model, its range and provenance."""

from __future__ import annotations

import copy
import hashlib
import json
import math
import re
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from plant.errors import InputError
from plant.rig import rig_file_data, rig_from_text
from tuner.identify.identification import Identification
from tuner.outputs import FileOutput

__all__ = ["identified_rig_text", "toml_text", "write_identified_rig"]


def identified_rig_text(ident: Identification, destination: str = "rig file") -> str:
    """The base rig file with ``ident``'s model, uncertainty range and provenance for its axis.

    Everything else of the base file is kept, including tables it adds to the format; its comments
    are not (the file is written anew from its data). The rig is renamed ``<base>-identified``.
    When pitch is identified and the base gives roll no model of its own, roll keeps following
    pitch (the paper's pitch/roll model, Eq. 15). ``destination`` names the text in errors. A log
    at another sample time than the rig's is an :class:`InputError`.
    """
    base = copy.deepcopy(rig_file_data(ident.rig))
    if not base:
        raise InputError("option", "--rig", ident.rig.name, "a rig loaded from a rig file or the embedded paper rig")
    logged = float(np.median(np.diff(ident.estimation.record.t)))  # the median: a few ticks lost to overruns do not count
    if not math.isclose(logged, ident.rig.sample_time, rel_tol=1e-3):
        # the rig file's delay and the tuner's discretisation are in the rig's samples; a model from a log at
        # another rate belongs in a rig file of that rate
        raise InputError(
            ident.estimation.record.source, "t", f"{logged:g} s sample time",
            f"the {ident.rig.sample_time:g} s of rig {ident.rig.name!r} to write a rig file from it "
            f"(or a --rig whose sample_time is {logged:g} s)",
        )  # fmt: skip
    axis, m = ident.axis, ident.model
    base["name"] = ident.rig.name if ident.rig.name.endswith("-identified") else f"{ident.rig.name}-identified"
    base.setdefault("models", {})[axis] = {"identified": {"num": list(m.num), "den": list(m.den)}}
    for k, v in ident.spreads.items():
        if not v < 1.0:  # a relative range of ±100 % or more includes a zero or negative coefficient
            raise InputError(
                ident.estimation.record.source, f"{k} spread", f"±{100 * v:.3g} % (±{ident.k_sigma:g} std)",
                "data that pin every coefficient within ±100 %: a longer or stronger excitation, or a smaller --k-sigma",
            )  # fmt: skip
    base.setdefault("uncertainty", {})[axis] = ident.spreads
    base.setdefault("identification", {})[axis] = _provenance(ident)
    act = ident.rig.actuator(axis)
    header = [
        f"# Written by `tune identify` from {ident.estimation.record.source}, on rig {ident.rig.name!r} ({ident.rig.source}).",
        f"# [models.{axis}] identified: the {axis} output over the actuator's output, the logged command turned into",
        f"# {'torque' if axis == 'yaw' else 'thrust'} by the rig's actuator {act.gain:g}/({act.tau:g} s + 1) (Eq. 21-23).",
        f"# [uncertainty.{axis}]: ±{ident.k_sigma:g} std of each coefficient, relative, at least ±{100 * ident.min_spread:g} %",
        "# (for what the noise does not show: model structure, the actuator model, drift). The tuner judges each",
        "# coefficient on the wider of this range and the spec's [robustness] one (their union): it never narrows the spec's.",
    ]
    text = "\n".join(header) + "\n" + toml_text(base)
    rig_from_text(text, destination)  # the file must load as a rig before it is written
    return text


def write_identified_rig(path: str | Path, ident: Identification, *, force: bool = False) -> Path:
    """Write :func:`identified_rig_text` to ``path`` whole (:class:`tuner.outputs.FileOutput`); a file there only if ``force``."""
    output = FileOutput(Path(path), force=force)
    return output.write_text(identified_rig_text(ident, str(path)))


def _provenance(ident: Identification) -> dict[str, Any]:
    m, est, val = ident.model, ident.estimation, ident.validation
    out: dict[str, Any] = {
        "log": est.record.source,
        "log_sha256": _sha256(est.record.source),
        "columns": [est.record.input_column, est.record.output_column],
        "samples": int(est.record.t.size),
        "sample_time": m.sample_time,
        "delay": m.delay,
        "fit_estimation": round(est.fit, 3),
        "offset": m.offset,
        "std": dict(zip(m.parameter_names, m.std, strict=True)),
        "k_sigma": ident.k_sigma,
        "min_spread": ident.min_spread,
        "created": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }
    if ident.closed_loop is not None:
        out |= {"method": "closed-loop instrumental variables", "controller": ident.closed_loop,
                "controller_sha256": _sha256(ident.closed_loop)}  # fmt: skip
    if val is not None:
        source = val.record.source
        out |= {"validation": source, "validation_sha256": _sha256(source), "fit_validation": round(val.fit, 3)}
    return out


def _sha256(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def toml_text(data: dict[str, Any]) -> str:
    """TOML text of ``data``: tables at the first two levels as ``[a.b]`` headers, deeper ones inline.

    That is the layout of a rig file (``[params]``, ``[models.pitch]`` with ``identified = {...}``);
    ``tomllib.loads`` gives ``data`` back.
    """
    lines: list[str] = []

    def table(path: tuple[str, ...], value: dict[str, Any]) -> None:
        nested = {k: v for k, v in value.items() if isinstance(v, dict) and len(path) < 2}
        flat = {k: v for k, v in value.items() if k not in nested}
        if path and (flat or not nested):
            lines.extend(("", "[" + ".".join(_key(p) for p in path) + "]"))
        lines.extend(f"{_key(k)} = {_value(v)}" for k, v in flat.items())
        for k, v in nested.items():
            table((*path, k), v)

    table((), data)
    return "\n".join(lines) + "\n"


def _key(key: str) -> str:
    return key if _BARE_KEY.fullmatch(key) else json.dumps(key)


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("nan" if math.isnan(value) else ("inf" if value > 0 else "-inf"))
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(v)}" for k, v in value.items()) + " }"
    return str(value.isoformat())  # TOML dates and times, as tomllib gives them
