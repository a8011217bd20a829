"""The live system: ``pixelpath run`` on real cameras and robot links (``docs/live.md``).

:mod:`pixelpath.live.config` is the config file's schema.
"""
