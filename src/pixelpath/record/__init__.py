"""Recordings of live runs (MCAP, for Foxglove) and their replay (``docs/live.md``).

Needs the ``record`` extra (``foxglove-sdk``, ``mcap``), imported lazily.
"""
