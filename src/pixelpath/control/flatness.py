"""The image-space flatness controller (docs/math.md §4).

Per camera frame, from the observer's flat state ``(c, c_dot)`` and the reference ``(c_d, c_dot_d,
c_ddot_d)``:

1. flat-space PD with feedforward: ``v = c_ddot_d + k1 (c_dot_d - c_dot) + k0 (c_d - c)``;
2. the nonlinear map ``(nu_dot, omega) = P (v - alpha)`` (image-measurable form, low-speed floor);
3. ``nu`` integrated (dynamic extension), then the speed, acceleration and turn-rate limits:
   with ``saturation="project"`` (docs/math.md §12) as the projection of the asked ground
   acceleration onto the admissible ones (acceleration and turn rate clipped independently);
   ``saturation="curvature"`` is the earlier law that keeps the curvature by lowering the speed
   (:func:`pixelpath.control.saturation.saturate`).

The three steps are fused in :mod:`pixelpath.control._kernel`, which runs on floats for one robot and
on arrays for many; a test checks it against the composition of the published functions.

A robot starts from rest with a short *probe*: it accelerates straight ahead to ``probe.speed_mps``
for ``probe.duration_s`` so that the observer sees an image velocity (which gives the heading) before
the flat map, singular at ``nu = 0``, is used. The controller sees only image quantities and the
:class:`~pixelpath.geometry.ImageModel`; never ground truth.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from pixelpath._kernels import ckernel
from pixelpath._types import BoolArray, FloatArray
from pixelpath.control._kernel import (
    ARRAY,
    SATURATIONS,
    flatness_update,
    flatness_update1,
    projected_update,
    projected_update1,
)
from pixelpath.control.base import ControllerBase, ControlOutput, ProbeConfig
from pixelpath.control.gains import Gains, RobotLimits
from pixelpath.errors import ConfigError
from pixelpath.geometry.image_model import ImageModel
from pixelpath.records import Command, FlatReference, FlatState

__all__ = [
    "DESIGNS",
    "ControlOutput",
    "FlatnessController",
    "ProbeConfig",
    "flat_pd",
    "sampled_gains",
]

#: How the gains are read (docs/math.md §12): ``"sampled"`` places the poles of the sampled loop,
#: ``"continuous"`` uses ``k0 = omega_n^2``, ``k1 = 2 zeta omega_n`` as they are (§4).
DESIGNS = ("sampled", "continuous")


def flat_pd(gains: Gains, estimate: FlatState, reference: FlatReference) -> FloatArray:
    """The flat input ``v = c_ddot_d + k1 (c_dot_d - c_dot) + k0 (c_d - c)`` (px/s²), ``(..., 2)``."""
    return np.asarray(
        reference.accel_px_s2
        + gains.k1 * (reference.velocity_px_s - estimate.velocity_px_s)
        + gains.k0 * (reference.position_px - estimate.position_px)
    )


def sampled_gains(gains: Gains, dt_s: float, lead_s: float = 0.0) -> tuple[float, float, float]:
    """The gains of the sampled flat-space law with the poles of ``gains`` (docs/math.md §12).

    Per image axis the error ``x = (e, e_dot)`` of the flat double integrator under a flat input
    held for ``dt_s`` obeys ``x+ = A x + B w`` exactly (``A = [[1, T], [0, 1]]``, ``B = [T²/2,
    T]``). ``w = -K x`` puts the eigenvalues of ``A - B K`` at ``z = exp(s T)``, ``s`` the roots of
    ``s² + k1 s + k0`` (the continuous design's poles): with ``tr = z1 + z2``, ``det = z1 z2``,
    ``K0 T² = 1 - tr + det`` and ``K1 T = (3 - tr - det) / 2``. The law is evaluated at the state
    ``lead_s`` into the hold interval, predicted under the input in force, ``x_l = A(l) x + B(l)
    w_old``; solving for ``x`` gives ``w = -K0 e_l - (K1 - l K0) e_dot_l + c w_old``.

    Returns
    -------
    k0, k1, c : float
        The gains on the error at the lead [1/s², 1/s] and the weight of the previous flat
        feedback input ``w_old`` (``c = K1 l - K0 l² / 2``).

    Examples
    --------
    >>> t = 1 / 30
    >>> k0, k1, c = sampled_gains(Gains.from_natural_frequency(6.0), t)
    >>> rho = math.exp(-6.0 * t)  # critical damping: a double pole at exp(-omega_n T)
    >>> abs(k0 * t**2 - (1 - rho) ** 2) < 1e-12, abs(k1 * t - (1 - rho) * (3 + rho) / 2) < 1e-12
    (True, True)
    """
    k0, k1 = gains.k0, gains.k1
    t = float(dt_s)
    disc = k1 * k1 - 4.0 * k0
    if disc >= 0.0:  # real poles
        r = math.sqrt(disc)
        z1, z2 = math.exp(0.5 * (-k1 + r) * t), math.exp(0.5 * (-k1 - r) * t)
        tr, det = z1 + z2, z1 * z2
    else:
        mag = math.exp(-0.5 * k1 * t)
        tr, det = 2.0 * mag * math.cos(0.5 * math.sqrt(-disc) * t), mag * mag
    big0 = (1.0 - tr + det) / (t * t)
    big1 = (3.0 - tr - det) / (2.0 * t)
    lead = float(lead_s)
    return big0, big1 - lead * big0, big1 * lead - 0.5 * big0 * lead * lead


class FlatnessController(ControllerBase):
    """Flatness-based tracking in the image for ``n_robots`` robots at once.

    Parameters
    ----------
    model : ImageModel
        The limited-parameter camera model (exact, or estimated by calibration).
    gains : Gains
    limits : RobotLimits
    dt_s : float
        Control period (the camera period) [s], in ``(0, 10]``; ``omega_n dt_s <= 1`` is required.
    n_robots : int
    probe : ProbeConfig
    saturation : {"project", "curvature"}
        How the limits act (docs/math.md §12): ``"project"`` clips the forward
        acceleration and the turn rate independently, the admissible command closest to the flat
        law's in the ground frame; ``"curvature"`` keeps the curvature by lowering the speed (§4).

    Examples
    --------
    >>> from pixelpath.control import Gains, RobotLimits
    >>> from pixelpath.geometry import ImageModel, PinholeCamera
    >>> from pixelpath.records import FlatReference, FlatState
    >>> cam = PinholeCamera(1280, 720, focal_px=1000, height_m=3.0, tilt_deg=20)
    >>> model = ImageModel.from_ground_to_image(cam.ground_to_image, cam.principal)
    >>> ctrl = FlatnessController(model, Gains.from_natural_frequency(1.5), RobotLimits(), 1 / 30)
    >>> est = FlatState(np.array([[640.0, 360.0]]), np.array([[0.0, 0.0]]))
    >>> ref = FlatReference(est.position_px, np.array([[30.0, 0.0]]), np.zeros((1, 2)))
    >>> out = ctrl.step(0.0, est, ref)  # from rest: the start-up probe, straight ahead
    >>> bool(out.probing[0]), float(out.command.turn_radps[0])
    (True, 0.0)
    """

    def __init__(
        self,
        model: ImageModel,
        gains: Gains,
        limits: RobotLimits,
        dt_s: float,
        *,
        n_robots: int = 1,
        probe: ProbeConfig | None = None,
        saturation: str = "curvature",
        design: str = "continuous",
        lead_s: float = 0.0,
    ) -> None:
        super().__init__(model, limits, dt_s, n_robots=n_robots, probe=probe)
        if design not in DESIGNS:
            raise ConfigError(
                f"controller.design: must be one of {list(DESIGNS)}, got {design!r:.40}"
            )
        self.design = design
        self.lead_s = 0.0
        if saturation not in SATURATIONS:
            raise ConfigError(
                f"controller.saturation: must be one of {list(SATURATIONS)}, got {saturation!r:.40}"
            )
        self.saturation = saturation
        curvature = saturation == "curvature"
        self._update = flatness_update if curvature else projected_update
        self._update1 = flatness_update1 if curvature else projected_update1
        if gains.k0 * self.dt_s**2 > 1.0:
            raise ConfigError(
                f"controller.natural_freq_radps: must be <= 1 / dt_s = {1.0 / self.dt_s:.4g} rad/s "
                f"(the loop cannot close faster than the camera rate), got {gains.k0**0.5:.6g}"
            )
        self.gains = gains
        m = model
        self._theta = m.coefficients
        self._gains = (gains.k0, gains.k1)
        #: weight of the previous flat feedback input (the sampled design; 0 for continuous)
        self._carry = 0.0
        #: the previous flat feedback input per robot: applied flat acceleration - reference's
        self._w_old: FloatArray = np.zeros((self.n_robots, 2))
        self._limits = (
            limits.max_speed_mps,
            limits.max_turn_radps,
            limits.max_accel_mps2,
            limits.min_speed_mps,
            self.probe_speed_mps,
        )
        # the compiled form of the kernel (pixelpath._kernels, both saturations), or None: the
        # Python forms; its parameters (_cprm) follow the gains (set_lead)
        self._ck = ckernel()
        self._cprm = b""
        self.set_lead(lead_s)

    def step(
        self,
        t_s: float,
        estimate: FlatState,
        reference: FlatReference,
        *,
        tracked: ArrayLike | None = None,
    ) -> ControlOutput:
        """One control update (``controller.step(t, estimate, reference)``).

        ``tracked`` (bool, per robot) says which robots the observer has a state for; the others are
        commanded to zero. A tracked robot whose estimate or reference is unusable (NaN, inf, beyond
        the bounds of :mod:`pixelpath.control._kernel`, or beyond the horizon) is *invalid*: it
        brakes straight ahead at the acceleration limit, its probe is re-armed, and
        ``ControlOutput.invalid`` says so. Returns the applied command with what the observer needs;
        whatever the inputs, it is finite and within the limits.
        """
        del t_s  # the law is time-invariant; the reference carries the time
        n = self.n_robots
        ok = np.ones(n, dtype=bool) if tracked is None else np.asarray(tracked, dtype=bool)
        c, cd = estimate.position_px, estimate.velocity_px_s
        if self._ck is not None and n > 1 and np.shape(c) == (n, 2) and ok.shape == (n,):
            return self._step_c(ok, estimate, reference)
        probing = self._start_probes(ok)
        if n == 1:
            (u, v), (du, dv) = np.reshape(c, 2).tolist(), np.reshape(cd, 2).tolist()
            ru, rv = np.reshape(reference.position_px, 2).tolist()
            rdu, rdv = np.reshape(reference.velocity_px_s, 2).tolist()
            rau, rav = np.reshape(reference.accel_px_s2, 2).tolist()
            cw = self._carry
            wu, wv = self._w_old[0].tolist()
            one = self._update1(
                self._theta,
                self._gains,
                self._limits,
                self.dt_s,
                (u, v, du, dv),
                (ru, rv, rdu, rdv, rau + cw * wu, rav + cw * wv),
                float(self.speed_mps[0]),
                bool(probing[0]),
                bool(ok[0]),
            )
            speed = np.array([one[0]])
            turn = np.array([one[1]])
            flat_accel = np.array([[one[2], one[3]]])
            saturated = np.array([one[4]])
            invalid = np.array([one[5]])
            w_new = flat_accel - np.array([[rau, rav]])
        else:
            rp, rd, ra = (
                a if a.shape == c.shape else np.broadcast_to(a, c.shape)
                for a in map(
                    np.asarray,
                    (reference.position_px, reference.velocity_px_s, reference.accel_px_s2),
                )
            )
            ra_c = ra + self._carry * self._w_old if self._carry else ra
            with np.errstate(all="ignore"):
                out = self._update(
                    ARRAY,
                    self._theta,
                    self._gains,
                    self._limits,
                    self.dt_s,
                    (c[..., 0], c[..., 1], cd[..., 0], cd[..., 1]),
                    (rp[..., 0], rp[..., 1], rd[..., 0], rd[..., 1], ra_c[..., 0], ra_c[..., 1]),
                    self.speed_mps,
                    probing,
                    ok,
                )
            speed, turn, saturated, invalid = out[0], out[1], out[4], out[5]
            flat_accel = np.empty(c.shape)
            flat_accel[..., 0] = out[2]
            flat_accel[..., 1] = out[3]
            w_new = flat_accel - ra
        self._remember(w_new, ok & ~invalid & ~probing)
        self.speed_mps = speed
        self._tick_probes(ok)
        if invalid.any():
            probing = self._rearm(invalid, probing)
        return ControlOutput(Command(speed, turn), flat_accel, saturated, probing, invalid)

    def _step_c(
        self, ok: BoolArray, estimate: FlatState, reference: FlatReference
    ) -> ControlOutput:
        """:meth:`step` for many robots by the compiled kernel: the probes' timers and the law in
        one call (the float form's operations robot by robot, as :meth:`step1`), with either
        saturation; the sampled design's carried input is added to the reference's acceleration
        here, as :meth:`step` does."""
        assert self._ck is not None
        n, f64 = self.n_robots, np.float64
        shape = (n, 2)
        speed, turn, left = np.empty(n), np.empty(n), np.empty(n)
        flat_accel = np.empty(shape)
        saturated, probing, invalid = (np.empty(n, dtype=bool) for _ in range(3))
        refs = (reference.position_px, reference.velocity_px_s, reference.accel_px_s2)
        rp, rd, ra = (
            np.ascontiguousarray(a if a.shape == shape else np.broadcast_to(a, shape), dtype=f64)
            for a in map(np.asarray, refs)
        )
        # the sampled design: the previous input carried into the reference's acceleration (the
        # same floats as step's array form)
        ra_c = ra + self._carry * self._w_old if self._carry else ra
        self._ck.flat_step(
            self._cprm,
            np.ascontiguousarray(estimate.position_px, dtype=f64),
            np.ascontiguousarray(estimate.velocity_px_s, dtype=f64),
            rp,
            rd,
            np.ascontiguousarray(ra_c, dtype=f64),
            np.ascontiguousarray(self.speed_mps, dtype=f64),
            np.ascontiguousarray(self.probe_left_s, dtype=f64),
            np.ascontiguousarray(ok, dtype=bool),
            self.probe.duration_s,
            speed,
            turn,
            flat_accel,
            saturated,
            probing,
            invalid,
            left,
        )
        if self._carry:
            self._remember(flat_accel - ra, ok & ~invalid & ~probing)
        self.speed_mps = speed
        self.probe_left_s = left
        return ControlOutput(Command(speed, turn), flat_accel, saturated, probing, invalid)

    def set_lead(self, lead_s: float) -> None:
        """Where in the hold interval the law is evaluated: the state it is given is ``lead_s``
        after the command's start (the EKF's ``ahead``; 0 for the linear observer). Only the
        sampled design depends on it (:func:`sampled_gains`)."""
        if not (math.isfinite(lead_s) and 0.0 <= lead_s <= 2.0 * self.dt_s):
            raise ConfigError(f"controller: lead_s must be in [0, 2 dt_s], got {lead_s!r:.40}")
        self.lead_s = float(lead_s)
        if self.design == "sampled":
            k0, k1, self._carry = sampled_gains(self.gains, self.dt_s, self.lead_s)
            self._gains = (k0, k1)
        project = 1.0 if self.saturation == "project" else 0.0
        prm = [*self._theta, *self._gains, *self._limits, self.dt_s, project]
        self._cprm = np.array(prm).tobytes()  # flat.h's FlatPrm

    def stop(self, which: ArrayLike | None = None) -> None:
        """:meth:`ControllerBase.stop`, and the sampled law forgets the previous input."""
        super().stop(which)
        sel = slice(None) if which is None else np.asarray(which)
        self._w_old[sel] = 0.0

    def reset(self) -> None:
        """:meth:`ControllerBase.reset`, and the sampled law forgets the previous input."""
        super().reset()
        self._w_old = np.zeros((self.n_robots, 2))

    def _remember(self, w_new: FloatArray, live: BoolArray) -> None:
        if not self._carry:
            return
        keep = np.asarray(live)[..., None] & np.isfinite(w_new)
        self._w_old = np.where(keep, w_new, 0.0)

    def step1(
        self, state: tuple[float, float, float, float], reference: tuple[float, ...], tracked: bool
    ) -> tuple[float, float, float, float, bool, bool, bool]:
        """:meth:`step` for a controller of one robot, on Python floats (no arrays in or out).

        ``state`` is ``(u, v, u_dot, v_dot)``, ``reference`` starts with ``(u_d, v_d, u_dot_d,
        v_dot_d, u_ddot_d, v_ddot_d)`` (a path follower's frame tuple will do). Returns ``(speed,
        turn, flat_accel_u, flat_accel_v, saturated, probing, invalid)``; the same arithmetic as
        :meth:`step` (the one fused kernel, on floats).
        """
        dt = self.dt_s
        left = self.probe_left_s.item(0)
        if tracked and left != left:  # NaN: not started, start the probe
            left = self.probe.duration_s
        probing = tracked and left > 0.5 * dt
        ref = reference
        if self._carry:
            cw = self._carry
            wu, wv = self._w_old[0].tolist()
            r = reference
            ref = (r[0], r[1], r[2], r[3], r[4] + cw * wu, r[5] + cw * wv)
        if self._ck is not None:
            out = self._ck.flat_update1(
                self._cprm, state, ref, self.speed_mps.item(0), probing, tracked
            )
        else:
            out = self._update1(
                self._theta,
                self._gains,
                self._limits,
                dt,
                state,
                ref,
                self.speed_mps.item(0),
                probing,
                tracked,
            )
        speed, turn, au, av, saturated, invalid = out
        if self._carry:
            w = self._w_old
            if tracked and not invalid and not probing:
                wu, wv = au - reference[4], av - reference[5]
                if wu - wu == 0.0 and wv - wv == 0.0:
                    w[0, 0], w[0, 1] = wu, wv
                else:
                    w[0, 0] = w[0, 1] = 0.0
            else:
                w[0, 0] = w[0, 1] = 0.0
        self.speed_mps[0] = speed
        if tracked:
            left -= dt
        if invalid:
            left, probing = math.nan, False
        self.probe_left_s[0] = left
        return speed, turn, au, av, bool(saturated), probing, bool(invalid)
