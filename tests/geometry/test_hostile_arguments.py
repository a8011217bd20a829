"""Issue 9 §2/§5: nonsense given to the geometry constructors is refused with the argument named."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pixelpath.errors import ConfigError, PathError
from pixelpath.geometry import Homography, ImageModel, PinholeCamera
from pixelpath.path.quadratic import QuadraticPath

CAM = PinholeCamera(1280, 720, 1000.0, 3.0, tilt_deg=20.0, yaw_deg=10.0)
CENTER = (639.5, 359.5)


@pytest.mark.parametrize("kind", ["ndarray", "list"])
def test_image_model_accepts_array_like_homographies(kind: str) -> None:
    """Issue 9: ``from_ground_to_image`` with a list or ndarray raised AttributeError."""
    m = CAM.ground_to_image.matrix
    value = np.array(m) if kind == "ndarray" else m.tolist()
    ref = ImageModel.from_ground_to_image(CAM.ground_to_image, CENTER)
    got = ImageModel.from_ground_to_image(value, CENTER)
    np.testing.assert_array_equal(got.theta, ref.theta)
    back = ImageModel.from_image_to_ground(np.linalg.inv(m).tolist(), CENTER)
    np.testing.assert_allclose(back.theta, ref.theta, rtol=1e-9)


@pytest.mark.parametrize(
    "value",
    [
        np.eye(2),
        [[1.0, 2.0, 3.0]],
        "H",
        None,
        np.zeros((3, 3)),
        np.full((3, 3), np.inf),
        [[1, "a"]],
    ],
)
def test_image_model_refuses_bad_homographies_naming_the_argument(value: object) -> None:
    with pytest.raises(ConfigError, match=r"from_ground_to_image: ground_to_image"):
        ImageModel.from_ground_to_image(value, CENTER)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"from_image_to_ground: image_to_ground"):
        ImageModel.from_image_to_ground(value, CENTER)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("center", "scale", "field"),
    [
        ((1.0,), 500.0, "center_px"),
        ((np.nan, 1.0), 500.0, "center_px"),
        (CENTER, math.inf, "scale"),
    ],
)
def test_image_model_refuses_bad_normalisation(center: object, scale: float, field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        ImageModel.from_ground_to_image(CAM.ground_to_image, center, scale)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"focal_px": 1e-300}, "camera.focal_px"),
        ({"focal_px": 1e300}, "camera.focal_px"),
        ({"focal_px": math.nan}, "camera.focal_px"),
        ({"height_m": 1e308}, "camera.height_m"),
        ({"width_px": 10**20}, "camera.width_px"),
        ({"width_px": 1280.5}, "camera.width_px"),
        ({"yaw_deg": 1e308}, "camera.yaw_deg"),
        ({"principal_px": (1e300, 0.0)}, "camera.principal_px"),
    ],
)
def test_camera_names_the_field_at_fault(kwargs: dict[str, object], field: str) -> None:
    """Issue 9: focal_px = 1e-300 was blamed on tilt_deg, 1e300 on a singular homography."""
    args: dict[str, object] = {
        "width_px": 1280,
        "height_px": 720,
        "focal_px": 1000.0,
        "height_m": 3.0,
    }
    args.update(kwargs)
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        PinholeCamera(**args)  # type: ignore[arg-type]


def test_homography_of_strings_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="3x3 matrix of numbers"):
        Homography([["a"] * 3] * 3)  # type: ignore[arg-type]


@pytest.mark.parametrize("big", [1e308, -1e308, 2e6])
def test_waypoints_beyond_the_bound_are_refused_with_the_index(big: float) -> None:
    """Issue 9: ±1e308 gave an infinite s_max and a NaN length."""
    pts = [[0.0, 0.0], [100.0, 50.0], [big, 10.0]]
    with pytest.raises(PathError, match=r"points_px\[2\].*1e\+06"):
        QuadraticPath.from_waypoints(pts)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(allow_nan=True, allow_infinity=True),
            st.floats(allow_nan=True, allow_infinity=True),
        ),
        min_size=0,
        max_size=6,
    )
)
def test_from_waypoints_on_arbitrary_floats_is_a_path_or_a_path_error(
    pts: list[tuple[float, float]],
) -> None:
    try:
        path = QuadraticPath.from_waypoints(pts)
    except PathError:
        return
    assert math.isfinite(path.length_px) and math.isfinite(path.s_max)
    assert np.all(np.isfinite(path.point(np.linspace(0.0, path.s_max, 7))))
