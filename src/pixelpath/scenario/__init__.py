"""Scenario files: TOML, validated strictly, every error naming its field.

A scenario describes one closed-loop run: the camera, the robot, the reference, the controller, the
sensing and the run itself. See ``docs/scenario.md`` for the format. Unknown keys are errors, NaN and
infinity are errors, and every message is one line that names the field (``reference.radius_px: must
be > 0, got -3``).

* :mod:`~pixelpath.scenario.schema` -- the pydantic models, one per table;
* :mod:`~pixelpath.scenario.messages` -- pydantic's errors as one-line :class:`ConfigError`\\ s;
* :mod:`~pixelpath.scenario.resolve` -- the resolved :class:`Scenario` and the feasibility checks;
* :mod:`~pixelpath.scenario.load` -- TOML text and files, and the built-in examples.
"""

from pixelpath.scenario.load import (
    EXAMPLES,
    example_text,
    load_example,
    load_scenario,
    parse_scenario,
)
from pixelpath.scenario.resolve import LandmarkSpec, RobotSetup, Scenario
from pixelpath.scenario.schema import (
    ARUCO_DICTIONARIES,
    CONTROLLER_KINDS,
    MIN_MARKER_PX,
    CalibrationConfig,
    CameraConfig,
    CameraMotionConfig,
    CircleConfig,
    ControllerConfig,
    DetectorOptionsConfig,
    EllipseConfig,
    Figure8Config,
    LandmarkConfig,
    MarkersConfig,
    ObserverConfig,
    ObstacleConfig,
    ReferenceConfig,
    RobotConfig,
    RobotsEntryConfig,
    RunConfig,
    SafetyFilterConfig,
    ScenarioConfig,
    SensingConfig,
    WaypointsConfig,
)

__all__ = [
    "ARUCO_DICTIONARIES",
    "CONTROLLER_KINDS",
    "EXAMPLES",
    "MIN_MARKER_PX",
    "CalibrationConfig",
    "CameraConfig",
    "CameraMotionConfig",
    "CircleConfig",
    "ControllerConfig",
    "DetectorOptionsConfig",
    "EllipseConfig",
    "Figure8Config",
    "LandmarkConfig",
    "LandmarkSpec",
    "MarkersConfig",
    "ObserverConfig",
    "ObstacleConfig",
    "ReferenceConfig",
    "RobotConfig",
    "RobotSetup",
    "RobotsEntryConfig",
    "RunConfig",
    "SafetyFilterConfig",
    "Scenario",
    "ScenarioConfig",
    "SensingConfig",
    "WaypointsConfig",
    "example_text",
    "load_example",
    "load_scenario",
    "parse_scenario",
]
