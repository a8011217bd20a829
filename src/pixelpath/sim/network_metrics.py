"""Judging a run across a camera network (``docs/math.md`` §9): floor cross-track, command jumps at
the hand-offs, and the one-camera run it is compared with.

* :func:`floor_cross_track_m` -- each frame's distance on the floor [m] from the robot's true
  position to its path (the path as the floor curve its home image describes). This is the
  measure that means the same in any camera: pixels of two cameras are not the same length.
* :func:`handoff_jumps` -- at each hand-off, the change of the commanded speed and turn rate from
  the frame before to the frame after, beside the frame-to-frame changes away from hand-offs.
* :func:`single_view_equivalent` -- the same task seen by one hypothetical camera wide enough to see
  the whole network's floor: straight down from the same height with the same focal length (so the
  same floor distance per pixel as the network's cameras, to within their small tilts), the same
  pixel noise (hence the same noise on the floor), rate, latency, robot, gains and floor waypoints,
  the same mean floor speed along the path, and (rendered) the same smallest marker the detector
  accepts, in pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError
from pixelpath.scenario import Scenario, parse_scenario
from pixelpath.sim.result import RunResult

__all__ = ["HandoffJumps", "floor_cross_track_m", "handoff_jumps", "single_view_equivalent"]


def _home_g(result: RunResult, robot: int = 0) -> Any:
    s = result.scenario
    setup = s.robots[robot]
    if s.network is not None and setup.camera is not None:
        return s.network.camera(setup.camera).ground_to_image
    return s.tracked_to_image


def floor_cross_track_m(
    result: RunResult, robot: int = 0, *, window_px: float = 20.0, samples: int = 81
) -> FloatArray:
    """Per frame of robot ``robot``: its true floor distance to its path [m], ``(K,)``.

    The floor's closest point lies near the image's (the home image's map to the floor is smooth):
    the path is sampled ``samples`` times over ``window_px`` either side of the image's closest
    point, mapped to the floor, and the distance to that polyline taken (exact to the sampling's
    sagitta, far below a micrometre here).
    """
    s = result.scenario
    setup = s.robots[robot]
    if setup.path is None:
        raise ConfigError("floor_cross_track_m: the robot has no path")
    g = _home_g(result, robot)
    tr = result.trace.for_robot(str(setup.name)) if len(s.robots) > 1 else result.trace
    xy = np.stack([tr["x_m"], tr["y_m"]], axis=-1)
    path = setup.path
    s0 = np.asarray(path.closest(g.apply(xy)).s, dtype=np.float64)
    grid = np.clip(s0[:, None] + np.linspace(-window_px, window_px, samples), 0.0, path.s_max)
    curve = g.inverse.apply(path.point(grid))  # (K, samples, 2)
    a, ab = curve[:, :-1], curve[:, 1:] - curve[:, :-1]
    p = xy[:, None, :]
    t = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-300), 0.0, 1.0)
    d = np.linalg.norm(a + t[..., None] * ab - p, axis=-1)
    return np.asarray(d.min(axis=1), dtype=np.float64)


@dataclass(frozen=True, slots=True)
class HandoffJumps:
    """Command changes at the hand-offs and away from them (one robot).

    Attributes
    ----------
    frames : ndarray of int
        Trace row of each hand-off (the first row controlled by the new camera).
    pairs : list of (str, str)
        From which camera to which, per hand-off.
    speed_jump_mps, turn_jump_radps : ndarray
        ``|command[k] - command[k-1]|`` at each hand-off row.
    speed_steps_mps, turn_steps_radps : ndarray
        The same frame-to-frame changes at every other row of steady driving (after the start-up,
        before the braking, and at least ``guard_s`` from any hand-off).
    """

    frames: np.ndarray
    pairs: list[tuple[str, str]]
    speed_jump_mps: FloatArray
    turn_jump_radps: FloatArray
    speed_steps_mps: FloatArray
    turn_steps_radps: FloatArray


def handoff_jumps(
    result: RunResult, robot: int = 0, *, guard_s: float = 1.0, settle_s: float = 5.0
) -> HandoffJumps:
    """The command's change at each hand-off of robot ``robot`` beside its normal variation."""
    s = result.scenario
    name = str(s.robots[robot].name)
    tr = result.trace.for_robot(name) if len(s.robots) > 1 else result.trace
    cams = tr.camera
    if len(cams) != len(tr):
        raise ConfigError("handoff_jumps: the run has no camera network")
    t = tr["t_s"]
    speed, turn = tr["speed_mps"], tr["turn_radps"]
    ds, dw = np.abs(np.diff(speed)), np.abs(np.diff(turn))
    at = np.flatnonzero(cams[1:] != cams[:-1]) + 1
    pairs = [(str(cams[k - 1]), str(cams[k])) for k in at]
    steady = np.ones(len(ds), dtype=bool)
    steady &= t[1:] >= t[0] + settle_s
    # before the braking: the speed stays above 90 % of its median while driving
    cruise = float(np.median(speed[speed > 0])) if np.any(speed > 0) else 0.0
    steady &= speed[1:] > 0.9 * cruise
    for k in at:
        steady &= np.abs(t[1:] - t[k]) > guard_s
    return HandoffJumps(at, pairs, ds[at - 1], dw[at - 1], ds[steady], dw[steady])


def single_view_equivalent(scenario: Scenario) -> Scenario:
    """The first robot's task under one camera that sees the whole network (see module docs).

    Raises
    ------
    ConfigError
        The scenario has no camera network or no path, or its cameras are not pinhole cameras.
    """
    net = scenario.network
    setup = scenario.robots[0]
    if net is None or setup.path is None or setup.camera is None:
        raise ConfigError("single_view_equivalent: needs a camera network and a path")
    cams = [c.camera for c in net.cameras]
    if any(c is None for c in cams):
        raise ConfigError("single_view_equivalent: needs pinhole cameras (not ground_to_image)")
    first = cams[0]
    assert first is not None
    # the floor the network sees, and a straight-down camera over its middle that sees all of it
    corners = []
    for c in net.cameras:
        w, h = c.width_px - 0.5, c.height_px - 0.5
        px = np.array([[-0.5, -0.5], [w, -0.5], [w, h], [-0.5, h]])
        corners.append(c.ground_to_image.inverse.apply(px))
    floor = np.concatenate(corners)
    lo, hi = floor.min(axis=0), floor.max(axis=0)
    mid = 0.5 * (lo + hi)
    f, z = first.focal_px, first.height_m
    width = math.ceil((hi[0] - lo[0]) * f / z) + 2
    height = math.ceil((hi[1] - lo[1]) * f / z) + 2
    home = net.camera(setup.camera).ground_to_image
    wp_floor = home.inverse.apply(setup.path.waypoints_px)
    cfg = scenario.config
    rob = setup.config
    doc: dict[str, Any] = cfg.model_dump(
        exclude_none=True, exclude={"cameras", "handoff", "robots"}
    )
    doc.pop("reference", None)
    doc["camera"] = {"width_px": width, "height_px": height, "focal_px": f, "height_m": z}
    doc["camera"]["tilt_deg"] = 0.0
    # the wide camera's own ground frame has its origin under it: shift the world by -mid
    from pixelpath.geometry import PinholeCamera

    wide = PinholeCamera(width, height, f, z, 0.0)
    wp = wide.plane_to_image(scenario.tracked_height_m).apply(wp_floor - mid)
    task = setup.task.model_dump(exclude_none=True)
    task.pop("camera", None)
    task["waypoints_px"] = [[float(a), float(b)] for a, b in wp]
    # the same mean floor speed along the path
    grid = np.linspace(0.0, setup.path.s_max, 2001)
    m_home = net.camera(setup.camera).model.speed_scale(setup.path.point(grid))
    task["speed_px_s"] = float(task["speed_px_s"] * np.mean(m_home) * f / z)
    doc["reference"] = task
    # the detector's perimeter bounds are fractions of the image's larger side: keep them the same
    # in pixels (the same markers, the same pixels per metre, a larger image)
    det = doc.get("detector")
    if det is not None:
        scale = max(first.width_px, first.height_px) / max(width, height)
        det["min_marker_perimeter_rate"] = det["min_marker_perimeter_rate"] * scale
    robot = rob.model_dump(exclude_none=True)
    robot.pop("camera", None)
    robot.pop("start_px", None)
    robot["start_m"] = [setup.start_pose[0] - mid[0], setup.start_pose[1] - mid[1]]
    doc["robot"] = robot
    return parse_scenario(_tomlable(doc), f"{scenario.source} (one wide camera)")


def _tomlable(doc: Any) -> Any:
    """Tuples to lists (the schema's TOML arrays)."""
    if isinstance(doc, dict):
        return {k: _tomlable(v) for k, v in doc.items()}
    if isinstance(doc, list | tuple):
        return [_tomlable(v) for v in doc]
    return doc
