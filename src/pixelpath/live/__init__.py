"""The live system: camera, measurements, recordings around the one loop (``docs/live.md``)."""
