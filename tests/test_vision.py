"""Vision: the detectors on seeded synthetic images (ground truth), not-found, and bad images."""

import json

import cv2
import numpy as np
import pytest

from cellpuncture.cli import main
from cellpuncture.core.errors import ConfigError
from cellpuncture.vision.detect import check_image, detect, read_image
from cellpuncture.vision.synthetic import CameraParams, Scene, random_scene, render

KEYS = {"mitochondria": "mitochondria_xy_um", "nucleus": "nucleus_xy_um", "store": "store_xy_um",
        "tip": "pipette_tip_xy_um"}


@pytest.mark.parametrize("organelle", sorted(KEYS))
def test_detection_error_under_half_a_micrometre_and_no_false_finds(organelle):
    """200 seeded images across brightness and noise; one in five without the organelle (the tip: a new
    pipette each image, anywhere left of the cell and within 0.3 rad of +x, before a cell or the store)."""
    rng = np.random.default_rng({"mitochondria": 1, "nucleus": 2, "store": 3, "tip": 4}[organelle])
    errs, false_finds, absent = [], 0, 0
    for i in range(200):
        cam = CameraParams(brightness=rng.uniform(0.7, 1.3), photons_per_level=rng.uniform(1, 8),
                           read_noise=rng.uniform(1, 5))
        present = i % 5 != 0
        r = render(random_scene(rng, organelle=organelle, present=present), cam, seed=i)
        d = detect(r.image, organelle, cam.pixel_um)
        if KEYS[organelle] in r.truth:
            tx, ty = r.truth[KEYS[organelle]]
            errs.append(np.hypot(d.x_um - tx, d.y_um - ty) if d.found else np.inf)
        else:
            absent += 1
            false_finds += d.found
    errs = np.array(errs)
    assert absent == 40 and false_finds == 0
    assert np.mean(errs < 0.5) >= 0.95, np.percentile(errs, [50, 95])



@pytest.mark.parametrize("angle", [-0.3, -0.1, 0.0, 0.15, 0.3])
def test_the_tip_is_found_along_a_tilted_pipette_and_not_beyond_the_field(angle):
    """On a nearly noiseless camera the tip's error is the half-contrast rule's on the blurred end (under
    0.25 um: the found tip lies at most that far behind the true one, along the axis); a pipette whose
    tip is outside the field, or none at all, is "not found"."""
    cam = CameraParams(photons_per_level=1000.0, read_noise=0.1)
    for tip in ((6.0, 27.0), (12.0, 30.0), (17.0, 33.0)):
        r = render(Scene(pipette_tip_xy_um=tip, pipette_angle_rad=angle), cam, seed=1)
        d = detect(r.image, "tip", cam.pixel_um)
        err = np.array([d.x_um, d.y_um]) - tip
        u = np.array([np.cos(angle), np.sin(angle)])
        assert d.found and np.hypot(*err) < 0.25, (tip, err)
        assert -0.25 < err @ u < 0.0 and abs(err[0] * u[1] - err[1] * u[0]) < 0.1  # behind, on the axis
    beyond = render(Scene(pipette_tip_xy_um=(82.0, 30.0), pipette_angle_rad=angle), cam, seed=1)
    none = render(Scene(show_pipette=False), cam, seed=1)
    for img in (beyond.image, none.image):
        d = detect(img, "tip", cam.pixel_um)
        assert not d.found and d.reason


def test_detection_reports_micrometres_consistently():
    r = render(Scene(), CameraParams(pixel_um=0.25), seed=0)
    d = detect(r.image, "nucleus", 0.25)
    assert d.found and d.x_um == pytest.approx(d.x_px * 0.25) and 0 < d.confidence <= 1


@pytest.mark.parametrize("img,needle", [
    (np.zeros((0, 0, 3), np.uint8), "empty"),
    (np.zeros((100, 100), np.uint8), "not a colour image"),
    (np.zeros((10, 10, 3), np.uint8), "out of range"),
    (np.zeros((100, 100, 3), np.float64), "depth float64"),
])
def test_bad_arrays(img, needle):
    with pytest.raises(ConfigError, match=needle):
        check_image(img)


def test_bad_image_files_and_cli(tmp_path, capsys):
    gray = tmp_path / "gray.png"
    cv2.imwrite(str(gray), np.zeros((64, 64), np.uint8))
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not an image")
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((8, 8, 3), np.uint8))
    for path, needle in ((gray, "grayscale"), (junk, "not a readable image"), (small, "out of range"),
                         (tmp_path / "none.png", "cannot read")):
        with pytest.raises(ConfigError, match=needle):
            read_image(path)
        rc = main(["detect", str(path), "--json"])
        err = capsys.readouterr().err
        assert rc == 2 and needle in err and err.count("\n") == 1 and "Traceback" not in err


def test_detect_cli_on_png_and_tiff(tmp_path, capsys):
    r = render(Scene(), CameraParams(), seed=4)
    for ext in ("png", "tif"):
        p = tmp_path / f"cell.{ext}"
        cv2.imwrite(str(p), r.image)
        rc = main(["detect", str(p), "--organelle", "mitochondria", "--pixel-um", "0.2", "--json"])
        obj = json.loads(capsys.readouterr().out)
        assert rc == 0 and obj["found"] and {"x_px", "y_px", "x_um", "y_um", "confidence"} <= set(obj)
        assert np.hypot(obj["x_um"] - 35.0, obj["y_um"] - 27.0) < 0.5
        rc = main(["detect", str(p), "--organelle", "tip", "--json"])
        obj = json.loads(capsys.readouterr().out)
        assert rc == 0 and obj["found"] and np.hypot(obj["x_um"] - 8.0, obj["y_um"] - 30.0) < 0.5
    rc = main(["detect", str(p), "--organelle", "golgi"])
    assert rc == 2 and "organelle 'golgi' is unknown" in capsys.readouterr().err


def test_the_compiled_scene_is_the_scene_and_the_noise_is_poisson_plus_read_noise():
    from cellpuncture.vision import synthetic

    rng = np.random.default_rng(3)
    for k, org in enumerate(("mitochondria", "nucleus", "store") * 2):
        sc = random_scene(rng, organelle=org, present=bool(k % 2), with_store=k == 0)
        cam = CameraParams(brightness=rng.uniform(0.7, 1.3))
        np.testing.assert_allclose(synthetic.scene_bgr(sc, cam), synthetic.scene_bgr_reference(sc, cam),
                                   rtol=0, atol=1e-9)
        # the frame from the reference scene, the same blur and the same noise, is the frame to the bit
        assert np.array_equal(synthetic.render(sc, cam, seed=k).image,
                              synthetic.render(sc, cam, seed=k, reference=True).image)
    # the noise: on a flat grey scene, mean = the level, variance = level / photons + read^2 (+ 1/12 rounding)
    cam = CameraParams(photons_per_level=4.0, read_noise=2.0, brightness=1.0)
    sc = Scene(show_cell=False, channel_y_um=(-10.0, -10.0), pipette_tip_xy_um=(-10.0, 0.0))
    img = render(sc, cam, seed=11).image.astype(float)
    assert img.mean() == pytest.approx(70.0, abs=0.02)
    assert img.var() == pytest.approx(70.0 / 4.0 + 2.0 ** 2 + 1 / 12, rel=0.02)
