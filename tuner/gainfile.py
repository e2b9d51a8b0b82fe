"""Gain files (JSON, schema ``quadtune.gains/1``), one per axis and controller, written by the tuner, read by deploy and sweep.

A file written by `tune design` carries a ``digest``: the sha256 of a canonical JSON of what was
judged (:data:`DIGEST_COVERS`), so that a reader can tell a file edited since it was judged (a
``gains.ki`` typed in by hand, an ``axis`` changed) from the one the judge saw. The key is
optional, so the schema stays ``quadtune.gains/1``: files of older versions and the shipped
examples have none and read as before (they are "unverified", see :meth:`GainFile.digest_status`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

from plant.errors import InputError, finite, shown
from plant.rig import AXES
from runtime.laws import CONTROLLERS, LQRGains, PIDGains, ServoGains
from runtime.model_following import ModelFollowingGains
from runtime.mpc import MpcGains
from runtime.robust_ff import RobustFfGains
from tuner.gainfile_2dof import law_2dof, validated_2dof
from tuner.gainfile_mpc import law_mpc, validated_mpc
from tuner.gainfile_robust_ff import law_robust_ff, validated_robust_ff
from tuner.outputs import FileOutput

__all__ = [
    "DIGEST_COVERS",
    "SCHEMA",
    "DigestStatus",
    "GainFile",
    "canonical_json",
    "digest_note",
    "load_gain_file",
    "write_gain_file",
]

SCHEMA = "quadtune.gains/1"
VERSION = "0.1.0"
DIGEST_COVERS = ("axis", "controller", "sample_time", "u_max", "gains", "spec", "rig.sha256")
"""What a gain file's digest covers: the law, the loop it was judged on, the requirements and the rig."""
_GAIN_KEYS = {"pid": ("kp", "ki", "kd", "tf"), "pi": ("kp", "ki", "kd", "tf"), "lqr": ("K", "ki"), "lqr-ff": ("K", "ki", "kff")}


DigestStatus = Literal["holds", "differs", "absent"]
"""``holds``: the content is what was judged; ``differs``: edited since; ``absent``: unverified (no digest)."""


def canonical_json(value: Any) -> str:
    """``value`` as canonical JSON: sorted keys, no spaces, every number a float, inf and NaN as null.

    Numbers are normalised so that a file re-saved by a tool that writes ``5`` for ``5.0`` (jq) or
    17 digits for ``0.1`` reads as the same content: the digest is over values, not their spelling.
    """

    def norm(v: Any) -> Any:
        if isinstance(v, bool) or v is None or isinstance(v, str):
            return v
        if isinstance(v, int | float):
            try:
                f = float(v)
            except OverflowError:  # an integer too large for a float: keep it, it differs from any float
                return v
            return f if math.isfinite(f) else None
        if isinstance(v, dict):
            return {str(k): norm(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [norm(x) for x in v]
        return str(v)

    return json.dumps(norm(value), sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)


@dataclass(frozen=True)
class GainFile:
    """A gain file's content; ``extra`` keeps every other top-level key (design, rig, spec, predicted, ...)."""

    axis: str
    controller: str
    sample_time: float  #: [s]
    u_max: float  #: [PWM]
    gains: dict[str, Any]
    extra: dict[str, Any] = field(default_factory=dict)
    source: str = ""

    def law(self) -> PIDGains | LQRGains | ModelFollowingGains | MpcGains | RobustFfGains:
        """The law's gains in the form the paper writes them (a 2-DOF, MPC or robust-ff law: as it runs)."""
        g = self.gains
        if self.controller == "robust-ff":
            return law_robust_ff(g, self.u_max)
        if self.controller == "mpc":
            return law_mpc(g, self.u_max)
        if self.controller == "2dof":
            return law_2dof(g, self.u_max)
        if self.controller in ("pid", "pi"):
            return PIDGains(g["kp"], g["ki"], g["kd"], g["tf"])
        return LQRGains(tuple(g["K"]), g["ki"], g.get("kff", 0.0))

    def servo(self) -> ServoGains | ModelFollowingGains | MpcGains | RobustFfGains:
        """The law as it runs: canonical law parameters, or the 2-DOF, MPC or robust-ff law (converted once, at load)."""
        law = self.law()
        return law if isinstance(law, ModelFollowingGains | MpcGains | RobustFfGains) else law.servo(self.u_max)

    @property
    def passed(self) -> bool | None:
        """``predicted.pass`` as the file claims it, or None if the file makes no claim."""
        p = self.extra.get("predicted", {}).get("pass") if isinstance(self.extra.get("predicted"), dict) else None
        return p if isinstance(p, bool) else None

    def judged(self) -> dict[str, Any]:
        """The fields the digest covers (:data:`DIGEST_COVERS`), as they stand in this file."""
        rig = self.extra.get("rig")
        return {
            "axis": self.axis,
            "controller": self.controller,
            "sample_time": self.sample_time,
            "u_max": self.u_max,
            "gains": self.gains,
            "spec": self.extra.get("spec"),
            "rig.sha256": rig.get("sha256") if isinstance(rig, dict) else None,
        }

    def content_digest(self) -> str:
        """sha256 (hex) of :func:`canonical_json` of :meth:`judged`."""
        return hashlib.sha256(canonical_json(self.judged()).encode("utf-8")).hexdigest()

    def with_digest(self) -> GainFile:
        """This file with its digest set to its content: for the writer that has just judged that content."""
        digest = {"sha256": self.content_digest(), "covers": list(DIGEST_COVERS)}
        return dataclasses.replace(self, extra={**self.extra, "digest": digest})

    @property
    def digest_status(self) -> DigestStatus:
        """Whether the content is what was judged; a file without a digest is ``absent`` (unverified)."""
        if "digest" not in self.extra:
            return "absent"
        # any digest that does not verify, malformed ones included, is an edit: judged afresh, never believed
        recorded = self.extra["digest"]
        if not isinstance(recorded, dict) or recorded.get("covers") != list(DIGEST_COVERS):
            return "differs"
        return "holds" if recorded.get("sha256") == self.content_digest() else "differs"

    def to_json(self) -> dict[str, Any]:
        """The JSON object, in the key order of docs/reference.md §15."""
        out: dict[str, Any] = {
            "schema": SCHEMA,
            "axis": self.axis,
            "controller": self.controller,
            "sample_time": self.sample_time,
            "u_max": self.u_max,
            "gains": self.gains,
        }
        out.update(self.extra)
        out.setdefault("created", datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"))
        out.setdefault("version", VERSION)
        return out


def digest_note(gf: GainFile) -> str | None:
    """What a reader should say about ``gf``'s digest, in words; None when it holds."""
    return {
        "differs": "its content differs from its digest (edited since it was judged): its recorded prediction is not believed",
        "absent": "it has no digest (an example, or a file written before gain files carried one): unverified",
    }.get(gf.digest_status)


def _number(value: object, source: str, field_name: str, *, positive: bool = False, nonnegative: bool = False) -> float:
    if not finite(value):
        raise InputError(source, field_name, shown(value), "a finite number")
    if positive and value <= 0:
        raise InputError(source, field_name, value, "a positive number")
    if nonnegative and value < 0:
        raise InputError(source, field_name, value, "a number >= 0")
    return float(value)


def load_gain_file(path: str | Path) -> GainFile:
    """Read and validate a gain file; every problem is an :class:`InputError` naming the field."""
    source = str(path)
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(source, "(file)", (exc.strerror or "unreadable").lower(), "a readable gain file (JSON)") from None
    except UnicodeDecodeError as exc:
        raise InputError(
            source, "(file)", f"byte 0x{exc.object[exc.start]:02x} at offset {exc.start}", "UTF-8 text (a gain file is JSON)"
        ) from None
    except json.JSONDecodeError as exc:
        raise InputError(source, "(syntax)", f"line {exc.lineno} col {exc.colno}: {exc.msg}", "valid JSON") from None
    except ValueError as exc:  # an integer of more than sys.get_int_max_str_digits() digits
        raise InputError(source, "(syntax)", str(exc).split(":")[0], "valid JSON with numbers of a sensible size") from None
    except RecursionError:
        raise InputError(source, "(syntax)", "arrays or objects nested too deeply", "valid JSON of a sensible depth") from None
    if not isinstance(data, dict):
        kind = "an array" if isinstance(data, list) else "a string" if isinstance(data, str) else f"the value {json.dumps(data)}"
        raise InputError(source, "(top level)", kind, "a JSON object")  # in JSON's words, not Python's type names
    if data.get("schema") != SCHEMA:
        raise InputError(source, "schema", data.get("schema"), f'"{SCHEMA}"')
    axis = data.get("axis")
    if axis not in AXES:
        raise InputError(source, "axis", axis, "one of " + ", ".join(AXES))
    controller = data.get("controller")
    if controller not in CONTROLLERS:
        raise InputError(source, "controller", controller, "one of " + ", ".join(CONTROLLERS))
    sample_time = _number(data.get("sample_time"), source, "sample_time", positive=True)
    u_max = _number(data.get("u_max"), source, "u_max", positive=True)
    raw = data.get("gains")
    if not isinstance(raw, dict):
        raise InputError(source, "gains", raw, "an object of gains")
    if controller == "mpc":
        gains = validated_mpc(raw, axis, sample_time, u_max, source)
    elif controller == "robust-ff":
        gains = validated_robust_ff(raw, axis, sample_time, u_max, source)
    elif controller == "2dof":
        gains = validated_2dof(raw, axis, sample_time, source)
    else:
        gains = _gains(raw, controller, axis, source)
    extra = {k: v for k, v in data.items() if k not in ("schema", "axis", "controller", "sample_time", "u_max", "gains")}
    return GainFile(axis, controller, sample_time, u_max, gains, extra, source)


def _gains(raw: dict[str, Any], controller: str, axis: str, source: str) -> dict[str, Any]:
    keys = _GAIN_KEYS[controller]
    for key in raw:
        if key not in keys:
            raise InputError(source, f"gains.{key}", raw[key], f"only {', '.join(keys)} for {controller}")
    out: dict[str, Any] = {}
    for key in keys:
        if key not in raw and not (key == "tf" and controller in ("pid", "pi")) and not (key == "kd" and controller == "pi"):
            raise InputError(source, f"gains.{key}", None, f"a value for {key} ({controller} needs {', '.join(keys)})")
        if key == "K":
            k = raw["K"]
            n_states = 1 if axis == "yaw" else 2
            if not isinstance(k, list) or len(k) != n_states:
                raise InputError(source, "gains.K", k, f"a list of {n_states} state gains for {axis}")
            out["K"] = [_number(v, source, "gains.K", nonnegative=False) for v in k]
        else:
            out[key] = _number(raw.get(key, 0.0), source, f"gains.{key}", nonnegative=True)
    if controller == "pi" and out["kd"] != 0.0:
        raise InputError(source, "gains.kd", out["kd"], "0 for a PI controller")
    if axis == "yaw" and out.get("kd", 0.0) != 0.0:
        raise InputError(source, "gains.kd", out["kd"], "0 on yaw: the gyro measures the yaw rate, not its derivative")
    return out


def _strict_json(value: Any) -> Any:
    """Standard JSON has no inf/NaN: a metric that is infinite (never settles, never rises) is written as null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _strict_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_strict_json(v) for v in value]
    return value


def write_gain_file(path: str | Path, gain_file: GainFile, *, overwrite: bool = False) -> Path:
    """Write a gain file whole (:class:`tuner.outputs.FileOutput`); refuses to replace a file that exists unless ``overwrite``.

    Non-finite numbers (a predicted settling time that is infinite) are written as ``null``.
    """
    text = json.dumps(_strict_json(gain_file.to_json()), indent=2, allow_nan=False) + "\n"
    return FileOutput(Path(path), force=overwrite, make_parents=True).write_text(text)
