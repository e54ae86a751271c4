"""Simulation: the one fixed-step closed loop, references, disturbances, metrics, batch runs."""
