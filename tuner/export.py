"""`tune export`: a gain file as python-control objects, a MATLAB .mat file, JSON matrices or a C header for the firmware.

Every format carries the same three systems of :mod:`tuner.loops` on one scenario of the rig (the
nominal one by default): the controller, the sampled closed loop from r to ``[y, u]`` (constant-reference
laws only) and the loop broken at the actuator input, with the gains and the sample time.

- ``control``: a Python file that builds them as ``control.StateSpace`` objects (``controller``,
  ``closed_loop``, ``loop``) from literal matrices when run or imported: readable, no pickle.
- ``mat``: a MATLAB file (scipy.io.savemat, format 5): structs ``controller``, ``closed_loop``, ``loop`` with
  fields ``A, B, C, D, Ts, inputs, outputs, states`` (``ss(s.A, s.B, s.C, s.D, s.Ts)`` in MATLAB), ``gains``.
- ``json``: the same as JSON (schema ``quadtune.export/1``).
- ``c``: a C99 header in firmware/'s conventions (include guard, ``QT_`` macros, units in comments, floats
  with ``f``, arrays as initialiser macros as in ``rig_config.h``): the law's canonical parameters (the 2-DOF
  law's with its reference model) and its linear controller's matrices.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from plant.errors import InputError
from plant.models import DiscretePlant
from runtime.laws import ServoGains
from runtime.model_following import ModelFollowingGains
from runtime.robust_ff import RobustFfGains
from tuner.gainfile import VERSION, GainFile
from tuner.loops import Matrices, closed_loop_of, controller_of, loop_at_input_of
from tuner.outputs import FileOutput

__all__ = ["FORMATS", "default_path", "export_text", "systems", "write_export"]

FORMATS = {"control": "-control.py", "mat": ".mat", "json": "-ss.json", "c": ".h"}
"""Each format and the ending of its default file name (beside nothing: in the current directory)."""

SCHEMA = "quadtune.export/1"


def default_path(gain_file: Path, fmt: str) -> Path:
    """``<gain file's stem><ending>`` in the current directory (never beside the gain file: `tune design`'s set is its own)."""
    return Path(gain_file.stem + FORMATS[fmt])


def systems(gain_file: GainFile, plant: DiscretePlant) -> dict[str, Matrices]:
    """``controller``, ``loop`` and, for a constant-reference law, ``closed_loop`` of ``gain_file`` on ``plant``."""
    out = {"controller": controller_of(gain_file), "loop": loop_at_input_of(gain_file, plant)}
    if isinstance(gain_file.servo(), ServoGains | RobustFfGains):  # robust-ff: FIR + reference model + observer
        out["closed_loop"] = closed_loop_of(gain_file, plant)
    return out


def _header(gain_file: GainFile, scenario: str) -> dict[str, Any]:
    return {
        "schema": SCHEMA, "source": gain_file.source, "axis": gain_file.axis, "controller": gain_file.controller,
        "sample_time": gain_file.sample_time, "u_max": gain_file.u_max, "gains": gain_file.gains, "scenario": scenario,
        "version": VERSION,
        "note": "linear, discrete at sample_time, without the ±u_max clamp and the anti-windup hold (docs/api.md)",
    }  # fmt: skip


def _finite(value: Any) -> Any:
    """Non-finite numbers as null, the one encoding of infinity in quadtune's written files."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def _json(gain_file: GainFile, found: dict[str, Matrices], scenario: str) -> str:
    data = {**_header(gain_file, scenario), **{k: m.as_dict() for k, m in found.items()}}
    return json.dumps(_finite(data), indent=2, allow_nan=False) + "\n"


def _python(gain_file: GainFile, found: dict[str, Matrices], scenario: str) -> str:
    lines = [
        f'"""{gain_file.axis}-{gain_file.controller} ({gain_file.source}) as python-control StateSpace objects.',
        "",
        f"Written by `tune export --format control` (quadtune {VERSION}) on scenario {scenario!r}. Linear, discrete at",
        f"Ts = {gain_file.sample_time!r} s, without the ±u_max clamp and the anti-windup hold (docs/api.md).",
        '"""',
        "",
        "import control",
        "import numpy as np",
        "",
        f"gains = {json.dumps(_finite(gain_file.gains))}",
        f"sample_time = {gain_file.sample_time!r}",
        f"u_max = {gain_file.u_max!r}",
    ]
    for name in ("controller", "closed_loop", "loop"):
        if name not in found:
            lines += ["", f"{name} = None  # a {gain_file.controller} law's reference is not a linear filter of r (docs/api.md)"]
            continue
        m = found[name]
        lines += [
            "",
            f"{name} = control.ss(",
            f"    np.array({m.a.tolist()!r}),",
            f"    np.array({m.b.tolist()!r}),",
            f"    np.array({m.c.tolist()!r}),",
            f"    np.array({m.d.tolist()!r}),",
            f"    {m.sample_time!r}, inputs={list(m.inputs)!r}, outputs={list(m.outputs)!r}, states={list(m.states)!r},",
            ")",
        ]
    return "\n".join(lines) + "\n"


def _mat(gain_file: GainFile, found: dict[str, Matrices], scenario: str, path: Path) -> None:
    import scipy.io

    def cell(names: tuple[str, ...]) -> np.ndarray:
        out = np.empty((len(names), 1), dtype=object)
        for i, n in enumerate(names):
            out[i, 0] = n
        return out

    data: dict[str, Any] = {
        k: v for k, v in _header(gain_file, scenario).items() if k not in ("gains", "schema")
    }
    data["schema"] = SCHEMA
    data["gains"] = {k.replace("-", "_"): np.asarray(v, dtype=float) if not isinstance(v, dict) else json.dumps(v)
                     for k, v in gain_file.gains.items()}  # fmt: skip
    for name, m in found.items():
        data[name] = {"A": m.a, "B": m.b, "C": m.c, "D": m.d, "Ts": m.sample_time,
                      "inputs": cell(m.inputs), "outputs": cell(m.outputs), "states": cell(m.states)}  # fmt: skip
    with path.open("wb") as f:
        scipy.io.savemat(f, data, format="5", oned_as="column")


def _c_float(v: float) -> str:
    if not math.isfinite(v):
        raise InputError("gain file", "gains", v, "finite numbers for a C header")
    text = f"{float(v):.9g}"
    if "e" not in text and "." not in text:
        text += ".0"
    return text + "f"


def _c_array(m: np.ndarray) -> str:
    if m.ndim == 1:
        return "{" + ", ".join(_c_float(x) for x in m) + "}"
    return "{" + ", ".join(_c_array(row) for row in m) + "}"


def _c(gain_file: GainFile, found: dict[str, Matrices], scenario: str) -> str:
    ax = gain_file.axis.upper()
    p = f"QT_GAINS_{ax}"
    guard = f"QT_GAINS_{ax}_H"
    law = gain_file.servo()
    unit = "rad/s" if gain_file.axis == "yaw" else "rad"
    lines = [
        f"/* Gains of {gain_file.axis}-{gain_file.controller} ({gain_file.source}) for the rig firmware, written by",
        f" * `tune export --format c` (quadtune {VERSION}). C99, no code: macros only, floats as the Due computes them.",
        " * The law each tick k, as runtime/laws.py servo_step runs it (docs/reference.md):",
        " *   e = r - y;  D = a D - (1 - a) kd (ydot - rdot), a = tf / (tf + Ts);  I = I + ki Ts e",
        " *   (I held while the demand is beyond +-u_max in the direction of e);  u = kr r - ky y + I + D + u_ff,",
        " *   clamped to +-u_max. Constant-reference laws: rdot = u_ff = 0. */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        f'#define {p}_AXIS "{gain_file.axis}"',
        f'#define {p}_CONTROLLER "{gain_file.controller}"',
        f"#define {p}_SAMPLE_TIME {_c_float(gain_file.sample_time)} /* Ts [s] */",
        f"#define {p}_U_MAX {_c_float(gain_file.u_max)} /* per-axis command limit [PWM] */",
    ]
    feedback = law.feedback if isinstance(law, ModelFollowingGains) else law if isinstance(law, ServoGains) else None
    if feedback is not None:
        lines += [
            "",
            "/* The law's canonical parameters (runtime/laws.py ServoGains). */",
            f"#define {p}_KR {_c_float(feedback.kr)} /* reference gain [PWM/{unit}] */",
            f"#define {p}_KY {_c_float(feedback.ky)} /* output gain [PWM/{unit}] */",
            f"#define {p}_KI {_c_float(feedback.ki)} /* integral gain [PWM/({unit} s)] */",
            f"#define {p}_KD {_c_float(feedback.kd)} /* rate gain [PWM s/rad] */",
            f"#define {p}_TF {_c_float(feedback.tf)} /* derivative filter time constant [s] */",
        ]
    if isinstance(law, ModelFollowingGains):
        mdl = law.model
        n = len(mdl.gamma)
        lines += [
            "",
            "/* The 2-DOF law's reference model (runtime/model_following.py): a 7th-order step of duration T, its",
            " * feedforward u_ff = P0 yd + P1 yd' + P2 yd'' + P3 yd''', and the nominal sampled model it runs. */",
            f"#define {p}_DURATION {_c_float(law.duration)} /* T [s] */",
            *(f"#define {p}_P{i} {_c_float(c)} /* [PWM s^{i}/{unit}] */" for i, c in enumerate(mdl.inverse())),
            f"#define {p}_MODEL_STATES {n}",
            f"#define {p}_MODEL_DELAY {mdl.delay} /* [samples] */",
            f"#define {p}_MODEL_PHI {_c_array(np.array(mdl.phi))}",
            f"#define {p}_MODEL_GAMMA {_c_array(np.array(mdl.gamma))}",
            f"#define {p}_MODEL_CY {_c_array(np.array(mdl.cy))}",
            f"#define {p}_MODEL_CD {_c_array(np.array(mdl.cd))}",
        ]
    ctl = found["controller"]
    nc = ctl.a.shape[0]
    lines += [
        "",
        "/* The law as a linear controller while nothing clamps: xc[k+1] = A xc[k] + B m[k], u[k] = C xc[k] + D m[k],",
        f" * m = [{', '.join(ctl.inputs)}], state [{', '.join(ctl.states)}]"
        + (" (the MPC's constrained law needs its QP, runtime/mpc.py)." if gain_file.controller == "mpc" else ".") + " */",
        f"#define {p}_NC {nc}",
        f"#define {p}_NM {len(ctl.inputs)}",
        f"#define {p}_A {_c_array(ctl.a)}",
        f"#define {p}_B {_c_array(ctl.b)}",
        f"#define {p}_C {_c_array(ctl.c[0])}",
        f"#define {p}_D {_c_array(ctl.d[0])}",
        "",
        f"#endif /* {guard} */",
    ]
    return "\n".join(lines) + "\n"


def export_text(gain_file: GainFile, fmt: str, found: dict[str, Matrices], scenario: str) -> str:
    """The text of a ``control``, ``json`` or ``c`` export."""
    return {"control": _python, "json": _json, "c": _c}[fmt](gain_file, found, scenario)


def write_export(
    gain_file: GainFile, plant: DiscretePlant, scenario: str, fmt: str, path: Path, *, force: bool = False
) -> Path:
    """Write ``gain_file``'s export in ``fmt`` on ``plant`` (labelled ``scenario``) to ``path``, whole; a file there only
    with ``force``."""
    if fmt not in FORMATS:
        raise InputError("option", "--format", fmt, ", ".join(FORMATS))
    output = FileOutput(path, force=force)
    found = systems(gain_file, plant)
    if fmt == "mat":
        with output.staged() as staged:
            _mat(gain_file, found, scenario, staged)
        return path
    return output.write_text(export_text(gain_file, fmt, found, scenario))
