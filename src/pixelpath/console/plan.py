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
from typing import Any, Protocol

import numpy as np
from pydantic import ValidationError

from pixelpath.errors import ConfigError
from pixelpath.geometry.image_model import ImageModel
from pixelpath.records import RobotId
from pixelpath.runtime.tasks import PathTask
from pixelpath.scenario import Scenario, WaypointsConfig
from pixelpath.scenario.messages import config_error
from pixelpath.scenario.resolve import resolve_robot

__all__ = ["Planner", "ScenarioPlanner"]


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
        base: dict[str, Any] = {}
        if isinstance(setup.task, WaypointsConfig):
            base = setup.task.model_dump()
        points = [[float(start_px[0]), float(start_px[1])]]
        points += [[float(p[0]), float(p[1])] for p in waypoints_px]
        if not np.all(np.isfinite(points)):
            raise ConfigError("waypoints: must be finite numbers")
        data: dict[str, Any] = {
            "kind": "waypoints",
            "waypoints_px": points,
            **{
                k: base[k]
                for k in ("speed_px_s", "timing", "arrive_px", "decel_px_s2")
                if k in base
            },
            "end": "midpoint",  # local slopes: a click moves only the path near it
        }
        try:
            ref = WaypointsConfig.model_validate(data)
        except ValidationError as exc:
            raise config_error(exc, "path") from None
        rob = setup.config.model_copy(update={"start_px": tuple(points[0]), "start_m": None})
        try:
            out, _ = resolve_robot(
                self.scenario.config,
                i,
                "robot",
                "path",
                rob,
                ref,
                setup.name,
                setup.marker_id,
                self._g,
                self._model,
                self.scenario.obstacles,
                "console",
            )
        except ConfigError as exc:
            raise ConfigError(self._reason(str(exc))) from None
        assert out.path is not None
        return PathTask(out.path, ref.speed_px_s, ref.timing, ref.decel_px_s2)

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
