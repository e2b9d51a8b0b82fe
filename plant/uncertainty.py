"""Uncertainty sets: the scenarios (plant model, parameter vertex, actuator lag, delay) a design must pass."""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass

from plant.models import DiscretePlant, TransferFunction, discretise
from plant.rig import Actuator, Rig

__all__ = ["Robustness", "Scenario", "nominal_scenario", "robustness_for", "scenarios"]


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

    def discrete(self, sample_time: float) -> DiscretePlant:
        """ZOH form at ``sample_time`` [s]."""
        return discretise(self.plant, self.actuator.gain, self.actuator.tau, sample_time, self.delay)


def nominal_scenario(rig: Rig, axis: str) -> Scenario:
    """The rig's nominal model of ``axis`` with its actuator and delay as the rig file gives them."""
    name, tf = rig.nominal_model(axis)
    act = rig.actuator(axis)
    return Scenario(axis, name, tf, act, rig.delay, f"{name} nominal tau={act.tau:g}s delay={rig.delay}")


def scenarios(rig: Rig, axis: str, robustness: Robustness | None = None) -> list[Scenario]:
    """The uncertainty set of ``axis``: the nominal scenario first, then every vertex.

    For each of ``robustness.models`` the rig has: the nominal (if asked) and every vertex of
    ``gain × damping × stiffness`` (second order) or ``gain × pole`` (first order) at ``1 ± spread``,
    times each actuator time constant and each delay. Spreads the rig file identified from data
    (``[uncertainty.<axis>]``) replace the given ones (:func:`robustness_for`). With the defaults this gives 66 pitch
    scenarios (2 models × 32 vertices + 2 nominals) and 17 yaw scenarios.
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
            out.append(Scenario(axis, name, tf, act, rig.delay, f"{name} nominal tau={act.tau:g}s delay={rig.delay}"))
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
                            axis, name, perturbed, Actuator(act.gain, tau), delay, f"{name} {text} tau={tau:g}s delay={delay}"
                        )
                    )
    return out


def robustness_for(rig: Rig, axis: str, robustness: Robustness | None = None) -> Robustness:
    """``robustness`` with the coefficient spreads of ``axis`` taken from the rig file, where it has them.

    ``tune identify`` writes the identified model of an axis together with its uncertainty range,
    relative half-ranges from the estimate's standard deviations, as a table the rig file adds::

        [uncertainty.pitch]          # or roll; yaw has gain and pole
        gain = 0.013
        damping = 0.017
        stiffness = 0.008

    Those spreads replace the ones of ``robustness`` (the spec's guess) for this axis: the data
    say how well the coefficients are known. They scale every model in ``robustness.models``, as the
    spec's do; actuator lags, delays and the model list stay the spec's. Roll takes
    ``[uncertainty.roll]`` or, when the file gives roll no model of its own (roll is then pitch's
    model, Eq. 15), ``[uncertainty.pitch]``. A rig without the table leaves ``robustness`` as it is.
    """
    rob = robustness or Robustness()
    spreads = rig.uncertainty.get(axis)
    if not spreads:
        return rob
    get = spreads.get
    return dataclasses.replace(
        rob, gain=get("gain", rob.gain), damping=get("damping", rob.damping), stiffness=get("stiffness", rob.stiffness),
        pole=get("pole", rob.pole),
    )  # fmt: skip
