"""Learning methods as plugins of the trainer: one module per method, registered by name (``algo.name``).

    from uvpn_rl.trainers.methods import Method, LossEntry, register_method

A new method subclasses :class:`Method` (or a shipped one), declares its loss entries, the head that collects
and the policies it reports, and registers itself; ``examples/custom_method.py`` shows one.
"""

from .base import METHODS, LossEntry, Method, get_method, register_method
from .gred import GRED
from .uvpn import UVPN, calibrate_metric

__all__ = ["Method", "LossEntry", "METHODS", "register_method", "get_method", "UVPN", "GRED", "calibrate_metric"]
