"""Core shapes shared by every layer: errors, units and configuration loading."""
