"""Every shipped model (``models/*/``) loads through ``ppo:PATH`` and reproduces the episodes recorded for it."""

import json
from pathlib import Path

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
