"""The loop across several overhead cameras: which image controls each robot, and the exact hand-off.

A :class:`~pixelpath.runtime.loop.Loop` given ``views=`` (a :class:`ViewsSpec`: a
:class:`~pixelpath.geometry.network.CameraNetwork`, a
:class:`~pixelpath.geometry.network.HandoffRule` and each robot's *home* camera) runs every robot in
one camera's image at a time. This module holds that state and the transfers; the loop calls it from
a few marked hooks and is otherwise unchanged (``docs/math.md`` §9, ``docs/runtime.md``):

* **measurements** carry the camera they came from (``Measurement.camera``; None: the robot's
  current camera). Each robot's measurement of the frame is its current camera's if that camera saw
  it, otherwise the one deepest inside its own image, transferred point-wise into the current image;
* **paths and curves live in the home image** (where their waypoints were given): the closest-point
  search and the progress run there on the estimate transferred into it, and the reference
  (position, velocity, acceleration) is transferred, exactly, into the current image;
* **hand-off**: per step :meth:`CameraNetwork.choose_view` decides, on the estimate and the last
  tracking error; the observer's state (its delayed position and velocity, and the flat inputs it
  replays over the latency) moves exactly into the new image, the controller's speed state (the
  integrator ``nu``) and probe carry over unchanged, the path progress is kept (it never left the
  home image), and the robot joins the controller group of the new camera's image model.

Pure array arithmetic over the robots; no clock, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError
from pixelpath.estimation.observer import ImageObserver
from pixelpath.flatness.maps import controls_to_flat_input
from pixelpath.geometry.image_model import ImageModel
from pixelpath.geometry.network import CameraNetwork, HandoffRule
from pixelpath.geometry.transfer import ImageTransfer
from pixelpath.records import FlatState, LoopOutput, Measurement, MeasurementBatch, RobotId

if TYPE_CHECKING:
    from pixelpath.runtime.loop import Loop, _References

__all__ = ["Handoff", "LoopViews", "ViewsSpec"]


@dataclass(frozen=True, slots=True)
class ViewsSpec:
    """A loop's camera network (``Loop(..., views=ViewsSpec(...))``).

    Attributes
    ----------
    network : CameraNetwork
        The cameras (names, sizes, image models) and the floor homographies between them.
    rule : HandoffRule
        When a robot moves to another camera's image.
    home : mapping of robot to camera name
        Each robot's home camera: its task's paths and curves are in that image, and it starts
        there. Robots not named start in the network's first camera.

    Examples
    --------
    >>> import numpy as np
    >>> from pixelpath.geometry import ImageModel, PinholeCamera
    >>> from pixelpath.geometry.network import CameraNetwork, CameraView
    >>> from pixelpath.geometry.transfer import ImageTransfer
    >>> from pixelpath.geometry.homography import Homography
    >>> from pixelpath.records import Measurement
    >>> from pixelpath.runtime import Loop, RobotSpec
    >>> cams = [PinholeCamera(1280, 720, 900, 3.0, origin_m=(x, 0.0)) for x in (0.0, 3.4)]
    >>> views = tuple(
    ...     CameraView(n, 1280, 720, ImageModel.from_ground_to_image(c.ground_to_image, c.principal))
    ...     for n, c in zip("ab", cams)
    ... )
    >>> m = cams[1].ground_to_image.matrix @ cams[0].ground_to_image.inverse.matrix
    >>> net = CameraNetwork(views, {("a", "b"): ImageTransfer(Homography(m))})
    >>> loop = Loop([RobotSpec("ada")], views[0].model, dt_s=1 / 30, views=ViewsSpec(net))
    >>> out = loop.step(0.0, [Measurement(0.0, "ada", [69.5, 360.0], camera="b")])
    >>> out.cameras, out.measured_px.round(1).tolist()  # b's detection, in a's image
    (('a',), [[1089.5, 360.0]])
    """

    network: CameraNetwork
    rule: HandoffRule = field(default_factory=HandoffRule)
    home: Mapping[RobotId, str] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class Handoff:
    """One hand-off: at ``t_s`` robot ``robot`` moved from camera ``source`` to ``target``."""

    t_s: float
    robot: RobotId
    source: str
    target: str
    position_px: tuple[float, float]  # in the source image, at the hand-off
    error_px: float  # the tracking error the rule saw


class LoopViews:
    """Each robot's current and home camera, and the transfers between their images.

    Made by the loop from a :class:`ViewsSpec`; the loop's hooks call it. ``current[i]`` and
    ``home[i]`` are indices into ``network.views``.
    """

    def __init__(self, spec: ViewsSpec, robots: Sequence[RobotId]) -> None:
        net = spec.network
        self.network = net
        self.rule = spec.rule
        self.names: tuple[str, ...] = net.names
        index = {n: k for k, n in enumerate(self.names)}
        self._camera_index = index
        for robot, cam in spec.home.items():
            if robot not in robots:
                raise ConfigError(f"views.home: unknown robot {robot!r:.60}")
            if cam not in index:
                raise ConfigError(
                    f"views.home: robot {robot!r:.60} names camera {cam!r:.60}; the network has "
                    f"{list(self.names)}"
                )
        self.robots = tuple(robots)
        n = len(robots)
        self.home = np.array([index[spec.home.get(r, self.names[0])] for r in robots], np.intp)
        self.current = self.home.copy()
        self.models: tuple[ImageModel, ...] = tuple(v.model for v in net.views)
        k = len(self.names)
        self._transfer = [
            [net.transfer(self.names[a], self.names[b]) for b in range(k)] for a in range(k)
        ]
        self.error_px: FloatArray = np.full(n, math.nan)
        self.handoffs: list[Handoff] = []
        self.changed = False  # a hand-off happened: the loop regroups its controllers

    # ------------------------------------------------------------------ lookups
    def transfer(self, a: int, b: int) -> ImageTransfer:
        """Image of camera ``a`` -> image of camera ``b`` (indices)."""
        return self._transfer[a][b]

    def camera_names(self) -> tuple[str, ...]:
        """The camera controlling each robot now."""
        return tuple(self.names[k] for k in self.current.tolist())

    def home_model(self, i: int) -> ImageModel:
        return self.models[int(self.home[i])]

    def _pairs(self, src: np.ndarray, dst: np.ndarray) -> Iterable[tuple[int, int, np.ndarray]]:
        """The (source, target, rows) of the robots whose two cameras differ."""
        differ = src != dst
        if not differ.any():
            return
        keys = src * len(self.names) + dst
        for key in np.unique(keys[differ]).tolist():
            a, b = divmod(int(key), len(self.names))
            yield a, b, np.flatnonzero(keys == key)

    # ------------------------------------------------------------------ hooks
    def ingest(
        self, loop: Loop, t: float, measurements: Iterable[Measurement] | MeasurementBatch
    ) -> FloatArray:
        """This frame's measurement of each robot in its current image, ``(R, 2)`` (NaN: none).

        The current camera's own measurement is preferred; otherwise the one deepest inside its
        own camera's image, transferred point-wise. A measurement from an unknown camera is
        ignored, like one of an unknown robot; a non-finite one faults the robot (as ever); one
        that lands behind the current camera's horizon is dropped.
        """
        n = len(self.robots)
        y = np.full((n, 2), np.nan)
        if isinstance(measurements, MeasurementBatch):  # no camera: the current ones
            for k, robot in enumerate(measurements.robots):
                i = loop._index.get(robot)
                if i is not None:
                    p = measurements.position_px[k]
                    if np.isfinite(p).all():
                        y[i] = p
                    else:
                        loop._bad_measurement(t, i, p)
            return y
        best: dict[int, tuple[int, float, FloatArray]] = {}  # robot -> (camera, depth, px)
        for m in measurements:
            i = loop._index.get(m.robot)
            if i is None:
                continue
            cur = int(self.current[i])
            cam = cur if m.camera is None else self._camera_index.get(m.camera, -1)
            if cam < 0:
                continue
            p = m.position_px
            if not (math.isfinite(p[0]) and math.isfinite(p[1])):
                loop._bad_measurement(t, i, p)
                continue
            depth = math.inf if cam == cur else float(self.network.views[cam].margin_px(p))
            if i not in best or depth > best[i][1]:
                best[i] = (cam, depth, p)
        for i, (cam, _, p) in best.items():
            cur = int(self.current[i])
            q = p if cam == cur else self._transfer[cam][cur].position(p)
            if cam != cur and not bool(self.models[cur].sees_ground(q)):
                continue
            y[i] = q
        return y

    def handoff(self, loop: Loop, t: float, est: FlatState, y: FloatArray) -> FlatState:
        """Move every robot the rule says to another camera's image; returns the moved estimate.

        Only tracked robots move. The observer's state moves exactly (:meth:`move_observer`);
        the controllers' speed and probe states carry over when the loop regroups. This frame's
        measurements ``y`` (R, 2) are moved too, in place.
        """
        tracked = loop.observer.tracked
        pos, vel = est.position_px.copy(), est.velocity_px_s.copy()
        moved = False
        for i in np.flatnonzero(tracked).tolist():
            cur = int(self.current[i])
            here = self.names[cur]
            err = float(self.error_px[i])
            err = 0.0 if math.isnan(err) else err  # no reference yet: nothing to disagree on
            to = self.network.choose_view(here, pos[i], err, self.rule)
            if to == here:
                continue
            b = self._camera_index[to]
            tr = self._transfer[cur][b]
            self.move_observer(loop, i, tr)
            at = (float(pos[i, 0]), float(pos[i, 1]))
            p_b, v_b, _ = tr.flat_state(pos[i], vel[i])
            pos[i], vel[i] = p_b, v_b
            if np.isfinite(y[i]).all():
                y[i] = tr.position(y[i])
            self.current[i] = b
            self.handoffs.append(Handoff(t, self.robots[i], here, to, at, err))
            loop.supervisor.record(
                t, self.robots[i], "handoff", f"{here} -> {to} (tracking error {err:.2f} px)"
            )
            moved = True
        if not moved:
            return est
        self.changed = True
        return FlatState(pos, vel)

    @staticmethod
    def move_observer(loop: Loop, i: int, tr: ImageTransfer) -> None:
        """Carry robot ``i``'s observer state into another image through ``tr`` (exact, §9)."""
        observer = loop.observer
        if not isinstance(observer, ImageObserver):  # the Loop refuses a network with the EKF
            raise ConfigError('observer.kind: a camera network needs kind = "kalman" for now')
        observer.transfer_robot(i, tr.flat_state)

    def references(self, loop: Loop, t: float, est: FlatState) -> _References:
        """The loop's references computed in each robot's home image, moved into its current one.

        Also records each robot's tracking error (estimate to reference, current image) for the
        next hand-off decision.
        """
        cur, home = self.current, self.home
        pos_h, vel_h = est.position_px.copy(), est.velocity_px_s.copy()
        for a, b, rows in self._pairs(cur, home):
            p_h, v_h, _ = self._transfer[a][b].flat_state(
                est.position_px[rows], est.velocity_px_s[rows]
            )
            pos_h[rows], vel_h[rows] = p_h, v_h
        refs = loop._references(t, FlatState(pos_h, vel_h))
        moved = list(self._pairs(home, cur))
        if moved:  # never write into arrays the references may share (e.g. a curve set's)
            refs.position_px = refs.position_px.copy()
            refs.velocity_px_s = refs.velocity_px_s.copy()
            refs.accel_px_s2 = refs.accel_px_s2.copy()
            if refs.path is not None:
                s_, arc, rem, tan, done = refs.path
                refs.path = (s_, arc, rem, tan.copy(), done)
        for a, b, rows in moved:
            tr = self._transfer[a][b]
            p_h = refs.position_px[rows]
            p, v, acc = tr.flat_state(p_h, refs.velocity_px_s[rows], refs.accel_px_s2[rows])
            assert acc is not None
            if refs.path is not None:  # the path's unit tangent, as a direction in the new image
                tan = refs.path[3]
                d = tr.velocity(p_h, tan[rows])
                tan[rows] = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-300)
            refs.position_px[rows], refs.velocity_px_s[rows], refs.accel_px_s2[rows] = p, v, acc
        # a robot without a reference holds its estimate: its error is 0 (to round-off)
        self.error_px = np.linalg.norm(refs.position_px - est.position_px, axis=-1)
        return refs

    def flat_input(
        self,
        position_px: FloatArray,
        velocity_px_s: FloatArray,
        speed_mps: FloatArray,
        accel_mps2: FloatArray,
        turn_radps: FloatArray,
    ) -> FloatArray:
        """``controls_to_flat_input`` with each robot's current camera model, ``(R, 2)``."""
        out = np.zeros_like(position_px)
        for k in np.unique(self.current).tolist():
            rows = np.flatnonzero(self.current == k)
            out[rows] = controls_to_flat_input(
                self.models[k],
                position_px[rows],
                velocity_px_s[rows],
                speed_mps[rows],
                accel_mps2[rows],
                turn_radps[rows],
            )
        return out

    def tag(self, out: LoopOutput) -> LoopOutput:
        """The step's output with the controlling camera of every robot."""
        return replace(out, cameras=self.camera_names())

    def predictions_in(self, camera: str, predicted_px: FloatArray) -> FloatArray:
        """The loop's predictions (each in its robot's current image) in ``camera``'s image."""
        k = self._camera_index[camera]
        out = np.array(predicted_px, dtype=np.float64, copy=True)
        for a, b, rows in self._pairs(self.current, np.full_like(self.current, k)):
            with np.errstate(all="ignore"):
                out[rows] = self._transfer[a][b].position(out[rows])
        return out
