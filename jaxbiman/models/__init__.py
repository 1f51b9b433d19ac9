"""Models: the paper's equations, one home each: the adaptive law, the controller's torques,
the ball, the disturbances, the reference trajectory, the joint dynamics, the failure checks,
sensors and actuators, and the metrics."""
