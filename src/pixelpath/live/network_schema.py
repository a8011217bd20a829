"""Validation of a live config's camera network (``[[cameras]]``, ``[network]``, ``[handoff]``):
the parts of :class:`pixelpath.live.config.LiveConfig`'s validators that concern the network
(:mod:`pixelpath.live.network` resolves it). No imports of the rest of :mod:`pixelpath.live`."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pixelpath.live.config import LiveConfig

__all__ = ["check_network_config", "network_defaults"]

_CAMERA_KEYS = ("source", "width_px", "height_px", "fps", "lens_path")


def network_defaults(data: Any) -> Any:
    """A parsed config with ``[camera]`` and ``[calibration]`` filled in from the first
    ``[[cameras]]`` entry when they are missing (the single-camera tools read them)."""
    if not isinstance(data, dict):
        return data
    cams = data.get("cameras")
    if not (isinstance(cams, list) and cams and isinstance(cams[0], dict)):
        return data
    out = dict(data)
    if "camera" not in out:
        out["camera"] = {k: cams[0][k] for k in _CAMERA_KEYS if k in cams[0]}
    if "calibration" not in out and "calibration" in cams[0]:
        out["calibration"] = {"source": "file", "path": cams[0]["calibration"]}
    return out


def check_network_config(cfg: LiveConfig) -> None:
    """The network keys agree with each other (raises ``ValueError``: the schema's one line)."""
    names = [c.name for c in cfg.cameras]
    if not names:
        for key in ("network", "handoff"):
            if getattr(cfg, key) is not None:
                raise ValueError(f"{key}: needs a camera network ([[cameras]] tables)")
        for i, r in enumerate(cfg.robots):
            if r.camera is not None:
                raise ValueError(f"robots[{i}].camera: needs a camera network ([[cameras]] tables)")
        if cfg.lab is not None and cfg.lab.cameras:
            raise ValueError("lab.cameras: needs a camera network ([[cameras]] tables)")
        return
    seen: dict[str, int] = {}
    for i, n in enumerate(names):
        if n in seen:
            raise ValueError(f"cameras[{i}].name: {n!r} is already cameras[{seen[n]}]'s")
        seen[n] = i
    if cfg.network is None:
        raise ValueError(
            'network: required with [[cameras]] (e.g. endpoint = "tcp/127.0.0.1:7448", where '
            "the controller listens and the camera nodes connect)"
        )
    for i, r in enumerate(cfg.robots):
        if r.camera is not None and r.camera not in seen:
            raise ValueError(
                f"robots[{i}].camera: no camera named {r.camera!r}; the cameras are "
                f"{', '.join(names)}"
            )
        c = r.controller if r.controller is not None else cfg.controller
        if c.kind != "flatness":
            raise ValueError(
                f'robots[{i}].controller.kind: with [[cameras]], only "flatness" (yet)'
            )
    if cfg.safety.enabled is True:
        raise ValueError(
            "safety.enabled: with [[cameras]], the safety filter is not supported (yet)"
        )
    if "kind" in cfg.observer.model_fields_set and cfg.observer.kind == "ekf":
        raise ValueError(
            'observer.kind: with [[cameras]], only "kalman" (the EKF\'s hand-off is not built yet)'
        )
    if cfg.calibration.source == "lab":
        for i, cam in enumerate(cfg.cameras):
            if cam.calibration is not None:
                raise ValueError(
                    f'cameras[{i}].calibration: not used with calibration.source = "lab"'
                )
        if cfg.network.homographies is not None:
            raise ValueError('network.homographies: not used with calibration.source = "lab"')
        if cfg.lab is None:
            raise ValueError('calibration.source: "lab" needs a [lab] table')
        lab_names = [c.name for c in cfg.lab.cameras]
        if sorted(lab_names) != sorted(names):
            raise ValueError(
                f"lab.cameras: give one [[lab.cameras]] per camera ({', '.join(names)}), got "
                f"{', '.join(lab_names) or 'none'}"
            )
    else:
        for i, cam in enumerate(cfg.cameras):
            if cam.calibration is None:
                raise ValueError(f"cameras[{i}].calibration: required (its calibration.json)")
        if len(names) > 1 and cfg.network.homographies is None:
            raise ValueError(
                "network.homographies: required (the network.json of pixelpath calibrate network)"
            )
    if cfg.lab is not None and cfg.lab.cameras:
        lab_names = [c.name for c in cfg.lab.cameras]
        for j, n in enumerate(lab_names):
            if n not in seen:
                raise ValueError(f"lab.cameras[{j}].name: {n!r} is not one of the [[cameras]]")
            if lab_names.index(n) != j:
                raise ValueError(f"lab.cameras[{j}].name: {n!r} appears more than once")
