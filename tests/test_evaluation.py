"""The benchmark harness: suites, runner (determinism, resume), metrics, and the run / bench commands."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pettingzoo.utils.wrappers import BaseParallelWrapper

import minik_env
from controllers import make_controller
from evaluation.cli import resolve_specs, split_specs
from evaluation.episode import run_episode
from evaluation.metrics import markdown_table, summarize, table_rows, wilson_interval
from evaluation.runner import load_results, make_job, plan, run_suite
from evaluation.suite import SuiteError, list_suites, load_suite, parse_suite
from minik_cli import main
from minik_env import tasks

TINY = {
    "name": "tiny",
    "env": {"observation": "oracle", "max_steps": 50, "hold_steps": 5},
    "tasks": [
        {"name": "pair", "A": [[0, 1], [1, 0]], "rho": 3.0,
         "layouts": [[[0.0, 0.0], [3.5, 0.0]], [[0.0, 0.0, 0.0], [0.0, 4.0, 1.0]]]},
        {"name": "path3", "goal": "path3", "rho": 3.0, "collision_distance": 0.5,
         "layouts": [[[-4, 0], [0, 0], [4, 0]], [[0, 0], [2, 0], [4, 0]]]},
    ],
    "seeds": [0],
}


def strip_wall(episodes: list[dict]) -> list[dict]:
    return [{k: v for k, v in e.items() if k != "wall_s"} for e in episodes]


@pytest.fixture
def tiny_path(tmp_path):
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(TINY))
    return path


# --- metrics -----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("successes, n, low, high", [
    (81, 263, 0.2553, 0.3662),  # Newcombe (1998), Statistics in Medicine 17:857, method 3
    (15, 148, 0.0624, 0.1605),
    (0, 20, 0.0, 0.1611),
    (1, 29, 0.0061, 0.1718),
    (10, 10, 0.7225, 1.0),
])
def test_wilson_interval_known_values(successes, n, low, high):
    lo, hi = wilson_interval(successes, n)
    assert lo == pytest.approx(low, abs=1e-4) and hi == pytest.approx(high, abs=1e-4)


def test_wilson_interval_rejects_bad_counts():
    with pytest.raises(ValueError):
        wilson_interval(3, 2)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_summary_groups_and_pools():
    base = {"controller": "law", "sensor": "oracle", "noise_model": "none", "noise": 0.0, "time_to_first_realize": 1.0,
            "path_length": [1.0, 3.0], "collisions": 1, "min_separation": 0.6,
            "realized_on_estimates_not_truth": False, "estimate_error": None}
    episodes = [{**base, "task": "a", "realized": True, "time_to_realize": 10.0},
                {**base, "task": "a", "realized": False, "time_to_realize": None},
                {**base, "task": "b", "realized": True, "time_to_realize": 30.0}]
    a, b = summarize(episodes)
    assert (a.task, a.successes, a.episodes, a.median_time_to_realize, a.median_path_length) == ("a", 1, 2, 10.0, 2.0)
    rows = table_rows(episodes)
    assert [r.task for r in rows] == ["a", "b", "all"]
    assert rows[-1].successes == 2 and rows[-1].median_time_to_realize == 20.0
    assert "| law | oracle | - | **all** | 2/3 |" in markdown_table(rows)


# --- suites ------------------------------------------------------------------------------------------------------
def test_shipped_suites_load():
    names = [name for name, _ in list_suites()]
    assert {"reference", "seed-turtlesim", "random-N"} <= set(names)
    reference = load_suite("reference")
    assert [t.name for t in reference.tasks] == list(tasks.REFERENCE_GOALS)
    params = tasks.reference_data()["parameters"]
    for t in reference.tasks:
        assert t.task == tasks.reference_task(t.name) and len(t.layouts) == 10
        np.testing.assert_array_equal(t.layouts[2], tasks.reference_layout(3))
    job = make_job(reference, reference.tasks[0], "law", layout=1, seed=0, sensor="oracle")
    assert job.env["max_steps"] * job.env["dt"] == 600.0
    assert (job.env["v_max"], job.env["omega_max"]) == (params["max_linear_speed"], params["max_angular_speed"])
    assert job.env["hold_steps"] * job.env["dt"] == params["hold_after_realized_s"]
    turtle = load_suite("seed-turtlesim")
    assert turtle.noise_levels == (0.1, 0.5, 1.0, 2.0) and turtle.controllers == ("law:k=3",)


def test_random_suites_are_deterministic_feasible_goals():
    first, again = load_suite("random-6"), load_suite("random-6")
    assert [t.task for t in first.tasks] == [t.task for t in again.tasks]
    assert len(first.tasks) == 5 and all(t.layouts is None and t.task.n == 6 for t in first.tasks)
    assert len({t.task for t in first.tasks}) == 5
    with pytest.raises(ValueError, match="N = 3..10"):
        load_suite("random-11")


@pytest.mark.parametrize("change, message", [
    (lambda d: d["tasks"][0].update(A=[[0, 1], [0, 0]]),
     "tiny.json: task 'pair': field 'A': adjacency matrix must be symmetric"),
    (lambda d: d["tasks"][1].update(rho=-1), "tiny.json: task 'path3': field 'rho': rho must be > 0"),
    (lambda d: d["tasks"][0].update(colour="red"), "tiny.json: task 'pair': unknown key(s) ['colour']"),
    (lambda d: d["tasks"][0].update(env={"v_max": 0}), "tiny.json: task 'pair': field 'env': v_max must be"),
    (lambda d: d["tasks"][0].update(env={"speed": 1}), "tiny.json: task 'pair': field 'env': unknown EnvConfig"),
    (lambda d: d["tasks"][1]["layouts"].append([[0, 0], [1, 0]]),
     "tiny.json: task 'path3': field 'layouts': layout 3 must have shape (3, 2)"),
    (lambda d: d["tasks"][1].update(goal="blob3"), "tiny.json: task 'path3': field 'goal': unknown goal 'blob3'"),
    (lambda d: d.update(seeds=[]), "tiny.json: field 'seeds'"),
    (lambda d: d.pop("tasks"), "tiny.json: field 'tasks': missing"),
])
def test_malformed_suite_names_file_task_and_field(tmp_path, change, message):
    data = json.loads(json.dumps(TINY))
    change(data)
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(data))
    with pytest.raises(SuiteError) as info:
        load_suite(path)
    assert message in str(info.value)


# --- runner ------------------------------------------------------------------------------------------------------
def test_jobs_run_the_spec_as_given_and_share_seeds(capsys):
    suite = parse_suite(TINY)
    task = suite.tasks[0]
    onboard = make_job(suite, task, "law", layout=1, seed=0, sensor="onboard", noise_model="gaussian_relative",
                       noise=0.05)
    oracle = make_job(suite, task, "law", layout=1, seed=0, sensor="oracle")
    assert (onboard.controller, onboard.noise) == ("law", 0.05)  # the runner never wraps a spec
    # the CLI adds discovery+ on on-board sensing, says so, and leaves specs that have it (or oracle) alone
    assert resolve_specs(["law", "discovery+planner"], suite, "onboard", True) == ["discovery+law", "discovery+planner"]
    assert "law -> discovery+law" in capsys.readouterr().err
    assert resolve_specs(["law"], suite, "oracle", True) == ["law"]
    assert resolve_specs(["law"], suite, "onboard", False) == ["law"]
    assert (oracle.controller, oracle.noise_model, oracle.noise) == ("law", "none", 0.0)
    assert make_job(suite, task, "discovery+law", layout=1, seed=0, sensor="onboard").controller == "discovery+law"
    assert onboard.episode_seed == oracle.episode_seed != make_job(suite, task, "law", layout=2, seed=0).episode_seed
    assert len(plan(suite, ["law", "random:seed=0"], noise_levels=[0.01, 0.05], sensor="onboard")) == 2 * 4 * 2
    oracle_jobs = plan(suite, ["law"], noise_levels=[0.01, 0.05], sensor="oracle", trajectories=1)
    assert len(oracle_jobs) == 8 and oracle_jobs[0].keep_trajectory
    assert {(j.noise_model, j.noise) for j in oracle_jobs} == {("gaussian_absolute", 0.01), ("gaussian_absolute", 0.05)}
    assert oracle_jobs[0].env["oracle_noise"] == 0.01
    image = make_job(suite, task, "law", layout=1, seed=0, sensor="aruco_image")
    assert (image.controller, image.noise_model, image.noise) == ("law", "image", 0.0)
    with pytest.raises(ValueError, match="fast marker sensor only"):
        make_job(suite, task, "law", layout=1, seed=0, sensor="aruco_image", noise=0.05)
    zero = make_job(suite, task, "law", layout=1, seed=0, sensor="oracle", noise=0.0)
    assert (zero.noise_model, zero.noise) == ("none", 0.0)


def test_tiny_suite_same_results_with_one_or_two_jobs(tiny_path):
    serial = run_suite(tiny_path, ["law", "random:seed=3"], jobs=1, progress=False)
    parallel = run_suite(tiny_path, ["law", "random:seed=3"], jobs=2, progress=False)
    assert len(serial.episodes) == 8 and serial.computed == 8
    assert strip_wall(serial.episodes) == strip_wall(parallel.episodes)
    law = serial.episodes[0]
    assert (law["task"], law["layout"], law["controller"], law["sensor"]) == ("pair", 1, "law", "oracle")
    assert law["steps"] <= 50 and len(law["path_length"]) == 2


def test_resume_keeps_finished_episodes(tmp_path, tiny_path):
    results = tmp_path / "out" / "results.json"
    first = run_suite(tiny_path, "law", results_path=results, progress=False)
    again = run_suite(tiny_path, "law", results_path=results, progress=False)
    assert again.computed == 0 and again.episodes == first.episodes  # same wall_s: nothing recomputed
    data = load_results(results)
    assert data["suite"] == "tiny" and data["schema_version"] == 1
    data["episodes"].pop(1)
    results.write_text(json.dumps(data))
    third = run_suite(tiny_path, "law", results_path=results, progress=False)
    assert third.computed == 1 and strip_wall(third.episodes) == strip_wall(first.episodes)
    assert len(load_results(results)["episodes"]) == 4


# --- commands ----------------------------------------------------------------------------------------------------
def test_split_specs():
    assert split_specs("law:k=3,mapping=near_identity,random") == ["law:k=3,mapping=near_identity", "random"]
    assert split_specs("law, discovery+law") == ["law", "discovery+law"]


def test_cli_bench_and_run(tmp_path, tiny_path, capsys):
    out = tmp_path / "bench"
    assert main(["bench", "--suite", str(tiny_path), "--controllers", "law", "--out", str(out), "--quiet",
                 "--trajectories", "1"]) == 0
    for name in ("results.json", "summary.csv", "summary.md", "success_vs_noise.png", "time_to_realize.png",
                 "trajectories/pair_pos1_law_oracle.png"):
        assert (out / name).is_file(), name
    assert "| law | oracle | - | **all** |" in (out / "summary.md").read_text()
    episodes = load_results(out / "results.json")["episodes"]
    capsys.readouterr()
    assert main(["run", "--task", f"{tiny_path}:path3", "--layout", "2", "--controller", "law", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    same = next(e for e in episodes if e["task"] == "path3" and e["layout"] == 2)
    assert strip_wall([record]) == strip_wall([same])  # minik run reproduces the bench episode
    video = tmp_path / "run.gif"
    assert main(["run", "--task", "path3", "--sensor", "oracle", "--max-steps", "10", "--video", str(video)]) == 0
    assert video.stat().st_size > 0 and "random start" in capsys.readouterr().out


# --- episode -----------------------------------------------------------------------------------------------------
class PublicOnly(BaseParallelWrapper):
    """Forwards the env's public attributes but not its internals: the harness must do with the public API."""

    def __getattr__(self, name: str):
        if name in ("world", "provider", "odometry"):
            raise AttributeError(f"{name!r} is internal to the env, not its public API")
        return super().__getattr__(name)


@pytest.mark.parametrize("observation, spec", [("oracle", "planner"), ("onboard", "discovery+law")])
def test_run_episode_needs_only_the_public_env_api(observation, spec):
    task = tasks.reference_task("tree5")
    runs = []
    for wrap in (False, True):
        env = minik_env.parallel_env(task.A, task.rho, observation=observation, max_steps=300)
        runs.append(run_episode(PublicOnly(env) if wrap else env, make_controller(spec), seed=1,
                                initial_poses=tasks.reference_layout(3)))
    (bare, bare_trace), (wrapped, wrapped_trace) = runs
    assert wrapped.to_dict() == bare.to_dict()
    np.testing.assert_array_equal(wrapped_trace.trajectory, bare_trace.trajectory)
    np.testing.assert_array_equal(wrapped_trace.estimate_error, bare_trace.estimate_error)
