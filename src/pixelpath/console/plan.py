"""Paths from clicked waypoints, checked with the scenario's own feasibility checks.

The console never judges a path with checks of its own: :class:`ScenarioPlanner` re-runs, for the
robot and the waypoints the operator clicked (after the robot's current position), exactly the
checks a scenario file's waypoints get in :mod:`pixelpath.scenario.resolve` — the waypoints and the
curve inside the image, no cusp, clear of every obstacle, and the reference's ground speed within
the robot's speed range — and builds the same :class:`~pixelpath.path.quadratic.QuadraticPath` the
controller then follows.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from pydantic import ValidationError

from pixelpath._types import FloatArray
from pixelpath.errors import ConfigError
from pixelpath.geometry.homography import Homography
from pixelpath.geometry.image_model import ImageModel
from pixelpath.records import RobotId
from pixelpath.runtime.tasks import PathTask
from pixelpath.scenario import Scenario, WaypointsConfig
from pixelpath.scenario.messages import config_error
from pixelpath.scenario.resolve import resolve_robot
from pixelpath.scenario.schema import RobotConfig, ScenarioConfig

if TYPE_CHECKING:
    from pixelpath.live.config import LiveConfig

__all__ = ["LivePlanner", "Planner", "ScenarioPlanner"]


class Planner(Protocol):
    """What the console needs to turn clicks into a task (the simulator's or the live config's)."""

    def plan(
        self, robot: RobotId, start_px: Sequence[float], waypoints_px: Sequence[Sequence[float]]
    ) -> PathTask:
        """The task through ``start_px`` and ``waypoints_px`` [px]; ConfigError (one line, the
        reason) when it is infeasible."""
        ...


class ScenarioPlanner:
    """Plans with a scenario's camera, obstacles, robots' limits and reference settings.

    The reference settings (speed, end condition, timing, deceleration) are the robot's own
    ``reference`` table when it has waypoints, the defaults of ``kind = "waypoints"`` otherwise.

    Examples
    --------
    >>> from pixelpath.scenario import load_example
    >>> planner = ScenarioPlanner(load_example("demo"))
    >>> task = planner.plan("robot", [110, 640], [[300, 640], [500, 600]])
    >>> task.path.waypoints_px.shape, task.speed_px_s
    ((3, 2), 30.0)
    >>> try:
    ...     planner.plan("robot", [110, 640], [[400, 300]])
    ... except ConfigError as e:
    ...     print(e)
    the path passes through obstacle "crate" (at [320, 394] px); move the waypoints around it
    """

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self._g = scenario.tracked_to_image
        self._model = ImageModel.from_ground_to_image(self._g, scenario.image_center_px)
        self._index = {r.name: i for i, r in enumerate(scenario.robots)}
        self._names = [o.name for o in scenario.config.obstacles]

    def plan(
        self, robot: RobotId, start_px: Sequence[float], waypoints_px: Sequence[Sequence[float]]
    ) -> PathTask:
        i = self._index.get(str(robot))
        if i is None:
            raise ConfigError(f"robot: unknown robot {robot!r:.60}")
        setup = self.scenario.robots[i]
        base = setup.task.model_dump() if isinstance(setup.task, WaypointsConfig) else {}
        try:
            return _plan(
                self.scenario.config,
                i,
                setup.config,
                base,
                setup.name,
                setup.marker_id,
                self._g,
                self._model,
                self.scenario.obstacles,
                start_px,
                waypoints_px,
            )
        except ConfigError as exc:
            raise ConfigError(self._reason(str(exc))) from None

    def _reason(self, text: str) -> str:
        """The scenario's message, for the operator: no file name, obstacles by their names."""
        text = re.sub(r"^console: ", "", text)

        def name(m: re.Match[str]) -> str:
            k = int(m.group(1))
            label = self._names[k] if k < len(self._names) and self._names[k] else f"#{k + 1}"
            return f'obstacle "{label}"'

        m = re.match(r"obstacles\[(\d+)\]: the path passes through it (.*)$", text)
        if m:
            return f"the path passes through {name(m)} {m.group(2)}"
        # waypoint 0 is the robot's position: path.waypoints_px[k] is the operator's k-th click
        text = re.sub(r"^path\.waypoints_px\[(\d+)\]: ", r"waypoint \1: ", text)
        text = re.sub(r"^path\.waypoints_px: ", "", text)
        text = re.sub(r"^path\.speed_px_s: ", "", text)
        return re.sub(r"obstacles\[(\d+)\]", name, text)


def _plan(
    config: ScenarioConfig,
    index: int,
    robot: RobotConfig,
    base: dict[str, Any],
    name: str,
    marker_id: int,
    g: Homography,
    model: ImageModel,
    obstacles: tuple[FloatArray, ...],
    start_px: Sequence[float],
    waypoints_px: Sequence[Sequence[float]],
) -> PathTask:
    """The scenario's checks (:func:`~pixelpath.scenario.resolve.resolve_robot`) on the path through
    ``start_px`` and ``waypoints_px``, with the reference settings of ``base``."""
    points = [[float(start_px[0]), float(start_px[1])]]
    points += [[float(p[0]), float(p[1])] for p in waypoints_px]
    if not np.all(np.isfinite(points)):
        raise ConfigError("waypoints: must be finite numbers")
    data: dict[str, Any] = {
        "kind": "waypoints",
        "waypoints_px": points,
        **{k: base[k] for k in ("speed_px_s", "timing", "arrive_px", "decel_px_s2") if k in base},
        "end": "midpoint",  # local slopes: a click moves only the path near it
    }
    try:
        ref = WaypointsConfig.model_validate(data)
    except ValidationError as exc:
        raise config_error(exc, "path") from None
    rob = robot.model_copy(update={"start_px": tuple(points[0]), "start_m": None})
    out, _ = resolve_robot(
        config, index, "robot", "path", rob, ref, name, marker_id, g, model, obstacles, "console"
    )
    assert out.path is not None
    return PathTask(out.path, ref.speed_px_s, ref.timing, ref.decel_px_s2)


class LivePlanner:
    """Plans with a live config (``pixelpath run --console``): its image model, image size,
    robots' limits, controllers and tasks' reference settings — the same checks as
    :class:`ScenarioPlanner`, without obstacles (a live config has none).

    Examples
    --------
    >>> import tomllib
    >>> from pixelpath.live.config import lab_image_model, parse_live_config
    >>> config = parse_live_config(tomllib.loads('''
    ... camera = { source = "video.mp4" }
    ... calibration = { source = "lab" }
    ... robots = [{ name = "ada", marker_id = 1, link = { kind = "none" } }]
    ... lab = {}
    ... '''))
    >>> planner = LivePlanner(config, lab_image_model(config), (1280, 720))
    >>> planner.plan("ada", [300, 400], [[400, 400], [500, 380]]).path.waypoints_px.shape
    (3, 2)
    >>> try:
    ...     planner.plan("ada", [300, 400], [[1400, 400]])
    ... except ConfigError as e:
    ...     print(e)
    waypoint 1: (1400, 400) is outside the image [-0.5, 1279.5] x [-0.5, 719.5]
    """

    def __init__(
        self, config: LiveConfig, model: ImageModel, image_size_px: tuple[int, int]
    ) -> None:
        w, h = int(image_size_px[0]), int(image_size_px[1])
        # resolve_robot reads the image size, the controller and the markers of a scenario
        base = ScenarioConfig.model_validate(
            {
                "camera": {"width_px": w, "height_px": h},
                "reference": {"kind": "waypoints", "waypoints_px": [[0.0, 0.0], [1.0, 1.0]]},
            }
        )
        self.model = model
        self._g = Homography(np.eye(3))  # only for a start given in metres, never here
        self._robots = {r.name: (i, r) for i, r in enumerate(config.robots)}
        self._configs: dict[str, ScenarioConfig] = {}
        for r in config.robots:
            ctrl = r.controller if r.controller is not None else config.controller
            self._configs[r.name] = base.model_copy(
                update={"controller": ctrl, "markers": config.markers}
            )

    def plan(
        self, robot: RobotId, start_px: Sequence[float], waypoints_px: Sequence[Sequence[float]]
    ) -> PathTask:
        entry = self._robots.get(str(robot))
        if entry is None:
            raise ConfigError(f"robot: unknown robot {robot!r:.60}")
        i, r = entry
        base = r.task.model_dump() if isinstance(r.task, WaypointsConfig) else {}
        limits = RobotConfig(
            max_speed_mps=r.max_speed_mps,
            max_turn_radps=r.max_turn_radps,
            max_accel_mps2=r.max_accel_mps2,
        )
        try:
            return _plan(
                self._configs[r.name],
                i,
                limits,
                base,
                r.name,
                r.marker_id,
                self._g,
                self.model,
                (),
                start_px,
                waypoints_px,
            )
        except ConfigError as exc:
            raise ConfigError(_reason(str(exc))) from None


def _reason(text: str) -> str:
    """A scenario check's message for the operator (no file name; waypoints by click)."""
    text = re.sub(r"^console: ", "", text)
    # waypoint 0 is the robot's position: path.waypoints_px[k] is the operator's k-th click
    text = re.sub(r"^path\.waypoints_px\[(\d+)\]: ", r"waypoint \1: ", text)
    text = re.sub(r"^path\.waypoints_px: ", "", text)
    return re.sub(r"^path\.speed_px_s: ", "", text)
