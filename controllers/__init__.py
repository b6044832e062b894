"""Policies for minik: the analytic realization law and baselines, behind one ``Controller`` protocol.

``make_controller("law:k=3")`` builds a registered controller from a spec; see :mod:`controllers.base`.
"""

from controllers.base import Controller, available, make_controller, register
from controllers.law import RealizationLaw
from controllers.random_policy import RandomController

__all__ = ["Controller", "RandomController", "RealizationLaw", "available", "make_controller", "register"]
