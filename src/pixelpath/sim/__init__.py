"""Simulation: exact unicycle dynamics, the analytic overhead camera, the renderer and the world loop."""
