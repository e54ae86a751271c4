"""Organelle and store detection in microscope images (ch. 9), OpenCV, ndarray in, result out.

* mitochondria (MitoTracker red): HSV threshold on the book's red hue bands
  (0-10 and 160-179), Gaussian and median filters, contours, then normalised
  cross-correlation template matching (``TM_CCORR_NORMED``) of a blob template
  to choose the target: the contour whose best match is strongest;
* nucleus (Hoechst blue): HSV threshold, filters, the largest contour, its
  centroid from the image moments;
* store (bright field): grayscale, Gaussian, threshold (dark outline; the level
  a fraction of the background so that brightness does not matter: 0.65, midway
  between the 0.8 um rim's depth once blurred, about 0.57, and the channel's thin
  walls', about 0.71), template matching of a rectangle outline
  (``TM_CCOEFF_NORMED``), the rectangle's centre;
* the pipette tip (bright field, any colour image): grayscale, Gaussian, a
  threshold at a fraction of the background below it (deeper than the channel's
  walls), the elongated dark region that enters from the image's edge,
  its axis from the region's second moments, and the tip where the intensity
  along that axis rises through half its contrast (sub-pixel).  The book
  aligns each target with the detected tip (§9.4.3); finding it in every frame
  is what lets the workflow survive a new pipette.

Each returns a :class:`Detection`: position in pixels and micrometres, a
confidence in [0, 1], or ``found = False`` — never a guess.  Thresholds are
parameters with the book's values (or ours, where it gives none) as defaults.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from ..core.errors import ConfigError


@dataclass(frozen=True)
class Detection:
    """A detector's answer."""

    found: bool
    x_px: float | None = None
    y_px: float | None = None
    x_um: float | None = None
    y_um: float | None = None
    confidence: float = 0.0
    reason: str = ""

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Thresholds:
    """Detector settings (OpenCV HSV: hue 0-179, saturation and value 0-255)."""

    red_hue_bands: tuple[tuple[int, int], ...] = ((0, 10), (160, 179))
    blue_hue_band: tuple[int, int] = (100, 130)
    min_saturation: int = 90
    min_value: int = 90
    gaussian_px: int = 5
    median_px: int = 5
    min_area_um2: float = 0.8
    mito_template_sigma_um: float = 0.9
    min_match: float = 0.5
    store_size_um: tuple[float, float] = (15.0, 10.0)
    store_dark_fraction: float = 0.65
    min_store_match: float = 0.4
    tip_dark_fraction: float = 0.35
    tip_smooth_um: float = 0.3
    min_tip_area_um2: float = 2.0
    min_tip_elongation: float = 2.5


def check_image(img) -> np.ndarray:
    """A colour image as uint8 BGR, or a one-line :class:`ConfigError` saying what is wrong."""
    if not isinstance(img, np.ndarray):
        raise ConfigError("image: not an array")
    if img.size == 0:
        raise ConfigError("image: empty")
    if img.ndim != 3 or img.shape[2] != 3:
        raise ConfigError(f"image: shape {img.shape} is not a colour image (valid: height x width x 3)")
    if img.shape[0] < 32 or img.shape[1] < 32 or img.shape[0] > 20000 or img.shape[1] > 20000:
        raise ConfigError(f"image: size {img.shape[1]}x{img.shape[0]} px is out of range (valid: 32..20000 px)")
    if img.dtype == np.uint16:
        img = (img / 257).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise ConfigError(f"image: depth {img.dtype} is not supported (valid: 8 or 16 bit)")
    return img


def read_image(path: str | Path) -> np.ndarray:
    """Read a PNG or TIFF as 8-bit BGR (one-line error when unreadable or wrong)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: cannot read (no such file)")
    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ConfigError(f"{p}: not a readable image (PNG or TIFF)")
    if img.ndim == 2:
        raise ConfigError(f"{p}: a grayscale image; the detectors need colour (fluorescence channels)")
    if img.shape[2] == 4:
        img = img[:, :, :3]
    try:
        return check_image(img)
    except ConfigError as exc:
        raise ConfigError(f"{p}: {str(exc).removeprefix('image: ')}") from None


def _mask(hsv, bands, th: Thresholds):
    m = np.zeros(hsv.shape[:2], np.uint8)
    for lo, hi in bands:
        m |= cv2.inRange(hsv, (lo, th.min_saturation, th.min_value), (hi, 255, 255))
    return cv2.medianBlur(m, th.median_px)


def _blur(img, th):
    k = th.gaussian_px | 1
    return cv2.GaussianBlur(img, (k, k), 0)


def _gauss_template(sigma_px: float) -> np.ndarray:
    n = int(np.ceil(3 * sigma_px)) * 2 + 1
    ax = np.arange(n) - n // 2
    t = np.exp(-(ax[None, :] ** 2 + ax[:, None] ** 2) / (2 * sigma_px ** 2))
    return (255 * t).astype(np.float32)


def _done(x, y, pixel_um, conf, reason=""):
    return Detection(True, float(x), float(y), float(x * pixel_um), float(y * pixel_um), float(conf), reason)


def detect_mitochondria(img: np.ndarray, pixel_um: float, th: Thresholds = Thresholds()) -> Detection:
    """The target mitochondrion: the red contour with the strongest template match."""
    img = check_image(img)
    hsv = cv2.cvtColor(_blur(img, th), cv2.COLOR_BGR2HSV)
    mask = _mask(hsv, th.red_hue_bands, th)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    min_area = th.min_area_um2 / pixel_um ** 2
    contours = [c for c in contours if cv2.contourArea(c) >= min_area]
    if not contours:
        return Detection(False, reason="no red region above the threshold")
    red = img[:, :, 2].astype(np.float32) - 0.5 * (img[:, :, 0].astype(np.float32) + img[:, :, 1])
    red = np.clip(red, 0, None)
    tmpl = _gauss_template(th.mito_template_sigma_um / pixel_um)
    score = cv2.matchTemplate(red, tmpl, cv2.TM_CCORR_NORMED)
    h, w = tmpl.shape
    best = None
    for c in contours:
        x, y, cw, ch = cv2.boundingRect(c)
        x0, y0 = max(0, x - w // 2), max(0, y - h // 2)
        x1, y1 = min(score.shape[1], x + cw - w // 2 + 1), min(score.shape[0], y + ch - h // 2 + 1)
        if x1 <= x0 or y1 <= y0:
            continue
        sub = score[y0:y1, x0:x1]
        j = np.unravel_index(int(np.argmax(sub)), sub.shape)
        s = float(sub[j])
        # rank by match and brightness of the region (the target is the bright, blob-like one)
        m = cv2.moments(c)
        strength = s * float(red[y:y + ch, x:x + cw].max())
        if best is None or strength > best[0]:
            best = (strength, s, c, m)
    if best is None or best[1] < th.min_match:
        return Detection(False, reason="no region matches the mitochondrion template")
    _, s, c, m = best
    # sub-pixel centre: intensity-weighted centroid of the red signal inside the contour
    cm = np.zeros(mask.shape, np.uint8)
    cv2.drawContours(cm, [c], -1, 255, -1)
    wts = red * (cm > 0)
    tot = wts.sum()
    ys, xs = np.mgrid[0:mask.shape[0], 0:mask.shape[1]]
    x = float((wts * (xs + 0.5)).sum() / tot)
    y = float((wts * (ys + 0.5)).sum() / tot)
    return _done(x, y, pixel_um, s)


def detect_nucleus(img: np.ndarray, pixel_um: float, th: Thresholds = Thresholds()) -> Detection:
    """The nucleus: the largest blue contour, its centroid from the moments."""
    img = check_image(img)
    hsv = cv2.cvtColor(_blur(img, th), cv2.COLOR_BGR2HSV)
    mask = _mask(hsv, (th.blue_hue_band,), th)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    min_area = 10 * th.min_area_um2 / pixel_um ** 2
    contours = [c for c in contours if cv2.contourArea(c) >= min_area]
    if not contours:
        return Detection(False, reason="no blue region large enough for a nucleus")
    c = max(contours, key=cv2.contourArea)
    m = cv2.moments(c)
    x, y = m["m10"] / m["m00"] + 0.5, m["m01"] / m["m00"] + 0.5
    area = cv2.contourArea(c)
    hull = cv2.contourArea(cv2.convexHull(c))
    return _done(x, y, pixel_um, area / hull if hull > 0 else 0.0)


def detect_store(img: np.ndarray, pixel_um: float, th: Thresholds = Thresholds()) -> Detection:
    """The store pocket: a dark rectangular outline found by template matching."""
    img = check_image(img)
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    gray = _blur(gray, th)
    # dark = below a fraction of the background (the median), so brightness does not matter
    level = th.store_dark_fraction * float(np.median(gray))
    _, dark = cv2.threshold(gray, level, 255, cv2.THRESH_BINARY_INV)
    w = int(round(th.store_size_um[0] / pixel_um))
    h = int(round(th.store_size_um[1] / pixel_um))
    if w + 4 >= img.shape[1] or h + 4 >= img.shape[0]:
        return Detection(False, reason="the image is smaller than the store")
    # the outline as the pocket's wall: a band 0.8 um wide just inside the nominal rectangle,
    # drawn symmetrically so that the template's centre is the store's
    t = np.zeros((h + 4, w + 4), np.uint8)
    band = max(1, int(round(0.8 / pixel_um)))
    inset = 2 + band // 2
    cv2.rectangle(t, (inset, inset), (w + 3 - inset, h + 3 - inset), 255, band)
    score = cv2.matchTemplate(dark, t, cv2.TM_CCOEFF_NORMED)
    _, s, _, loc = cv2.minMaxLoc(score)
    if s < th.min_store_match:
        return Detection(False, reason="no rectangle outline matches the store template")

    def peak(a, i, n):  # parabolic sub-pixel refinement of the score's maximum
        if 0 < i < n - 1:
            l, c, r = a(i - 1), a(i), a(i + 1)
            den = l - 2 * c + r
            return i + (0.5 * (l - r) / den if den < 0 else 0.0)
        return float(i)

    xs = peak(lambda i: score[loc[1], i], loc[0], score.shape[1])
    ys = peak(lambda j: score[j, loc[0]], loc[1], score.shape[0])
    x, y = xs + (w + 4) / 2, ys + (h + 4) / 2
    return _done(x, y, pixel_um, s)


def detect_tip(img: np.ndarray, pixel_um: float, th: Thresholds = Thresholds()) -> Detection:
    """The pipette's tip: the end, away from the image's edge, of the elongated dark region entering from it.

    The smoothed grey levels are compared with the background (their median): the region more
    than ``tip_dark_fraction`` below it (the pipette darkens the bright field by half, the
    channel's thin walls by less than a third) that touches the image's edge, covers
    ``min_tip_area_um2`` and is ``min_tip_elongation`` times longer than wide (second moments: a
    store's outline or a cell is not) is the pipette.  Its axis is taken again from its last 5 um,
    which the edge does not cut askew; along it, the tip is where the grey level rises through
    half the contrast it has 0.7-2 um behind the region's end.  A region whose end is on the
    image's edge has its tip outside the field: not found.  The confidence is 1 less the
    width-to-length ratio of the region.
    """
    img = check_image(img)
    gray = img.astype(np.float32).mean(axis=2)
    bg = float(np.median(gray))
    if bg <= 0:
        return Detection(False, reason="a black image has no bright field to see the pipette in")
    norm = cv2.GaussianBlur(gray, (0, 0), th.tip_smooth_um / pixel_um) - bg
    mask = (norm < -th.tip_dark_fraction * bg).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    h, w = mask.shape
    best = None
    for k in range(1, n):
        x, y, cw, ch, area = stats[k]
        if area * pixel_um ** 2 < th.min_tip_area_um2 or not (x == 0 or y == 0 or x + cw == w or y + ch == h):
            continue
        ys, xs = np.nonzero(labels == k)
        pts = np.column_stack([xs, ys]).astype(float) + 0.5
        c = pts.mean(axis=0)
        evals, evecs = np.linalg.eigh(np.cov((pts - c).T))
        if evals[0] <= 0 or evals[1] < th.min_tip_elongation ** 2 * evals[0]:
            continue
        u = evecs[:, 1]
        edge = (xs == 0) | (ys == 0) | (xs == w - 1) | (ys == h - 1)
        if np.dot(c - pts[edge].mean(axis=0), u) < 0:  # the axis from the edge towards the tip
            u = -u
        if best is None or area > best[0]:
            best = (area, pts, c, u, float(np.sqrt(evals[0] / evals[1])))
    if best is None:
        return Detection(False, reason="no elongated dark region enters the image from its edge")
    _, pts, c, u, ratio = best
    near = pts[(pts - c) @ u > float(np.max((pts - c) @ u)) - 5.0 / pixel_um]
    if len(near) >= 3:
        c2 = near.mean(axis=0)
        u2 = np.linalg.eigh(np.cov((near - c2).T))[1][:, 1]
        c, u = c2, (u2 if np.dot(u2, u) > 0 else -u2)
    end = float(np.max((pts - c) @ u))
    step = 0.1
    along = np.arange(end - 2.5 / pixel_um, end + 1.5 / pixel_um, step)
    xy = c[None, :] + along[:, None] * u[None, :] - 0.5  # pixel centres at index + 0.5
    prof = cv2.remap(norm, xy[:, 0].astype(np.float32)[None, :], xy[:, 1].astype(np.float32)[None, :],
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0]
    inside = (along > end - 2.0 / pixel_um) & (along < end - 0.7 / pixel_um)
    half = 0.5 * float(np.median(prof[inside]))
    below = np.nonzero(prof < half)[0]
    if half >= 0 or below.size == 0 or below[-1] + 1 >= along.size:
        return Detection(False, reason="the dark region has no end inside the image")
    i = below[-1]  # the last sample darker than half, then the rise through it
    f = (half - prof[i]) / (prof[i + 1] - prof[i])
    tip = c + (along[i] + f * step) * u
    if not (0.5 / pixel_um < tip[0] < w - 0.5 / pixel_um and 0.5 / pixel_um < tip[1] < h - 0.5 / pixel_um):
        return Detection(False, reason="the pipette's tip is outside the field (its shadow ends on the edge)")
    return _done(tip[0], tip[1], pixel_um, 1.0 - ratio)


DETECTORS = {"mitochondria": detect_mitochondria, "nucleus": detect_nucleus, "store": detect_store,
             "tip": detect_tip}


def detect(img: np.ndarray, organelle: str, pixel_um: float, th: Thresholds = Thresholds()) -> Detection:
    """Run a detector by name.

    Raises
    ------
    ConfigError
        For an unknown organelle or a pixel size out of range.
    """
    if organelle not in DETECTORS:
        raise ConfigError(f"organelle {organelle!r} is unknown (valid: {', '.join(DETECTORS)})")
    if not (np.isfinite(pixel_um) and 0.01 <= pixel_um <= 10):
        raise ConfigError(f"--pixel-um = {pixel_um!r} is out of range (valid: 0.01 <= value <= 10 um)")
    return DETECTORS[organelle](img, pixel_um, th)
