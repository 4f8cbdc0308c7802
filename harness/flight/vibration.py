"""Vibration at the IMU mount: engine/propeller harmonics plus broadband, through an
optional isolator, added to the integrated IMU increments at JSBSim's internal rate.

Model (per aircraft, TOML table ``[vibration]``; amplitudes are the airframe's motion at
the mount, before the isolator):

* harmonics of the shaft frequency f_s(t) = RPM(t) / 60 from JSBSim's engine 0 (or a fixed
  ``shaft_hz``): harmonic i has order n_i (1 = shaft, 2 = blade passing of a two-blade
  propeller, ...), an angular oscillation of the case (rotation vector, per axis)
      delta(t) = sum_i |T(w_i)| A_i sin(n_i theta(t) + p_i + arg T(w_i)),
  theta(t) = 2 pi integral f_s dt, w_i = 2 pi n_i f_s, and a linear acceleration
      a(t) = sum_i |T(w_i)| B_i sin(n_i theta(t) + q_i + arg T(w_i));
* broadband: angular rate and acceleration of root-PSD ``*_rt_hz``, white at the internal
  rate (so band-limited to its Nyquist frequency) above ``broadband_low_hz`` (a 2nd-order
  Butterworth high-pass, so that the case angle and velocity it makes stay bounded, as a
  vibration's do, instead of random-walking), through the same isolator;
* isolator (optional): the base-excitation transmissibility of a mass on a spring-damper,
      T(s) = (2 z w_n s + w_n^2) / (s^2 + 2 z w_n s + w_n^2)
  (Harris' Shock and Vibration Handbook, ch. 30), discretised by the bilinear transform
  for the broadband part.

What the IMU case then senses (small angles, first order in delta; Bortz's rotation-vector
rate for the angular part, Savage 2000 §7.1.1):
    w_case = w + d(delta)/dt - 1/2 delta x d(delta)/dt - delta x w
    f_case = f + a - delta x f
so the increments get delta(t_k) - delta(t_{k-1}) exactly, the velocity increment of the
harmonics exactly (-B cos(.)/w_i differences, frequency held over each internal step), and
the cross terms by the trapezoidal rule at the internal rate. The -1/2 delta x d(delta)/dt
term is the physical coning of the case (it cancels, over a cycle, the rotation the
transverse rates would otherwise leave); -delta x f is what makes sculling with gravity.
The truth attitude and position stay the airframe's: the case oscillates about them by
|delta| (micro-radians) and by |B| / w^2 (micrometres).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_KEYS = ("enabled", "harmonic_orders", "angle_amplitude_rad", "angle_phase_deg",
         "accel_amplitude_m_s2", "accel_phase_deg", "broadband_rate_rad_s_rt_hz",
         "broadband_accel_m_s2_rt_hz", "broadband_low_hz", "isolator_natural_hz", "isolator_damping",
         "shaft_hz")


@dataclass(frozen=True)
class VibrationSpec:
    """A validated [vibration] table in SI (phases in radians). Per-harmonic values are
    tuples (H,) and (H, 3) so that the spec compares and hashes like plain data."""

    orders: tuple  # (H,)
    angle_amp_rad: tuple  # (H, 3)
    angle_phase_rad: tuple  # (H, 3)
    accel_amp_m_s2: tuple  # (H, 3)
    accel_phase_rad: tuple  # (H, 3)
    bb_rate_rad_s_rt_hz: float = 0.0
    bb_accel_m_s2_rt_hz: float = 0.0
    bb_low_hz: float = 10.0  # high-pass corner of the broadband part
    isolator_hz: float = 0.0  # 0: rigid mount
    isolator_damping: float = 0.1
    shaft_hz: float = 0.0  # > 0: fixed shaft frequency instead of the engine's RPM
    enabled: bool = True  # applied by default (fly(vibration=None)); False: only on request

    @property
    def active(self) -> bool:
        return bool(np.any(np.asarray(self.angle_amp_rad))
                    or np.any(np.asarray(self.accel_amp_m_s2))
                    or self.bb_rate_rad_s_rt_hz or self.bb_accel_m_s2_rt_hz)


def _rows(table: dict, key: str, n: int, where: str) -> np.ndarray:
    value = table.get(key, [[0.0, 0.0, 0.0]] * n)
    try:
        arr = np.asarray(value, dtype=float).reshape(-1, 3) if isinstance(value, list) else None
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (n, 3) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{where}: key '{key}' must be {n} rows of [x, y, z] numbers "
                         f"(one per harmonic order), got {value!r}")
    return tuple(map(tuple, arr.tolist()))


def _radians(rows: tuple) -> tuple:
    return tuple(tuple(math.radians(x) for x in r) for r in rows)


def _scalar(table: dict, key: str, default: float, where: str, lo: float, hi: float) -> float:
    v = table.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
        raise ValueError(f"{where}: key '{key}' must be a number in [{lo:g}, {hi:g}], "
                         f"got {v!r}")
    return float(v)


def parse_vibration(table: dict, where: str) -> VibrationSpec | None:
    """Validate an aircraft's [vibration] table (``where`` names file and table); None when
    the table is absent or empty."""
    if not table:
        return None
    unknown = sorted(set(table) - set(_KEYS))
    if unknown:
        raise ValueError(f"{where}: unknown key '{unknown[0]}'; allowed: {', '.join(_KEYS)}")
    orders = table.get("harmonic_orders", [])
    if not isinstance(orders, list) or not all(
            isinstance(o, (int, float)) and not isinstance(o, bool) and 0 < o <= 64
            for o in orders):
        raise ValueError(f"{where}: key 'harmonic_orders' must be a list of numbers in "
                         f"(0, 64], got {orders!r}")
    n = len(orders)
    enabled = table.get("enabled", True)
    if not isinstance(enabled, bool):
        raise ValueError(f"{where}: key 'enabled' must be true or false, got {enabled!r}")
    return VibrationSpec(
        enabled=enabled,
        orders=tuple(float(o) for o in orders),
        angle_amp_rad=_rows(table, "angle_amplitude_rad", n, where),
        angle_phase_rad=_radians(_rows(table, "angle_phase_deg", n, where)),
        accel_amp_m_s2=_rows(table, "accel_amplitude_m_s2", n, where),
        accel_phase_rad=_radians(_rows(table, "accel_phase_deg", n, where)),
        bb_rate_rad_s_rt_hz=_scalar(table, "broadband_rate_rad_s_rt_hz", 0.0, where, 0, 1.0),
        bb_accel_m_s2_rt_hz=_scalar(table, "broadband_accel_m_s2_rt_hz", 0.0, where, 0, 10.0),
        bb_low_hz=_scalar(table, "broadband_low_hz", 10.0, where, 0.1, 1e3),
        isolator_hz=_scalar(table, "isolator_natural_hz", 0.0, where, 0, 1e4),
        isolator_damping=_scalar(table, "isolator_damping", 0.1, where, 1e-3, 10.0),
        shaft_hz=_scalar(table, "shaft_hz", 0.0, where, 0, 1e4),
    )


def transmissibility(spec: VibrationSpec, w_rad_s):
    """Complex T(j w) of the isolator (1 for a rigid mount)."""
    w = np.asarray(w_rad_s, dtype=float)
    if spec.isolator_hz <= 0.0:
        return np.ones_like(w, dtype=complex)
    wn, z = 2 * math.pi * spec.isolator_hz, spec.isolator_damping
    s = 1j * w
    return (2 * z * wn * s + wn**2) / (s**2 + 2 * z * wn * s + wn**2)


def _cross(a, b):
    return np.cross(a, b)


class MountVibration:
    """Stateful generator over consecutive blocks of internal steps (phase and isolator
    states carry over), deterministic for a given ``rng``."""

    def __init__(self, spec: VibrationSpec, rng: np.random.Generator, h_s: float):
        self.spec, self.rng, self.h = spec, rng, float(h_s)
        self.orders = np.asarray(spec.orders, dtype=float)
        self.angle = (np.reshape(spec.angle_amp_rad, (-1, 3)),
                      np.reshape(spec.angle_phase_rad, (-1, 3)))
        self.accel = (np.reshape(spec.accel_amp_m_s2, (-1, 3)),
                      np.reshape(spec.accel_phase_rad, (-1, 3)))
        self.theta = 0.0  # shaft phase at the first sample of the next block
        self.zi = None
        self.ba = None
        from scipy.signal import bilinear, butter  # only with a vibration (start-up time)

        self.hp = butter(2, spec.bb_low_hz, btype="highpass", fs=1.0 / h_s)
        self.zi_hp = np.zeros((2, 6))
        if spec.isolator_hz > 0.0:
            wn, z = 2 * math.pi * spec.isolator_hz, spec.isolator_damping
            self.ba = bilinear([2 * z * wn, wn**2], [1.0, 2 * z * wn, wn**2], fs=1.0 / h_s)
        self._last_bb = None

    def _broadband(self, n_new: int) -> np.ndarray:
        """(n_new, 6) rate and acceleration samples, white at the internal rate with
        variance N^2 / h (the root-PSD convention of the IMU's ARW/VRW), then high-passed
        at ``bb_low_hz`` and through the isolator."""
        from scipy.signal import lfilter

        sp = self.spec
        sig = np.repeat([sp.bb_rate_rad_s_rt_hz, sp.bb_accel_m_s2_rt_hz], 3) / math.sqrt(self.h)
        x = self.rng.standard_normal((n_new, 6)) * sig
        x, self.zi_hp = lfilter(*self.hp, x, axis=0, zi=self.zi_hp)
        if sp.isolator_hz > 0.0:
            b, a = self.ba
            if self.zi is None:
                self.zi = np.zeros((len(a) - 1, 6))
            x, self.zi = lfilter(b, a, x, axis=0, zi=self.zi)
        return x

    def block(self, shaft_hz: np.ndarray, w: np.ndarray, f: np.ndarray):
        """Extra (dtheta, dv) of the case over each internal step of a block of n + 1
        samples (the first is the previous block's last), rows (n, 3) each, from the shaft
        frequency (Hz), the airframe's body rate w and specific force f (SI) at the samples.
        """
        sp = self.spec
        n = len(shaft_hz) - 1
        # shaft phase at the samples: frequency held over each step
        theta = self.theta + 2 * math.pi * self.h * np.r_[0.0, np.cumsum(shaft_hz[:-1])]
        self.theta = float(theta[-1]) % (2 * math.pi)
        delta = np.zeros((n + 1, 3))
        ddelta = np.zeros((n + 1, 3))
        vel = np.zeros((n + 1, 3))
        accel = np.zeros((n + 1, 3))
        (a_amp, a_ph), (b_amp, b_ph) = self.angle, self.accel
        for i, order in enumerate(self.orders):
            w_i = 2 * math.pi * order * shaft_hz
            T = transmissibility(sp, w_i)[:, None]
            ph = order * theta[:, None] + np.angle(T)
            gain = np.abs(T)
            arg_a = ph + a_ph[i]
            delta += gain * a_amp[i] * np.sin(arg_a)
            ddelta += gain * a_amp[i] * w_i[:, None] * np.cos(arg_a)
            arg_v = ph + b_ph[i]
            accel += gain * b_amp[i] * np.sin(arg_v)
            with np.errstate(divide="ignore", invalid="ignore"):
                vel += np.where(w_i[:, None] > 0, -gain * b_amp[i] * np.cos(arg_v)
                                / w_i[:, None], 0.0)
        # first-order rates/forces sensed by the case, integrated by the trapezoid
        rate_x = -0.5 * _cross(delta, ddelta) - _cross(delta, w)
        force_x = -_cross(delta, f + accel)
        if sp.bb_rate_rad_s_rt_hz or sp.bb_accel_m_s2_rt_hz:
            if self._last_bb is None:
                self._last_bb = np.zeros(6)
            bb = np.vstack([self._last_bb, self._broadband(n)])
            self._last_bb = bb[-1].copy()
            rate_x = rate_x + bb[:, :3]
            force_x = force_x + bb[:, 3:]
        trap = lambda x: 0.5 * self.h * (x[1:] + x[:-1])  # noqa: E731
        dth = np.diff(delta, axis=0) + trap(rate_x)
        dv = np.diff(vel, axis=0) + trap(force_x)
        return dth, dv
