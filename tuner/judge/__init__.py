"""Judging a design: specs, step metrics, the batched evaluator, verdicts, assessments, certificates, tables."""
