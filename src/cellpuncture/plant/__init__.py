"""Pure physics models: the piezo stage with Bouc-Wen hysteresis, amplifier, sensors, catalogue."""
