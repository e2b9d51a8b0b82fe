"""The compiled noise-free flight is tuner.sweep.nonlinear.fly's flight (numpy, the simulator's reference step), to 1e-9."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from plant.rig import load_rig
from plant.sim_kernel import packed
from tuner.judge.spec import load_spec
from tuner.sweep.flight_kernel import fly_servo
from tuner.sweep.nonlinear import _CONSTANT, fly, loops_of, perturbed_all
from tuner.sweep.run import SweepOptions, plan_sweep
from tuner.sweep.sampling import draw

EXAMPLES = Path(str(resources.files("tuner") / "examples"))
FILES = [EXAMPLES / n for n in ("paper-lqr-ff-pitch.json", "paper-pid-roll.json", "paper-pi-yaw.json")]


@pytest.mark.parametrize("coupled", [False, True])
def test_the_compiled_flight_is_the_numpy_flight(coupled: bool) -> None:
    options = SweepOptions(samples=40, spread=0.4, seed=7, nonlinear=True, coupled=coupled)
    plan = plan_sweep(FILES, load_rig("paper"), load_spec(), options)
    assert plan.nonlinear is not None
    n = 120
    for design in plan.designs:
        draws = draw(design.space, plan.seed, 0, 40)
        loops = loops_of(design, draws, coupled)
        params = perturbed_all(plan.nonlinear, loops)
        want = fly(loops, params, n, plan)
        prof = np.stack([np.tile(_CONSTANT, (n, 1)) if lp.profile is None else lp.profile[:n] for lp in loops])
        y, u = fly_servo(
            [lp.axis for lp in loops], np.stack([lp.gains for lp in loops]), prof,
            np.stack([lp.draws.step for lp in loops]), np.stack([lp.draws.delay for lp in loops]), packed(params, 40), n,
            plan.sample_time,
        )  # fmt: skip
        scale = np.abs(want.y[design.axis]).max()
        assert scale > 0.01  # it flew a step
        np.testing.assert_allclose(y, want.y[design.axis], rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(u, want.u[design.axis], rtol=0, atol=1e-9 * np.abs(want.u[design.axis]).max())
