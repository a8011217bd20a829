"""File formats at the edge: everything that reads or writes a file lives here, not in the core.

* :mod:`~pixelpath.io.atomic` -- atomic writes (a temporary file renamed into place);
* :mod:`~pixelpath.io.calibration_json` -- ``calibration.json``;
* :mod:`~pixelpath.io.track_csv` -- the motion-track and point-pair CSVs of calibration;
* :mod:`~pixelpath.io.detections_csv` -- ``detections.csv`` of ``pixelpath track``;
* :mod:`~pixelpath.io.run_files` -- ``metrics.json``, ``trace.csv``, ``camera.json`` of a run.
"""

from pixelpath.io.atomic import atomic_path, atomic_write_bytes, atomic_write_text
from pixelpath.io.calibration_json import (
    calibration_from_dict,
    calibration_to_dict,
    read_calibration,
    write_calibration,
)
from pixelpath.io.run_files import camera_json, ensure_out_dir, trace_csv, write_run_files
from pixelpath.io.track_csv import (
    read_motion_track,
    read_point_pairs,
    write_motion_track,
    write_point_pairs,
)

__all__ = [
    "atomic_path",
    "atomic_write_bytes",
    "atomic_write_text",
    "calibration_from_dict",
    "calibration_to_dict",
    "camera_json",
    "ensure_out_dir",
    "read_calibration",
    "read_motion_track",
    "read_point_pairs",
    "trace_csv",
    "write_calibration",
    "write_motion_track",
    "write_point_pairs",
    "write_run_files",
]
