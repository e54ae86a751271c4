"""The autonomous puncture: stages, supervisor, campaigns."""
