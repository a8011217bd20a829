"""Differential flatness of the unicycle in the image plane (docs/math.md §2–3)."""

from pixelpath.flatness.maps import (
    controls_to_flat_input,
    decoupling_matrix,
    drift,
    flat_input_to_controls,
    flat_to_controls,
    flat_to_pose,
    pose_to_flat,
)

__all__ = [
    "controls_to_flat_input",
    "decoupling_matrix",
    "drift",
    "flat_input_to_controls",
    "flat_to_controls",
    "flat_to_pose",
    "pose_to_flat",
]
