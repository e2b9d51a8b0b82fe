"""What runs at 100 Hz: the control laws, the estimator, the mixer, the loop, backends and safety."""
