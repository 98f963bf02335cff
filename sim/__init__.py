"""The simulated boxfish: the paper's model, sensors, estimator and controller. Pure computation, no I/O."""
