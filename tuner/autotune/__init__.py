"""`tune autotune`: from an untuned rig to validated gains in one command, in closed loop (issue 24).

Stage by stage (:mod:`tuner.autotune.session`): hold the rig with a design on the rig file's nominal
model, excite it in closed loop at the reference, identify the plant from that run (closed-loop
instrumental variables, :mod:`tuner.identify.closed_loop`), design on the identified model and its
uncertainty (the design job, :mod:`tuner.design.job`), fly the new design's step profile and set each
measured step beside its prediction (:mod:`tuner.deploy.session`); the report says what each stage found
(:mod:`tuner.autotune.report`).
"""

from tuner.autotune.session import STAGES, AutotuneResult, StageFailed, is_autotune_output, run_autotune

__all__ = ["STAGES", "AutotuneResult", "StageFailed", "is_autotune_output", "run_autotune"]
