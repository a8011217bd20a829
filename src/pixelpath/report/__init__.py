"""Reporting: metrics, trace/metrics/camera files, and figures (matplotlib, imported lazily)."""
