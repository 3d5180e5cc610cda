"""Controllers: the protocol (`Controller`, `ControlOutput`), the paper's gains and
its two controllers (robust, feedback linearisation), the kinematic law, the
boundary layers and the motor saturation."""
