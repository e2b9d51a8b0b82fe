"""System identification (`tune excite`, `tune identify`): excitation profiles, models from run logs, rig files."""
