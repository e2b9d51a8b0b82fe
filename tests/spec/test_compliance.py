"""Spec compliance: every gain file that says it passes is re-checked, independently, on every scenario.

The re-check does not use quadtune's evaluator or metrics: each scenario's sampled loop is built
with python-control alone (:mod:`tuner.judge.reference`: ``control.c2d``, the law's linear recursion as
discrete transfer functions, ``control.interconnect``), simulated with ``control.forced_response``,
and scored with ``control.step_info`` against the reference; and its ``digest`` must hold (the sha256
of what was judged, recomputed by :func:`support.expected_digest` from the issue's definition), so
that the file checked is the file that was judged. A file
that claims to pass must not saturate, so the unsaturated linear loop is exact for it; the
exception is the MPC, whose box is part of the law: it is re-run as the rig runs it (the runtime's
OSQP law, deterministic settings) on the plant python-control discretises, and scored the same way
(:func:`support.mpc_step_response`). Times are compared with one sample of slack, the resolution of ``step_info``.

Gain files checked: those the default ``tune design`` writes (the session fixture), plus any in
the directory named by ``QUADTUNE_GAINS``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from support import recheck

pytestmark = pytest.mark.spec


def _gain_files(default_design: tuple[Path, object]) -> list[Path]:
    out, _ = default_design
    files = sorted(out.glob("*.json"))
    extra = os.environ.get("QUADTUNE_GAINS")
    if extra:
        files += sorted(Path(extra).glob("*.json"))
    return files


def test_every_passing_gain_file_meets_the_spec_on_every_scenario(default_design: tuple[Path, object]) -> None:
    files = _gain_files(default_design)
    assert files, "tune design wrote no gain files"
    claimed = 0
    for path in files:
        doc = json.loads(path.read_text())
        if doc.get("predicted", {}).get("pass") is not True:
            continue
        claimed += 1
        recheck(path)
    assert claimed > 0, "no gain file claims to pass: nothing was re-checked"
