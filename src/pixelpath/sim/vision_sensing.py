"""Sensors for the closed loop: the analytic camera, a moving analytic camera, and vision in the loop.

Every sensor has the same small interface (:class:`Sensor`)::

    measure(t_capture_s, poses (..., 3), rng, *, predicted_px=None) -> (..., 2) positions in the
                                                          reference image [px], NaN when none
    last_frame                                                 -> the rendered image, or None

``t_capture_s`` is when the frame is taken (the tick time minus the latency), ``poses`` the robots'
true poses then (one ``(3,)`` pose, or ``(R, 3)`` for R robots in the same frame),
``predicted_px`` the observer's predictions of the measurements (``(..., 2)``, used for gating; None,
or a NaN row, before the observer has tracked a robot).

* :class:`AnalyticSensor` is :class:`~pixelpath.sim.sensing.AnalyticCamera` behind this interface:
  it ignores the time and the prediction and draws from ``rng`` exactly as before, so existing
  seeds give identical traces.
* :class:`MovingAnalyticSensor` projects the tracked point and the landmarks' corners through the
  camera *at the capture time*, adds Gaussian pixel noise to each, and — when stabilising —
  registers the frame to the reference image with a DLT over the visible landmarks' corners (the
  reference corners are their exact projections through the reference camera). No OpenCV: fast
  enough for many closed-loop runs in the tests.
* :class:`RenderedSensor` runs the vision stack: render the frame
  (:class:`~pixelpath.sim.render.Renderer`), detect ArUco markers
  (:class:`~pixelpath.vision.detect.MarkerDetector`), estimate ``frame_to_reference`` from the
  landmarks (:class:`~pixelpath.vision.stabilize.Stabilizer`; every frame registered to the
  reference directly, never chained) and track the robot's marker with gating against the
  prediction (:class:`~pixelpath.vision.track.MarkerTracker`). The measurement is the marker
  centre in the reference image.

**The reference image and the stabiliser.** The reference image is the image of the camera at
``t = 0`` (the scenario's ``[camera]``). The rendered sensor builds its :class:`Stabilizer` from
what the detector sees in a frame rendered once, at ``t = 0`` with the robot at its start pose
(:meth:`Stabilizer.from_reference_frame`), not from ground truth: that is what a real deployment
has (a first image, no survey of the landmarks), and it puts the reference frame's own detection
error (a few hundredths of a pixel, a fixed bias of the registration) into the measured accuracy.
It never uses ground truth afterwards.

**Which point is tracked.** The analytic sensors measure the axle centre on the floor; the
rendered sensor measures the marker centre, ``markers.height_m`` above it. The scenario's
:attr:`~pixelpath.scenario.Scenario.tracked_to_image` is the homography of that point's plane in
the reference camera, and the controller's image model, the field of view and the error use it.

**No measurement (NaN)** when the point is outside the frame, the marker is not detected (or cut by
the image border), fewer than 4 landmarks are visible while stabilising, the measurement falls
outside the gate around the prediction, or the frame is dropped (``sensing.dropout``).
:attr:`SensorStats` counts each.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import ArrayLike

from pixelpath._types import FloatArray, ImageArray
from pixelpath.errors import ConfigError
from pixelpath.geometry.camera import PinholeCamera, in_image
from pixelpath.geometry.homography import apply_homography, dlt_homography
from pixelpath.records import RobotId
from pixelpath.sim.camera_motion import CameraMotion, camera_world_to_image
from pixelpath.sim.render import Landmark, Renderer, plane_to_image
from pixelpath.sim.sensing import AnalyticCamera

if TYPE_CHECKING:
    from pixelpath.scenario import Scenario
    from pixelpath.scenario.schema import DetectorOptionsConfig
    from pixelpath.vision.detect import MarkerDetector
    from pixelpath.vision.stabilize import Stabilizer
    from pixelpath.vision.track import MarkerTracker
    from pixelpath.vision.windowed import WindowedDetector

__all__ = [
    "GATE_PX",
    "AnalyticSensor",
    "MovingAnalyticSensor",
    "RenderedSensor",
    "Sensor",
    "SensorStats",
    "detector_from_options",
    "dlt_homography",
    "make_renderer",
]


#: Gate radius around the observer's prediction [px] (the tracker's default): several frames of
#: motion at any speed the robot can reach, far below the spacing of markers.
GATE_PX = 50.0
#: Corners closer than this to the frame edge make a landmark (or marker) unusable [px].
BORDER_PX = 2.0
_NAN2 = np.array([np.nan, np.nan])


class Sensor(Protocol):
    """What the simulator needs of a sensor (see the module docstring)."""

    @property
    def last_frame(self) -> ImageArray | None:
        """The image of the latest :meth:`measure` (None for sensors that draw nothing)."""
        ...

    def measure(
        self,
        t_capture_s: float,
        pose: ArrayLike,
        rng: np.random.Generator,
        *,
        predicted_px: ArrayLike | None = None,
    ) -> FloatArray:
        """The measurements ``(..., 2)`` in the reference image [px], NaN where there is none."""
        ...


@dataclass(slots=True)
class SensorStats:
    """How many frames a sensor measured and why the others gave nothing (counts of frames)."""

    frames: int = 0
    measured: int = 0
    out_of_view: int = 0
    not_detected: int = 0
    unstabilised: int = 0
    gated: int = 0
    dropped: int = 0


# ---------------------------------------------------------------------- analytic, fixed camera
@dataclass(slots=True)
class AnalyticSensor:
    """The fixed analytic camera (:class:`AnalyticCamera`) behind the :class:`Sensor` interface.

    The time and the prediction are ignored; ``rng`` is used exactly as by
    :meth:`AnalyticCamera.measure` (two normals, then one uniform, per frame).
    """

    camera: AnalyticCamera
    stats: SensorStats = field(default_factory=SensorStats)

    @property
    def last_frame(self) -> ImageArray | None:
        return None

    def measure(
        self,
        t_capture_s: float,
        pose: ArrayLike,
        rng: np.random.Generator,
        *,
        predicted_px: ArrayLike | None = None,
    ) -> FloatArray:
        out = self.camera.measure(pose, rng)
        self.stats.frames += 1
        self.stats.measured += int(np.isfinite(out[..., 0]).sum())
        return out


# ---------------------------------------------------------------------- analytic, moving camera
@dataclass(slots=True)
class MovingAnalyticSensor:
    """Analytic measurements through a moving camera, registered to the reference by DLT.

    Attributes
    ----------
    reference : PinholeCamera
        The camera at ``t = 0``; its image is the reference image.
    motion : CameraMotion or None
        The camera's motion (None: fixed; stabilising a fixed camera only adds the registration
        noise, which is a way to measure it).
    tracked_height_m : float
        Height of the tracked point above the floor [m] (0: the axle centre).
    landmark_corners_m : ndarray, shape (L, 4, 2)
        The landmarks' corners on the floor [m].
    noise_px : float
        Standard deviation of the Gaussian noise on every projected point, per axis [px].
    dropout : float
        Probability that a frame gives no measurement.
    stabilize : bool
        Register each frame to the reference image; when False the frame position is passed on as
        if the camera had not moved (what happens without stabilisation).
    gate_px : float or None
        Reject measurements farther than this from the prediction [px]; None disables gating.
    """

    reference: PinholeCamera
    motion: CameraMotion | None
    tracked_height_m: float
    landmark_corners_m: FloatArray
    noise_px: float
    dropout: float
    stabilize: bool
    gate_px: float | None = GATE_PX
    stats: SensorStats = field(default_factory=SensorStats)
    _reference_corners_px: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        corners = np.asarray(self.landmark_corners_m, dtype=np.float64).reshape(-1, 4, 2)
        self.landmark_corners_m = corners
        if self.stabilize and len(corners) < 4:
            raise ConfigError(f"landmarks: stabilisation needs at least 4, got {len(corners)}")
        self._reference_corners_px = self.reference.ground_to_image.apply(corners)

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> MovingAnalyticSensor:
        """The sensor of a scenario with ``mode = "analytic"`` and a moving camera (or stabilising)."""
        cam = scenario.camera
        if cam is None:
            raise ConfigError("camera: a moving analytic camera needs the physical camera")
        motion_cfg = scenario.config.camera.motion
        sens = scenario.config.sensing
        corners = (
            np.array([lm.corners_m() for lm in scenario.landmarks])
            if scenario.landmarks
            else np.zeros((0, 4, 2))
        )
        return cls(
            reference=cam,
            motion=None if motion_cfg is None else CameraMotion.from_config(cam, motion_cfg),
            tracked_height_m=scenario.tracked_height_m,
            landmark_corners_m=corners,
            noise_px=sens.noise_px,
            dropout=sens.dropout,
            stabilize=scenario.stabilizes,
        )

    @property
    def last_frame(self) -> ImageArray | None:
        return None

    def frame_to_reference(self, t_capture_s: float, rng: np.random.Generator) -> FloatArray | None:
        """DLT registration of the frame at ``t_capture_s`` from noisy landmark corners, or None.

        None when fewer than 4 landmarks are wholly inside the frame. Draws ``L * 8`` normals.
        """
        p = camera_world_to_image(self.reference, self.motion, t_capture_s)
        floor = plane_to_image(p, 0.0)
        w, h = self.reference.width_px, self.reference.height_px
        corners = apply_homography(floor, self.landmark_corners_m)
        corners = corners + self.noise_px * rng.normal(0.0, 1.0, corners.shape)
        seen = np.all(in_image(corners, w, h, margin_px=BORDER_PX), axis=-1)
        if int(seen.sum()) < 4:
            return None
        return dlt_homography(corners[seen], self._reference_corners_px[seen])

    def measure(
        self,
        t_capture_s: float,
        pose: ArrayLike,
        rng: np.random.Generator,
        *,
        predicted_px: ArrayLike | None = None,
    ) -> FloatArray:
        """Measure the tracked points; the random draws are the same whatever the outcome.

        Per frame: two normals per robot, one uniform per robot, then the landmarks' noise.
        """
        st = self.stats
        st.frames += 1
        q, shape = _poses(pose)
        p = camera_world_to_image(self.reference, self.motion, t_capture_s)
        c = apply_homography(plane_to_image(p, self.tracked_height_m), q[:, :2])
        c = c + self.noise_px * rng.normal(0.0, 1.0, c.shape)
        dropped = rng.random(len(q)) < self.dropout
        s = self.frame_to_reference(t_capture_s, rng) if self.stabilize else None
        pred = _predictions(predicted_px, len(q))
        out = np.full((len(q), 2), np.nan)
        for i in range(len(q)):
            if not bool(in_image(c[i], self.reference.width_px, self.reference.height_px)):
                st.out_of_view += 1
                continue
            if dropped[i]:
                st.dropped += 1
                continue
            ci = c[i]
            if self.stabilize:
                if s is None:
                    st.unstabilised += 1
                    continue
                ci = apply_homography(s, ci)
            if not _within_gate(ci, pred[i], self.gate_px):
                st.gated += 1
                continue
            st.measured += 1
            out[i] = ci
        return out.reshape(shape)


def _poses(pose: ArrayLike) -> tuple[FloatArray, tuple[int, ...]]:
    """Poses as (R, 3), and the shape to give the (R, 2) measurements back."""
    q = np.asarray(pose, dtype=np.float64)
    return q.reshape(-1, 3), (*q.shape[:-1], 2)


def _predictions(predicted_px: ArrayLike | None, n: int) -> list[FloatArray | None]:
    """Per robot, its prediction, or None where there is none (None given, or a NaN row)."""
    if predicted_px is None:
        return [None] * n
    pred = np.asarray(predicted_px, dtype=np.float64).reshape(n, 2)
    return [row if bool(np.all(np.isfinite(row))) else None for row in pred]


def _within_gate(c: FloatArray, predicted_px: ArrayLike | None, gate_px: float | None) -> bool:
    if predicted_px is None or gate_px is None:
        return True
    pred = np.asarray(predicted_px, dtype=np.float64)
    return bool(np.hypot(*(c - pred)) <= gate_px)


# ---------------------------------------------------------------------- vision in the loop
def make_renderer(scenario: Scenario) -> Renderer:
    """The renderer of a scenario: its markers, landmarks, obstacles and image options.

    Obstacles (image polygons of the reference camera) are drawn on the floor: their vertices are
    mapped to the floor through the reference camera's floor homography.
    """
    cfg = scenario.config
    mk, sens = cfg.markers, cfg.sensing
    to_floor = scenario.ground_to_image.inverse
    return Renderer(
        scenario.width_px,
        scenario.height_px,
        marker_dictionary=mk.dictionary,
        marker_size_m=mk.size_m,
        marker_height_m=mk.height_m,
        body_radius_m=mk.body_radius_m,
        obstacles=[to_floor.apply(poly) for poly in scenario.obstacles],
        landmarks=[
            Landmark(lm.marker_id, np.array(lm.center_m), lm.size_m, lm.yaw_rad)
            for lm in scenario.landmarks
        ],
        blur_px=sens.blur_px,
        noise_sigma=sens.image_noise_grey,
        jpeg_quality=sens.jpeg_quality,
    )


def _detector(scenario: Scenario, ids: list[int]) -> MarkerDetector | WindowedDetector:
    """The scenario's marker detector (``[detector]``): only ``ids`` allowed, windowed if asked."""
    try:
        return detector_from_options(
            scenario.config.detector,
            scenario.config.markers.dictionary,
            ids,
            windowed_default=not scenario.camera_moves,
        )
    except ConfigError as exc:
        raise ConfigError(f"{scenario.source}: detector.{exc}") from None


def detector_from_options(
    opts: DetectorOptionsConfig, dictionary: str, ids: list[int], *, windowed_default: bool
) -> MarkerDetector | WindowedDetector:
    """The marker detector of a ``[detector]`` table (scenarios and live configs): only ``ids``
    allowed, windowed when ``opts.windowed`` says so (``windowed_default`` when it is unset)."""
    from pixelpath.vision.detect import DetectorConfig, MarkerDetector
    from pixelpath.vision.windowed import WindowedDetector

    config = DetectorConfig(
        dictionary=dictionary,
        allowed_ids=frozenset(ids),
        refine=opts.refine,
        refine_window_px=opts.refine_window_px,
        adaptive_window_min_px=opts.adaptive_window_min_px,
        adaptive_window_max_px=opts.adaptive_window_max_px,
        adaptive_window_step_px=opts.adaptive_window_step_px,
        min_marker_perimeter_rate=opts.min_marker_perimeter_rate,
        max_marker_perimeter_rate=opts.max_marker_perimeter_rate,
        error_correction_rate=opts.error_correction_rate,
    )
    detector = MarkerDetector.from_config(config)
    windowed = opts.windowed if opts.windowed is not None else windowed_default
    if not windowed:
        return detector
    return WindowedDetector(detector, full_every=opts.full_every, expected=ids)


class RenderedSensor:
    """Render, detect, stabilise, track: the vision stack in the closed loop.

    Parameters
    ----------
    renderer : Renderer
    detector : MarkerDetector
    tracker : MarkerTracker
        Maps the robot's marker id to robot ``0``; landmark ids are ignored.
    reference : PinholeCamera
        The camera at ``t = 0``.
    motion : CameraMotion or None
        The camera's motion (None: fixed).
    marker_ids : int or sequence of int
        Each robot's marker id (robot ``i`` carries ``marker_ids[i]``).
    stabilizer : Stabilizer or None
        Registers frames to the reference image; None passes frame positions on unchanged.
    dropout : float
        Probability that a frame's measurement is dropped after detection.
    gate_px : float or None
        Gate radius around the prediction [px].
    """

    def __init__(
        self,
        renderer: Renderer,
        detector: MarkerDetector | WindowedDetector,
        tracker: MarkerTracker,
        reference: PinholeCamera,
        motion: CameraMotion | None,
        marker_ids: int | list[int],
        stabilizer: Stabilizer | None = None,
        *,
        dropout: float = 0.0,
        gate_px: float | None = GATE_PX,
    ) -> None:
        self.renderer = renderer
        self.detector = detector
        self.tracker = tracker
        self.reference = reference
        self.motion = motion
        ids = [marker_ids] if isinstance(marker_ids, int) else list(marker_ids)
        self.marker_ids = [int(i) for i in ids]
        self.stabilizer = stabilizer
        self.dropout = float(dropout)
        self.gate_px = gate_px
        self.stats = SensorStats()
        self._last_frame: ImageArray | None = None

    @classmethod
    def from_scenario(
        cls, scenario: Scenario, *, reference_rng: np.random.Generator
    ) -> RenderedSensor:
        """The sensor of a scenario with ``mode = "rendered"``.

        When stabilising, a reference frame is rendered at ``t = 0`` with the robot at its start
        pose (noise from ``reference_rng``, not the run's generator) and the stabiliser is built
        from the landmarks the detector finds in it.

        Raises
        ------
        ConfigError
            When fewer than 4 landmarks are detected in the reference frame.
        """
        from pixelpath.vision.stabilize import Stabilizer
        from pixelpath.vision.track import MarkerTracker

        cam = scenario.camera
        if cam is None:
            raise ConfigError('sensing.mode: "rendered" needs the physical camera')
        cfg = scenario.config
        mk = cfg.markers
        renderer = make_renderer(scenario)
        ids = [lm.marker_id for lm in scenario.landmarks]
        robot_ids = [r.marker_id for r in scenario.robots] or [mk.id]
        detector = _detector(scenario, robot_ids + ids)
        tracker = MarkerTracker(
            {marker: i for i, marker in enumerate(robot_ids)},
            image_size_px=(scenario.width_px, scenario.height_px),
            border_margin_px=BORDER_PX,
            gate_px=GATE_PX,
            ignore_ids=ids,
        )
        motion_cfg = cfg.camera.motion
        motion = None if motion_cfg is None else CameraMotion.from_config(cam, motion_cfg)
        stabilizer = None
        if scenario.stabilizes:
            starts = [r.start_pose for r in scenario.robots] or [scenario.start_pose]
            first = renderer.render(cam.world_to_image, np.array(starts), robot_ids, reference_rng)
            det = detector.detect(first.image)
            try:
                stabilizer = Stabilizer.from_reference_frame(det, ids)
            except ConfigError as exc:
                raise ConfigError(
                    f"{scenario.source}: landmarks: {exc}; make them larger or keep the robot's "
                    "start off them"
                ) from None
        return cls(
            renderer,
            detector,
            tracker,
            cam,
            motion,
            robot_ids,
            stabilizer,
            dropout=cfg.sensing.dropout,
        )

    @property
    def last_frame(self) -> ImageArray | None:
        return self._last_frame

    def measure(
        self,
        t_capture_s: float,
        pose: ArrayLike,
        rng: np.random.Generator,
        *,
        predicted_px: ArrayLike | None = None,
    ) -> FloatArray:
        """Render the frame at ``t_capture_s`` and measure the marker centres in the reference image."""
        st = self.stats
        st.frames += 1
        p = camera_world_to_image(self.reference, self.motion, t_capture_s)
        q, shape = _poses(pose)
        frame = self.renderer.render(p, q, self.marker_ids[: len(q)], rng)
        self._last_frame = frame.image
        dropped = rng.random(len(q)) < self.dropout
        det = self.detector.detect(frame.image)
        out = np.full((len(q), 2), np.nan)
        s: FloatArray | None = None
        if self.stabilizer is not None:
            s = self.stabilizer.estimate(det)
            if s is None:
                st.unstabilised += len(q)
                return out.reshape(shape)
        pred: dict[RobotId, ArrayLike] = {
            i: row for i, row in enumerate(_predictions(predicted_px, len(q))) if row is not None
        }
        update = self.tracker.update(
            det,
            t_capture_s,
            predicted_px=pred or None,
            gate_px=self.gate_px,
            frame_to_reference=s,
        )
        found = update.by_robot()
        for i in range(len(q)):
            m = found.get(i)
            if m is None:
                if update.rejected.gated:
                    st.gated += 1
                elif not bool(frame.visible[i]):
                    st.out_of_view += 1
                else:
                    st.not_detected += 1
                continue
            if dropped[i]:
                st.dropped += 1
                continue
            st.measured += 1
            out[i] = m.position_px
        return out.reshape(shape)
