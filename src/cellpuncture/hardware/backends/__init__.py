"""Backends behind the capability interfaces; real-device ones are imported only when chosen."""
