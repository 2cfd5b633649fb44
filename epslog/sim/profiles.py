"""The profiles of the simulated scenarios (:data:`epslog.sim.scenarios.SCENARIOS`).

Each scenario is a reference wheel angle for the driver, a tyre stiffness
profile and a vehicle speed (which sets the boost gain).  ``paper``
reproduces section IV of the paper; the others are manoeuvres a calibration
engineer runs on a testbed.
"""

from __future__ import annotations

import numpy as np

from .scenarios import RELEASES, Profile


def _min_jerk(t: np.ndarray, waypoints: list[tuple[float, float]]) -> np.ndarray:
    """Piecewise minimum-jerk interpolation through ``(time [s], angle [deg])`` waypoints [rad]."""
    times = np.array([w[0] for w in waypoints])
    values = np.deg2rad([w[1] for w in waypoints])
    out = np.full_like(t, values[-1])
    out[t <= times[0]] = values[0]
    for (t0, t1), (v0, v1) in zip(zip(times[:-1], times[1:]), zip(values[:-1], values[1:])):
        sel = (t >= t0) & (t < t1)
        s = (t[sel] - t0) / (t1 - t0)
        out[sel] = v0 + (v1 - v0) * (10 * s**3 - 15 * s**4 + 6 * s**5)
    return out


def _chirp(t: np.ndarray, t0: float, t1: float, amp_deg: float, f0: float, f1: float) -> np.ndarray:
    """A zigzag of linearly rising frequency between ``t0`` and ``t1`` [rad], zero elsewhere.

    The amplitude fades in and out over half a second so that the driver's
    reference stays smooth.
    """
    out = np.zeros_like(t)
    sel = (t >= t0) & (t <= t1)
    tau = t[sel] - t0
    rate = (f1 - f0) / (t1 - t0)
    phase = 2 * np.pi * (f0 * tau + 0.5 * rate * tau**2)
    fade = np.clip(np.minimum(tau, t1 - t[sel]) / 0.5, 0.0, 1.0)
    fade = fade * fade * (3 - 2 * fade)
    out[sel] = np.deg2rad(amp_deg) * fade * np.sin(phase)
    return out


def _ramp(t: np.ndarray, points: list[tuple[float, float]]) -> np.ndarray:
    times, values = zip(*points)
    return np.interp(t, times, values)


def paper(t: np.ndarray) -> Profile:
    # 0-11 s: a realistic manoeuvre (turn in, counter-steer, settle);
    # 11-14 s: hold the angle while the tyre stiffness rises to three times its
    # value (the torques must grow to hold it); then back to zero and a zigzag
    # of rising frequency until the end.
    ref = _min_jerk(
        t,
        [(0.0, 0.0), (1.0, 0.0), (2.6, 40.0), (3.6, 40.0), (5.6, -30.0), (6.6, -30.0),
         (8.2, 10.0), (9.0, 10.0), (11.0, 45.0), (14.0, 45.0), (15.5, 0.0)],
    )  # fmt: skip
    ref = ref + _chirp(t, 16.0, 22.0, 20.0, 0.3, 1.5)
    k_scale = _ramp(t, [(0.0, 1.0), (11.0, 1.0), (14.0, 3.0), (15.5, 1.0), (30.0, 1.0)])
    speed = np.full_like(t, 30 / 3.6)
    return Profile(ref=ref, k_scale=k_scale, speed=speed)


def parking(t: np.ndarray) -> Profile:
    # Standstill: lock to lock at parking speed, the highest rack forces an
    # EPS sees, with the largest boost.
    ref = _min_jerk(
        t, [(0.0, 0.0), (0.5, 0.0), (3.0, 300.0), (4.0, 300.0), (8.0, -300.0), (9.0, -300.0), (11.5, 0.0)]
    )
    k_scale = np.full_like(t, 2.0)
    speed = np.zeros_like(t)
    return Profile(ref=ref, k_scale=k_scale, speed=speed)


def lane_change(t: np.ndarray) -> Profile:
    # A double lane change at 100 km/h: small angles, quick, low boost, soft tyre.
    ref = _min_jerk(
        t,
        [(0.0, 0.0), (1.0, 0.0), (1.8, 25.0), (3.0, -25.0), (3.8, 0.0), (5.0, 0.0),
         (5.8, -20.0), (7.0, 20.0), (7.8, 0.0)],
    )  # fmt: skip
    ref = ref + _chirp(t, 8.5, 12.0, 6.0, 1.0, 3.0)
    k_scale = np.full_like(t, 0.7)
    speed = np.full_like(t, 100 / 3.6)
    return Profile(ref=ref, k_scale=k_scale, speed=speed)


def release(t: np.ndarray) -> Profile:
    # Release tests at 60 km/h: steer, let go (the tyre's aligning torque
    # brings the wheel back to centre through the torsion bar, with no
    # driver torque at all), take the wheel again; the last release follows
    # a quick zigzag, so that the wheel is let go while it moves fast.
    ref = _min_jerk(
        t, [(0.0, 0.0), (1.0, 0.0), (2.2, 60.0), (3.0, 60.0), (5.0, 0.0), (5.5, 0.0), (6.7, -70.0), (7.5, -70.0),
            (9.5, 0.0), (10.0, 0.0), (12.0, 50.0), (15.0, 0.0)],
    )  # fmt: skip
    ref = ref + _chirp(t, 10.0, 13.0, 15.0, 0.5, 2.0)
    hands = np.ones_like(t)
    for a, b in RELEASES:
        hands[(t >= a) & (t < b)] = 0.0
    return Profile(ref=ref, k_scale=np.ones_like(t), speed=np.full_like(t, 60 / 3.6), hands=hands)
