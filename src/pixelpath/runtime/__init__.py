"""The heart of every pixelpath process: one control loop, its ports and its supervisor.

``pixelpath sim``/``demo`` = loop + simulated camera + simulated robots + stepped clock;
``pixelpath run`` = loop + camera/tracker + robot links + wall clock; a replay = loop + recorded
measurements. They share :class:`Loop` and :func:`run`, so what passes in simulation is what runs on
the floor. See ``docs/runtime.md``.
"""

from pixelpath._kernels import kernel_backend
from pixelpath.runtime.driver import Actuator, Clock, MeasurementSource, SteppedClock, run
from pixelpath.runtime.loop import CommandFilter, Loop
from pixelpath.runtime.specs import ControllerSpec, ObserverSpec, RobotSpec
from pixelpath.runtime.supervisor import Supervisor, SupervisorConfig, SupervisorVerdict
from pixelpath.runtime.tasks import CurveTask, PathTask, Task, make_follower
from pixelpath.runtime.views import ViewsSpec

__all__ = [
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
]
