"""The controller protocol every policy follows, and the registry that builds controllers from short specs.

A controller is used as::

    ctrl = make_controller("law:k=3,mapping=near_identity")
    ctrl.reset(env.team_spec())          # once per episode, after env.reset(...)
    actions = ctrl(observations)         # every step

``reset`` gets a :class:`minik_env.spec.TeamSpec`, what the robots are told before the start (goal A, rho,
collision distance, agent names = robot indices, v_max, omega_max, dt, the observation layout), never the env
object: a learned policy that sees only its observation vector starts on equal terms. ``__call__`` maps
the per-agent observation vectors to per-agent float32 actions in [-1, 1]^2 (``a[0] = v / v_max``,
``a[1] = omega / omega_max``), one for every agent present in ``observations``.

**One controller per robot.** ``make_controller`` returns a :class:`Team`: at ``reset`` it builds one instance of
the spec per robot, and each instance only ever sees its own robot's observation; the team only fans observations
out and actions in. Robots share nothing but messages.

**Messages.** A controller that talks has ``outbox() -> {agent: payload}`` (what its robots broadcast after this
call) and ``inbox({agent: [(sender, payload), ...]})`` (what they received, before the next call). The messages go
through the env's radio, ``env.comm`` (:mod:`minik_env.comm`: the same delayed, lossy link as the estimator's):
:func:`send_messages` before ``env.step`` and :func:`receive_messages` with the step's infos after it, as the
benchmark runner and the training adapter do.

Specs: ``name`` or ``name:key=value,key=value``; a first value without a key is the class's required parameter
(``ppo:models/NAME`` is ``ppo:path=models/NAME``); values are read as int, float, bool (``true``/``false``),
``none``, else kept as strings. The keys are the keyword arguments of the registered class. Bad values are a
ValueError naming the spec (and, from the class's own checks, the parameter): numbers must be finite, and bools are
not numbers (:func:`check_number`, :func:`check_int`, :func:`check_bool`).
"""

from __future__ import annotations

import functools
import hashlib
import inspect
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from minik_env.spec import TeamSpec

_REGISTRY: dict[str, type] = {}


@runtime_checkable
class Controller(Protocol):
    """A policy for all agents of a ``minik_env`` episode."""

    def reset(self, spec: TeamSpec) -> None:
        """Start an episode from what the robots are told before it (nothing else)."""

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Actions (float32, shape (2,), in [-1, 1]) for every agent in ``observations``."""


def register(name: str) -> Callable[[type], type]:
    """Class decorator: make a controller class available to :func:`make_controller` under ``name``."""

    def decorate(cls: type) -> type:
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise ValueError(f"controller name {name!r} is already registered to {_REGISTRY[name].__name__}")
        _REGISTRY[name] = cls
        return cls

    return decorate


def available() -> dict[str, list[str]]:
    """Registered controller names and the parameters each accepts."""
    return {name: _parameters(cls) for name, cls in sorted(_REGISTRY.items())}


def make_controller(spec: str) -> Team:
    """Build a controller from a spec such as ``law``, ``law:k=3``, ``law:k=3,mapping=near_identity``, ``random``:
    a :class:`Team` that runs one instance of it per robot.

    ``wrapper+inner`` composes: ``discovery+law:k=3`` is ``Discovery(controller=Law(k=3))`` on every robot
    (the wrapper's own parameters go before the ``+``: ``discovery:omega=0.3+law``). A bad spec fails here, once.
    """
    build_controller(spec)
    return Team(spec)


def build_controller(spec: str) -> Controller:
    """One instance of ``spec`` (what a :class:`Team` runs on each robot)."""
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"controller spec must be a non-empty string, got {spec!r}")
    head, plus, inner = spec.partition("+")
    if not plus:
        return make_controller_with(spec)
    name = head.partition(":")[0].strip()
    if name in _REGISTRY and "controller" not in _parameters(_REGISTRY[name]):
        raise ValueError(f"controller {name!r} in spec {spec!r} does not wrap another controller")
    return make_controller_with(head, controller=build_controller(inner))


class Team:
    """One controller instance per robot, built from ``spec`` when a robot first appears and reset at every
    ``reset`` (an instance lives across episodes, as a robot's program does); the team fans observations out,
    actions in, and each robot's messages to and from its own instance. ``members``: ``{agent: controller}`` of the
    current episode's robots."""

    def __init__(self, spec: str | Callable[[], Controller]) -> None:
        """spec: a controller spec, or a function that builds one robot's controller (a model in memory)."""
        self.spec = spec
        self._build = spec if callable(spec) else functools.partial(build_controller, spec)
        self.members: dict[str, Controller] = {}
        self._built: dict[str, Controller] = {}

    def reset(self, spec: TeamSpec) -> None:
        for agent in spec.agents:
            if agent not in self._built:
                self._built[agent] = self._build()
        self.members = {agent: self._built[agent] for agent in spec.agents}
        for member in self.members.values():
            member.reset(spec)

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        unknown = sorted(set(observations) - set(self.members))
        if unknown:  # before reset, or an agent the team spec did not name
            raise ValueError(f"no controller for {unknown}: call reset(env.team_spec()) first; the team drives "
                             f"{sorted(self.members)}")
        actions = {}
        for agent, obs in observations.items():
            actions.update(self.members[agent]({agent: obs}))
        return actions

    def outbox(self) -> dict[str, np.ndarray]:
        out = {}
        for agent, member in self.members.items():
            payload = getattr(member, "outbox", dict)().get(agent)
            if payload is not None:
                out[agent] = payload
        return out

    def inbox(self, messages: dict[str, list]) -> None:
        for agent, received in messages.items():
            member = self.members.get(agent)
            if member is not None and hasattr(member, "inbox"):
                member.inbox({agent: received})

    @property
    def infeasible(self) -> bool:
        return self.infeasible_reason is not None

    @property
    def infeasible_reason(self) -> str | None:
        """Why a robot's controller gave up, if one did (the planner's "no configuration found")."""
        return next(filter(None, (gave_up(member) for member in self.members.values())), None)


def gave_up(controller) -> str | None:
    """Why ``controller`` (or one it wraps: ``discovery+``, a team's members) gave up, if it did."""
    for _ in range(8):  # wrappers nest a few deep at most
        if getattr(controller, "infeasible", False):
            return str(getattr(controller, "infeasible_reason", None) or "gave up")
        controller = getattr(controller, "controller", None)
        if controller is None:
            return None
    return None


def send_messages(controller, comm) -> None:
    """Put ``controller``'s ``outbox()`` on the env's radio (``env.comm``), if it talks."""
    for agent, payload in getattr(controller, "outbox", dict)().items():
        comm.send(agent, payload)


def receive_messages(controller, infos: dict[str, dict]) -> None:
    """Hand ``controller`` what its robots received (``infos[agent]["messages"]`` of the step), if it listens."""
    if hasattr(controller, "inbox"):
        controller.inbox({agent: info.get("messages", []) for agent, info in infos.items()})


def with_discovery(spec: str) -> str:
    """``discovery+spec`` unless ``spec`` already starts with the discovery motion: the one place that adds it (the
    CLI uses it for on-board sensing and says so; the API and the benchmark runner run a spec exactly as given)."""
    spec = spec.strip()
    return spec if spec.partition("+")[0].partition(":")[0].strip() == "discovery" else f"discovery+{spec}"


def make_controller_with(spec: str, **extra: Any) -> Controller:
    """Build one (non-composed) spec, passing ``extra`` keyword arguments to the class as well."""
    name, _, arg_text = spec.strip().partition(":")
    name = name.strip()
    if name not in _REGISTRY:
        raise ValueError(f"unknown controller {name!r} in spec {spec!r}; available: {_describe()}")
    kwargs = _parse_kwargs(spec, name, arg_text)
    try:
        return _REGISTRY[name](**kwargs, **extra)
    except TypeError as exc:  # a value of the wrong type ("law:k=abc") or a missing required parameter
        given = f" (parameters given: {sorted(kwargs)})" if kwargs else ""
        raise ValueError(f"controller spec {spec!r}: {exc}{given}") from None
    except ValueError as exc:
        raise ValueError(f"controller spec {spec!r}: {exc}") from None


def resolved_spec(spec: str) -> dict[str, Any]:
    """What a spec builds, for the benchmark's resume key: ``{"name", "params"}`` with every constructor argument of
    the registered class, defaults filled in (``inspect.signature(...).bind`` + ``apply_defaults``); a wrapped
    controller (``wrapper+inner``, or a wrapper's default spec string) is resolved the same way, recursively; a
    ``ppo`` spec adds ``model_sha1``, a hash of its ``policy.safetensors`` and ``config.json`` bytes; a class with a
    ``resolve_deferred(params)`` fills in what its None defaults take from the task controller (the discovery's
    turning rate and min_time), so that a change of those changes the key. A bad spec
    raises the error :func:`make_controller` raises for it."""
    try:
        head, plus, inner = spec.partition("+")
        name, _, arg_text = head.strip().partition(":")
        name = name.strip()
        cls = _REGISTRY[name]
        kwargs = _parse_kwargs(head, name, arg_text)
        if plus:
            kwargs["controller"] = inner
        bound = inspect.signature(cls.__init__).bind(None, **kwargs)  # None: self
        bound.apply_defaults()
        params = dict(list(bound.arguments.items())[1:])
        if isinstance(params.get("controller"), str):
            params["controller"] = resolved_spec(params["controller"])
        if hasattr(cls, "resolve_deferred"):  # values the class takes from its task controller (discovery's omega)
            params = cls.resolve_deferred(params)
        if name == "ppo":
            params["model_sha1"] = _model_sha1(Path(params["path"]))
    except (KeyError, TypeError, ValueError, OSError):
        make_controller(spec)  # the error a bad spec gets everywhere
        raise
    return {"name": name, "params": params}


def declared(resolved: dict[str, Any], attribute: str) -> Any:
    """A class attribute that a controller declares for its wrappers (``discovery_omega``), from a
    :func:`resolved_spec` dict without building it: a wrapper that declares it as a property passes its controller's
    on (:class:`controllers.safety.SafetyFilter`); None where no class declares it."""
    value = inspect.getattr_static(_REGISTRY[resolved["name"]], attribute, None)
    if isinstance(value, property):
        inner = resolved["params"].get("controller")
        return declared(inner, attribute) if isinstance(inner, dict) else None
    return value


def _model_sha1(path: Path) -> str:
    files = [path / "policy.safetensors", path / "config.json"]
    return _file_sha1(tuple((str(f.resolve()), f.stat().st_size, f.stat().st_mtime_ns) for f in files))


@functools.lru_cache(maxsize=64)
def _file_sha1(files: tuple[tuple[str, int, int], ...]) -> str:
    """sha1 over the bytes of the files (cached by path, size and modification time)."""
    digest = hashlib.sha1()
    for name, _, _ in files:
        digest.update(Path(name).read_bytes())
    return digest.hexdigest()


def _parse_kwargs(spec: str, name: str, arg_text: str) -> dict[str, Any]:
    cls = _REGISTRY[name]
    kwargs: dict[str, Any] = {}
    for position, item in enumerate(filter(None, (part.strip() for part in arg_text.split(",")))):
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq and position == 0 and _required(cls):  # a bare first value: the required parameter (ppo:PATH)
            key, eq, value = _required(cls)[0], "=", item
        if not eq or not key:
            raise ValueError(f"malformed parameter {item!r} in spec {spec!r}; expected key=value")
        if key in kwargs:
            raise ValueError(f"parameter {key!r} given twice in spec {spec!r}")
        kwargs[key] = _parse_value(value.strip())
    unknown = sorted(set(kwargs) - set(_parameters(cls)))
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown} for controller {name!r}; "
                         f"it accepts: {_parameters(cls)}")
    return kwargs


def check_number(name: str, value: Any, *, low: float | None = None, strict: bool = False,
                 none: bool = False) -> float | None:
    """``value`` as a float: a finite real number, not a bool or a string, ``> low`` (strict) or ``>= low``; None
    passes through when ``none``. Otherwise a ValueError naming ``name``."""
    if value is None and none:
        return None
    ok = (isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
          and np.isfinite(value))
    if ok and low is not None:
        ok = value > low if strict else value >= low
    if not ok:
        bound = "" if low is None else f" {'>' if strict else '>='} {low:g}"
        raise ValueError(f"{name} must be a finite number{bound}{' or None' if none else ''}, got {value!r}")
    return float(value)


def check_int(name: str, value: Any, *, low: int, none: bool = False) -> int | None:
    """``value`` as an int >= ``low`` (not a bool, not a float); None passes through when ``none``."""
    if value is None and none:
        return None
    if not (isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)) and value >= low):
        raise ValueError(f"{name} must be an integer >= {low}{' or None' if none else ''}, got {value!r}")
    return int(value)


def check_bool(name: str, value: Any) -> bool:
    """``value`` if it is True or False (a spec writes ``true``/``false``)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be true or false, got {value!r}")
    return bool(value)


def to_action(v: np.ndarray, omega: np.ndarray, v_max: float, omega_max: float) -> np.ndarray:
    """Normalised, clipped float32 actions ``(..., 2)`` from velocities in m/s and rad/s."""
    if np.shape(v) != np.shape(omega):
        raise ValueError(f"v and omega must have one shape, got {np.shape(v)} and {np.shape(omega)}")
    action = np.empty(np.shape(v) + (2,))
    action[..., 0] = v / v_max
    action[..., 1] = omega / omega_max
    return np.clip(action, -1.0, 1.0, out=action).astype(np.float32)


def _parameters(cls: type) -> list[str]:
    params = inspect.signature(cls.__init__).parameters.values()
    return [p.name for p in params if p.name != "self" and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]


def _required(cls: type) -> list[str]:
    params = inspect.signature(cls.__init__).parameters.values()
    return [p.name for p in params if p.name != "self" and p.default is p.empty
            and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]


def _describe() -> str:
    return "; ".join(f"{name}({', '.join(params)})" for name, params in available().items()) or "none"


def _parse_value(text: str) -> Any:
    lowered = text.lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    if lowered == "none":
        return None
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text
