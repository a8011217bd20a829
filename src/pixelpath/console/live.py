"""The console on the live system: ``pixelpath run LIVE.toml --console``.

:class:`LiveConsole` is a :class:`~pixelpath.console.hub.ConsoleHub` and its
:class:`~pixelpath.console.server.ConsoleServer` for the loop that ``pixelpath run`` drives: the
scene is the camera's image (its size, the camera rate, the config's robots), paths are planned by
:class:`~pixelpath.console.plan.LivePlanner` (the config's limits, controllers and image model), and
the browser's commands reach the loop through its queued operator calls. It has no loop of its
own: ``run`` calls :meth:`LiveConsole.on_step` from the driver's ``on_step``, which hands the hub the
step's output and the camera frame the tracker used (the array itself, not a copy: the camera makes
a new one per frame), stamped with its capture time on the wall clock.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

from pixelpath.console.hub import ConsoleHub, Scene
from pixelpath.console.plan import LivePlanner
from pixelpath.console.server import ConsoleServer
from pixelpath.records import LoopOutput
from pixelpath.runtime.tasks import Task

__all__ = ["LiveConsole"]


class LiveConsole:
    """The console of a live run (see the module's description).

    Parameters
    ----------
    config : LiveConfig
    model : ImageModel
        The calibration (the planner's speed checks).
    image_size_px : (int, int)
        The camera's frame size (width, height).
    loop : Loop
        The loop ``run`` drives (the console's operator).
    tasks : dict
        The robots' tasks from the config (their paths are shown from the start).
    source : LiveSource
        Where the step's frame is (``last_frame``: ``image`` and ``t_capture_s`` on
        :func:`time.monotonic`).
    title : str
    host, port, token, allow_origins : as for :class:`~pixelpath.console.server.ConsoleServer`
        The server binds at construction: a port in use raises ``ConfigError`` before anything
        is sent to a robot.
    """

    def __init__(
        self,
        config: Any,
        model: Any,
        image_size_px: tuple[int, int],
        loop: Any,
        tasks: dict[str, Task | None],
        source: Any,
        *,
        title: str = "live",
        host: str = "127.0.0.1",
        port: int = 8780,
        token: str | None = None,
        allow_origins: Sequence[str] = (),
    ) -> None:
        w, h = image_size_px
        scene = Scene(int(w), int(h), 1.0 / loop.dt_s, tuple(loop.robots), title=title)
        self.hub = ConsoleHub(
            scene, operator=loop, planner=LivePlanner(config, model, (int(w), int(h)))
        )
        for name in loop.robots:
            self.hub.show_path(name, tasks.get(str(name)))
        self.source = source
        self.server = ConsoleServer(
            self.hub, host=host, port=port, token=token, allow_origins=allow_origins
        )

    @property
    def url(self) -> str:
        return self.server.url

    def start(self) -> None:
        """Serve (the hub's thread and the web server's)."""
        self.server.start()

    def on_step(self, output: LoopOutput) -> None:
        """The driver's ``on_step``: the step and its camera frame to the hub; returns at once."""
        frame = self.source.last_frame
        if frame is None:
            self.hub.on_step(output)
            return
        # the capture on the wall clock: the camera stamps time.monotonic()
        age_s = time.monotonic() - float(frame.t_capture_s)
        self.hub.on_step(output, frame.image, capture_wall_ms=(time.time() - age_s) * 1000.0)

    def close(self) -> None:
        self.server.close()
