"""Simulation: the integrators, the closed-loop rollout, its costs, divergence
checks, stiffness and the metrics of a recorded rollout. It knows the protocols of
`wmrjax.control` and `wmrjax.model`, never a concrete controller or a name."""
