"""The virtual lab (``pixelpath lab``): simulated robots on real links and a camera stream.

An edge package (threads, sockets, OpenCV). :class:`~pixelpath.lab.app.Lab` is the whole lab;
:class:`~pixelpath.lab.world.LabWorld` the robots (exact unicycle integration, robot-side timeout);
:class:`~pixelpath.lab.stream.MjpegServer` the MJPEG stream; :class:`~pixelpath.lab.serial_robot.PtyRobot`
the far end of a serial link. ``docs/live.md`` documents the ready file and the ground truth.
"""

from pixelpath.lab.app import TRUTH_COLUMNS, Lab, LabReady, lab_start_poses, read_ready_file
from pixelpath.lab.world import LabRobotState, LabWorld

__all__ = [
    "TRUTH_COLUMNS",
    "Lab",
    "LabReady",
    "LabRobotState",
    "LabWorld",
    "lab_start_poses",
    "read_ready_file",
]
