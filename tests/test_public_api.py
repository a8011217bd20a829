"""The public names of the core packages, pinned: a change here is an API change (update the docs)."""

from __future__ import annotations

import importlib

import pytest

PUBLIC = {
    "pixelpath.geometry": [
        "CameraNetwork",
        "CameraView",
        "HandoffRule",
        "Homography",
        "ImageModel",
        "ImageTransfer",
        "PinholeCamera",
        "TransferFit",
        "apply_homography",
        "canonicalize",
        "dehomogenize",
        "dlt_homography",
        "fit_image_transfer",
        "ground_velocity_jacobian",
        "homogenize",
        "image_corners_px",
        "image_velocity_jacobian",
        "in_image",
        "sees_ground_everywhere",
    ],
    "pixelpath.flatness": [
        "controls_to_flat_input",
        "decoupling_matrix",
        "drift",
        "flat_input_to_controls",
        "flat_to_controls",
        "flat_to_pose",
        "pose_to_flat",
    ],
    "pixelpath.control": [
        "ControlOutput",
        "ControllerBase",
        "FlatnessController",
        "Gains",
        "LqrController",
        "ProbeConfig",
        "PurePursuitController",
        "RearWheelController",
        "RobotLimits",
        "SafetyConfig",
        "SafetyFilter",
        "SafetyResult",
        "StanleyController",
        "flat_pd",
        "saturate",
    ],
    "pixelpath.estimation": ["EkfObserver", "EkfParams", "ImageObserver", "ObserverGains"],
    "pixelpath.calibration": [
        "Calibration",
        "Manoeuvre",
        "MotionTrack",
        "SpeedMapError",
        "WORK_AREA_FRACTION",
        "calibrate_motion",
        "calibrate_points",
        "dead_reckon",
        "dlt_homography",
        "excitation_manoeuvre",
        "free_radius_m",
        "predicted_speed_map_error",
        "speed_map_error",
        "speed_map_grid",
    ],
    "pixelpath.io": [
        "atomic_path",
        "atomic_write_bytes",
        "atomic_write_text",
        "calibration_from_dict",
        "calibration_to_dict",
        "camera_json",
        "ensure_out_dir",
        "read_calibration",
        "read_motion_track",
        "read_point_pairs",
        "trace_csv",
        "write_calibration",
        "write_motion_track",
        "write_point_pairs",
        "write_run_files",
    ],
    "pixelpath.records": [
        "Command",
        "EVENT_KINDS",
        "EventKind",
        "FlatReference",
        "FlatState",
        "LoopOutput",
        "Measurement",
        "MeasurementBatch",
        "OperatorCall",
        "OperatorKind",
        "RobotId",
        "RobotState",
        "SupervisorEvent",
    ],
    "pixelpath.runtime": [
        "Actuator",
        "Clock",
        "CommandFilter",
        "ControllerSpec",
        "CurveTask",
        "Loop",
        "MeasurementSource",
        "ObserverSpec",
        "PathTask",
        "RobotSpec",
        "SteppedClock",
        "Supervisor",
        "SupervisorConfig",
        "SupervisorVerdict",
        "Task",
        "ViewsSpec",
        "kernel_backend",
        "make_follower",
        "run",
    ],
    "pixelpath.vision": [
        "BoardSpec",
        "DEFAULT_DICTIONARY",
        "Detections",
        "DetectorConfig",
        "Frame",
        "FrameSource",
        "H264Writer",
        "LensModel",
        "MarkerDetector",
        "MarkerTracker",
        "Measurement",
        "MissingDependencyError",
        "RejectionCounts",
        "Stabilizer",
        "TrackSummary",
        "TrackUpdate",
        "UndistortingDetector",
        "WindowedDetector",
        "calibrate_lens",
        "map_headings",
        "map_points",
        "marker_center_and_heading",
        "marker_center_px",
        "marker_heading_img_rad",
        "marker_to_image",
        "open_source",
        "pushforward_heading_rad",
        "require_cv2",
        "run_track",
        "touches_border",
    ],
    "pixelpath.errors": [
        "CalibrationError",
        "ConfigError",
        "OutputError",
        "PathError",
        "PixelpathError",
        "TrackingLost",
        "TransportError",
        "VisionError",
    ],
}


@pytest.mark.parametrize("module", sorted(PUBLIC))
def test_all_is_pinned(module: str) -> None:
    mod = importlib.import_module(module)
    assert sorted(mod.__all__) == PUBLIC[module]
    assert len(set(mod.__all__)) == len(mod.__all__)
    for name in mod.__all__:
        assert getattr(mod, name) is not None, name


@pytest.mark.parametrize("module", sorted(PUBLIC))
def test_star_import_gives_exactly_all(module: str) -> None:
    namespace: dict[str, object] = {}
    exec(f"from {module} import *", namespace)
    assert sorted(k for k in namespace if k != "__builtins__") == PUBLIC[module]


def test_submodule_names_are_re_exported_unchanged() -> None:
    from pixelpath import control, flatness, geometry
    from pixelpath.control import saturation
    from pixelpath.flatness import maps
    from pixelpath.geometry import homography, image_model

    assert geometry.Homography is homography.Homography
    assert geometry.ImageModel is image_model.ImageModel
    assert flatness.flat_to_controls is maps.flat_to_controls
    assert control.saturate is saturation.saturate
    assert sorted(maps.__all__) == PUBLIC["pixelpath.flatness"]


def test_errors_hierarchy() -> None:
    from pixelpath import errors

    for name in PUBLIC["pixelpath.errors"]:
        assert issubclass(getattr(errors, name), errors.PixelpathError)
    assert issubclass(errors.ConfigError, ValueError)
