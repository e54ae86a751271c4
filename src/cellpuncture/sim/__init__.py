"""Simulation: the one fixed-step closed loop, references, disturbances, metrics, batch runs, the
puncture loop and the XYZ stage's moves."""
