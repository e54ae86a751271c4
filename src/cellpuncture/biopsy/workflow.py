"""The automated organelle extraction of §9.3.1 (Fig. 9.5) as a declarative state machine.

For one trapped cell: detect the organelle, align it with the pipette tip in
y, approach in x until the tip reaches it, aspirate, retract in x, move 15 um
in y to bring the store into view, detect the store, align with it in y,
penetrate the PDMS in x, eject.  Every step has a timeout (a stage move must
settle within ``move_timeout_s``), detection has retries (a fresh frame each
time), and any failure aborts safely (retract in x, nothing ejected).  Every
transition is recorded with its time, reason and the frame that decided it.

The stage is the XYZ stage of (9.1) under the sliding controller (9.5-9.8)
(:func:`~cellpuncture.sim.xyz.move_axis`); the camera is the synthetic
microscope looking at the chip through a camera rotated by ``theta`` with the
stage carrying the chip; the workflow works in stage coordinates through the
camera calibration (:mod:`~cellpuncture.vision.calibrate`).

The pipette's tip is found in the same frame as each target
(:func:`~cellpuncture.vision.detect.detect_tip`), as the book aligns the
detected organelle with the detected tip (§9.4.3): the workflow reads from the
simulated world only its images and the stage's encoder, so a new pipette
(``BiopsySettings.pipette_xy_um``, ``pipette_angle_rad``) needs no new setting.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import IntEnum
from numbers import Integral

import numpy as np

from ..core.errors import ConfigError
from ..sim.xyz import move_axis
from ..vision.calibrate import CameraCalibration, calibrate_camera
from ..vision.detect import detect
from ..vision.synthetic import CameraParams, Scene, render
from .injector import VOLUMES, Injector, InjectorModel, check_tip_um


class Step(IntEnum):
    """Steps of one extraction."""

    DETECT = 0
    ALIGN_Y = 1
    APPROACH_X = 2
    ASPIRATE = 3
    RETRACT = 4
    TO_STORE = 5
    DETECT_STORE = 6
    ALIGN_STORE = 7
    PENETRATE = 8
    EJECT = 9
    DONE = 10
    ABORTED = 11


_ORDER = list(Step)[:11]
TRANSITIONS = {(a, b) for a, b in zip(_ORDER, _ORDER[1:])} | {(s, Step.ABORTED) for s in _ORDER[:10]}
"""The legal transitions: each step to the next, and any working step to the abort."""

CELLS = {"nb4": 18.0, "hdf": 20.0}
"""Cell diameters [um] (NB4 about 18 um, HDF about 20 um)."""

ASPIRATION_S = 10.0
"""The book's aspiration: 250 Pa for 10 s."""

PIXEL_UM = (0.1, 0.3)
"""The objectives' pixel sizes the simulated microscope and the workflow are tested on [um/px]
(ours 0.2): at 0.3 the mitochondrion's 0.9 um blob is three pixels across."""


@dataclass
class Microscope:
    """The synthetic camera over a chip carried by the stage.

    A chip feature at ``c`` (chip coordinates, um) appears at
    ``R(theta) (c + q) + origin`` in the image (um), for a stage at ``q``.
    """

    scene: Scene
    camera: CameraParams
    theta: float
    origin_um: tuple[float, float]
    rng: np.random.Generator
    q: np.ndarray = field(default_factory=lambda: np.zeros(2))
    frames: int = 0

    def to_image(self, c):
        ct, st = np.cos(self.theta), np.sin(self.theta)
        r = np.array([[ct, -st], [st, ct]])
        return r @ (np.asarray(c, float) + self.q) + np.asarray(self.origin_um)

    def from_image(self, p_um):
        ct, st = np.cos(self.theta), np.sin(self.theta)
        r = np.array([[ct, -st], [st, ct]])
        return r.T @ (np.asarray(p_um, float) - np.asarray(self.origin_um)) - self.q

    def grab(self, *, store_view: bool = False):
        """Render the current field of view; return ``(image, truth in image um)``."""
        sc = self.scene
        if store_view:
            s = Scene(store_xy_um=tuple(self.to_image(sc.store_xy_um)), show_cell=False,
                      pipette_tip_xy_um=sc.pipette_tip_xy_um, pipette_angle_rad=sc.pipette_angle_rad)
        else:
            s = replace(sc, cell_xy_um=tuple(self.to_image(sc.cell_xy_um)),
                        nucleus_xy_um=tuple(self.to_image(sc.nucleus_xy_um)),
                        mito_target_xy_um=tuple(self.to_image(sc.mito_target_xy_um)),
                        mito_others_xy_um=tuple(tuple(self.to_image(m)) for m in sc.mito_others_xy_um),
                        store_xy_um=None)
        self.frames += 1
        r = render(s, self.camera, seed=int(self.rng.integers(2 ** 31)))
        return r.image, r.truth


@dataclass(frozen=True)
class BiopsySettings:
    """Workflow settings (SI at the edges of the function names: um here, as the images are)."""

    organelle: str = "mitochondria"
    cell: str = "nb4"
    tip_um: float | None = None          # default: 2 um (mitochondria), 6.5 um (nucleus)
    volume: str = "p1"
    detection_retries: int = 3
    move_timeout_s: float = 5.0
    store_offset_um: float = 15.0
    theta_rad: float = 0.03              # the camera's rotation against the stage (ours)
    pipette_xy_um: tuple[float, float] = (8.0, 30.0)  # the simulated pipette's tip in the image (never read
    pipette_angle_rad: float = 0.0                    # by the workflow, which finds it) and its axis to +x
    camera_pixel_um: float = 0.2         # the simulated objective's pixel (never read by the workflow)
    nominal_pixel_um: float = 0.2        # the pixel the operator gives: the calibration's first detections

    def __post_init__(self) -> None:
        # named as the CLI's options, as run_biopsy (which checks through here) reports them
        if self.cell not in CELLS:
            raise ConfigError(f"--cell = {self.cell!r} is not valid (valid: {', '.join(CELLS)})")
        if self.organelle not in ("mitochondria", "nucleus"):
            raise ConfigError(f"--organelle = {self.organelle!r} is not valid (valid: mitochondria, nucleus)")
        if self.volume not in VOLUMES:
            raise ConfigError(f"--volume = {self.volume!r} is not valid (valid: {', '.join(VOLUMES)})")
        if self.tip_um is not None:
            check_tip_um(self.tip_um)
        n = self.detection_retries
        if isinstance(n, bool) or not isinstance(n, Integral) or not 0 <= n <= 100:
            raise ConfigError(f"detection_retries = {n!r} is out of range (valid: integer 0..100)")
        if not 0.0 < self.move_timeout_s <= 600.0:  # NaN too: a watchdog that never fires
            raise ConfigError(f"move_timeout_s = {self.move_timeout_s!r} is out of range (valid: 0 < value <= 600 s)")
        if not 0.0 < self.store_offset_um <= 1000.0:
            raise ConfigError(f"store_offset_um = {self.store_offset_um!r} is out of range "
                              f"(valid: 0 < value <= 1000 um)")
        if not -0.5 <= self.theta_rad <= 0.5:
            raise ConfigError(f"theta_rad = {self.theta_rad!r} is out of range (valid: -0.5 <= value <= 0.5 rad)")
        x, y = self.pipette_xy_um
        if not (5.0 <= x <= 18.0 and 26.0 <= y <= 34.0):  # in the field, left of any trapped cell, in the channel
            raise ConfigError(f"--pipette-xy-um = {x:g},{y:g} is out of range "
                              f"(valid: 5 <= x <= 18 um, 26 <= y <= 34 um: in the field, left of the cell)")
        for name, v in (("--pixel-um", self.camera_pixel_um), ("nominal_pixel_um", self.nominal_pixel_um)):
            if not PIXEL_UM[0] <= v <= PIXEL_UM[1]:
                raise ConfigError(f"{name} = {v!r} is out of range (valid: {PIXEL_UM[0]:g} <= value <= "
                                  f"{PIXEL_UM[1]:g} um)")
        if not -0.3 <= self.pipette_angle_rad <= 0.3:
            raise ConfigError(f"--pipette-angle-deg = {float(np.degrees(self.pipette_angle_rad)):g} is out of range "
                              f"(valid: -17.2 <= value <= 17.2 deg)")


def calibrate(mic: Microscope, *, pixel_um: float = 0.2,
              moves=((10.0, 0.0), (0.0, 10.0), (-10.0, -10.0))) -> CameraCalibration:
    """Calibrate the camera by moving the stage and tracking the nucleus, found with the operator's
    nominal ``pixel_um`` [um/px] (only its smallest area depends on it); the fit gives the real one."""
    pos = []
    q0 = mic.q.copy()
    for i in range(len(moves) + 1):
        img, _ = mic.grab()
        d = detect(img, "nucleus", pixel_um)
        pos.append([d.x_px, d.y_px])
        if i < len(moves):
            mic.q = mic.q + np.asarray(moves[i])
    mic.q = q0
    return calibrate_camera(np.array(moves, float), np.array(pos))


def extract(mic: Microscope, cal: CameraCalibration, settings: BiopsySettings, rng: np.random.Generator,
            model: InjectorModel = InjectorModel()) -> dict:
    """One extraction on one cell; returns the outcome, errors, time and the recorded transitions."""
    px = cal.pixel_um  # the calibration's, not the camera's: a new objective needs no new setting
    tip_true = np.array(mic.scene.pipette_tip_xy_um)  # the physics' (the miss), and the report's; never aimed at
    events, frames = [], []
    step = Step.DETECT
    t = 0.0
    align = {"x": None, "y": None}
    out = {"extracted": False, "survived": True, "detection_error_um": None, "tip_error_um": None, "reason": ""}
    injector = Injector()
    tip_um = settings.tip_um or {"mitochondria": 2.0, "nucleus": 6.5}[settings.organelle]

    def go(to, reason, frame=None):
        nonlocal step
        assert (step, to) in TRANSITIONS, (step, to)
        events.append({"t_s": t, "from": step.name.lower(), "to": to.name.lower(), "reason": reason,
                       "frame": frame})
        step = to

    inserted = [0.0]  # how far the tip is inside the device along x (retracted on an abort)

    def move(axis, d_um):
        nonlocal t
        dur, err = move_axis(d_um * 1e-6, axis=axis)
        if not np.isfinite(dur) or dur > settings.move_timeout_s:
            return False
        mic.q[axis] += d_um + err * 1e6
        if axis == 0:
            inserted[0] += d_um
        t += dur
        return err * 1e6

    def find(org, store_view=False):
        """The target and the pipette's tip in one frame (a fresh frame while either is missing):
        ``(target, tip [um], truth, frame, "")``, or ``(None, None, None, frame, what was not found)``."""
        absent = missing = f"{'organelle' if org != 'store' else 'store'} not found"
        for _ in range(settings.detection_retries):
            img, truth = mic.grab(store_view=store_view)
            frames.append(img)
            d = detect(img, org, px)
            tip = detect(img, "tip", px) if d.found else None
            if d.found and tip.found:
                return d, np.array([tip.x_um, tip.y_um]), truth, len(frames) - 1, ""
            missing = "pipette tip not found" if d.found else absent  # what the last frame lacked
        return None, None, None, len(frames) - 1, missing

    def abort(reason, frame=None):
        go(Step.ABORTED, reason, frame)
        out["reason"] = reason
        if inserted[0] != 0.0:  # the safe state: the tip back out in x, nothing ejected
            move(0, -inserted[0])
        out["retracted"] = inserted[0] == 0.0
        return _result(out, events, t, align, frames)

    # detect the organelle
    d, tip_img, truth, f, missing = find(settings.organelle)
    if d is None:
        return abort(missing, f)
    key = "mitochondria_xy_um" if settings.organelle == "mitochondria" else "nucleus_xy_um"
    # the detectors' errors, their pixels at the camera's true pixel (the report's; the calibration's own
    # error of scale is not theirs)
    true_px = mic.camera.pixel_um
    out["detection_error_um"] = float(np.hypot(d.x_px * true_px - truth[key][0], d.y_px * true_px - truth[key][1]))
    out["tip_error_um"] = float(np.linalg.norm(tip_img / px * true_px - tip_true))
    target_img = np.array([d.x_um, d.y_um])
    dq = cal.image_to_stage((tip_img - target_img) / px)  # stage move that brings it to the tip [um]
    go(Step.ALIGN_Y, "detected", f)
    ey = move(1, dq[1])
    if ey is False:
        return abort("y alignment did not settle")
    align["y"] = abs(ey)
    go(Step.APPROACH_X, "aligned in y")
    ex = move(0, dq[0])
    if ex is False:
        return abort("x approach did not settle")
    align["x"] = abs(ex)
    go(Step.ASPIRATE, "tip at the organelle")
    organelle_chip = np.asarray(getattr(mic.scene, "mito_target_xy_um" if settings.organelle == "mitochondria"
                                        else "nucleus_xy_um"))
    miss = float(np.linalg.norm(mic.to_image(organelle_chip) - tip_true))
    out["miss_um"] = miss
    pe, ps = model.probabilities(settings.cell, settings.organelle, tip_um, VOLUMES[settings.volume], miss)
    injector.aspirate(VOLUMES[settings.volume])
    t += ASPIRATION_S
    out["extracted"] = bool(rng.random() < pe)
    out["survived"] = bool(rng.random() < ps)
    go(Step.RETRACT, "aspirated")
    if move(0, -dq[0]) is False:
        return abort("retract did not settle")
    go(Step.TO_STORE, "retracted")
    if move(1, settings.store_offset_um) is False:
        return abort("move to the store did not settle")
    go(Step.DETECT_STORE, "store in view")
    ds, tip_img, _, f, missing = find("store", store_view=True)
    if ds is None:
        return abort(missing, f)
    dqs = cal.image_to_stage((tip_img - np.array([ds.x_um, ds.y_um])) / px)
    go(Step.ALIGN_STORE, "store detected", f)
    if move(1, dqs[1]) is False:
        return abort("store alignment did not settle")
    go(Step.PENETRATE, "aligned with the store")
    if move(0, dqs[0]) is False:
        return abort("penetration did not settle")
    go(Step.EJECT, "in the store")
    injector.eject(VOLUMES[settings.volume])
    go(Step.DONE, "ejected")
    return _result(out, events, t, align, frames)


def _result(out, events, t, align, frames):
    return {**out, "time_s": t, "align_error_x_um": align["x"], "align_error_y_um": align["y"],
            "events": events, "frames": frames}


def new_cell(rng: np.random.Generator, cell: str, settings: BiopsySettings = BiopsySettings()) -> Microscope:
    """A cell trapped in the channel (chip coordinates), seen by a camera rotated by ``settings.theta_rad``,
    the pipette where ``settings`` puts it."""
    cx, cy = rng.uniform(28, 44), rng.uniform(27, 33)
    ang = rng.uniform(0, 2 * np.pi)
    nuc = (cx + 1.5 * np.cos(ang), cy + 1.5 * np.sin(ang))
    mt = (cx + 5.5 * np.cos(ang + np.pi), cy + 5.5 * np.sin(ang + np.pi))
    others = tuple((cx + 6.0 * np.cos(ang + a), cy + 6.0 * np.sin(ang + a)) for a in (1.8, 2.6, 4.2))
    store = (float(rng.uniform(34, 46)), cy - 15.0 + 0.0)  # the pocket, 15 um along -y in the image
    scene = Scene(cell_xy_um=(cx, cy), cell_diameter_um=CELLS[cell], nucleus_xy_um=nuc, mito_target_xy_um=mt,
                  mito_others_xy_um=others, store_xy_um=store, pipette_tip_xy_um=tuple(settings.pipette_xy_um),
                  pipette_angle_rad=settings.pipette_angle_rad)
    brightness = rng.uniform(0.8, 1.2)
    px = settings.camera_pixel_um  # the same 80 x 60 um field at any objective
    cam = CameraParams(width_px=int(round(80.0 / px)), height_px=int(round(60.0 / px)), pixel_um=px,
                       brightness=brightness, photons_per_level=rng.uniform(2, 8), read_noise=rng.uniform(1, 4))
    return Microscope(scene, cam, settings.theta_rad, (0.0, 0.0), rng)
