"""Point calibration: Hartley-normalised DLT, degeneracy checks, RANSAC, the covariance."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from pixelpath.calibration import calibrate_points, dlt_homography, speed_map_error
from pixelpath.errors import CalibrationError, ConfigError
from pixelpath.geometry.homography import Homography
from pixelpath.geometry.image_model import canonicalize

from ._sim import CENTER, SIZE, random_camera, rel_error, true_model

# the corners of the central work area (60 % of 1280 x 720), well spread
CORNERS = np.array([[256.0, 144.0], [1024.0, 144.0], [1024.0, 576.0], [256.0, 576.0]])


def _pairs(seed: int, image_px: np.ndarray) -> tuple[Homography, np.ndarray]:
    cam = random_camera(np.random.default_rng(seed))
    g2i = cam.ground_to_image
    return g2i, g2i.inverse.apply(image_px)


@pytest.mark.parametrize("seed", range(5))
def test_noise_free_dlt_is_exact(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    image = rng.uniform([0.0, 0.0], SIZE, (25, 2))
    for pts in (CORNERS, image):
        g2i, ground = _pairs(seed, pts)
        cal = calibrate_points(pts, ground, center_px=CENTER)
        assert rel_error(cal.theta, true_model(g2i).theta) <= 1e-9
        assert Homography(cal.image_to_ground).approx_equal(g2i.inverse, rtol=1e-9)
        assert cal.residual_rms < 1e-9
        assert cal.method == "points" and cal.mirror_source == "points"
        assert cal.duration_s is None
        assert cal.samples == cal.valid_samples == pts.shape[0]
        assert np.linalg.det(cal.image_to_ground) == pytest.approx(1.0)


def test_dlt_homography_maps_source_to_target() -> None:
    rng = np.random.default_rng(0)
    h = np.array([[1.2, 0.1, 30.0], [-0.2, 0.9, -12.0], [1e-4, 2e-4, 1.0]])
    src = rng.uniform(-200.0, 200.0, (7, 2))
    dst = Homography(h).apply(src)
    est = dlt_homography(src, dst)
    assert np.allclose(Homography(est).apply(src), dst, atol=1e-9)
    assert Homography(est).approx_equal(Homography(h), rtol=1e-10)


def test_noisy_points_accuracy_and_predicted_error() -> None:
    """0.5 px and 2 mm noise; spread matters more than count (docs/math.md §7)."""
    rng = np.random.default_rng(1)
    results: dict[str, list[float]] = {"corners": [], "25 spread": [], "8 clustered": []}
    ratios = []
    half = np.array([200.0, 150.0])
    for seed in range(10):
        g2i = random_camera(np.random.default_rng(seed)).ground_to_image
        sets = {
            "corners": CORNERS,
            "25 spread": rng.uniform([0.0, 0.0], SIZE, (25, 2)),
            "8 clustered": rng.uniform(CENTER - half, CENTER + half, (8, 2)),
        }
        for name, pts in sets.items():
            ground = g2i.inverse.apply(pts) + 0.002 * rng.standard_normal(pts.shape)
            noisy = pts + 0.5 * rng.standard_normal(pts.shape)
            cal = calibrate_points(noisy, ground, center_px=CENTER, noise_px=1.0)
            err = speed_map_error(cal.model, true_model(g2i), SIZE).work_area
            results[name].append(err)
            ratios.append(err / cal.speed_map_error.work_area)
    med = {k: float(np.median(v)) for k, v in results.items()}
    assert med["corners"] < 0.015
    assert med["25 spread"] < 0.01
    assert med["8 clustered"] > 2.0 * med["25 spread"]
    assert 0.3 <= np.median(ratios) <= 3.0


def test_covariance_matches_monte_carlo() -> None:
    g2i, ground = _pairs(3, np.random.default_rng(3).uniform([0.0, 0.0], SIZE, (12, 2)))
    image = g2i.apply(ground)
    sigma = 0.5
    rng = np.random.default_rng(4)
    cal = calibrate_points(image, ground, center_px=CENTER, noise_px=sigma)
    normalizer = np.array([[500.0, 0.0, CENTER[0]], [0.0, 500.0, CENTER[1]], [0.0, 0.0, 1.0]])
    draws = np.array(
        [
            canonicalize(
                dlt_homography(image + sigma * rng.standard_normal(image.shape), ground)
                @ normalizer
            )[0]
            for _ in range(400)
        ]
    )
    ratio = np.std(draws, axis=0) / cal.theta_std
    assert np.all((ratio > 0.8) & (ratio < 1.25)), ratio


def test_noise_estimated_from_residuals() -> None:
    g2i, ground = _pairs(5, np.random.default_rng(5).uniform([0.0, 0.0], SIZE, (40, 2)))
    rng = np.random.default_rng(6)
    image = g2i.apply(ground) + 0.7 * rng.standard_normal(ground.shape)
    est = calibrate_points(image, ground, center_px=CENTER)
    given = calibrate_points(image, ground, center_px=CENTER, noise_px=0.7)
    ratio = est.theta_std / given.theta_std
    assert np.allclose(ratio, ratio[0]) and 0.8 < ratio[0] < 1.25


def test_refuses_three_collinear_of_four() -> None:
    pts = np.array([[100.0, 100.0], [400.0, 300.0], [700.0, 500.0], [900.0, 100.0]])
    _, ground = _pairs(0, pts)
    with pytest.raises(CalibrationError, match="points 0, 1 and 2 of the 4 are"):
        calibrate_points(pts, ground, center_px=CENTER)
    nearly = pts.copy()
    nearly[1, 1] += 2.0  # 2 px off a 750 px line
    with pytest.raises(CalibrationError, match="collinear"):
        calibrate_points(nearly, _pairs(0, nearly)[1], center_px=CENTER)


def test_refuses_degenerate_sets() -> None:
    line = np.stack([np.linspace(100.0, 1100.0, 8), np.linspace(100.0, 600.0, 8)], axis=-1)
    with pytest.raises(CalibrationError, match="one line"):
        calibrate_points(line, _pairs(0, line)[1], center_px=CENTER)
    four_on_a_line = np.vstack([line[:5], [[300.0, 600.0]]])
    with pytest.raises(CalibrationError, match="no four"):
        calibrate_points(four_on_a_line, _pairs(0, four_on_a_line)[1], center_px=CENTER)
    with pytest.raises(CalibrationError, match="at least 4"):
        calibrate_points(CORNERS[:3], _pairs(0, CORNERS[:3])[1], center_px=CENTER)


def test_refuses_tightly_clustered_points() -> None:
    rng = np.random.default_rng(9)
    pts = rng.uniform(CENTER - 40.0, CENTER + 40.0, (6, 2))
    _, ground = _pairs(9, pts)
    noisy = pts + 0.5 * rng.standard_normal(pts.shape)
    with pytest.raises(CalibrationError, match="predicted speed-map error"):
        calibrate_points(noisy, ground, center_px=CENTER)
    loose = calibrate_points(noisy, ground, center_px=CENTER, max_predicted_error=np.inf)
    assert loose.speed_map_error.work_area > 0.25


def test_rejects_malformed_input() -> None:
    ground = _pairs(0, CORNERS)[1]
    bad = CORNERS.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ConfigError, match=r"image_px\[2\] must be finite"):
        calibrate_points(bad, ground, center_px=CENTER)
    with pytest.raises(ConfigError, match="pair up"):
        calibrate_points(CORNERS, ground[:3], center_px=CENTER)
    with pytest.raises(ConfigError, match=r"shape \(N, 2\)"):
        calibrate_points(CORNERS[:, :1], ground, center_px=CENTER)


def test_ransac_rejects_outliers() -> None:
    rng = np.random.default_rng(8)
    pts = rng.uniform([0.0, 0.0], SIZE, (30, 2))
    g2i, ground = _pairs(8, pts)
    image = pts + 0.5 * rng.standard_normal(pts.shape)
    image[:6] += rng.uniform(40.0, 120.0, (6, 2)) * rng.choice([-1.0, 1.0], (6, 2))
    truth = true_model(g2i)
    plain = calibrate_points(image, ground, center_px=CENTER)
    robust = calibrate_points(image, ground, center_px=CENTER, ransac=True, ransac_px=3.0)
    err_plain = speed_map_error(plain.model, truth, SIZE).work_area
    err_robust = speed_map_error(robust.model, truth, SIZE).work_area
    assert err_robust < 0.01
    assert err_plain > 3.0 * err_robust
    assert robust.samples == 30 and 22 <= robust.valid_samples <= 24


def test_ransac_without_opencv_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "cv2", None)  # makes `import cv2` raise ImportError
    ground = _pairs(0, CORNERS)[1]
    with pytest.raises(ConfigError, match=r'pip install "pixelpath\[vision\]"'):
        calibrate_points(CORNERS, ground, center_px=CENTER, ransac=True)


def test_core_does_not_import_opencv() -> None:
    code = (
        "import sys, pixelpath.calibration as c; "
        "assert 'cv2' not in sys.modules and 'matplotlib' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("n", [4, 40, 300])
def test_analytic_covariance_matches_monte_carlo_for_any_count(n: int) -> None:
    """The O(N) first-order covariance (null-vector perturbation) against 400 noisy re-solves."""
    rng = np.random.default_rng(10 + n)
    pts = CORNERS if n == 4 else rng.uniform([0.0, 0.0], SIZE, (n, 2))
    g2i, ground = _pairs(7, pts)
    image = g2i.apply(ground)
    sigma = 0.5
    cal = calibrate_points(image, ground, center_px=CENTER, noise_px=sigma)
    normalizer = np.array([[500.0, 0.0, CENTER[0]], [0.0, 500.0, CENTER[1]], [0.0, 0.0, 1.0]])
    draws = np.array(
        [
            canonicalize(
                dlt_homography(image + sigma * rng.standard_normal(image.shape), ground)
                @ normalizer
            )[0]
            for _ in range(400)
        ]
    )
    ratio = np.std(draws, axis=0) / cal.theta_std
    assert np.all((ratio > 0.8) & (ratio < 1.25)), ratio
    # and the full covariance, not only its diagonal: the correlations agree too
    mc = np.corrcoef(draws.T)
    sd = cal.theta_std
    model = cal.covariance / np.outer(sd, sd)
    assert np.abs(mc - model).max() < 0.2


def test_a_thousand_points_in_well_under_a_second() -> None:
    """Issue 9 §4: 1,000 points took 287 s (4N full SVDs for the covariance)."""
    import time

    rng = np.random.default_rng(11)
    g2i, ground = _pairs(8, rng.uniform([0.0, 0.0], SIZE, (1000, 2)))
    image = g2i.apply(ground) + 0.5 * rng.standard_normal(ground.shape)
    start = time.perf_counter()
    cal = calibrate_points(image, ground, center_px=CENTER)
    elapsed = time.perf_counter() - start
    assert elapsed < 1.0, elapsed
    assert cal.valid_samples == 1000 and np.all(np.isfinite(cal.covariance))


def test_too_many_points_are_refused_before_any_work() -> None:
    from pixelpath.calibration.points import MAX_POINTS

    pts = np.zeros((MAX_POINTS + 1, 2))
    with pytest.raises(ConfigError, match=f"at most {MAX_POINTS} point pairs"):
        calibrate_points(pts, pts, center_px=CENTER)
    with pytest.raises(ConfigError, match="must be numbers"):
        calibrate_points([["a", "b"]] * 4, CORNERS, center_px=CENTER)
