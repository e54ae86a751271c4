"""Hardware: capability interfaces, rig files, backends (sim, hil; daqmx and ljm for NI and LabJack DAQs,
a Sutter or Sensapex manipulator beside either), and the real-time loop runner."""
