"""The operator console: the camera image in the browser, waypoints clicked on it, robots started
and stopped from it (``pixelpath demo --console``, ``pixelpath run LIVE.toml --console``,
``pixelpath replay REC.mcap --console``; ``docs/console.md``).

* :mod:`~pixelpath.console.hub` -- :class:`ConsoleHub`, what a process feeds from the driver's
  ``on_step`` and what turns the browser's commands into the loop's operator calls;
* :mod:`~pixelpath.console.server` -- the web server (FastAPI on uvicorn, in a thread) and its
  security;
* :mod:`~pixelpath.console.messages` -- the WebSocket messages;
* :mod:`~pixelpath.console.plan` -- paths from clicks, with the scenario's feasibility checks
  (a scenario's or a live config's);
* :mod:`~pixelpath.console.sim` -- the simulator in real time behind the console;
* :mod:`~pixelpath.console.live` -- the console of ``pixelpath run`` (the live system);
* :mod:`~pixelpath.console.replay` -- a recording in the console, read-only, with a time slider.

FastAPI and uvicorn are optional (``pip install "pixelpath[console]"``); they are imported only when
a server is made.
"""

from pixelpath.console.hub import ConsoleHub, Packet, Scene
from pixelpath.console.messages import MessageError, parse_command
from pixelpath.console.plan import LivePlanner, Planner, ScenarioPlanner

__all__ = [
    "ConsoleHub",
    "LivePlanner",
    "MessageError",
    "Packet",
    "Planner",
    "ScenarioPlanner",
    "Scene",
    "parse_command",
]
