"""Vision: ArUco detection, marker geometry, tracking, stabilisation and frame sources.

OpenCV is an optional extra (``pip install "pixelpath[vision]"``). Importing this package does not
import it; the classes that need it (:class:`MarkerDetector`, :class:`Stabilizer`,
:func:`open_source`, :func:`run_track`, the lens calibration) import it when constructed or called and raise
:class:`MissingDependencyError` (a ``ConfigError`` and an ``ImportError``) with the install command
when it is missing; :class:`H264Writer` likewise needs PyAV (``av``, in the same extra).
:mod:`pixelpath.vision.markers` and :mod:`pixelpath.vision.track` are numpy
only.
"""

from pixelpath.vision._cv import MissingDependencyError, require_cv2
from pixelpath.vision.detect import DEFAULT_DICTIONARY, Detections, DetectorConfig, MarkerDetector
from pixelpath.vision.h264 import H264Writer
from pixelpath.vision.lens import BoardSpec, LensModel, UndistortingDetector, calibrate_lens
from pixelpath.vision.markers import (
    marker_center_and_heading,
    marker_center_px,
    marker_heading_img_rad,
    marker_to_image,
    pushforward_heading_rad,
    touches_border,
)
from pixelpath.vision.sources import Frame, FrameSource, open_source
from pixelpath.vision.stabilize import Stabilizer, map_headings, map_points
from pixelpath.vision.track import MarkerTracker, Measurement, RejectionCounts, TrackUpdate
from pixelpath.vision.track_run import TrackSummary, run_track
from pixelpath.vision.windowed import WindowedDetector

__all__ = [
    "DEFAULT_DICTIONARY",
    "BoardSpec",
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
]
