"""Every shipped model (``models/*/``) loads through ``ppo:PATH`` and reproduces the episodes recorded for it."""

import json
from pathlib import Path

import numpy as np
import pytest

from controllers import make_controller
from evaluation.runner import execute, recorded_job

ROOT = Path(__file__).resolve().parent.parent
CHECKS = sorted((ROOT / "models").glob("*/checks.json"))


def test_models_are_shipped_with_checks():
    assert len(CHECKS) >= 2, "at least two trained policies ship under models/, each with checks.json"


@pytest.mark.parametrize("check_file", CHECKS, ids=lambda p: p.parent.name)
def test_shipped_model_reproduces_its_recorded_episodes(check_file, monkeypatch):
    monkeypatch.chdir(ROOT)  # controller specs name the model by its path from the repository root
    model = check_file.parent
    config = json.loads((model / "config.json").read_text())
    assert config["training"]["command"].startswith("minik train") and config["training"]["total_wall_s"] > 0
    assert (model / "policy.safetensors").stat().st_size < 5 * 2**20
    make_controller(f"ppo:{model.relative_to(ROOT)}")  # loads without torch or pickles
    for check in json.loads(check_file.read_text()):
        job = recorded_job(check)
        episode, _ = execute(job)
        assert {k: episode[k] for k in check["expected"]} == check["expected"], job.describe()


def test_failed_checks_stop_at_the_scripts_step_count():
    """A failed episode's check runs its first FAILED_CHECK_STEPS only (the test time of a full run buys nothing)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location("model_checks", ROOT / "scripts" / "model_checks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    for check_file in CHECKS:
        for check in json.loads(check_file.read_text()):
            assert check["expected"]["realized"] or check["max_steps"] <= module.FAILED_CHECK_STEPS, check_file


class LookingPlanner:
    """A stand-in for a guided policy's planner: it turns in place (its look round) or not, as told."""

    def __init__(self, looking):
        self.looking, self.lost, self.poor_link = looking, looking, False
        self.pass_hints = object()  # what its plan tells a safety layer (forwarded as it is)

    def __call__(self, observations):
        (name,) = observations
        self.intent = {name: np.array([1.0, 0.0, 1.0, 1.0], dtype=np.float32)}  # target 1 m ahead, goal held
        return {name: np.array([0.0, 0.5], dtype=np.float32)}


def test_a_guided_policy_sends_its_planners_look_and_passes_on_whether_it_is_lost():
    """The planner decides where a guided robot goes and when it looks round; the network drives it otherwise."""
    import minik_env
    from minik_env import tasks

    env = minik_env.parallel_env(tasks.path(3), 3.0, observation="oracle")
    observations, _ = env.reset(seed=0)
    actions = {}
    for looking in (False, True):
        team = make_controller("ppo:models/ppo8-guided")
        team.reset(env.team_spec())
        member = team.members["robot_0"]
        member._base = LookingPlanner(looking)
        actions[looking] = member({"robot_0": observations["robot_0"]})["robot_0"]
        assert (member.looking, member.lost) == (looking, looking)
        assert member.pass_hints is member._base.pass_hints
    assert actions[True] == pytest.approx([0.0, 0.5])  # the planner's turn in place
    assert actions[False] != pytest.approx([0.0, 0.5])  # the network's own action


def test_the_safety_layer_passes_a_guided_pair_the_way_its_plan_turns_them(monkeypatch):
    """tree5 from layout 6 of the reference suite under the image-matched sensor: the guided policy's plan turns
    robots 0 and 3 round each other clockwise; with the right-hand rule the safety layer held them 0.65 m apart until
    the 600 s time-out (60% of the pairs right). With the plan's passes it realizes (39.5 s)."""
    from evaluation.runner import make_job
    from evaluation.suite import load_suite

    monkeypatch.chdir(ROOT)
    suite = load_suite("reference")
    job = make_job(suite, suite.task("tree5"), "discovery+safe+ppo:models/ppo5-guided", layout=6, seed=0,
                   sensor="matched", max_steps=1000)
    episode, _ = execute(job)
    assert episode["realized"] and episode["collisions"] == 0
