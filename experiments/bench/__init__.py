"""The parts of `python -m experiments.benchmark`: how a case is timed, the JAX cases
(forward passes and gradients), the baselines and the roofline."""
