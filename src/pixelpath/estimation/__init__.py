"""State estimation in the image: the flat-state observer and the unicycle EKF."""

from pixelpath.estimation import _ekf_c  # noqa: F401  (registers the compiled EKF)
from pixelpath.estimation.ekf import EkfObserver, EkfParams
from pixelpath.estimation.observer import ImageObserver, ObserverGains

__all__ = ["EkfObserver", "EkfParams", "ImageObserver", "ObserverGains"]
