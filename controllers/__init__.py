"""Policies for minik: the analytic realization law and baselines, behind one ``Controller`` protocol.

``make_controller("law:k=3")`` builds a registered controller from a spec; see :mod:`controllers.base`.
Importing this package registers every controller module below.
"""

from controllers.base import Controller, available, make_controller, register, with_discovery
from controllers.discovery import Discovery
from controllers.law import RealizationLaw
from controllers.planner import RelabelPlanner
from controllers.ppo import PPOController
from controllers.random_policy import RandomController, StopController
from controllers.safety import SafetyFilter

__all__ = ["Controller", "Discovery", "PPOController", "RandomController", "RealizationLaw", "RelabelPlanner",
           "SafetyFilter", "StopController", "available", "make_controller", "register", "with_discovery"]
