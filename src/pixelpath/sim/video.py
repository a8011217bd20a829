"""The camera view of a simulated run as a video, with overlays (``pixelpath sim --video``).

One frame per camera frame of the run: the image the camera captured (in rendered sensing, the
very frame the detector saw; in analytic sensing a frame rendered just for the video, with its own
random generator, so writing a video never changes the run), in colour, with

* the obstacles' outlines (red) and the reference: the path and its waypoints (yellow dots), or the
  whole reference curve (cyan);
* the current reference point (magenta disc) and the measurement that arrived (red cross);
* the robot's trail (green): its true tracked point so far.

Overlays live in the reference image; with a moving camera they are drawn through the *true* map
from the reference image to the frame at the capture time (for the tracked point's plane), so they
stay on the floor as the view sways. The file is H.264 in MP4 (yuv420p, faststart; what browsers
play), written with PyAV (:class:`~pixelpath.vision.h264.H264Writer`), each frame shown at its
capture time, to a temporary file beside the target and moved into place (``os.replace``) only when
the run finishes; an error removes it.
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError, VisionError
from pixelpath.geometry.homography import apply_homography
from pixelpath.sim.camera_motion import CameraMotion, camera_world_to_image
from pixelpath.vision._cv import require_cv2
from pixelpath.vision.h264 import H264Writer

if TYPE_CHECKING:
    from pixelpath.scenario import Scenario
    from pixelpath.sim.render import Renderer

__all__ = ["RunVideo"]


_SHIFT = 4
_SCALE = 1 << _SHIFT
_PATH_BGR = (0, 200, 230)
_WAYPOINT_BGR = (0, 230, 255)
_CURVE_BGR = (230, 200, 0)
_OBSTACLE_BGR = (60, 60, 230)
_TRAIL_BGR = (40, 200, 40)
_REFERENCE_BGR = (255, 0, 255)
_MEASURED_BGR = (0, 0, 255)


def _fixed(points_px: FloatArray) -> NDArray[np.int32]:
    """Sub-pixel fixed-point coordinates for OpenCV drawing, shape (K, 1, 2); non-finite dropped."""
    p = points_px.reshape(-1, 2)
    p = p[np.all(np.isfinite(p), axis=1)]
    out: NDArray[np.int32] = (
        np.rint(np.clip(p, -1e5, 1e5) * _SCALE).astype(np.int32).reshape(-1, 1, 2)
    )
    return out


class RunVideo:
    """Writes a run's camera view with overlays to ``path`` (H.264 MP4); a context manager.

    Parameters
    ----------
    path : Path
        The video file; its folder must exist. The suffix should be ``.mp4``.
    scenario : Scenario
        The run's scenario (camera, motion, reference, obstacles, markers).
    fps : float
        Nominal frame rate of the file (the camera rate); each frame is timed by its capture time.
    seed : int
        Seed of the video's own renderer noise (analytic sensing only).

    Raises
    ------
    VisionError
        When the folder does not exist or the video cannot be created there.
    MissingDependencyError
        When PyAV is not installed (the message says how to install it).
    """

    def __init__(self, path: Path, scenario: Scenario, *, fps: float, seed: int = 0) -> None:
        self._cv2 = require_cv2()
        self.path = Path(path)
        if not self.path.parent.is_dir():
            raise VisionError(f"{self.path}: the folder {self.path.parent} does not exist")
        if not (np.isfinite(fps) and fps > 0):
            raise ConfigError(f"video fps must be > 0, got {fps}")
        cam = scenario.camera
        if cam is None:
            raise ConfigError(
                "--video: needs the physical camera (focal_px, height_m, tilt_deg, ...) to draw "
                "frames, not camera.ground_to_image"
            )
        self._scenario = scenario
        self._reference = cam
        motion_cfg = scenario.config.camera.motion
        self._motion = None if motion_cfg is None else CameraMotion.from_config(cam, motion_cfg)
        self._size = (scenario.width_px, scenario.height_px)
        self._renderer: Renderer | None = None
        self._rng = np.random.default_rng([seed, 0x766964656F])
        self._trail: list[FloatArray] = []
        self.frames = 0
        # overlays never cover the robot's top plate, so that the video stays trackable
        self._model = scenario.exact_image_model()
        self._plate_m = scenario.config.markers.body_radius_m
        # the static overlays, in the reference image
        if scenario.path is not None:
            s = np.linspace(0.0, scenario.path.s_max, 600)
            self._curve = np.asarray(scenario.path.point(s), dtype=np.float64)
            self._waypoints = np.asarray(scenario.path.waypoints_px, dtype=np.float64)
            self._curve_bgr = _PATH_BGR
        else:
            assert scenario.reference is not None
            self._curve = np.asarray(scenario.reference.sample(), dtype=np.float64)
            self._waypoints = np.zeros((0, 2))
            self._curve_bgr = _CURVE_BGR
        # a fresh name beside the target (created by the writer, so it gets the usual permissions)
        token = f"{os.getpid()}.{secrets.token_hex(4)}"
        suffix = self.path.suffix or ".mp4"
        self._tmp = self.path.with_name(f".{self.path.stem}.{token}.partial{suffix}")
        try:
            self._writer = H264Writer(self._tmp, fps=float(fps))
        except VisionError:
            self._tmp.unlink(missing_ok=True)
            raise

    def __enter__(self) -> RunVideo:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.finish()
        else:
            self.abort()

    def _frame_image(
        self, t_capture_s: float, pose: FloatArray, frame: NDArray[np.uint8] | None
    ) -> NDArray[np.uint8]:
        if frame is not None:
            return frame
        if self._renderer is None:
            from pixelpath.sim.vision_sensing import make_renderer

            self._renderer = make_renderer(self._scenario)
        p = camera_world_to_image(self._reference, self._motion, t_capture_s)
        rendered = self._renderer.render(
            p, pose.reshape(1, 3), [self._scenario.config.markers.id], self._rng
        )
        return rendered.image

    def add(
        self,
        t_capture_s: float,
        pose: ArrayLike,
        *,
        frame: NDArray[np.uint8] | None,
        true_px: ArrayLike,
        reference_px: ArrayLike,
        measured_px: ArrayLike,
    ) -> None:
        """Append one frame.

        Parameters
        ----------
        t_capture_s : float
            When the frame was captured [s].
        pose : array_like, shape (3,)
            The robot's true pose then (used to render a frame when ``frame`` is None).
        frame : ndarray, shape (H, W), uint8, or None
            The captured grayscale frame, or None to render one.
        true_px, reference_px, measured_px : array_like, shape (2,)
            The true tracked point (appended to the trail), the reference point and the
            measurement (NaN: none), all in the reference image [px].
        """
        cv2 = self._cv2
        q = np.asarray(pose, dtype=np.float64)
        img = self._frame_image(t_capture_s, q, frame)
        out = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_GRAY2BGR)
        raw = out.copy()
        self._trail.append(np.asarray(true_px, dtype=np.float64).reshape(2))
        h = self._scenario.tracked_height_m
        to_frame = (
            np.eye(3)
            if self._motion is None
            else self._motion.reference_to_frame(t_capture_s, h).matrix
        )

        def draw(points_px: ArrayLike) -> NDArray[np.int32]:
            return _fixed(apply_homography(to_frame, np.asarray(points_px, dtype=np.float64)))

        aa = cv2.LINE_AA
        for poly in self._scenario.obstacles:
            cv2.polylines(out, [draw(poly)], True, _OBSTACLE_BGR, 1, aa, _SHIFT)
        cv2.polylines(out, [draw(self._curve)], False, self._curve_bgr, 1, aa, _SHIFT)
        for wp in draw(self._waypoints):
            cv2.circle(
                out, (int(wp[0, 0]), int(wp[0, 1])), 4 * _SCALE, _WAYPOINT_BGR, -1, aa, _SHIFT
            )
        if len(self._trail) > 1:
            trail = draw(np.array(self._trail))
            cv2.polylines(out, [trail], False, _TRAIL_BGR, 2, aa, _SHIFT)
        ref = draw(reference_px)
        if len(ref):
            c = (int(ref[0, 0, 0]), int(ref[0, 0, 1]))
            cv2.circle(out, c, 5 * _SCALE, _REFERENCE_BGR, -1, aa, _SHIFT)
        meas = draw(measured_px)
        if len(meas):
            u, v = int(meas[0, 0, 0]), int(meas[0, 0, 1])
            d = 6 * _SCALE
            cv2.line(out, (u - d, v - d), (u + d, v + d), _MEASURED_BGR, 1, aa, _SHIFT)
            cv2.line(out, (u - d, v + d), (u + d, v - d), _MEASURED_BGR, 1, aa, _SHIFT)
        # put the robot's top plate back as the camera saw it (the marker stays detectable)
        centre = apply_homography(to_frame, np.asarray(true_px, dtype=np.float64).reshape(2))
        if np.all(np.isfinite(centre)):
            m_per_px = float(self._model.speed_scale(np.asarray(true_px, dtype=np.float64)))
            radius = int(np.ceil(1.15 * self._plate_m / max(m_per_px, 1e-9))) + 2
            mask = np.zeros(out.shape[:2], dtype=np.uint8)
            cv2.circle(mask, (round(float(centre[0])), round(float(centre[1]))), radius, 255, -1)
            keep = mask > 0
            out[keep] = raw[keep]
        cv2.putText(
            out,
            f"t = {t_capture_s:6.2f} s",
            (10, 24),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.6,
            (255, 255, 255),
            1,
            aa,
        )
        self._writer.write(out, t_capture_s)
        self.frames += 1

    def finish(self) -> Path:
        """Close the file and move it into place; returns its path."""
        self._writer.close()
        os.replace(self._tmp, self.path)
        return self.path

    def abort(self) -> None:
        """Close and delete the partial file."""
        self._writer.close()
        self._tmp.unlink(missing_ok=True)
