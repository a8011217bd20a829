"""Image-space paths: C¹ piecewise-quadratic waypoint curves with exact closest-point queries."""

from pixelpath.path.quadratic import END_CONDITIONS, Closest, EndCondition, QuadraticPath

__all__ = ["END_CONDITIONS", "Closest", "EndCondition", "QuadraticPath"]
