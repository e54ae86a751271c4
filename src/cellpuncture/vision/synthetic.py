"""A synthetic microscope: renders the field of view of a trapped cell with ground truth (ch. 9).

The scene (micrometres, image axes: x to the right, y down, origin at the
top-left corner of the field of view): a channel of the PDMS device, the
cell trapped in it (NB4 about 18 um, HDF about 20 um), its nucleus (Hoechst,
blue), its mitochondria (MitoTracker, red: one target cluster and dimmer
ones), the store pocket (a rectangle in bright field), and the pipette tip.
The camera: pixel size, a Gaussian point-spread function, brightness, shot
(Poisson) and read (Gaussian) noise, 8-bit BGR output like the book's colour
camera.  Everything is seeded; :func:`render` returns the image and the true
positions, so it is both the detectors' test source and the simulator's
camera.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import cv2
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


def _grid(cam: CameraParams):
    y, x = np.mgrid[0:cam.height_px, 0:cam.width_px].astype(float)
    return (x + 0.5) * cam.pixel_um, (y + 0.5) * cam.pixel_um


def _blob(X, Y, xy, r):
    return np.exp(-((X - xy[0]) ** 2 + (Y - xy[1]) ** 2) / (2 * r * r))


def render(scene: Scene, cam: CameraParams = CameraParams(), *, seed: int = 0) -> Rendered:
    """The 8-bit BGR image of the scene, and the true positions [um] of what is visible."""
    rng = np.random.default_rng(seed)
    X, Y = _grid(cam)
    # bright field: background, channel walls, cell, pipette, store (grey, dim under fluorescence)
    bf = np.full(X.shape, 70.0)
    y0, y1 = scene.channel_y_um
    bf -= 25.0 * ((np.abs(Y - y0) < 0.6) | (np.abs(Y - y1) < 0.6))
    if scene.show_cell:
        r = scene.cell_diameter_um / 2
        d = np.hypot(X - scene.cell_xy_um[0], Y - scene.cell_xy_um[1])
        bf -= 12.0 * (d < r) - 20.0 * (np.abs(d - r) < 0.5)
    tx, ty = scene.pipette_tip_xy_um
    bf -= 35.0 * ((X < tx) & (np.abs(Y - ty) < 0.4 + 0.15 * (tx - X)))
    truth = {"cell_xy_um": scene.cell_xy_um, "pipette_tip_xy_um": scene.pipette_tip_xy_um}
    if scene.store_xy_um is not None:
        sx, sy = scene.store_xy_um
        w, h = scene.store_size_um
        inside = (np.abs(X - sx) < w / 2) & (np.abs(Y - sy) < h / 2)
        edge = inside & ~((np.abs(X - sx) < w / 2 - 0.8) & (np.abs(Y - sy) < h / 2 - 0.8))
        bf -= 45.0 * edge
        truth["store_xy_um"] = scene.store_xy_um
    b = bf.copy()
    g = bf.copy()
    rr = bf.copy()
    if scene.show_nucleus and scene.show_cell:
        nx, ny = scene.nucleus_xy_um
        ax, ay = scene.nucleus_radii_um
        nuc = 1.0 / (1.0 + np.exp(8.0 * (np.hypot((X - nx) / ax, (Y - ny) / ay) - 1.0)))
        b += 150.0 * nuc
        g += 20.0 * nuc
        rr -= 30.0 * nuc
        truth["nucleus_xy_um"] = scene.nucleus_xy_um
    if scene.show_mitochondria and scene.show_cell:
        m = 170.0 * _blob(X, Y, scene.mito_target_xy_um, 0.9)
        for xy in scene.mito_others_xy_um:
            m += 90.0 * _blob(X, Y, xy, 0.5)
        rr += m
        g -= 0.25 * m
        b -= 0.25 * m
        truth["mitochondria_xy_um"] = scene.mito_target_xy_um
    img = np.stack([b, g, rr], axis=-1) * cam.brightness
    s = cam.psf_sigma_um / cam.pixel_um
    img = cv2.GaussianBlur(img, (0, 0), s)
    img = np.clip(img, 0, None)
    img = rng.poisson(img * cam.photons_per_level) / cam.photons_per_level
    img = img + rng.normal(0.0, cam.read_noise, img.shape)
    return Rendered(np.clip(np.round(img), 0, 255).astype(np.uint8), truth)


def random_scene(rng: np.random.Generator, *, cell_um: float = 18.0, organelle: str = "mitochondria",
                 present: bool = True, with_store: bool = False) -> Scene:
    """A randomly placed cell (and organelles), or none of the organelle when ``present`` is False."""
    cx, cy = rng.uniform(30, 50), rng.uniform(27, 33)
    ang = rng.uniform(0, 2 * np.pi)
    nuc = (cx + 1.5 * np.cos(ang), cy + 1.5 * np.sin(ang))
    mt = (cx + 5.5 * np.cos(ang + np.pi), cy + 5.5 * np.sin(ang + np.pi))
    others = tuple((cx + 6.0 * np.cos(ang + a), cy + 6.0 * np.sin(ang + a)) for a in (1.8, 2.6, 4.2))
    if organelle == "store":  # the store's field of view, 15 um along y from the cell's: no cell in it
        store = (rng.uniform(25, 55), rng.uniform(25, 35)) if present else None
        return Scene(cell_xy_um=(cx, cy), store_xy_um=store, show_cell=False)
    store = (rng.uniform(20, 60), rng.uniform(20, 40)) if with_store else None
    return Scene(cell_xy_um=(cx, cy), cell_diameter_um=cell_um, nucleus_xy_um=nuc, mito_target_xy_um=mt,
                 mito_others_xy_um=others, store_xy_um=store,
                 show_nucleus=not (organelle == "nucleus" and not present),
                 show_mitochondria=not (organelle == "mitochondria" and not present))
