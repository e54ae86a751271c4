"""A synthetic microscope: renders the field of view of a trapped cell with ground truth (ch. 9).

The scene (micrometres, image axes: x to the right, y down, origin at the
top-left corner of the field of view): a channel of the PDMS device, the
cell trapped in it (NB4 about 18 um, HDF about 20 um), its nucleus (Hoechst,
blue), its mitochondria (MitoTracker, red: one target cluster and dimmer
ones), the store pocket (a rectangle in bright field), and the pipette: a
dark wedge 0.8 um wide at its tip, widening 0.3 um per um behind it, whose
axis makes ``pipette_angle_rad`` with the image's x axis (0: pointing along +x,
entering from the left edge, as in the book's Fig. 9.4).
The camera: pixel size, a Gaussian point-spread function, brightness, shot
(Poisson) and read (Gaussian) noise, 8-bit BGR output like the book's colour
camera.  Everything is seeded; :func:`render` returns the image and the true
positions, so it is both the detectors' test source and the simulator's
camera.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import cv2
import numba as nb
import numpy as np


@dataclass(frozen=True)
class CameraParams:
    """Camera model.

    Attributes
    ----------
    width_px, height_px : int
        Image size.
    pixel_um : float
        Object-side pixel size [um/px].
    psf_sigma_um : float
        Standard deviation of the Gaussian blur [um].
    brightness : float
        Gain on every channel (1: nominal).
    photons_per_level : float
        Photons per grey level (shot noise: fewer is noisier).
    read_noise : float
        Read noise [grey levels, 1 sigma].
    """

    width_px: int = 400
    height_px: int = 300
    pixel_um: float = 0.2
    psf_sigma_um: float = 0.35
    brightness: float = 1.0
    photons_per_level: float = 4.0
    read_noise: float = 2.0


@dataclass(frozen=True)
class Scene:
    """What is under the objective (micrometres in image coordinates)."""

    cell_xy_um: tuple[float, float] = (40.0, 30.0)
    cell_diameter_um: float = 18.0
    nucleus_xy_um: tuple[float, float] = (41.5, 31.0)
    nucleus_radii_um: tuple[float, float] = (4.0, 3.2)
    mito_target_xy_um: tuple[float, float] = (35.0, 27.0)
    mito_others_xy_um: tuple[tuple[float, float], ...] = ((44.0, 25.0), (37.0, 35.5), (46.5, 34.0))
    store_xy_um: tuple[float, float] | None = None
    store_size_um: tuple[float, float] = (15.0, 10.0)
    pipette_tip_xy_um: tuple[float, float] = (8.0, 30.0)
    pipette_angle_rad: float = 0.0
    show_pipette: bool = True
    show_nucleus: bool = True
    show_mitochondria: bool = True
    show_cell: bool = True
    channel_y_um: tuple[float, float] = (22.5, 37.5)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Rendered:
    """An image and its ground truth."""

    image: np.ndarray
    truth: dict = field(default_factory=dict)


MITO_TARGET_BLOB = (0.9, 170.0)
"""The target mitochondria cluster: Gaussian sigma [um] and peak [grey levels, red]."""
MITO_OTHER_BLOB = (0.5, 90.0)
"""The dimmer mitochondria: sigma [um] and peak."""


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _scene_bgr(h_px, w_px, pixel_um, channel_y, cell, show_cell, tip, show_tip, store, show_store, nucleus,
               show_nucleus, mito, show_mito, brightness):  # pragma: no cover - compiled
    """The noiseless BGR intensities [grey levels] of the scene, before the PSF.

    ``cell`` is (x, y, diameter), ``tip`` (x, y, cos, sin of the pipette's axis), ``store``
    (x, y, width, height), ``nucleus`` (x, y, rx, ry) and ``mito`` rows (x, y, sigma, peak), all in um.
    """
    out = np.empty((h_px, w_px, 3))
    y0, y1 = channel_y[0], channel_y[1]
    r = cell[2] / 2
    nm = mito.shape[0]
    gx = np.empty((nm, w_px))  # the Gaussian blobs are separable: exp(-dx^2/2s^2) exp(-dy^2/2s^2)
    gy = np.empty((nm, h_px))
    for k in range(nm):
        s2 = 2.0 * mito[k, 2] * mito[k, 2]
        for j in range(w_px):
            gx[k, j] = mito[k, 3] * np.exp(-((j + 0.5) * pixel_um - mito[k, 0]) ** 2 / s2)
        for i in range(h_px):
            gy[k, i] = np.exp(-((i + 0.5) * pixel_um - mito[k, 1]) ** 2 / s2)
    for i in range(h_px):
        yy = (i + 0.5) * pixel_um
        for j in range(w_px):
            xx = (j + 0.5) * pixel_um
            bf = 70.0
            if abs(yy - y0) < 0.6 or abs(yy - y1) < 0.6:
                bf -= 25.0
            if show_cell:
                d = np.hypot(xx - cell[0], yy - cell[1])
                bf -= 12.0 * (d < r) - 20.0 * (abs(d - r) < 0.5)
            if show_tip:
                back = (tip[0] - xx) * tip[2] + (tip[1] - yy) * tip[3]  # behind the tip, along the axis
                if back > 0.0 and abs((yy - tip[1]) * tip[2] - (xx - tip[0]) * tip[3]) < 0.4 + 0.15 * back:
                    bf -= 35.0
            if show_store:
                ex, ey = abs(xx - store[0]), abs(yy - store[1])
                hw, hh = store[2] / 2, store[3] / 2
                if ex < hw and ey < hh and not (ex < hw - 0.8 and ey < hh - 0.8):  # the pocket's 0.8 um rim
                    bf -= 45.0
            b, g, rr = bf, bf, bf
            if show_nucleus:
                nuc = 1.0 / (1.0 + np.exp(8.0 * (np.hypot((xx - nucleus[0]) / nucleus[2],
                                                          (yy - nucleus[1]) / nucleus[3]) - 1.0)))
                b += 150.0 * nuc
                g += 20.0 * nuc
                rr -= 30.0 * nuc
            if show_mito:
                m = 0.0
                for k in range(nm):
                    m += gx[k, j] * gy[k, i]
                rr += m
                g -= 0.25 * m
                b -= 0.25 * m
            out[i, j, 0] = b * brightness
            out[i, j, 1] = g * brightness
            out[i, j, 2] = rr * brightness
    return out


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _to_8bit(counts, photons_per_level, read):  # pragma: no cover - compiled
    """Photon counts and read noise [grey levels] to the camera's rounded, clipped 8-bit image."""
    out = np.empty(counts.shape, np.uint8)
    c = counts.ravel()
    n = read.ravel()
    o = out.ravel()
    for k in range(c.size):
        v = np.rint(c[k] / photons_per_level + n[k])
        o[k] = 0 if v < 0 else (255 if v > 255 else np.uint8(v))
    return out


def scene_bgr(scene: Scene, cam: CameraParams = CameraParams()) -> np.ndarray:
    """The noiseless BGR intensities [grey levels] of the scene before the PSF (the compiled pass)."""
    mito = np.array([(*scene.mito_target_xy_um, *MITO_TARGET_BLOB)]
                    + [(*xy, *MITO_OTHER_BLOB) for xy in scene.mito_others_xy_um], float)
    return _scene_bgr(cam.height_px, cam.width_px, cam.pixel_um, np.asarray(scene.channel_y_um, float),
                      np.array([*scene.cell_xy_um, scene.cell_diameter_um], float), scene.show_cell,
                      np.array([*scene.pipette_tip_xy_um, np.cos(scene.pipette_angle_rad),
                                np.sin(scene.pipette_angle_rad)], float), scene.show_pipette,
                      np.array([*(scene.store_xy_um or (0.0, 0.0)), *scene.store_size_um], float),
                      scene.store_xy_um is not None,
                      np.array([*scene.nucleus_xy_um, *scene.nucleus_radii_um], float),
                      scene.show_nucleus and scene.show_cell, mito, scene.show_mitochondria and scene.show_cell,
                      float(cam.brightness))


def scene_bgr_reference(scene: Scene, cam: CameraParams = CameraParams()) -> np.ndarray:
    """:func:`scene_bgr` written the direct way, as whole-image NumPy algebra.

    The reference the compiled pass is tested against, and the baseline of
    ``benchmarks/biopsy.py``; not used to render.
    """
    y, x = np.mgrid[0:cam.height_px, 0:cam.width_px].astype(float)
    X, Y = (x + 0.5) * cam.pixel_um, (y + 0.5) * cam.pixel_um
    bf = np.full(X.shape, 70.0)
    bf -= 25.0 * ((np.abs(Y - scene.channel_y_um[0]) < 0.6) | (np.abs(Y - scene.channel_y_um[1]) < 0.6))
    if scene.show_cell:
        r = scene.cell_diameter_um / 2
        d = np.hypot(X - scene.cell_xy_um[0], Y - scene.cell_xy_um[1])
        bf -= 12.0 * (d < r) - 20.0 * (np.abs(d - r) < 0.5)
    if scene.show_pipette:
        (tx, ty), c, s = scene.pipette_tip_xy_um, np.cos(scene.pipette_angle_rad), np.sin(scene.pipette_angle_rad)
        back = (tx - X) * c + (ty - Y) * s
        bf -= 35.0 * ((back > 0) & (np.abs((Y - ty) * c - (X - tx) * s) < 0.4 + 0.15 * back))
    if scene.store_xy_um is not None:
        (sx, sy), (w, h) = scene.store_xy_um, scene.store_size_um
        inside = (np.abs(X - sx) < w / 2) & (np.abs(Y - sy) < h / 2)
        bf -= 45.0 * (inside & ~((np.abs(X - sx) < w / 2 - 0.8) & (np.abs(Y - sy) < h / 2 - 0.8)))
    b, g, rr = bf.copy(), bf.copy(), bf.copy()
    if scene.show_nucleus and scene.show_cell:
        (nx, ny), (ax, ay) = scene.nucleus_xy_um, scene.nucleus_radii_um
        nuc = 1.0 / (1.0 + np.exp(8.0 * (np.hypot((X - nx) / ax, (Y - ny) / ay) - 1.0)))
        b, g, rr = b + 150.0 * nuc, g + 20.0 * nuc, rr - 30.0 * nuc
    if scene.show_mitochondria and scene.show_cell:
        def blob(xy, sigma_peak):
            s, peak = sigma_peak
            return peak * np.exp(-((X - xy[0]) ** 2 + (Y - xy[1]) ** 2) / (2 * s * s))
        m = blob(scene.mito_target_xy_um, MITO_TARGET_BLOB) + sum(blob(xy, MITO_OTHER_BLOB)
                                                                   for xy in scene.mito_others_xy_um)
        b, g, rr = b - 0.25 * m, g - 0.25 * m, rr + m
    return np.stack([b, g, rr], axis=-1) * cam.brightness


def render(scene: Scene, cam: CameraParams = CameraParams(), *, seed: int = 0, reference: bool = False) -> Rendered:
    """The 8-bit BGR image of the scene, and the true positions [um] of what is visible.

    The noiseless scene is compiled (:func:`scene_bgr`; ``reference``: from
    :func:`scene_bgr_reference` instead, for tests and benchmarks); the PSF
    is OpenCV's Gaussian blur; shot and read noise are NumPy's Poisson and
    normal draws from ``seed``.
    """
    rng = np.random.default_rng(seed)
    truth = {"cell_xy_um": scene.cell_xy_um}
    if scene.show_pipette:
        truth["pipette_tip_xy_um"] = scene.pipette_tip_xy_um
    if scene.store_xy_um is not None:
        truth["store_xy_um"] = scene.store_xy_um
    if scene.show_nucleus and scene.show_cell:
        truth["nucleus_xy_um"] = scene.nucleus_xy_um
    if scene.show_mitochondria and scene.show_cell:
        truth["mitochondria_xy_um"] = scene.mito_target_xy_um
    img = (scene_bgr_reference if reference else scene_bgr)(scene, cam)
    img = cv2.GaussianBlur(img, (0, 0), cam.psf_sigma_um / cam.pixel_um)
    counts = rng.poisson(np.clip(img, 0, None) * cam.photons_per_level)
    read = rng.normal(0.0, cam.read_noise, img.shape)
    return Rendered(_to_8bit(counts, cam.photons_per_level, read), truth)


def random_scene(rng: np.random.Generator, *, cell_um: float = 18.0, organelle: str = "mitochondria",
                 present: bool = True, with_store: bool = False) -> Scene:
    """A randomly placed cell (and organelles), or none of the organelle when ``present`` is False.

    ``organelle = "tip"``: a pipette whose tip is anywhere 5-18 um from the left edge and 26-34 um
    down, its axis within 0.3 rad of +x (a new pipette), in front of a cell or, one time in three,
    of the store; ``present = False`` leaves the pipette out.
    """
    cx, cy = rng.uniform(30, 50), rng.uniform(27, 33)
    ang = rng.uniform(0, 2 * np.pi)
    nuc = (cx + 1.5 * np.cos(ang), cy + 1.5 * np.sin(ang))
    mt = (cx + 5.5 * np.cos(ang + np.pi), cy + 5.5 * np.sin(ang + np.pi))
    others = tuple((cx + 6.0 * np.cos(ang + a), cy + 6.0 * np.sin(ang + a)) for a in (1.8, 2.6, 4.2))
    if organelle == "tip":
        pip = {"pipette_tip_xy_um": (float(rng.uniform(5, 18)), float(rng.uniform(26, 34))),
               "pipette_angle_rad": float(rng.uniform(-0.3, 0.3)), "show_pipette": present}
        if rng.random() < 1 / 3:
            return Scene(cell_xy_um=(cx, cy), store_xy_um=(rng.uniform(35, 55), rng.uniform(25, 35)),
                         show_cell=False, **pip)
        return Scene(cell_xy_um=(cx, cy), cell_diameter_um=cell_um, nucleus_xy_um=nuc, mito_target_xy_um=mt,
                     mito_others_xy_um=others, **pip)
    if organelle == "store":  # the store's field of view, 15 um along y from the cell's: no cell in it
        store = (rng.uniform(25, 55), rng.uniform(25, 35)) if present else None
        return Scene(cell_xy_um=(cx, cy), store_xy_um=store, show_cell=False)
    store = (rng.uniform(20, 60), rng.uniform(20, 40)) if with_store else None
    return Scene(cell_xy_um=(cx, cy), cell_diameter_um=cell_um, nucleus_xy_um=nuc, mito_target_xy_um=mt,
                 mito_others_xy_um=others, store_xy_um=store,
                 show_nucleus=not (organelle == "nucleus" and not present),
                 show_mitochondria=not (organelle == "mitochondria" and not present))
