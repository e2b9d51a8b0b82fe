"""A run the spin check refused does not replace the user's log, even with --overwrite (issue 20's hostile trial, L4).

README: "`tune deploy --overwrite` keeps the old log until the new run ends, and for good if the run never
started"; a refused run never played its profile. The rig is :class:`scripted_rig.ScriptedRig`, level and
still whatever the motors do, so the spin check refuses it ("hardly any response"), over a real pty.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from plant.errors import InputError
from plant.rig import load_rig
from runtime.loop import LoopConfig
from runtime.protocol import Arm
from runtime.runlog import partial_path
from runtime.safety import SafetyLimits
from scripted_rig import Script, ScriptedRig
from support import write_paper_designs


def test_a_refused_spin_check_keeps_the_old_log_with_overwrite(tmp_path: Path) -> None:
    from tuner.deploy.session import deploy

    rig = load_rig("paper")
    gains = write_paper_designs(tmp_path / "gains", rig) / "paper-lqr-ff-pitch.json"
    log = tmp_path / "run.csv"
    log.write_text("the user's own data\n")
    scripted = ScriptedRig(Script()).start()
    try:
        with pytest.raises(InputError) as caught:
            deploy([gains], rig, port=scripted.path, log=log, overwrite=True, realtime=False,
                   limits=SafetyLimits(silence=1.0, status_silence=2.0),
                   config=LoopConfig(sample_time=rig.sample_time, preflight=0.2, ramp=0.2))  # fmt: skip
    finally:
        scripted.stop()
    assert "spin check pitch" in str(caught.value) and "the existing log was kept" in str(caught.value)
    assert scripted.sent(Arm)  # it flew the ramp and the doublet: the refusal, not a run that never armed
    assert log.read_text() == "the user's own data\n" and not partial_path(log).exists()
