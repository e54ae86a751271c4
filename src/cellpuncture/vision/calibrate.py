"""Camera-to-stage calibration: pixel size and rotation from a few stage moves and a tracked feature.

Moving the stage by ``dq`` (stage axes, micrometres) moves a feature fixed to
the chip by ``dp = R(theta) dq / s`` in the image (pixels), with ``s`` the
pixel size [um/px] and ``theta`` the camera's rotation.  A least-squares fit
of the 2x2 map ``A = R / s`` over the moves gives both; the workflow then
works in stage coordinates: ``dq = s R^T dp``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.errors import ConfigError


@dataclass(frozen=True)
class CameraCalibration:
    """``pixel_um`` [um/px], ``rotation_rad`` (image axes relative to the stage's), fit residual [px]."""

    pixel_um: float
    rotation_rad: float
    residual_px: float

    def image_to_stage(self, dp_px: np.ndarray) -> np.ndarray:
        """A displacement in the image [px] as a stage displacement [um]."""
        c, s = np.cos(self.rotation_rad), np.sin(self.rotation_rad)
        return self.pixel_um * np.array([[c, s], [-s, c]]) @ np.asarray(dp_px, float)


def calibrate_camera(moves_um: np.ndarray, positions_px: np.ndarray) -> CameraCalibration:
    """Fit from stage moves ``(n, 2)`` [um] and the feature's image positions ``(n + 1, 2)`` [px].

    Raises
    ------
    ConfigError
        With fewer than two independent moves.
    """
    dq = np.asarray(moves_um, float)
    p = np.asarray(positions_px, float)
    if dq.ndim != 2 or dq.shape[1] != 2 or p.shape != (dq.shape[0] + 1, 2):
        raise ConfigError("calibration needs moves (n, 2) and positions (n + 1, 2)")
    if dq.shape[0] < 2 or np.linalg.matrix_rank(dq) < 2:
        raise ConfigError("calibration needs at least two independent stage moves")
    dp = np.diff(p, axis=0)
    # dp = dq A^T, least squares for A (2x2), then the nearest scaled rotation
    at, *_ = np.linalg.lstsq(dq, dp, rcond=None)
    a = at.T
    theta = float(np.arctan2(a[1, 0] - a[0, 1], a[0, 0] + a[1, 1]))
    scale = 0.5 * np.hypot(a[0, 0] + a[1, 1], a[1, 0] - a[0, 1])  # 1 / pixel size
    c, s = np.cos(theta), np.sin(theta)
    pred = dq @ (scale * np.array([[c, -s], [s, c]])).T
    return CameraCalibration(float(1.0 / scale), theta, float(np.sqrt(np.mean((pred - dp) ** 2))))
