"""Studies: many rollouts at once: sweeps and their labelled results, gradient and CMA-ES
tuning, success boundaries, the paper's reproduction and readings."""
