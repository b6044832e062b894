"""The cooperative team reward.

Every agent receives the same reward each step:

    r_t = progress_weight * (V(b_t) - V(b_{t-1}))  -  collision_penalty * (new robot-robot contacts this step)
          + success_bonus * [episode terminated by success this step]

with the potential ``V(b) = sum_{i<j} min(margin_ij(b), 0) / rho`` (total violation of the goal constraints in units
of rho; 0 when realized). The progress term is potential-based, so it rewards moving towards the goal without
changing which policies are optimal.
"""

from __future__ import annotations

import numpy as np


def violation_potential(margins: np.ndarray, rho: float) -> float:
    """``V = sum min(margin, 0) / rho`` over pairs; margins ``(P,)``."""
    return float(np.minimum(margins, 0.0).sum() / rho)


def team_reward(prev_margins: np.ndarray, margins: np.ndarray, rho: float, new_contacts: int, success: bool,
                progress_weight: float, collision_penalty: float, success_bonus: float) -> float:
    """The shared reward of one step (see the module docstring)."""
    progress = violation_potential(margins, rho) - violation_potential(prev_margins, rho)
    return progress_weight * progress - collision_penalty * new_contacts + success_bonus * float(success)
