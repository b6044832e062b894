"""The cooperative team reward.

Every agent receives the same reward each step:

    r_t = progress_weight * (V(b_t) - V(b_{t-1}))  -  collision_penalty * (new robot-robot contacts this step)
          - proximity_penalty * C(b_t)  +  success_bonus * [episode terminated by success this step]

with the potential ``V(b) = sum_{i<j} min(margin_ij(b), 0) / rho`` (total violation of the goal constraints in units
of rho; 0 when realized). The progress term is potential-based, so it rewards moving towards the goal without
changing which policies are optimal.

The closeness ``C(b) = sum_{i<j} clip((2 r + proximity_margin - d_ij) / proximity_margin, 0, 1)`` (r the body
radius, d_ij the centre distance) grows from 0 at ``proximity_margin`` of clearance to 1 per pair in contact: a dense
signal to keep clear, where the contact penalty only counts the rare contact begins. Its weight defaults to 0.
"""

from __future__ import annotations

import numpy as np


def _value(x: np.ndarray) -> float | np.ndarray:
    # one env: a float; the K teams of a batched env: an array (K,)
    return float(x) if np.ndim(x) == 0 else x


def violation_potential(margins: np.ndarray, rho: float) -> float | np.ndarray:
    """``V = sum min(margin, 0) / rho`` over pairs; margins ``(P,)`` (or ``(K, P)`` -> ``(K,)``)."""
    return _value(np.minimum(margins, 0.0).sum(axis=-1) / rho)


def closeness(pair_distances: np.ndarray, contact_distance: float, margin: float) -> float | np.ndarray:
    """``C = sum clip((contact_distance + margin - d) / margin, 0, 1)`` over pair centre distances ``(P,)`` (or
    ``(K, P)`` -> ``(K,)``)."""
    return _value(np.clip((contact_distance + margin - pair_distances) / margin, 0.0, 1.0).sum(axis=-1))


def team_reward(prev_margins: np.ndarray, margins: np.ndarray, rho: float, new_contacts, success,
                progress_weight: float, collision_penalty: float, success_bonus: float,
                proximity_penalty: float = 0.0, close=0.0) -> float | np.ndarray:
    """The shared reward of one step (see the module docstring); ``close`` is :func:`closeness` of the step. Team
    arrays broadcast: margins ``(K, P)``, new_contacts, success and close ``(K,)`` -> ``(K,)``."""
    progress = violation_potential(margins, rho) - violation_potential(prev_margins, rho)
    return _value(progress_weight * progress - collision_penalty * np.asarray(new_contacts)
                  - proximity_penalty * np.asarray(close) + success_bonus * np.asarray(success, dtype=float))
