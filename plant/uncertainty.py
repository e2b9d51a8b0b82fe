"""Uncertainty sets: the scenarios (plant model, parameter vertex, actuator lag, delay) a design must pass."""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass

from plant.models import DiscretePlant, TransferFunction, discretise
from plant.rig import Actuator, Rig

__all__ = [
    "JudgedSpread",
    "Robustness",
    "Scenario",
    "coefficient_names",
    "identified_range",
    "judged_spreads",
    "nominal_scenario",
    "robustness_for",
    "scenarios",
    "torque_input",
]


@dataclass(frozen=True)
class Robustness:
    """How the uncertainty set is built (the spec file's ``[robustness]`` table).

    Relative spreads scale the model coefficients to ``1 ± spread`` (vertices only):
    ``gain`` the numerator, ``damping`` the ``s`` coefficient and ``stiffness`` the constant term of
    a second-order model; ``pole`` the constant term of a first-order (yaw) model.
    """

    models: tuple[str, ...] = ("identified", "first-principles")
    gain: float = 0.2
    damping: float = 0.2
    stiffness: float = 0.2
    pole: float = 0.2
    actuator_tau: tuple[float, ...] = (0.05, 0.15)  #: actuator time constants [s]
    delay: tuple[int, ...] = (0, 1)  #: computational delays [samples]
    nominal: bool = True  #: also include each model at its nominal values


@dataclass(frozen=True)
class Scenario:
    """One plant the closed loop is simulated on."""

    axis: str
    model: str  #: model name, e.g. "identified"
    plant: TransferFunction  #: perturbed plant, actuator output -> axis output
    actuator: Actuator
    delay: int  #: computational delay [samples]
    label: str  #: human-readable description, e.g. "identified gain+20% tau=0.15s delay=1"
    torque_input: float | None = None  #: plant input per N m of torque on the body (:func:`torque_input`)

    def discrete(self, sample_time: float) -> DiscretePlant:
        """ZOH form at ``sample_time`` [s] (computed once per plant and sample time; each call gets its own arrays).

        A design job asks for the same scenarios' ZOH forms thousands of times (every batch its searches pack, every
        claim and certificate), each a matrix exponential: 22 s of the default job's CPU before they were kept.
        """
        key = (self.plant, self.actuator.gain, self.actuator.tau, sample_time, self.delay)
        try:
            d = _DISCRETE.get(key)
        except TypeError:  # an unhashable plant (coefficients in a list): not kept
            return discretise(self.plant, self.actuator.gain, self.actuator.tau, sample_time, self.delay)
        if d is None:
            d = _DISCRETE[key] = discretise(self.plant, self.actuator.gain, self.actuator.tau, sample_time, self.delay)
            if len(_DISCRETE) > 4096:
                _DISCRETE.pop(next(iter(_DISCRETE)))
        return dataclasses.replace(d, phi=d.phi.copy(), gamma=d.gamma.copy(), cy=d.cy.copy(), cd=d.cd.copy())


_DISCRETE: dict[tuple[object, ...], DiscretePlant] = {}
"""ZOH forms by (plant, actuator gain, time constant, sample time, delay): :meth:`Scenario.discrete`'s."""


def torque_input(rig: Rig, axis: str) -> float:
    """The plant input that acts as 1 N m of torque on the body: 1 / (4 R cos(alpha)) [N/(N m)] on pitch and roll
    (the torque of one newton of differential thrust, Eq. 13), 1 on the yaw rate (its input is the torque, Eq. 20)."""
    if axis == "yaw":
        return 1.0
    return 1.0 / (4.0 * rig.params.arm * math.cos(rig.params.arm_angle))


def nominal_scenario(rig: Rig, axis: str) -> Scenario:
    """The rig's nominal model of ``axis`` with its actuator and delay as the rig file gives them."""
    name, tf = rig.nominal_model(axis)
    act = rig.actuator(axis)
    label = f"{name} nominal tau={act.tau:g}s delay={rig.delay}"
    return Scenario(axis, name, tf, act, rig.delay, label, torque_input(rig, axis))


def scenarios(rig: Rig, axis: str, robustness: Robustness | None = None) -> list[Scenario]:
    """The uncertainty set of ``axis``: the nominal scenario first, then every vertex.

    For each of ``robustness.models`` the rig has: the nominal (if asked) and every vertex of
    ``gain × damping × stiffness`` (second order) or ``gain × pole`` (first order) at ``1 ± spread``,
    times each actuator time constant and each delay. Spreads the rig file identified from data
    (``[uncertainty.<axis>]``) widen the given ones where they are wider (:func:`robustness_for`). With the defaults
    this gives 66 pitch scenarios (2 models × 32 vertices + 2 nominals) and 17 yaw scenarios.
    """
    rob = robustness_for(rig, axis, robustness)
    act = rig.actuator(axis)
    available = rig.axis_models(axis)
    out = [nominal_scenario(rig, axis)]
    for name in rob.models:
        tf = available.get(name)
        if tf is None:
            continue
        if rob.nominal and name != out[0].model:
            label = f"{name} nominal tau={act.tau:g}s delay={rig.delay}"
            out.append(Scenario(axis, name, tf, act, rig.delay, label, torque_input(rig, axis)))
        spreads = [("gain", rob.gain)]
        spreads += [("damping", rob.damping), ("stiffness", rob.stiffness)] if tf.order == 2 else [("pole", rob.pole)]
        spreads = [(k, s) for k, s in spreads if s > 0]
        signs = itertools.product((-1.0, 1.0), repeat=len(spreads))
        for combo in signs:
            factors = {k: 1.0 + sign * s for (k, s), sign in zip(spreads, combo, strict=True)}
            perturbed = tf.scaled(
                gain=factors.get("gain", 1.0),
                damping=factors.get("damping", 1.0),
                stiffness=factors.get("stiffness", factors.get("pole", 1.0)),
            )
            text = " ".join(f"{k}{(f - 1) * 100:+.0f}%" for k, f in factors.items())
            for tau in rob.actuator_tau:
                for delay in rob.delay:
                    out.append(
                        Scenario(
                            axis, name, perturbed, Actuator(act.gain, tau), delay, f"{name} {text} tau={tau:g}s delay={delay}",
                            torque_input(rig, axis),
                        )
                    )
    return out


def robustness_for(rig: Rig, axis: str, robustness: Robustness | None = None) -> Robustness:
    """``robustness`` widened, coefficient by coefficient, to the range the rig file identified where that is wider.

    ``tune identify`` writes the identified model of an axis together with its uncertainty range,
    relative half-ranges from the estimate's standard deviations, as a table the rig file adds::

        [uncertainty.pitch]          # or roll; yaw has gain and pole
        gain = 0.05
        damping = 0.05
        stiffness = 0.05

    Both ranges are centred on the rig file's models, so their union is the wider of the two: the
    judged spread of each coefficient is ``max(spec, identified)`` (:func:`judged_spreads`). Data
    that pin a coefficient to ±5 % do not narrow the spec's ±20 %: the spec states what the design
    must survive, and the data say nothing of what the model leaves out; poor data (a range wider
    than the spec's) do widen it. To judge on a narrower set, say so in the spec file (a smaller
    ``[robustness]`` spread). Actuator lags, delays and the model list stay the spec's. An axis the
    rig file has no range for keeps the spec's (roll, while it follows pitch's model, see
    :func:`identified_range`).
    """
    rob = robustness or Robustness()
    judged = {s.name: s.judged for s in judged_spreads(rig, axis, rob)}
    get = judged.get
    return dataclasses.replace(
        rob, gain=get("gain", rob.gain), damping=get("damping", rob.damping), stiffness=get("stiffness", rob.stiffness),
        pole=get("pole", rob.pole),
    )  # fmt: skip


@dataclass(frozen=True)
class JudgedSpread:
    """One coefficient's relative half-range in the judged uncertainty set, and where it comes from."""

    name: str  #: gain, damping, stiffness (second order) or gain, pole (first order)
    spec: float  #: the spec's ``[robustness]`` half-range, relative
    identified: float | None  #: the rig file's identified half-range, relative, or None
    table: str | None  #: the rig-file table the identified range was read from, e.g. ``uncertainty.pitch``

    @property
    def judged(self) -> float:
        """The half-range the scenarios are built with: the wider of the two (their union)."""
        return self.spec if self.identified is None else max(self.spec, self.identified)

    @property
    def source(self) -> str:
        """Which range decided :attr:`judged`, in a gain file's words."""
        if self.identified is not None and self.identified > self.spec:
            return f"rig file [{self.table}]"
        return "spec [robustness]"


def coefficient_names(axis: str) -> tuple[str, ...]:
    """The spread names of an axis's model: ``gain, pole`` for the first-order yaw rate, else ``gain, damping, stiffness``."""
    return ("gain", "pole") if axis == "yaw" else ("gain", "damping", "stiffness")


def identified_range(rig: Rig, axis: str) -> tuple[str, dict[str, float]] | None:
    """The rig file's ``[uncertainty.<axis>]`` table as ``(table name, spreads)``, or None.

    Roll without a table of its own takes pitch's while its models are pitch's (a rig file without
    ``[models.roll]``, the paper's symmetry, §3.1): its nominal model then *is* the one the pitch
    data identified, known no better than they say. As the union can only widen the spec's range,
    this changes roll's set only when the pitch data know the model less well than the spec assumes.
    """
    if rig.uncertainty.get(axis):
        return f"uncertainty.{axis}", rig.uncertainty[axis]
    if axis == "roll" and rig.uncertainty.get("pitch") and rig.models.get("roll") == rig.models.get("pitch"):
        return "uncertainty.pitch", rig.uncertainty["pitch"]
    return None


def judged_spreads(rig: Rig, axis: str, robustness: Robustness | None = None) -> list[JudgedSpread]:
    """Each coefficient spread of ``axis``: the spec's, the rig file's identified one and the judged union."""
    rob = robustness or Robustness()
    found = identified_range(rig, axis)
    table, spreads = found if found is not None else (None, {})
    return [JudgedSpread(n, getattr(rob, n), spreads.get(n), table if n in spreads else None) for n in coefficient_names(axis)]
