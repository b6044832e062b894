"""The analytic realization law (navigation function with slack variables) as a decentralised controller."""

from __future__ import annotations

import warnings
from typing import Literal

import numpy as np

from controllers.base import check_bool, check_number, register, to_action
from controllers.mapping import MAPPINGS, to_unicycle
from controllers.navigation import (
    REFERENCE_K,
    exponent_bound,
    initial_slacks,
    least_exponent,
    navigation_gradient,
    realized_from_pair_d2,
    slack_step,
)
from minik_env.observation import unpack_all
from minik_env.spec import TeamSpec


@register("law")
class RealizationLaw:
    """Each robot descends phi = gamma / (gamma^k + beta)^(1/k) from its own observation (controllers.navigation).

    Arguments
        k: navigation exponent (reference: 6), or ``"auto"``: the larger of 6 and
            :func:`controllers.navigation.least_exponent` (N), the smallest k above N (N - 1) / 4. Below that
            bound phi falls as the team spreads, so far from the goal -grad phi drives the robots apart (from 6
            robots on, k = 6 is below it: a team that starts spread out flies into the walls), and at it the way
            depends on the goal; a numeric k at or below it is run as given, with a UserWarning at reset.
            ``"auto"`` is 6 for N <= 5, so there it is the reference law.
        v_max, omega_max: speed limits of the law in m/s and rad/s; None takes the spec's. Actions are
            normalised by the spec's limits, so a smaller value here makes the law slower.
        mapping: ``"heading"`` (reference: v = v_max cos(delta), omega = omega_max sin(delta), delta the angle of
            -grad phi in the ego frame; backs up when delta is beyond pi/2) or ``"near_identity"`` (look-ahead point
            driven with velocity v_max * unit(-grad phi)) or ``"reversible"`` (forwards or backwards, whichever end
            faces -grad phi; the planner's); see controllers.mapping.
        eta_dt: Euler step of the slack dynamics eta' = -d phi / d eta; None takes the spec's dt (reference:
            0.1 s). The true, unscaled slack gradient is integrated, as in the reference: it is about 1e-13 away from
            the goal, so the slacks keep their initial values (rho -+ rho_ij) until the robots are near the goal,
            where phi leaves 1 and they adapt (see controllers.navigation).
        stop_when_realized: reference behaviour after realization: once the robot's own estimate of the whole
            configuration has realized the goal for ``hold_s`` seconds (hold_s / dt consecutive calls), it
            outputs zero; it resumes the moment its estimate is no longer realized (the reference stops for good).
        hold_s: that hold time (reference: 10 s).
        look_ahead: look-ahead distance of the near-identity mapping, m.

    Numbers must be finite (no bools): k (or ``"auto"``), look_ahead, and v_max, omega_max, eta_dt when given,
    > 0; hold_s >= 0; stop_when_realized True or False.

    Reads at ``reset(spec)`` (a :class:`minik_env.spec.TeamSpec`): A, rho, collision_distance, the agents (robot
    index = position), v_max, omega_max, dt and the observation layout. Reads at each call: every agent's own
    observation only, through ``minik_env.observation.unpack`` (positions of all robots in its ego body frame, own
    heading 0 there, and the known flags).

    Keeps, per robot: its own slack matrix (``eta[i]``, (N, N), integrated from its own view only, made at the
    robot's first call) and the number of consecutive calls at which its estimate was realized
    (``realized_steps``).

    Per call, for every agent present: if some other robot is unknown in its observation the robot outputs zero,
    its slacks are frozen and its hold counter restarts (discovery is another component's job); otherwise it
    evaluates the whole gradient of phi from its own view (one vectorised evaluation for all agents), uses its own
    row as the motion direction, updates its slacks, and maps the direction to (v, omega). Observations are
    float32, so near symmetric configurations the outcome depends on their rounding (the reference is just as
    sensitive).
    """

    def __init__(self, k: float | Literal["auto"] = REFERENCE_K, v_max: float | None = None,
                 omega_max: float | None = None, mapping: str = "heading", eta_dt: float | None = None,
                 stop_when_realized: bool = True, hold_s: float = 10.0, look_ahead: float = 0.1) -> None:
        if mapping not in MAPPINGS:
            raise ValueError(f"mapping must be one of {list(MAPPINGS)}, got {mapping!r}")
        # finite and positive: k=inf would freeze the robots, a negative v_max drive them away from the goal
        if isinstance(k, str) and k != "auto":
            raise ValueError(f"k must be a finite number > 0 or 'auto', got {k!r}")
        self.k = k if k == "auto" else check_number("k", k, low=0.0, strict=True)
        check_number("v_max", v_max, low=0.0, strict=True, none=True)
        check_number("omega_max", omega_max, low=0.0, strict=True, none=True)
        check_number("eta_dt", eta_dt, low=0.0, strict=True, none=True)
        self.v_max, self.omega_max = v_max, omega_max
        self.mapping = mapping
        self.eta_dt = eta_dt
        self.stop_when_realized = check_bool("stop_when_realized", stop_when_realized)
        self.hold_s = check_number("hold_s", hold_s, low=0.0)
        self.look_ahead = check_number("look_ahead", look_ahead, low=0.0, strict=True)

    def reset(self, spec: TeamSpec) -> None:
        self._A = spec.adjacency
        self._n = spec.n
        self._rho = spec.rho
        self._rho_ij = spec.collision_distance
        self._k = max(REFERENCE_K, least_exponent(self._n)) if self.k == "auto" else self.k
        bound = exponent_bound(self._n)
        if self._k <= bound:
            warnings.warn(f"law: k = {self._k:g} is at most N (N - 1) / 4 = {bound:g} for {self._n} robots: far from "
                          f"the goal phi does not rise towards 1 as the team spreads, so the law may drive a "
                          f"spread-out team apart (law:k=auto takes k = {least_exponent(self._n)})", stacklevel=2)
        self._index = spec.index
        self._layout = spec.layout
        self._env_v_max, self._env_omega_max = spec.v_max, spec.omega_max
        self._v = self._env_v_max if self.v_max is None else float(self.v_max)
        self._omega = self._env_omega_max if self.omega_max is None else float(self.omega_max)
        self._eta_dt = spec.dt if self.eta_dt is None else float(self.eta_dt)
        self._hold_steps = int(round(self.hold_s / spec.dt))
        self._initial_eta = initial_slacks(self._A, self._rho, self._rho_ij)  # (N, N)
        # robot -> its (N, N) slacks, made at its first call: a team runs one instance per robot, so each holds one
        self.eta: dict[int, np.ndarray] = {}
        self.realized_steps = np.zeros(self._n, dtype=int)  # (N,)

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if not observations:
            return {}
        batch = unpack_all(observations, self._index, self._layout)
        names, idx = batch.names, batch.index  # (M,) agents present and their robot indices
        sees_all = batch.known.all(axis=1)  # (M,)
        self.realized_steps[idx[~sees_all]] = 0
        for i in idx:  # a robot's slacks start at the initial ones at its first call (copied once, not per call)
            if int(i) not in self.eta:
                self.eta[int(i)] = self._initial_eta.copy()
        own = np.zeros((idx.size, 2))  # (M, 2) own row of unit(-grad phi), ego frame; zero: the robot waits
        holding = np.zeros(idx.size, dtype=bool)  # (M,)
        if sees_all.any():  # the rest wait (zero command, slacks frozen): no gradient is evaluated for them
            moving_idx = idx[sees_all]  # (K,)
            eta = np.stack([self.eta[int(i)] for i in moving_idx])  # (K, N, N)
            # rel (K, N, 2): everyone in each agent's ego frame
            nav = navigation_gradient(batch.rel[sees_all], eta, self._A, self._rho, self._rho_ij, self._k)
            own[sees_all] = nav.direction[np.arange(moving_idx.size), moving_idx]
            for i, new in zip(moving_idx, slack_step(eta, nav.grad_eta, self._eta_dt)):
                self.eta[int(i)] = new
            realized = realized_from_pair_d2(nav.pair_d2, self._A, self._rho)  # (K,) on its own estimate
            self.realized_steps[moving_idx] = np.where(realized, self.realized_steps[moving_idx] + 1, 0)
            holding[sees_all] = self.stop_when_realized & (self.realized_steps[moving_idx] > self._hold_steps)

        # the heading mapping reads the direction alone: given ``own`` itself, as ever, its bits (and the law's
        # episodes) stay the same; a scaled copy rounds differently
        velocity = own if self.mapping == "heading" else own * self._v
        v, omega = to_unicycle(self.mapping, velocity, self._v, self._omega, self.look_ahead)
        moving = sees_all & ~holding
        actions = to_action(np.where(moving, v, 0.0), np.where(moving, omega, 0.0),
                            self._env_v_max, self._env_omega_max)  # (M, 2)
        return {name: actions[m] for m, name in enumerate(names)}
