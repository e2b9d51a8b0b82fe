"""The compiled batch stepper gives the numpy simulator's states (plant.simulator.advance) to 1e-9, batch or single rig."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from plant import sim_kernel
from plant.rig import load_rig
from plant.simulator import NX, SimParams, advance, sim_params


def _batch(rigs: int, seed: int) -> tuple[np.ndarray, np.ndarray, SimParams]:
    """Seeded states (tilted up to 0.6 rad, spinning, motors off their hover), commands beyond 0..180 and varied rigs."""
    rng = np.random.default_rng(seed)
    base = sim_params(load_rig("paper"))
    fields = {f.name: float(getattr(base, f.name)) * rng.uniform(0.7, 1.3, rigs) for f in dataclasses.fields(SimParams)}
    fields["disturbance_pitch"] = rng.normal(0.0, 0.02, rigs)
    fields["disturbance_roll"] = rng.normal(0.0, 0.02, rigs)
    x = np.concatenate(
        [rng.uniform(-0.6, 0.6, (rigs, 3)), rng.uniform(-2.0, 2.0, (rigs, 3)), rng.uniform(-0.3, 0.3, (rigs, 8))], axis=1
    )
    u = rng.uniform(-40.0, 220.0, (rigs, 4))
    return x, u, SimParams(**fields)


@pytest.mark.parametrize("rigs", [1, 7, 300])
def test_a_batch_step_is_the_numpy_step(rigs: int) -> None:
    x, u, params = _batch(rigs, 11 + rigs)
    for dt, substep in ((0.01, 0.005), (0.01, 0.002), (0.03, 0.005)):
        want = advance(x, u, params, dt, substep)
        got = sim_kernel.advance(x, u, params, dt, substep)
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
        assert not np.array_equal(want, x)  # it moved


def test_a_flight_of_many_steps_stays_on_the_numpy_trajectory() -> None:
    x, u, params = _batch(64, 3)
    xn = xc = x * 0.2
    table = sim_kernel.packed(params, 64)
    for k in range(200):
        uk = u if k % 50 < 25 else 180.0 - u
        xn = advance(xn, uk, params, 0.01)
        xc = sim_kernel.advance_packed(xc, uk, table, 0.01)
    np.testing.assert_allclose(xc, xn, rtol=1e-9, atol=1e-11)


def test_one_rig_with_float_parameters_as_the_simulated_rig_steps_it() -> None:
    params = sim_params(load_rig("paper"))
    x = np.zeros(NX)
    x[1] = 0.2
    u = np.array([120.0, 110.0, 70.0, 60.0])
    got = sim_kernel.advance(x, u, params, 0.01)
    assert got.shape == (NX,)
    np.testing.assert_allclose(got, advance(x, u, params, 0.01), rtol=1e-9, atol=1e-13)
