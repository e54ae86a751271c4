"""Vision: detectors (OpenCV), the synthetic microscope, calibration."""
