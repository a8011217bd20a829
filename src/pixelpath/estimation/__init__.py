"""State estimation in the image: the flat-state observer."""

from pixelpath.estimation.observer import ImageObserver, ObserverGains

__all__ = ["ImageObserver", "ObserverGains"]
