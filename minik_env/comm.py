"""The robots' radio: one broadcast channel for controllers, on the link model the estimator's messages use.

Card
----
``env.comm`` (a :class:`CommChannel`, rebuilt at every ``reset``) is how controllers talk to each other; it is the
same link as the estimator's own messages (:class:`minik_env.estimation.MessageBus`): ``comm_delay_steps`` and
``comm_drop_rate`` of the env's config.

- ``env.comm.send(agent, payload)`` before ``env.step(...)``: ``agent`` broadcasts ``payload``, a 1-D array of at most
  ``comm_message_size`` finite numbers (float32 on the air; default 512, 2 KiB), one message per agent per step.
- ``infos[agent]["messages"]`` after the step: what ``agent`` received, a list of ``(sender, payload)`` (sender's
  agent name, float32 array), in sending order. A message sent before step t is received in the infos of step
  ``t + comm_delay_steps``; each receiver loses each message independently with probability ``comm_drop_rate``. A
  robot never receives its own messages. Reset infos hold an empty list.

A PettingZoo user drives it by hand; the benchmark runner and the training adapter route a controller's
``outbox()`` and ``inbox(...)`` through it (``controllers.base``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from minik_env.estimation import MessageBus


@dataclass(frozen=True)
class Broadcast:
    """One message on the air: sender index and payload ``(K,)`` float32."""

    sender: int
    payload: np.ndarray


class CommChannel:
    """Broadcast radio of the robots ``agents`` (index = position) over a delayed, lossy link."""

    def __init__(self, agents: list[str], delay_steps: int, drop_rate: float, message_size: int,
                 rng: np.random.Generator) -> None:
        self.agents = list(agents)
        self.message_size = int(message_size)
        self._index = {agent: i for i, agent in enumerate(self.agents)}
        self._bus = MessageBus(len(self.agents), delay_steps, drop_rate, rng)
        self._sent: set[str] = set()

    def send(self, agent: str, payload) -> None:
        """Broadcast ``payload`` from ``agent`` (delivered by the next ``env.step``, after the link's delay)."""
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}; agents: {self.agents}")
        if agent in self._sent:
            raise ValueError(f"{agent} already sent a message this step (one per agent per step)")
        data = np.asarray(payload, dtype=np.float32)
        if data.ndim != 1 or data.size > self.message_size:
            raise ValueError(f"a message is a 1-D array of at most {self.message_size} numbers "
                             f"(comm_message_size), got shape {data.shape}")
        if not np.isfinite(data).all():
            raise ValueError(f"message from {agent} holds non-finite numbers")
        self._sent.add(agent)
        self._bus.post(Broadcast(self._index[agent], data.copy()))

    def deliver(self) -> dict[str, list[tuple[str, np.ndarray]]]:
        """Per agent, the others' messages due now (called once per env step)."""
        self._sent.clear()
        inboxes = self._bus.deliver()
        return {agent: [(self.agents[m.sender], m.payload) for m in inbox if m.sender != r]
                for r, (agent, inbox) in enumerate(zip(self.agents, inboxes))}
