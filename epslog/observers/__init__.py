"""The paper's three super-twisting observers: gains, compiled kernels, the estimate pass."""

from .gains import Gains, observer_gains
from .run import METHODS, Estimates, estimate, iter_estimate, iter_observers, run_observers

__all__ = ["Gains", "observer_gains", "METHODS", "Estimates", "estimate", "iter_estimate", "iter_observers", "run_observers"]
