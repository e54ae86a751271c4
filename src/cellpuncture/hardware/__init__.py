"""Hardware: capability interfaces, backends (sim, hil), and the real-time loop runner."""
