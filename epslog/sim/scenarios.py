"""Simulated test scenarios with known ground truth.

Each scenario is a reference wheel angle for the driver, a tyre stiffness
profile and a vehicle speed (which sets the boost gain).  ``paper``
reproduces section IV of the paper; the others are manoeuvres a calibration
engineer runs on a testbed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, kw_only=True)
class Profile:
    """What a scenario prescribes at the sample times.

    Attributes
    ----------
    ref : ndarray, shape (n,)
        Reference wheel angle [rad].
    k_scale : ndarray, shape (n,)
        Tyre stiffness as a multiple of the parameter set's ``tyre.k`` [-].
    speed : ndarray, shape (n,)
        Vehicle speed [m/s].
    hands : ndarray, shape (n,) or None
        1 where the driver holds the wheel, 0 where the hands are off (a
        release test); ``None``: hands on throughout.
    """

    ref: np.ndarray
    k_scale: np.ndarray
    speed: np.ndarray
    hands: np.ndarray | None = None


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """A named scenario: a duration and a function of time giving its :class:`Profile`."""

    name: str
    duration: float
    description: str
    profile: Callable[[np.ndarray], Profile]
    hands_off: tuple[tuple[float, float], ...] = ()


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


def _paper(t: np.ndarray) -> Profile:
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


def _parking(t: np.ndarray) -> Profile:
    # Standstill: lock to lock at parking speed, the highest rack forces an
    # EPS sees, with the largest boost.
    ref = _min_jerk(
        t, [(0.0, 0.0), (0.5, 0.0), (3.0, 300.0), (4.0, 300.0), (8.0, -300.0), (9.0, -300.0), (11.5, 0.0)]
    )
    k_scale = np.full_like(t, 2.0)
    speed = np.zeros_like(t)
    return Profile(ref=ref, k_scale=k_scale, speed=speed)


def _lane_change(t: np.ndarray) -> Profile:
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


# The release test's hands-off windows [s]: the driver lets go at each start and takes the wheel again at each end.
_RELEASES = ((3.0, 5.0), (7.5, 9.5), (13.0, 15.0))


def _release(t: np.ndarray) -> Profile:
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
    for a, b in _RELEASES:
        hands[(t >= a) & (t < b)] = 0.0
    return Profile(ref=ref, k_scale=np.ones_like(t), speed=np.full_like(t, 60 / 3.6), hands=hands)


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            name="paper",
            duration=22.0,
            description="section IV of the paper: manoeuvre, hold with rising tyre stiffness, zigzag",
            profile=_paper,
        ),
        Scenario(
            name="parking",
            duration=12.0,
            description="lock to lock at standstill: high rack force, high boost",
            profile=_parking,
        ),
        Scenario(
            name="lane_change",
            duration=12.0,
            description="double lane change and a quick zigzag at 100 km/h: low boost",
            profile=_lane_change,
        ),
        Scenario(
            name="release",
            duration=16.0,
            description="release tests at 60 km/h: steer, let go of the wheel, take it again (calibration of J_s, d_s)",
            profile=_release,
            hands_off=_RELEASES,
        ),
    )
}
