"""quadtune's public Python API: design, evaluate and sweep controllers, read and write gain files and rigs, and hand a
gain file's loop to python-control, MATLAB or the firmware.

Every function here is what a `tune` command runs (the CLI is a thin face on them); docs/api.md has a
walk-through with examples that the test suite runs. Import it as::

    import tuner.api as qt

Arguments that name a rig take the embedded name (``"paper"``), a rig file's path or a :class:`plant.rig.Rig`;
a spec, None (the paper's requirements, ``tuner/specs/paper.toml``), a spec file's path or a
:class:`tuner.judge.spec.Spec`; a gain file, its path or a :class:`tuner.gainfile.GainFile`. Bad input raises
:class:`plant.errors.InputError`, whose message is the one line `tune` prints. SI units throughout (rad, rad/s,
s); commands in PWM.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from plant.errors import InputError
from plant.rig import AXES, Rig
from plant.uncertainty import Scenario
from tuner.gainfile import GainFile
from tuner.judge.spec import Spec

if TYPE_CHECKING:
    import control

    from tuner.judge.assess import Assessment
    from tuner.sweep.run import SweepResult

__all__ = [
    "EXAMPLES",
    "Assessment",
    "GainFile",
    "Rig",
    "Scenario",
    "Spec",
    "closed_loop",
    "controller",
    "design",
    "evaluate",
    "export",
    "load_gain_file",
    "load_rig",
    "load_spec",
    "loop",
    "save_gain_file",
    "save_rig",
    "scenarios",
    "sweep",
]

EXAMPLES = Path(__file__).parent / "examples"
"""The paper's own designs as gain files (Table 2 PID, §4.3.1 LQR, LQR-FF, the yaw PI), shipped in the package."""

RigLike = str | Path | Rig
SpecLike = str | Path | Spec | None
GainFileLike = str | Path | GainFile


def __getattr__(name: str) -> object:  # the names of the annotations, importable without paying for the judge at import
    if name == "Assessment":
        from tuner.judge.assess import Assessment

        return Assessment
    raise AttributeError(f"module 'tuner.api' has no attribute {name!r}")


# ---------------------------------------------------------------------- files


def load_rig(rig: RigLike = "paper") -> Rig:
    """Read and validate a rig.

    Parameters
    ----------
    rig : ``"paper"`` (the embedded rig of the paper, Table 1, Eq. 15, 20, 22-23), a rig file's path (TOML), or a Rig

    Returns
    -------
    Rig
        Its models, actuators, sample time [s], ``u_max`` [PWM], delay [samples] and IMU figures.

    Examples
    --------
    >>> rig = load_rig("paper")
    >>> rig.sample_time, rig.u_max, rig.delay
    (0.01, 50.0, 1)
    """
    if isinstance(rig, Rig):
        return rig
    from plant.rig import load_rig as _load

    return _load(rig)


def save_rig(rig: RigLike, path: str | Path, *, overwrite: bool = False) -> Path:
    """Write ``rig`` as a rig file (TOML) that :func:`load_rig` reads back to the same rig.

    A rig read from a file is written with every table of that file (its comments are not kept).
    The file is written whole; one that exists is refused unless ``overwrite``.

    Parameters
    ----------
    rig : the rig (or its name or path)
    path : where to write
    overwrite : replace a file at ``path``

    Returns
    -------
    Path
        ``path``.
    """
    from plant.rig import rig_file_data, rig_from_text
    from tuner.identify.identified_rig import toml_text
    from tuner.outputs import FileOutput

    the_rig = load_rig(rig)
    data = rig_file_data(the_rig) or _rig_data(the_rig)
    text = toml_text(data)
    rig_from_text(text, str(path))  # it must load before it is written
    return FileOutput(Path(path), force=overwrite).write_text(text)


def _rig_data(rig: Rig) -> dict[str, object]:
    """The rig-file tables of a rig made in code (it has no file to copy)."""
    import dataclasses

    models: dict[str, object] = {}
    for axis in AXES:
        found = rig.models.get(axis, {})
        if "identified" in found and not (axis == "roll" and found == rig.models.get("pitch")):
            tf = found["identified"]
            models[axis] = {"identified": {"num": list(tf.num), "den": list(tf.den)}}
    data: dict[str, object] = {
        "name": rig.name, "sample_time": rig.sample_time, "u_max": rig.u_max, "delay": rig.delay,
        "params": dataclasses.asdict(rig.params),
        "actuator": {"thrust": dataclasses.asdict(rig.thrust), "torque": dataclasses.asdict(rig.torque)},
        "imu": dataclasses.asdict(rig.imu), "models": models,
    }  # fmt: skip
    if rig.uncertainty:
        data["uncertainty"] = rig.uncertainty
    return data


def load_spec(spec: SpecLike = None) -> Spec:
    """Read and validate a spec: the requirements per axis and the uncertainty set's spreads.

    Parameters
    ----------
    spec : None for the paper's requirements (``tuner/specs/paper.toml``, §4), a spec file's path, or a Spec

    Examples
    --------
    >>> req = load_spec().requirements("pitch")
    >>> req.rise_time, req.settling_time, req.overshoot  # s, s, % (paper §4)
    (1.5, 2.0, 10.0)
    """
    if isinstance(spec, Spec):
        return spec
    from tuner.judge.spec import load_spec as _load

    return _load(spec)


def load_gain_file(gain_file: GainFileLike) -> GainFile:
    """Read and validate a gain file (JSON, schema ``quadtune.gains/1``; docs/reference.md has its fields).

    Examples
    --------
    >>> gf = load_gain_file(EXAMPLES / "paper-lqr-ff-pitch.json")
    >>> gf.axis, gf.controller, gf.gains["K"], gf.gains["ki"]
    ('pitch', 'lqr-ff', [33.1, 7.9], 50.0)
    """
    if isinstance(gain_file, GainFile):
        return gain_file
    from tuner.gainfile import load_gain_file as _load

    return _load(gain_file)


def save_gain_file(gain_file: GainFile, path: str | Path, *, overwrite: bool = False) -> Path:
    """Write a gain file whole; one that exists is refused unless ``overwrite``. Infinite numbers are written as null."""
    from tuner.gainfile import write_gain_file

    return write_gain_file(path, gain_file, overwrite=overwrite)


# ---------------------------------------------------------------------- the uncertainty set


def scenarios(axis: str, *, rig: RigLike = "paper", spec: SpecLike = None) -> list[Scenario]:
    """The uncertainty set of ``axis``: the nominal scenario first, then every vertex (docs/reference.md).

    Each :class:`plant.uncertainty.Scenario` has a ``label`` and ``discrete(Ts)``, its ZOH plant with the delay.

    Examples
    --------
    >>> cases = scenarios("pitch")
    >>> cases[0].label, len(cases)
    ('identified nominal tau=0.1s delay=1', 66)
    """
    from plant.uncertainty import scenarios as _scenarios

    if axis not in AXES:
        raise InputError("option", "axis", axis, "one of " + ", ".join(AXES))
    return _scenarios(load_rig(rig), axis, load_spec(spec).robustness)


def _scenario(axis: str, rig: Rig, spec: Spec, scenario: int | str | Scenario) -> Scenario:
    if isinstance(scenario, Scenario):
        return scenario
    cases = scenarios(axis, rig=rig, spec=spec)
    if isinstance(scenario, int) and not isinstance(scenario, bool) and 0 <= scenario < len(cases):
        return cases[scenario]
    for c in cases:
        if c.label == scenario:
            return c
    expected = f"an index 0..{len(cases) - 1} or a label of the {axis} set, e.g. {cases[0].label!r}"
    raise InputError("option", "scenario", scenario, expected)


# ---------------------------------------------------------------------- design, evaluate, sweep


def design(
    axis: str,
    controller: str,
    *,
    rig: RigLike = "paper",
    spec: SpecLike = None,
    seed: int = 0,
    objective: str | None = None,
    settling: float | None = None,
    nominal_only: bool = False,
    force: bool = False,
) -> GainFile:
    """Tune one controller family on one axis, as ``tune design --axis AXIS --controller CONTROLLER`` does.

    The search, the interior worst-case search, the checks beyond the scenario set (1,000 interior plants,
    command noise) and the claim are those of `tune design`; the result is the gain file it would write,
    in memory (:func:`save_gain_file` writes it). Same seed, same gains.

    Parameters
    ----------
    axis : ``"pitch"``, ``"roll"`` or ``"yaw"``
    controller : ``"pid"``, ``"pi"``, ``"lqr"``, ``"lqr-ff"``, ``"2dof"`` or ``"mpc"``
    rig, spec : what to tune on and against (module docstring)
    seed : seed of the global search (an integer >= 0)
    objective : ``"robust"``, ``"fast"`` or ``"balanced"`` (``tune design --objective``); None: the family's default
    settling : hard goal on the worst-case settling time [s] (``tune design --settling``); not with ``objective``
    nominal_only : search on the nominal model only, as the paper did (still judged on the whole set)
    force : design on a spec step beyond the rig's envelope (a unit slip otherwise refused)

    Returns
    -------
    GainFile
        With ``extra["predicted"]`` (the claim: nominal and worst metrics, margins, disturbance, interior,
        command noise, pass) and a digest of what was judged.
    """
    from runtime.laws import CONTROLLERS
    from tuner.design.families import family
    from tuner.design.goal import OBJECTIVES
    from tuner.design.job import gain_file_of, searched
    from tuner.design.knob import check_settling
    from tuner.design.mpc_design import check_axis
    from tuner.design.problem import Problem
    from tuner.judge.safe_steps import check_steps

    if axis not in AXES:
        raise InputError("option", "axis", axis, "pitch, roll or yaw")
    if controller not in CONTROLLERS:
        raise InputError("option", "controller", controller, ", ".join(CONTROLLERS))
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError("option", "seed", seed, "an integer >= 0")
    if objective is not None and objective not in OBJECTIVES:
        raise InputError("option", "objective", objective, "robust, balanced or fast")
    if objective is not None and settling is not None:
        raise InputError("option", "settling", settling, "one of settling and objective, not both")
    the_rig, the_spec = load_rig(rig), load_spec(spec)
    the_spec.requirements(axis)
    if controller == "mpc":
        check_axis(axis)
    else:
        family(controller, axis, the_rig)
    if settling is not None:
        check_settling(settling, the_rig, the_spec, (axis,))
    check_steps(the_spec, the_rig, (axis,), force=force)
    problem = Problem.build(the_rig, the_spec, (axis,))
    run: dict[str, Any] = dict(seed=seed, nominal_only=nominal_only, progress=None, problem=problem)
    knob: dict[str, Any] = dict(settling_target=settling, objective=objective, front=None, effort=1.0)
    d = searched(the_rig, the_spec, axis, controller, run, knob)  # what `tune design` writes for it, the promise kept
    return gain_file_of(d, the_rig, the_spec, nominal_only, problem)


def evaluate(gain_file: GainFileLike, *, rig: RigLike = "paper", spec: SpecLike = None) -> Assessment:
    """Judge a gain file afresh on the rig's nominal model and its uncertainty set, as ``tune evaluate`` does.

    The file's own ``predicted`` block is never used. The step is the spec's, from rest, on the sampled loop
    that runs (docs/reference.md); the margins are those of the loop broken at the actuator input.

    Returns
    -------
    Assessment
        ``nominal`` and ``worst`` metrics (``rise_time`` [s], ``settling_time`` [s], ``overshoot`` [%],
        ``steady_state_error`` [%], ``peak_u`` [PWM]), ``passed``, ``margin`` and ``binding``, ``stability``
        (every scenario's margins), ``labels`` (the scenarios'), and ``predicted()``: the gain file's block.

    Examples
    --------
    >>> a = evaluate(EXAMPLES / "paper-lqr-ff-pitch.json")
    >>> round(a.nominal["overshoot"], 2), a.scenarios, a.passed
    (1.41, 66, True)
    """
    from tuner.judge.assess import assess

    gf = load_gain_file(gain_file)
    the_rig = load_rig(rig)
    if abs(gf.sample_time - the_rig.sample_time) > 1e-12:
        expected = f"the rig's sample time {the_rig.sample_time} s"
        raise InputError(gf.source or "gain file", "sample_time", gf.sample_time, expected)
    return assess(gf.servo(), the_rig, gf.axis, load_spec(spec))


def sweep(
    gain_files: Sequence[GainFileLike],
    out: str | Path,
    *,
    rig: str | Path | Rig = "paper",
    spec: str | Path | None = None,
    samples: int = 10_000,
    spread: float | None = 0.2,
    seed: int = 0,
    force: bool = False,
) -> SweepResult:
    """Monte Carlo robustness sweep of gain files, as ``tune sweep`` does (in this process): yield, worst cases, plots.

    Parameters
    ----------
    gain_files : gain files on disk (their paths, or GainFile objects read from files)
    out : directory for samples.csv, summary.json and the plots, written whole (``force`` replaces a previous set)
    samples : scenarios drawn per gain file
    spread : relative spread of every coefficient around the nominal model (0.2: ±20 %); None searches each
        file's robustness margin (``tune sweep --spread auto``)
    seed : seed of the draws

    Returns
    -------
    SweepResult
        ``summary`` (what summary.json holds: per file its yield and worst cases), ``written``, ``failing``.
    """
    from tuner.sweep.run import SweepOptions, run_sweep

    paths = [Path(g.source) if isinstance(g, GainFile) else Path(g) for g in gain_files]
    rig_name = rig.source if isinstance(rig, Rig) else rig
    options = SweepOptions(samples=samples, spread=spread, seed=seed, force=force, progress=False)
    return run_sweep(paths, Path(out), rig_name, None if spec is None else Path(spec), options)


# ---------------------------------------------------------------------- the loop, for python-control


def controller(gain_file: GainFileLike) -> control.StateSpace:
    """The law as a discrete python-control ``StateSpace`` while nothing clamps.

    PID, PI, LQR and LQR-FF: inputs ``[r, y, ydot]``, output ``u`` [PWM], state the law's ``[I, D]`` [PWM]
    (the integrator and the filtered rate term). 2-DOF and MPC: their linear feedback at r = 0, inputs
    ``[y, ydot]`` (the 2-DOF law's PID; the MPC's unconstrained law, state its observer and past commands).

    Examples
    --------
    >>> k = controller(EXAMPLES / "paper-lqr-ff-pitch.json")
    >>> k.ninputs, k.noutputs, k.dt
    (3, 1, 0.01)
    >>> [round(float(v), 3) for v in k.D[0]]  # [kff + kI Ts, -(K0 + kI Ts), -K1]
    [24.6, -33.6, -7.9]
    """
    from tuner.loops import controller_of

    return controller_of(load_gain_file(gain_file)).to_control()


def closed_loop(
    gain_file: GainFileLike, *, rig: RigLike = "paper", spec: SpecLike = None, scenario: int | str | Scenario = 0
) -> control.StateSpace:
    """The sampled closed loop of a PID, PI, LQR, LQR-FF or robust-ff gain file on one scenario: input r, outputs ``[y, u]``.

    The loop the judge simulates (ZOH plant with its actuator lag and computational delay, the law), as a
    python-control ``StateSpace`` with ``dt = Ts``: its step response is the judged one while ``|u| <= u_max``.

    Parameters
    ----------
    scenario : an index into :func:`scenarios` (0, the default: the nominal model), a label, or a Scenario

    Examples
    --------
    >>> import control, numpy as np
    >>> cl = closed_loop(EXAMPLES / "paper-lqr-ff-pitch.json")
    >>> info = control.step_info(cl[0, 0], T=np.arange(501) * 0.01, SettlingTimeThreshold=0.05)
    >>> round(info["Overshoot"], 2), round(info["SettlingTime"], 2)  # %, s
    (1.41, 0.84)
    """
    from tuner.loops import closed_loop_of

    gf = load_gain_file(gain_file)
    the_rig, the_spec = load_rig(rig), load_spec(spec)
    return closed_loop_of(gf, _scenario(gf.axis, the_rig, the_spec, scenario).discrete(the_rig.sample_time)).to_control()


def loop(
    gain_file: GainFileLike, *, rig: RigLike = "paper", spec: SpecLike = None, scenario: int | str | Scenario = 0
) -> control.StateSpace:
    """The loop broken at the actuator input, ``L(z) = -z^-D K(z) P(z)``, on one scenario (every family).

    python-control's negative-feedback convention: ``control.feedback(L, 1)`` is the closed loop and
    ``control.stability_margins(L)`` its margins, the judge's (docs/reference.md, "Margins").

    Examples
    --------
    >>> import control, numpy as np, warnings
    >>> with warnings.catch_warnings():
    ...     warnings.simplefilter("ignore")  # python-control's note that it uses its frequency-response method
    ...     gm, pm, *_ = control.stability_margins(loop(EXAMPLES / "paper-lqr-ff-pitch.json"))
    >>> round(float(20 * np.log10(gm)), 2), round(float(pm), 2)  # dB, deg
    (12.67, 30.61)
    """
    from tuner.loops import loop_at_input_of

    gf = load_gain_file(gain_file)
    the_rig, the_spec = load_rig(rig), load_spec(spec)
    return loop_at_input_of(gf, _scenario(gf.axis, the_rig, the_spec, scenario).discrete(the_rig.sample_time)).to_control()


def export(
    gain_file: GainFileLike,
    path: str | Path,
    fmt: str,
    *,
    rig: RigLike = "paper",
    spec: SpecLike = None,
    scenario: int | str | Scenario = 0,
    force: bool = False,
) -> Path:
    """Write a gain file's controller, closed loop and loop at the input on one scenario, as ``tune export`` does.

    Parameters
    ----------
    fmt : ``"control"`` (a Python file building python-control StateSpace objects ``controller``, ``closed_loop``,
        ``loop``), ``"mat"`` (MATLAB, scipy.io.savemat), ``"json"`` (the matrices) or ``"c"`` (a C99 header of the
        gains for the firmware)
    force : replace a file at ``path`` (refused otherwise)
    """
    from tuner.export import write_export

    gf = load_gain_file(gain_file)
    the_rig, the_spec = load_rig(rig), load_spec(spec)
    case = _scenario(gf.axis, the_rig, the_spec, scenario)
    return write_export(gf, case.discrete(the_rig.sample_time), case.label, fmt, Path(path), force=force)
