"""The robot and its world: robot parameters, kinematics, the plants (printed and
Lagrangian dynamics), scenarios, their time signals and presets."""
