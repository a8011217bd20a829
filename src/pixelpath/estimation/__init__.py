"""State estimation in the image: the flat-state observer and the unicycle EKF."""

from pixelpath.estimation.ekf import EkfObserver, EkfParams
from pixelpath.estimation.observer import ImageObserver, ObserverGains

__all__ = ["EkfObserver", "EkfParams", "ImageObserver", "ObserverGains"]
