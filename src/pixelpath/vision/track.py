"""From marker detections to per-robot measurements in the image (numpy only, no OpenCV).

:class:`MarkerTracker` maps marker ids to robots and turns one frame's :class:`Detections` into
:class:`Measurement` records: the image of the marker centre (the diagonal intersection) and
the image heading of the marker's up axis, which is the robot's forward axis. Detections are
rejected, and counted, when

* the id belongs to no robot (``unknown_id``; ids listed in ``ignore_ids``, e.g. stabilisation
  landmarks, are dropped without counting),
* a corner lies within ``border_margin_px`` of the image edge (``border``): a marker cut by the
  border has displaced corners,
* an observer's prediction for the robot is given and the detection is farther than the gate radius
  from it (``gated``),
* more than one detection remains for a robot (``duplicate``, e.g. a printed copy of its marker or
  a false identity): with a prediction the one nearest to it (the one consistent with the track) is
  kept and the others are counted and reported in ``TrackUpdate.duplicates``; without one there is
  no basis to choose, so all of them are dropped, counted and reported (a wrong identity is worse
  than a missing frame, which the observer bridges).

Markers the detector dropped because their id is not in its ``allowed_ids`` are counted as
``not_allowed`` (from ``Detections.not_allowed``).

**The marker's height above the floor.** The tracked point is the image of the marker centre, a
point on the plane ``z = marker_height`` parallel to the floor, directly above the axle centre. A
unicycle on the floor is the same unicycle, with the same ``(x, y, heading)``, on that raised plane,
so the image-space controller is exact when it uses the *marker plane's* homography
(``plane_to_image`` of the camera at ``z = marker_height``), not the floor's. Calibrating from
motion (docs/math.md §7) fits the map of the points actually tracked, so it estimates exactly the marker
plane's limited parameters with no extra step. A calibration from floor points (marker corners taped
to the floor, a DLT on ground correspondences) gives the floor homography instead; lifting it to the
marker plane needs the camera itself (intrinsics and pose, i.e. the full 3x4 projection), because a
homography alone does not determine how the image of a plane changes with its height. Neglecting the
lift is an error of about ``marker_height / camera_height`` in scale (2 % for 5 cm under a 2.5 m
camera) plus a shift away from the principal point on tilted cameras.

When the camera moves, pass ``frame_to_reference`` (from
:class:`~pixelpath.vision.stabilize.Stabilizer`) and positions and headings are mapped into the
reference image; the border test stays in the frame, gating happens in the reference image, where
the observer's predictions live.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError
from pixelpath.geometry.homography import apply_homography
from pixelpath.records import Measurement, RobotId
from pixelpath.vision.detect import Detections
from pixelpath.vision.markers import (
    marker_center_and_heading,
    pushforward_heading_rad,
    touches_border,
)

__all__ = ["MarkerTracker", "Measurement", "RejectionCounts", "TrackUpdate"]


@dataclass(frozen=True, slots=True)
class RejectionCounts:
    """How many detections were dropped, and why (see the module docstring)."""

    unknown_id: int = 0
    border: int = 0
    gated: int = 0
    duplicate: int = 0
    not_allowed: int = 0

    def __add__(self, other: RejectionCounts) -> RejectionCounts:
        return RejectionCounts(
            self.unknown_id + other.unknown_id,
            self.border + other.border,
            self.gated + other.gated,
            self.duplicate + other.duplicate,
            self.not_allowed + other.not_allowed,
        )

    @property
    def total(self) -> int:
        return self.unknown_id + self.border + self.gated + self.duplicate + self.not_allowed


@dataclass(frozen=True, slots=True)
class TrackUpdate:
    """The result of one frame.

    Attributes
    ----------
    measurements : tuple of Measurement
        At most one per robot, in the order robots first appear in ``id_to_robot``.
    rejected : RejectionCounts
        Detections dropped in this frame.
    missing : tuple
        Robots with no measurement in this frame.
    duplicates : tuple of Measurement
        The detections rejected as ``duplicate`` (a second marker with a robot's id), as they would
        have been measured, so that a caller can report where they were.
    """

    measurements: tuple[Measurement, ...]
    rejected: RejectionCounts
    missing: tuple[RobotId, ...] = field(default=())
    duplicates: tuple[Measurement, ...] = field(default=())

    def by_robot(self) -> dict[RobotId, Measurement]:
        """The measurements keyed by robot."""
        return {m.robot: m for m in self.measurements}


class _Default:
    pass


_DEFAULT = _Default()


class MarkerTracker:
    """Turns marker detections into per-robot measurements, rejecting doubtful ones.

    Parameters
    ----------
    id_to_robot : mapping of int to int or str
        Which robot carries each marker id (several ids may belong to one robot).
    image_size_px : (int, int)
        ``(width, height)`` of the frames [px], for the border test.
    border_margin_px : float
        Corners closer than this to the image edge reject the detection [px].
    gate_px : float or None
        Default gate radius around a predicted position [px]; None disables gating. 50 px is several
        frames of motion at typical speeds and far below the spacing of robots.
    ignore_ids : collection of int
        Ids to drop silently (landmarks used for stabilisation, say).
    """

    def __init__(
        self,
        id_to_robot: Mapping[int, RobotId],
        *,
        image_size_px: tuple[int, int],
        border_margin_px: float = 2.0,
        gate_px: float | None = 50.0,
        ignore_ids: Collection[int] = (),
    ) -> None:
        mapping: dict[int, RobotId] = {}
        for marker_id, robot in id_to_robot.items():
            if isinstance(marker_id, bool) or int(marker_id) != marker_id or marker_id < 0:
                raise ConfigError(
                    f"id_to_robot: marker ids must be integers >= 0, got {marker_id!r}"
                )
            if not isinstance(robot, int | str):
                raise ConfigError(
                    f"id_to_robot[{marker_id}]: robot must be an int or str, got {robot!r}"
                )
            mapping[int(marker_id)] = robot
        if not mapping:
            raise ConfigError("id_to_robot: must map at least one marker id to a robot")
        width, height = (int(v) for v in image_size_px)
        if width <= 0 or height <= 0:
            raise ConfigError(f"image_size_px must be positive, got {image_size_px}")
        if not border_margin_px >= 0:
            raise ConfigError(f"border_margin_px must be >= 0, got {border_margin_px}")
        _check_gate(gate_px)
        overlap = set(mapping) & {int(i) for i in ignore_ids}
        if overlap:
            raise ConfigError(f"ignore_ids: ids {sorted(overlap)} also belong to robots")
        self._id_to_robot = mapping
        self._robots: tuple[RobotId, ...] = tuple(dict.fromkeys(mapping.values()))
        self._ignore = frozenset(int(i) for i in ignore_ids)
        self._size = (width, height)
        self._margin = float(border_margin_px)
        self._gate = gate_px
        self._totals = RejectionCounts()
        self._last_seen: dict[RobotId, float] = {}
        self._frames_since: dict[RobotId, int] = {}

    @property
    def robots(self) -> tuple[RobotId, ...]:
        """The robots, in the order they first appear in ``id_to_robot``."""
        return self._robots

    @property
    def totals(self) -> RejectionCounts:
        """Rejections summed over all frames so far."""
        return self._totals

    def last_seen_t_s(self, robot: RobotId) -> float | None:
        """Time of the robot's latest measurement [s], or None if it was never seen."""
        return self._last_seen.get(robot)

    def frames_since_seen(self, robot: RobotId) -> int | None:
        """Frames since the robot's latest measurement (0: this frame), None if never seen."""
        return self._frames_since.get(robot)

    def update(
        self,
        detections: Detections,
        t_s: float,
        *,
        predicted_px: Mapping[RobotId, ArrayLike] | None = None,
        gate_px: float | _Default | None = _DEFAULT,
        frame_to_reference: ArrayLike | None = None,
    ) -> TrackUpdate:
        """Measurements for one frame.

        Parameters
        ----------
        detections : Detections
            The frame's markers.
        t_s : float
            Time of the frame [s].
        predicted_px : mapping of robot to array_like (2,), optional
            Predicted position of each robot [px] (in the reference image when
            ``frame_to_reference`` is given); robots without a prediction are not gated.
        gate_px : float or None, optional
            Gate radius for this frame [px]; defaults to the tracker's ``gate_px``.
        frame_to_reference : array_like, shape (3, 3), optional
            Homography from this frame to the reference image (a moving camera).

        Returns
        -------
        TrackUpdate
        """
        if not np.isfinite(t_s):
            raise ConfigError(f"t_s must be finite, got {t_s}")
        gate = self._gate if isinstance(gate_px, _Default) else gate_px
        _check_gate(gate)
        predictions = _predictions(predicted_px, self._robots)

        # few markers per frame: plain Python over ids, numpy only for the batched geometry
        gated = duplicate = 0
        ids = detections.ids.tolist()
        owners = [self._id_to_robot.get(i) for i in ids]
        unknown = sum(
            1 for i, r in zip(ids, owners, strict=True) if r is None and i not in self._ignore
        )
        known = [k for k, r in enumerate(owners) if r is not None]
        keep: list[int] = []
        centers: list[list[float]] = []
        headings: list[float] = []
        if known:
            corners = detections.corners_px[known]
            cut = touches_border(corners, *self._size, self._margin).tolist()
            keep = [k for k, c in zip(known, cut, strict=True) if not c]
            inside = [j for j, c in enumerate(cut) if not c]
            if keep:
                c_arr, h_arr = marker_center_and_heading(corners[inside])
                if frame_to_reference is not None:
                    s = _homography(frame_to_reference)
                    directions = np.stack([np.cos(h_arr), np.sin(h_arr)], axis=-1)
                    h_arr = pushforward_heading_rad(s, c_arr, directions)
                    c_arr = apply_homography(s, c_arr)
                centers = c_arr.tolist()
                headings = h_arr.tolist()
        border = len(known) - len(keep)

        candidates: dict[RobotId, list[int]] = {}
        for j, k in enumerate(keep):
            candidates.setdefault(owners[k], []).append(j)  # type: ignore[arg-type]

        measurements: list[Measurement] = []
        missing: list[RobotId] = []
        dups: list[Measurement] = []

        def measured(j: int, robot: RobotId) -> Measurement:
            return Measurement(float(t_s), robot, np.array(centers[j]), headings[j])

        for robot in self._robots:
            js = candidates.get(robot, [])
            pred = predictions.get(robot)
            if pred is not None and js:
                px, py = float(pred[0]), float(pred[1])
                dist = [math.hypot(centers[j][0] - px, centers[j][1] - py) for j in js]
                if gate is not None:
                    ok = [d <= gate for d in dist]
                    gated += ok.count(False)
                    js = [j for j, o in zip(js, ok, strict=True) if o]
                    dist = [d for d, o in zip(dist, ok, strict=True) if o]
                if len(js) > 1:
                    duplicate += len(js) - 1
                    best = js[dist.index(min(dist))]
                    dups.extend(measured(j, robot) for j in js if j != best)
                    js = [best]
            elif len(js) > 1:
                duplicate += len(js)
                dups.extend(measured(j, robot) for j in js)
                js = []
            if js:
                measurements.append(measured(js[0], robot))
                self._last_seen[robot] = float(t_s)
                self._frames_since[robot] = 0
            else:
                missing.append(robot)
                if robot in self._frames_since:
                    self._frames_since[robot] += 1
        rejected = RejectionCounts(unknown, border, gated, duplicate, int(detections.not_allowed))
        self._totals = self._totals + rejected
        return TrackUpdate(tuple(measurements), rejected, tuple(missing), tuple(dups))


def _check_gate(gate_px: float | None) -> None:
    if gate_px is not None and not (np.isfinite(gate_px) and gate_px > 0):
        raise ConfigError(f"gate_px must be > 0 or None, got {gate_px}")


def _homography(m: ArrayLike) -> FloatArray:
    a = np.asarray(m, dtype=np.float64)
    if a.shape != (3, 3) or not np.all(np.isfinite(a)):
        raise ConfigError(f"frame_to_reference must be a finite 3x3 matrix, got shape {a.shape}")
    return a


def _predictions(
    predicted_px: Mapping[RobotId, ArrayLike] | None, robots: tuple[RobotId, ...]
) -> dict[RobotId, FloatArray]:
    if predicted_px is None:
        return {}
    out: dict[RobotId, FloatArray] = {}
    for robot, p in predicted_px.items():
        if robot not in robots:
            raise ConfigError(f"predicted_px: unknown robot {robot!r}; robots are {list(robots)}")
        a = np.asarray(p, dtype=np.float64)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise ConfigError(f"predicted_px[{robot!r}] must be 2 finite numbers, got {p!r}")
        out[robot] = a
    return out
