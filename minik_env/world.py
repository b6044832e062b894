"""Top-down pymunk physics of N differential-drive robots (metres, seconds, no gravity).

Model
-----
Each robot is a dynamic disc (radius ``config.radius``, mass 1.5 kg). Its motors are modelled as in pymunk's
top-down "tank" example: a kinematic *control body* per robot is given the commanded velocity, and two
constraints with ``max_bias = 0`` pull the robot's velocity towards it with bounded effort:

- a ``PivotJoint`` at the robot centre (bounded ``max_force``) ties the robot's linear velocity to the control
  body's. It resists sideways motion as well, which is the no-slip constraint of a differential drive;
- a ``GearJoint`` (bounded ``max_force``, a torque) ties the yaw rate.

Why this and not setting the robot velocities directly: with joints, the motors are ordinary constraints that the
solver balances against the contact constraints in the same iterations, so robots push one another with finite
force and the contact solver, not the controller, decides where they end up; they cannot be driven through one
another. ``max_bias = 0`` makes the joints velocity-only, so they never drag a robot back to where the control
body "thinks" it is after a collision.

The motor limits are set from the config so that a robot can reverse from full speed within one substep
(``2 * v_max`` and ``2 * omega_max`` per substep, with a factor 2 margin). In free space the joints are therefore
never saturated and the constraints are solved exactly: the robot follows the command with no lag.

Free-space motion is the exact unicycle. In each substep ``h`` with constant ``(v, omega)`` the exact arc moves the
robot along the chord at angle ``theta + omega h / 2``, of length ``v h sinc(omega h / 2)``; pymunk integrates
positions with a constant velocity over the substep, so commanding that chord velocity (from the robot's actual
heading at the start of the substep) reproduces the arc to rounding error, whatever the number of substeps.

Pending motion: Chipmunk's ``space.step(h)`` first moves every body with its current velocity and only then
detects contacts and solves the new velocities (motors and contacts together). The velocity solved in the last
substep of a control step is therefore the motion of that substep, already decided but not yet applied. The world
reports poses *including* it, ``position + velocity h`` and ``angle + angular_velocity h``: that is exactly where
the shapes will be when contacts are next detected, and it makes a control step contain precisely ``substeps``
substeps of the current command (otherwise every step would lag one substep, about 2 mm at full speed).

``body_velocities`` inverts the same arc over the whole control step: the yaw rate is the heading change over
``dt``, and the forward speed is the displacement along the chord direction divided by ``dt sinc(dtheta / 2)``.
Sideways displacement (being pushed) is not seen, as with wheel encoders. In free space, integrating these
values with the exact arc (``minik_env.odometry``) gives back the true motion.

Contacts: ``space.on_collision(..., begin=..., separate=...)`` counts contact begins, per robot pair and per robot
with the arena walls (static segments whose inner faces lie on ``config.arena``). A persisting contact is one
begin. The solver can open a touching pair for a single substep (e.g. two robots sliding past each other, at the
point where the contact normal turns sideways), which pymunk reports as separate + begin; a begin is therefore
only counted when the pair had been apart for longer than one control step (``config.substeps`` substeps).

Determinism: ``reset`` builds a fresh space, adding bodies in index order, so equal inputs give bitwise equal
outputs, including across resets.

Teams (``World(n, config, teams=...)``, what :class:`minik_env.batch.BatchedEnv` steps): robots of different teams
share the space but never touch (pymunk collision categories, one bit per team: at most ``MAX_TEAMS``); the walls
hold every team. ``replace(team, poses)`` starts one team afresh (new bodies, motors and counters, as ``reset``
builds them) while the others go on. A team's motion is that of a world of its robots alone to the bit while no
robot touches another or a wall: each robot's motors are independent constraints. With contacts the solver visits
a team's contacts in an order that the other teams' shapes can change, so trajectories may differ in rounding.
"""

from __future__ import annotations

import numpy as np
import pymunk
import pymunk.batch

from minik_env.config import EnvConfig
from minik_env.geometry import wrap_angle

ROBOT_MASS = 1.5  # kg
ROBOT_FRICTION = 0.5
WALL_FRICTION = 0.5
WALL_RADIUS = 0.05  # m, half thickness of the wall segments
COLLISION_SLOP = 1e-3  # m; pymunk's default 0.1 is meant for pixel units
SOLVER_ITERATIONS = 20
MOTOR_MARGIN = 2.0  # motor effort / effort needed to reverse full speed in one substep

_ROBOT = 1
_WALL = 2
MAX_TEAMS = 32  # pymunk's collision categories are 32 bits: one per team

# Read and written for every body of the space at once (pymunk.batch), instead of one Python attribute at a time:
# per substep, the robots' headings and yaw rates, and the control bodies' velocities.
_FIELDS = pymunk.batch.BodyFields
_STATE_FIELDS = _FIELDS.POSITION | _FIELDS.ANGLE | _FIELDS.VELOCITY | _FIELDS.ANGULAR_VELOCITY
_STATE_LAYOUT = pymunk.batch.get_body_layout(_STATE_FIELDS)
_X = _STATE_LAYOUT[_FIELDS.POSITION][0]
_ANGLE = _STATE_LAYOUT[_FIELDS.ANGLE][0]
_V = _STATE_LAYOUT[_FIELDS.VELOCITY][0]
_OMEGA = _STATE_LAYOUT[_FIELDS.ANGULAR_VELOCITY][0]


class _ContactLog:
    """Contact counters of one episode.

    A fresh log per space: a discarded space may still call ``separate`` when it is garbage-collected, and those
    late calls must land in its own, forgotten log.
    """

    def __init__(self, n: int, debounce: int):
        self.substep = 0
        self.debounce = debounce
        self.new = np.zeros((n, n), dtype=np.int64)
        self.total = np.zeros((n, n), dtype=np.int64)
        self.walls = np.zeros(n, dtype=np.int64)
        never = -(debounce + 1)
        self.robot_apart_since = np.full((n, n), never, dtype=np.int64)
        self.wall_apart_since = np.full((n, 4), never, dtype=np.int64)

    def robot_begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data) -> None:
        i, j = (shape.robot_index for shape in arbiter.shapes)
        if self.substep - self.robot_apart_since[i, j] > self.debounce:
            self.new[i, j] += 1
            self.new[j, i] += 1

    def robot_separate(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data) -> None:
        i, j = (shape.robot_index for shape in arbiter.shapes)
        self.robot_apart_since[i, j] = self.robot_apart_since[j, i] = self.substep

    def wall_begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data) -> None:
        robot, wall = arbiter.shapes
        if self.substep - self.wall_apart_since[robot.robot_index, wall.wall_index] > self.debounce:
            self.walls[robot.robot_index] += 1

    def wall_separate(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data) -> None:
        robot, wall = arbiter.shapes
        self.wall_apart_since[robot.robot_index, wall.wall_index] = self.substep


class World:
    """Physics of ``n`` robots. Call :meth:`reset` before :meth:`step`.

    teams: ``(n,)`` team of each robot, integers in ``[0, MAX_TEAMS)``; robots of different teams never touch
    (default: one team).
    """

    def __init__(self, n: int, config: EnvConfig, teams: np.ndarray | None = None):
        if not (isinstance(n, (int, np.integer)) and n >= 1):
            raise ValueError(f"n must be an integer >= 1, got {n!r}")
        self.n = int(n)
        self.config = config
        teams = np.zeros(self.n, dtype=int) if teams is None else np.asarray(teams)
        if (teams.shape != (self.n,) or not np.issubdtype(teams.dtype, np.integer) or teams.min() < 0
                or teams.max() >= MAX_TEAMS):
            raise ValueError(f"teams must be {self.n} integers in [0, {MAX_TEAMS}), got {teams!r}")
        self.teams = teams.astype(int)
        self._h = config.dt / config.substeps
        self._moment = pymunk.moment_for_circle(ROBOT_MASS, 0.0, config.radius)
        self._max_force = MOTOR_MARGIN * ROBOT_MASS * 2.0 * config.v_max / self._h
        self._max_torque = MOTOR_MARGIN * self._moment * 2.0 * config.omega_max / self._h
        self._space: pymunk.Space | None = None
        self._bodies: list[pymunk.Body] = []
        self._controls: list[pymunk.Body] = []
        self._parts: list[tuple] = []  # per robot: what the space holds of it (body, shape, control, motors)
        self._contacts = _ContactLog(self.n, config.substeps)
        self._poses = np.zeros((self.n, 3))
        self._velocities = np.zeros((self.n, 2))
        self._make_batch_buffers()

    def _make_batch_buffers(self) -> None:
        # C arrays that pymunk.batch reads into and writes from: made once per World and reused at every reset
        # (pymunk never frees a Buffer's arrays); bound to the space of each reset by _bind_batch
        self._state_buffer = pymunk.batch.Buffer()
        self._velocity_buffer = pymunk.batch.Buffer()
        self._velocity_records: np.ndarray | None = None  # (bodies, 2), the velocity buffer's storage
        self._spin_buffer = pymunk.batch.Buffer()
        self._spin_records: np.ndarray | None = None  # (bodies,), the angular velocity buffer's storage

    def _bind_batch(self) -> None:
        """Rows of the robots and of their control bodies in the space's own body order, and the kept view of the
        state buffer (after every reset, and after unpickling)."""
        buffer = self._state_buffer
        buffer.clear()
        pymunk.batch.get_space_bodies(self._space, _STATE_FIELDS | _FIELDS.BODY_ID, buffer)
        row = {body_id: k for k, body_id in enumerate(memoryview(buffer.int_buf()).cast("P"))}
        self._robot_rows = np.array([row[b.id] for b in self._bodies])  # (N,)
        self._control_rows = np.array([row[c.id] for c in self._controls])  # (N,)
        # A view of the buffer's array, kept: every later read refills the same number of records into it (the
        # array only reallocates when it grows; _read_poses checks it), so the view stays valid and current.
        self._state = np.frombuffer(buffer.float_buf(), dtype=np.float64).reshape(-1, _STATE_LAYOUT.float_stride)
        if self._velocity_records is None or len(self._velocity_records) != len(row):
            self._velocity_records = np.zeros((len(row), 2))  # written in place and set every substep
            self._velocity_buffer.set_float_buf(self._velocity_records.reshape(-1))
            self._spin_records = np.zeros(len(row))  # written in place and set every step
            self._spin_buffer.set_float_buf(self._spin_records)

    def __getstate__(self) -> dict:
        # the batch buffers are C memory (not picklable) and the view points into them: rebuilt on unpickling
        state = self.__dict__.copy()
        for name in ("_state_buffer", "_velocity_buffer", "_velocity_records", "_spin_buffer", "_spin_records",
                     "_state"):
            state.pop(name, None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._make_batch_buffers()
        if self._space is not None:
            self._bind_batch()

    # ------------------------------------------------------------------ state
    def reset(self, poses: np.ndarray) -> None:
        """Place the robots exactly at ``poses`` (N, 3), at rest, with all contact counters at zero."""
        poses = np.asarray(poses, dtype=np.float64)
        if poses.shape != (self.n, 3):
            raise ValueError(f"poses must have shape ({self.n}, 3), got {poses.shape}")
        if not np.all(np.isfinite(poses)):
            raise ValueError(f"poses must be finite, got non-finite rows {np.flatnonzero(~np.isfinite(poses).all(1))}")

        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.collision_slop = COLLISION_SLOP
        space.iterations = SOLVER_ITERATIONS
        self._parts = [self._robot(i, pose) for i, pose in enumerate(poses)]
        for parts in self._parts:
            space.add(*parts)
        self._bodies = [parts[0] for parts in self._parts]
        self._controls = [parts[2] for parts in self._parts]
        if self.config.arena is not None:
            space.add(*self._walls(space.static_body, self.config.arena))
        log = _ContactLog(self.n, self.config.substeps)
        space.on_collision(_ROBOT, _ROBOT, begin=log.robot_begin, separate=log.robot_separate)
        space.on_collision(_ROBOT, _WALL, begin=log.wall_begin, separate=log.wall_separate)
        self._space, self._contacts = space, log
        self._bind_batch()
        self._velocities = np.zeros((self.n, 2))
        self._poses = self._read_poses()

    def _robot(self, i: int, pose: np.ndarray) -> tuple:
        """Robot i at ``pose`` (3,) at rest: body, shape, control body, pivot and gear (the order space.add takes)."""
        x, y, theta = pose
        body = pymunk.Body(ROBOT_MASS, self._moment)
        body.position = (float(x), float(y))
        body.angle = float(theta)
        shape = pymunk.Circle(body, self.config.radius)
        shape.friction = ROBOT_FRICTION
        shape.elasticity = 0.0
        shape.collision_type = _ROBOT
        shape.robot_index = i
        team_bit = 1 << int(self.teams[i])
        shape.filter = pymunk.ShapeFilter(categories=team_bit, mask=team_bit)  # walls keep every category
        control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        control.position = body.position
        control.angle = body.angle
        pivot = pymunk.PivotJoint(control, body, (0.0, 0.0), (0.0, 0.0))
        pivot.max_bias = 0.0  # velocity-only: never pull the robot back after a collision
        pivot.max_force = self._max_force
        gear = pymunk.GearJoint(control, body, 0.0, 1.0)
        gear.max_bias = 0.0
        gear.max_force = self._max_torque
        return body, shape, control, pivot, gear

    def replace(self, team: int, poses: np.ndarray) -> None:
        """Start team ``team`` afresh at ``poses`` ``(M, 3)`` (its robots in index order): new bodies and motors at
        rest, as :meth:`reset` builds them, and its contact counters at zero; the other teams go on."""
        if self._space is None:
            raise RuntimeError("World.reset(poses) must be called before replace()")
        rows = np.flatnonzero(self.teams == team)
        if rows.size == 0:
            raise ValueError(f"no robot is in team {team!r}; teams are {sorted(set(self.teams.tolist()))}")
        poses = np.asarray(poses, dtype=np.float64)
        if poses.shape != (rows.size, 3) or not np.all(np.isfinite(poses)):
            raise ValueError(f"team {team!r} needs finite poses of shape ({rows.size}, 3), got {poses.shape}")
        for i, pose in zip(rows.tolist(), poses):
            self._space.remove(*self._parts[i])  # removing the shapes drops their cached contacts too
            self._parts[i] = self._robot(i, pose)
            self._space.add(*self._parts[i])
            self._bodies[i], self._controls[i] = self._parts[i][0], self._parts[i][2]
        log = self._contacts
        for counts in (log.new, log.total):
            counts[rows, :] = 0
            counts[:, rows] = 0
        log.walls[rows] = 0
        never = -(log.debounce + 1)
        log.robot_apart_since[rows, :] = never
        log.robot_apart_since[:, rows] = never
        log.wall_apart_since[rows] = never
        self._bind_batch()  # the space's body order changed
        self._poses[rows] = poses
        self._velocities[rows] = 0.0

    @staticmethod
    def _walls(static: pymunk.Body, arena: tuple[float, float, float, float]) -> list[pymunk.Segment]:
        # Segment centre lines sit WALL_RADIUS outside the arena, so the inner faces are exactly on its edges.
        xmin, xmax, ymin, ymax = arena
        r = WALL_RADIUS
        x0, x1, y0, y1 = xmin - r, xmax + r, ymin - r, ymax + r
        corners = ((x0, y0), (x1, y0), (x1, y1), (x0, y1))
        walls = []
        for k in range(4):
            wall = pymunk.Segment(static, corners[k], corners[(k + 1) % 4], r)
            wall.friction = WALL_FRICTION
            wall.elasticity = 0.0
            wall.collision_type = _WALL
            wall.wall_index = k
            walls.append(wall)
        return walls

    def _read_state(self) -> np.ndarray:
        # (bodies, stride) records of every body now, _STATE_LAYOUT's columns (the kept view, refilled)
        self._state_buffer.clear()
        pymunk.batch.get_space_bodies(self._space, _STATE_FIELDS, self._state_buffer)
        return self._state

    def _read_poses(self) -> np.ndarray:
        # Poses including the pending substep (module docstring). Unwrapped angles: step() differences them.
        h = self._h
        state = self._read_state()
        if len(self._state_buffer.float_buf()) != state.nbytes:  # a body was added: the kept view is stale
            raise RuntimeError("the space's bodies changed after reset(); the world cannot read them")
        state = state[self._robot_rows]  # (N, stride)
        return np.stack([state[:, _X] + h * state[:, _V], state[:, _X + 1] + h * state[:, _V + 1],
                         state[:, _ANGLE] + h * state[:, _OMEGA]], axis=1)

    # ------------------------------------------------------------------- step
    def step(self, v: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """Drive for ``config.dt``; return the (N, N) counts of robot-pair contacts that began in this step."""
        if self._space is None:
            raise RuntimeError("World.reset(poses) must be called before step()")
        v = np.asarray(v, dtype=np.float64)
        omega = np.asarray(omega, dtype=np.float64)
        for name, arr in (("v", v), ("omega", omega)):
            if arr.shape != (self.n,):
                raise ValueError(f"{name} must have shape ({self.n},), got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be finite, got {arr}")
        v = np.clip(v, -self.config.v_max, self.config.v_max)
        omega = np.clip(omega, -self.config.omega_max, self.config.omega_max)

        h = self._h
        half = (0.5 * h) * omega  # (N,)
        chord_speed = v * np.sinc(half / np.pi)  # (N,) exact arc over a substep (np.sinc is sin(pi x)/(pi x))
        # the control bodies' yaw rates, every body's at once (the others keep theirs)
        self._spin_records[:] = self._read_state()[:, _OMEGA]
        self._spin_records[self._control_rows] = omega
        pymunk.batch.set_space_bodies(self._space, _FIELDS.ANGULAR_VELOCITY, self._spin_buffer)

        log = self._contacts
        log.new[:] = 0
        start = self._poses
        robots, controls, records = self._robot_rows, self._control_rows, self._velocity_records
        for _ in range(self.config.substeps):
            state = self._read_state()
            # Chord direction of the substep about to be decided, from the heading after the pending one.
            chord = state[robots, _ANGLE] + h * state[robots, _OMEGA] + half  # (N,)
            records[:] = state[:, _V:_V + 2]  # every body keeps its velocity but the control bodies
            records[controls, 0] = chord_speed * np.cos(chord)
            records[controls, 1] = chord_speed * np.sin(chord)
            pymunk.batch.set_space_bodies(self._space, _FIELDS.VELOCITY, self._velocity_buffer)
            log.substep += 1
            self._space.step(h)
        log.total += log.new
        self._poses = self._read_poses()

        # Invert the arc over the whole step (see module docstring).
        dt = self.config.dt
        dtheta = self._poses[:, 2] - start[:, 2]
        mid = start[:, 2] + 0.5 * dtheta
        d = self._poses[:, :2] - start[:, :2]
        along = d[:, 0] * np.cos(mid) + d[:, 1] * np.sin(mid)
        self._velocities = np.stack([along / (dt * np.sinc(0.5 * dtheta / np.pi)), dtheta / dt], axis=1)
        return log.new.copy()

    # ------------------------------------------------------------- read-outs
    @property
    def poses(self) -> np.ndarray:
        """(N, 3) x, y, theta with theta in [-pi, pi)."""
        poses = self._poses.copy()
        poses[:, 2] = wrap_angle(poses[:, 2])
        return poses

    @property
    def body_velocities(self) -> np.ndarray:
        """(N, 2) forward speed along the heading and yaw rate achieved over the last step (zeros after reset)."""
        return self._velocities.copy()

    @property
    def total_contacts(self) -> np.ndarray:
        """(N, N) robot-pair contact begins since reset (symmetric, zero diagonal)."""
        return self._contacts.total.copy()

    @property
    def wall_contacts(self) -> np.ndarray:
        """(N,) robot-wall contact begins since reset."""
        return self._contacts.walls.copy()
