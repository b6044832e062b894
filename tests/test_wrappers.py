"""minik_env.wrappers: the env as clients with stricter needs than PettingZoo's see it (TorchRL)."""

import math

import numpy as np
import pytest

import minik_env
from minik_env import tasks
from minik_env.wrappers import NumericInfos, numeric_info


def test_numeric_infos_have_fixed_shapes_from_reset_on():
    task = tasks.reference_task("tree5")
    env = NumericInfos(minik_env.parallel_env(task.A, task.rho, max_steps=30))
    _, infos = env.reset(seed=0)
    shapes = {a: {k: np.shape(v) for k, v in info.items()} for a, info in infos.items()}
    assert all(isinstance(info["estimate_error"], float) for info in infos.values())
    assert "messages" not in infos["robot_0"] and env.metadata["name"] == env.unwrapped.metadata["name"]
    rng = np.random.default_rng(0)
    while env.agents:
        _, _, _, _, infos = env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
        for agent, info in infos.items():
            assert {k: np.shape(v) for k, v in info.items()} == shapes[agent]
            assert all(np.issubdtype(np.asarray(v).dtype, np.number) or np.asarray(v).dtype == bool
                       for v in info.values())
    assert "end_reason" not in infos["robot_0"]  # the raw last step has it (a string); the ends say it anyway
    assert env.team_spec().n == 5  # attributes pass through


def test_numeric_info_replaces_none_drops_messages_and_copies_arrays():
    margins = np.zeros(3)
    margins.flags.writeable = False
    info = numeric_info({"estimate_error": None, "messages": [("robot_1", np.ones(8))], "margins": margins,
                         "known": 0})
    assert math.isnan(info["estimate_error"]) and "messages" not in info and info["known"] == 0
    assert info["margins"].flags.writeable and np.array_equal(info["margins"], margins)


def test_torchrl_pettingzoo_wrapper_accepts_the_wrapped_env():
    pytest.importorskip("torchrl")
    from torchrl.envs import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    task = tasks.reference_task("tree5")
    env = PettingZooWrapper(env=NumericInfos(minik_env.parallel_env(task.A, task.rho, max_steps=20)),
                            use_mask=False)
    check_env_specs(env)
    rollout = env.rollout(25, break_when_any_done=True)
    assert rollout.batch_size == (20,) and rollout["next", "robot", "reward"].shape == (20, 5, 1)
