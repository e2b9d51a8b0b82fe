"""Deploying gain files (`tune deploy`): validate on the target rig, run the 100 Hz loop, judge each step."""
