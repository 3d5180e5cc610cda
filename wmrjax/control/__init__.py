"""Controllers: the protocol (`Controller`, `ControlOutput`), the paper's gains and
its two controllers (robust, feedback linearisation), and the behaviours they hold as
objects (the kinematic laws, the boundary layers, the adaptation laws), and the motor
saturation."""
