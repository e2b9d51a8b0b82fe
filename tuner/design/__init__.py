"""Designing controllers (`tune design`): families, search, refinement, and the job that writes gain files."""
