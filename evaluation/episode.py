"""One episode of one controller in one environment, and the record of what happened.

Controllers see only their observations; every metric here comes from the environment's true state, read through
the env's public read-only API only (``true_poses()``, ``contacts()``, ``wall_contacts()``, ``known_matrix()``,
``estimated_views()``, ``estimate_errors()`` and public attributes; see the ``minik_env.env`` card), so a wrapped env
that forwards attributes runs too.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field

import numpy as np

from controllers.base import gave_up, receive_messages, send_messages
from minik_env.env import MinikParallelEnv


@dataclass
class EpisodeRecord:
    """Metrics of one episode (the per-episode schema of ``results.json``; later versions only add fields).

    ``extra`` holds ``truncated``, and only where they apply ``infeasible`` (why the goal cannot be realized, from
    ``Task.infeasibility()``), ``gave_up`` (why the controller stopped, e.g. the planner's "no configuration
    found") and ``unconnected`` (an episode that was not realized while some robot still did not know some other:
    how much of the team was known at the end, and whether ``connect_limit_s`` ended it).
    """

    realized: bool  # terminated by success: realized at the true positions and held for hold_steps
    time_to_first_realize: float | None  # s, first time the goal held at the true positions
    time_to_realize: float | None  # s, time of success (end of the hold)
    steps: int
    sim_time: float  # s
    path_length: list[float]  # m, per robot
    collisions: int  # robot-robot contact begins, all pairs
    wall_contacts: int
    min_separation: float  # m, smallest centre distance over the episode
    final_satisfied_fraction: float  # fraction of goal pairs satisfied at the end
    estimate_error: float | None  # m, median placement error at the end (on-board sensing)
    estimate_error_max: float | None
    realized_on_estimates_not_truth: bool  # every robot's estimates satisfy the goal, the true positions do not
    known_fraction: float  # fraction of ordered pairs (i, j), i != j, in which i knows j at the end (oracle: 1)
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class EpisodeTrace:
    """What an episode leaves for plots: true poses ``(T + 1, N, 3)``, estimate errors over time, frames."""

    trajectory: np.ndarray
    times: np.ndarray
    estimate_error: np.ndarray  # (T + 1,) median placement error (NaN where not applicable)
    frames: list[np.ndarray]


def start_episode(env: MinikParallelEnv, controller, *, seed: int | None = None, initial_poses=None) -> dict:
    """Reset ``env`` (``seed``; ``initial_poses`` ``(N, 2)`` or ``(N, 3)``, or None for random starts) and then
    ``controller`` on its ``team_spec()``; returns the first observations."""
    options = {"initial_poses": initial_poses} if initial_poses is not None else None
    observations, _ = env.reset(seed=seed, options=options)
    controller.reset(env.team_spec())
    return observations


def step_episode(env: MinikParallelEnv, controller, observations: dict) -> Iterator[tuple[dict, dict, dict]]:
    """Step ``controller`` in ``env`` from ``observations`` until the episode ends, its messages routed through
    ``env.comm``; yields ``(terminations, truncations, infos)`` after every step, so that a caller can read the env
    between steps (or stop early) while every episode is stepped the one way."""
    while env.agents:
        actions = controller(observations)
        send_messages(controller, env.comm)  # what the robots broadcast goes through the env's link
        observations, _, terms, truncs, infos = env.step(actions)
        receive_messages(controller, infos)
        yield terms, truncs, infos


def run_episode(env: MinikParallelEnv, controller, *, seed: int | None = None, initial_poses=None,
                record_frames: bool = False, frame_every: int = 5, progress=None) -> tuple[EpisodeRecord, EpisodeTrace]:
    """Run ``controller`` in ``env`` until termination or truncation.

    Args:
        env: a minik ``MinikParallelEnv``, or a wrapper that forwards its public attributes.
        controller: object with ``reset(spec)`` (it gets ``env.team_spec()``) and ``__call__(observations)``; its
            messages (``outbox()``, ``inbox(...)``, see ``controllers.base``) go through ``env.comm``.
        seed: reset seed (random starts, sensor noise).
        initial_poses: ``(N, 2)`` or ``(N, 3)`` start poses, or None for random starts.
        record_frames: keep an RGB frame every ``frame_every`` steps (for a GIF).
        progress: optional callable ``progress(step, max_steps, realized_now)`` called every step.
    """
    observations = start_episode(env, controller, seed=seed, initial_poses=initial_poses)
    poses = [env.true_poses()]
    errors = [_median_error(env)]
    frames = [env.render_frame()] if record_frames else []
    terminated = truncated = False
    infos: dict[str, dict] = {}
    for terms, truncs, infos in step_episode(env, controller, observations):  # noqa: B007 (infos: read after)
        terminated, truncated = any(terms.values()), any(truncs.values())
        poses.append(env.true_poses())
        errors.append(_median_error(env))
        if record_frames and (env.step_count % frame_every == 0 or not env.agents):
            frames.append(env.render_frame())
        if progress is not None:
            progress(env.step_count, env.config.max_steps, env.realized)
    trajectory = np.stack(poses)
    final_errors = env.estimate_errors()
    finite = final_errors[np.isfinite(final_errors)] if final_errors is not None else np.array([])
    satisfied = env.task.satisfied(trajectory[-1, :, :2])
    record = EpisodeRecord(
        realized=bool(terminated),
        time_to_first_realize=env.time_first_realized,
        time_to_realize=env.time if terminated else None,
        steps=env.step_count,
        sim_time=env.time,
        path_length=[float(x) for x in env.path_length],
        collisions=int(np.triu(env.contacts(), 1).sum()),
        wall_contacts=int(env.wall_contacts().sum()),
        min_separation=float(env.min_separation),
        final_satisfied_fraction=float(satisfied.mean()),
        estimate_error=float(np.median(finite)) if finite.size else None,
        estimate_error_max=float(finite.max()) if finite.size else None,
        realized_on_estimates_not_truth=bool(_realized_on_estimates(env) and not env.realized),
        known_fraction=_known_fraction(env),
        extra={"truncated": bool(truncated)},
    )
    # only for the episodes they concern, so that every other record keeps its fields
    infeasible = env.task.infeasibility()
    if infeasible is not None:
        record.extra["infeasible"] = infeasible  # the goal cannot be realized (minik_env.task.infeasibility)
    if not terminated and record.known_fraction is not None and record.known_fraction < 1.0:
        ended = (" (ended by connect_limit_s)" if any(i.get("end_reason") == "unconnected" for i in infos.values())
                 else "")
        record.extra["unconnected"] = (f"the team never connected: {record.known_fraction:.0%} of the robot pairs "
                                       f"known after {env.time:.0f} s{ended}")
    reason = gave_up(controller)
    if reason is not None:
        record.extra["gave_up"] = reason  # the controller stopped: "no configuration found" (the planner)
    times = np.arange(len(trajectory)) * env.config.dt
    return record, EpisodeTrace(trajectory, times, np.array(errors), frames)


def _median_error(env: MinikParallelEnv) -> float:
    errors = env.estimate_errors()
    if errors is None:
        return math.nan
    finite = errors[np.isfinite(errors)]
    return float(np.median(finite)) if finite.size else math.nan


def _known_fraction(env: MinikParallelEnv) -> float:
    known = env.known_matrix()
    n = env.task.n
    return float((known.sum() - np.trace(known)) / (n * (n - 1)))


def _realized_on_estimates(env: MinikParallelEnv) -> bool:
    """Whether every robot's own estimated configuration (its ego view) satisfies the goal."""
    if not env.known_matrix().all():
        return False
    views = env.estimated_views()  # (N, N, 2), own position at the origin
    return all(env.task.is_realized(view) for view in views)
