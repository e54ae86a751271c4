"""Experiments: named jobs that combine a plant, a controller and a reference, and save what they ran."""
