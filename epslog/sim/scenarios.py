"""The simulated test scenarios, declared once: one :class:`Scenario` entry each.

The command line's ``--scenario`` choices, the simulator's dispatch and the
release windows a simulated log carries all read :data:`SCENARIOS`.  Each
scenario is a reference wheel angle for the driver, a tyre stiffness profile
and a vehicle speed (which sets the boost gain), computed by its profile
function in :mod:`.profiles`; ``paper`` reproduces section IV of the paper,
the others are manoeuvres a calibration engineer runs on a testbed.  A new
scenario is its profile function and one entry here.

Standard library only: an entry names its profile as a ``"module:function"``
string, so that the command line builds its choices without loading numpy.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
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
    """A named scenario: a duration and a function of time giving its :class:`~.profiles.Profile`.

    Attributes
    ----------
    name : str
        What ``--scenario`` takes.
    duration : float
        Its length [s]; a longer simulation repeats it.
    description : str
        One line for help texts.
    profile : str
        ``"module:function"`` of ``function(t) -> Profile``, ``t`` the sample times [s], shape (n,).
    hands_off : tuple of (float, float)
        The windows [s] where the driver's hands are off the wheel.
    """

    name: str
    duration: float
    description: str
    profile: str
    hands_off: tuple[tuple[float, float], ...] = ()

    def profile_at(self, t: np.ndarray) -> Profile:
        """What the scenario prescribes at the sample times ``t`` [s]."""
        module, _, name = self.profile.partition(":")
        return getattr(importlib.import_module(module), name)(t)


# The release test's hands-off windows [s]: the driver lets go at each start and takes the wheel again at each end.
RELEASES = ((3.0, 5.0), (7.5, 9.5), (13.0, 15.0))


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            name="paper",
            duration=22.0,
            description="section IV of the paper: manoeuvre, hold with rising tyre stiffness, zigzag",
            profile="epslog.sim.profiles:paper",
        ),
        Scenario(
            name="parking",
            duration=12.0,
            description="lock to lock at standstill: high rack force, high boost",
            profile="epslog.sim.profiles:parking",
        ),
        Scenario(
            name="lane_change",
            duration=12.0,
            description="double lane change and a quick zigzag at 100 km/h: low boost",
            profile="epslog.sim.profiles:lane_change",
        ),
        Scenario(
            name="release",
            duration=16.0,
            description="release tests at 60 km/h: steer, let go of the wheel, take it again (calibration of J_s, d_s)",
            profile="epslog.sim.profiles:release",
            hands_off=RELEASES,
        ),
    )
}
