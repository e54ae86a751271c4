"""Controllers: update laws with explicit state, compiled kernels, and a registry by name."""

from .registry import available_controllers, make_controller  # noqa: F401
