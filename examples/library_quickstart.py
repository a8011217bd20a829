"""pixelpath as a library: camera model, a path through clicked waypoints, and a closed-loop run.

    python examples/library_quickstart.py

Runs headless in a second or two and prints what it computed.
"""

from __future__ import annotations

import numpy as np

from pixelpath.geometry import ImageModel, PinholeCamera
from pixelpath.path import QuadraticPath
from pixelpath.scenario import parse_scenario
from pixelpath.sim.world import simulate


def main() -> None:
    cam = PinholeCamera(1280, 720, focal_px=1000, height_m=3.0, tilt_deg=20)
    model = ImageModel.from_ground_to_image(cam.ground_to_image, cam.principal)
    print("limited parameters (l11, l12, l22, p1, p2):", np.round(model.theta, 4))

    waypoints = [[150, 560], [420, 520], [610, 260], [950, 470]]
    path = QuadraticPath.from_waypoints(waypoints, image_size_px=(1280, 720))
    hit = path.closest(np.array([[400.0, 500.0], [700.0, 300.0]]))
    print(
        f"path length {path.length_px:.1f} px; closest points {np.round(hit.point_px, 1).tolist()}"
    )

    scenario = parse_scenario(
        {
            "camera": {"tilt_deg": 20},
            "robot": {"start_px": [120, 600], "heading_deg": 0},
            "reference": {"kind": "waypoints", "waypoints_px": waypoints, "speed_px_s": 40},
            "run": {"duration_s": 60},
        }
    )
    result = simulate(scenario)
    m = result.metrics
    print(
        f"status {m['status']}, converged at {m['convergence_time_s']:.1f} s, "
        f"RMS cross-track {m['rms_error_after_convergence_px']:.3f} px, "
        f"{m['final_goal_distance_px']:.2f} px from the goal"
    )


if __name__ == "__main__":
    main()
