"""Simulation: the integrators, the closed-loop rollout and its settings, its one result
type (`Solution`), costs, the user's metrics (`Metric`), divergence checks, stiffness
and the metrics of a recorded rollout. It knows the protocols of `wmrjax.control` and
`wmrjax.model`, never a concrete controller or a name."""
