"""The benchmark harness: suites, runner (determinism, resume), metrics, and the run / bench commands."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pettingzoo.utils.wrappers import BaseParallelWrapper

import minik_env
from controllers import make_controller
from evaluation.cli import resolve_specs, split_specs
from evaluation.episode import run_episode, start_episode, step_episode
from evaluation.metrics import markdown_table, summarize, table_rows, wilson_interval
from evaluation.plots import plot_episode_trajectories, plot_name
from evaluation.runner import episode_settings, execute, load_results, make_job, plan, run_suite
from evaluation.suite import SuiteError, SuiteTask, list_suites, load_suite, parse_suite
from minik_cli import main
from minik_env import tasks
from minik_env.config import EnvConfig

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


def test_the_scripts_step_an_episode_the_way_the_benchmark_does():
    # start_episode + step_episode (what the scripts use) and run_episode (the benchmark) step the same episode:
    # the planner's messages through the radio, the same poses at every step; a caller may stop between steps
    from minik_env import tasks

    def make():
        env = minik_env.parallel_env(tasks.path(3), 2.0, observation="oracle", max_steps=600)
        return env, make_controller("planner")

    env, controller = make()
    record, trace = run_episode(env, controller, seed=4)
    env, controller = make()
    obs = start_episode(env, controller, seed=4)
    poses = [env.true_poses()]
    ends = []  # whether each step ended the episode by success
    for terms, _, _ in step_episode(env, controller, obs):
        poses.append(env.true_poses())
        ends.append(any(terms.values()))
    assert record.realized and ends[-1] and not any(ends[:-1]) and env.time == record.sim_time
    np.testing.assert_array_equal(np.stack(poses), trace.trajectory)
    env, controller = make()
    stepping = step_episode(env, controller, start_episode(env, controller, seed=4))
    for _ in range(10):
        next(stepping)
    assert env.step_count == 10 and env.agents  # stopped between steps, mid-episode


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


@pytest.mark.parametrize("name", ["holdout", "holdout2", "holdout3", "holdout4", "holdout5", "holdout6", "anywhere"])
def test_holdout_suites_share_no_goal_or_start_with_the_random_suites(name):
    """The holdout suites check the controllers away from the goals and starts the random-N figures were made on."""
    holdout = load_suite(name)
    for task in holdout.tasks:
        n = task.task.n
        if 3 <= n <= 20:
            random_goals = [t.task.A for t in load_suite(f"random-{n}").tasks]
            assert not any(np.array_equal(task.task.A, A) for A in random_goals), task.name
    assert not set(holdout.seeds) & set(load_suite("random-5").seeds)
    # nor a task (a goal at its rho) of another holdout; the same small graph may recur at another rho (holdout's
    # u4-g2 is holdout2's star4)
    for other in {"holdout", "holdout2", "holdout3", "holdout4", "holdout5", "holdout6", "anywhere"} - {name}:
        tasks = [(t.task.A, t.task.rho) for t in load_suite(other).tasks]
        assert not any(np.array_equal(t.task.A, A) and t.task.rho == rho for t in holdout.tasks for A, rho in tasks)
    # random starts come from the suite seed and the task name: none is a start of a random-N episode
    assert not episode_seeds(holdout) & set().union(*(episode_seeds(load_suite(f"random-{n}")) for n in range(3, 21)))


def test_a_robot_left_metres_off_by_a_searchers_wall_slide_is_found_again():
    """anywhere a3-g1 seed 532 (starts over the whole arena): a searcher slid along walls after fitting its pair with
    a robot of its group, every view placed that robot metres off, the team realized the goal in its views only, and
    that robot ended out of camera range of the others: not realized in 3,600 s before the planner's lost rule. Now
    the robot, having looked two turns and seen nobody, searches again and the goal is realized (580.6 s at
    4f23ec9, AMD EPYC)."""
    suite = load_suite("anywhere")
    task = next(t for t in suite.tasks if t.name == "a3-g1")
    job = make_job(suite, task, "discovery+planner", layout=None, seed=532, sensor="onboard", noise=0.05)
    episode, _ = execute(job, code={})
    assert episode["realized"] and episode["time_to_realize"] < 900.0, episode["time_to_realize"]
    assert not episode["realized_on_estimates_not_truth"]


def episode_seeds(suite) -> set[int]:
    """The episode seeds (random starts and noise) of every task and seed of a suite."""
    return {make_job(suite, t, "law", layout=None, seed=s).episode_seed for t in suite.tasks for s in suite.seeds}


def test_random_suites_are_deterministic_feasible_goals():
    first, again = load_suite("random-6"), load_suite("random-6")
    assert [t.task for t in first.tasks] == [t.task for t in again.tasks]
    assert len(first.tasks) == 5 and all(t.layouts is None and t.task.n == 6 for t in first.tasks)
    assert len({t.task for t in first.tasks}) == 5
    with pytest.raises(ValueError, match="N = 3..20"):
        load_suite("random-21")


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
    # names become output paths
    (lambda d: d.update(name="../../x"), "tiny.json: field 'name': must be a name of letters, digits"),
    (lambda d: d.update(name="/tmp/x"), "tiny.json: field 'name': must be a name"),
    (lambda d: d.update(name="x" * 65), "tiny.json: field 'name': must be a name"),
    (lambda d: d["tasks"][0].update(name="../pair"), "tiny.json: task '../pair': field 'name': must be a name"),
    (lambda d: d["tasks"][0].update(name=".hidden"), "task '.hidden': field 'name': must be a name"),
    (lambda d: d["tasks"].append({"reference": "tree5", "name": "a/b"}), "task 'a/b': field 'name': must be a name"),
    (lambda d: d["tasks"].append({"name": "r" * 62, "random_feasible": {"n": 3, "count": 10}, "rho": 3.0}),
     "the name of the last random goal, is longer than 64 characters"),
    # sizes that would exhaust the machine
    (lambda d: d["tasks"].append({"name": "r", "random_feasible": {"n": 3, "count": 1000000}, "rho": 3.0}),
     "task 'r': field 'random_feasible': count must be an integer in [1, 1000], got 1000000"),
    (lambda d: d["tasks"].append({"name": "r", "random_feasible": {"n": 101}, "rho": 3.0}),
     "field 'random_feasible': n must be an integer in [2, 100], got 101"),
    (lambda d: d["tasks"].extend({"name": f"r{k}", "random_feasible": {"n": 2, "count": 1000}, "rho": 3.0}
                                 for k in range(2)), "count 1000 would take the suite beyond 1000 tasks"),
    (lambda d: d["tasks"].append({"name": "big", "goal": "cycle101", "rho": 3.0}),
     "task 'big': field 'goal': a suite task may have at most 100 robots, got 101"),
    (lambda d: d["tasks"].append({"name": "huge", "goal": "cycle100000", "rho": 3.0}),
     "field 'goal': goal 'cycle100000': at most 1000 robots"),
    (lambda d: d.update(seeds=list(range(10001))), "field 'seeds': must be a non-empty list of at most 10000"),
    (lambda d: d.update(noise_levels=[0.1] * 101), "field 'noise_levels': must be a non-empty list of at most 100"),
    (lambda d: d["tasks"][0].update(env={"comm_delay_steps": 10**9}),
     "field 'env': comm_delay_steps must be an integer in [0, 10000], got 1000000000"),
    (lambda d: d["tasks"][0].update(env={"substeps": 10**7}), "field 'env': substeps must be an integer in [1, 1000]"),
    (lambda d: d["tasks"][0].update(env={"render_size": 5000}), "field 'env': render_size must be an integer in"),
    (lambda d: d["tasks"][0].update(env={"max_steps": 10**8}), "field 'env': max_steps must be an integer in"),
    # values that run but make no sense
    (lambda d: d["tasks"][0].update(env={"hold_steps": 51}),
     "task 'pair': field 'env': hold_steps (51) exceeds max_steps (50): no episode could succeed"),
    (lambda d: d["tasks"][0].update(env={"dt": 20.0}),
     "field 'env': dt * v_max / substeps = 0.4 m exceeds the robot radius 0.21 m"),
    (lambda d: d["tasks"].append({"name": "c5", "goal": "cycle5", "rho": 3.0, "env": {"start_extent": 1e-9}}),
     "task 'c5': field 'env': start_extent 1e-09 m is too small for 5 robots of radius 0.21 m"),
    # types: bools and strings are not numbers
    (lambda d: d["tasks"][0].update(rho=True), "task 'pair': field 'rho': rho must be a number, got True"),
    (lambda d: d["tasks"][0].update(rho="3"), "task 'pair': field 'rho': rho must be a number, got '3'"),
    (lambda d: d["tasks"][0].update(collision_distance=True), "field 'collision_distance': collision_distance must"),
    (lambda d: d["tasks"].append({"name": "r", "random_feasible": {"n": 3}, "rho": "3"}),
     "task 'r': field 'rho': rho must be a number, got '3'"),
    (lambda d: d["tasks"].append({"name": "r", "random_feasible": {"n": True}, "rho": 3.0}),
     "n must be an integer in [2, 100], got True"),
    (lambda d: d.update(seeds=[True]), "tiny.json: field 'seeds': must be a non-empty list"),
    (lambda d: d.update(seeds=["0"]), "tiny.json: field 'seeds': must be a non-empty list"),
    (lambda d: d.update(noise_levels=[True]), "tiny.json: field 'noise_levels'"),
    (lambda d: d.update(noise_levels=["0.1"]), "tiny.json: field 'noise_levels'"),
    (lambda d: d.update(noise_levels=[float("inf")]), "tiny.json: field 'noise_levels'"),
    (lambda d: d["tasks"][0]["layouts"][0].__setitem__(1, [True, 3.5]),
     "task 'pair': field 'layouts': layout 1: coordinates must be numbers, got True"),
    (lambda d: d["tasks"][0]["layouts"][0].__setitem__(1, ["3.5", 0.0]),
     "task 'pair': field 'layouts': layout 1: coordinates must be numbers, got '3.5'"),
    (lambda d: d["tasks"][1].update(goal=5), "task 'path3': field 'goal': must be a goal name such as 'cycle6', got 5"),
    (lambda d: d["tasks"].append({"reference": ["tree5"]}), "field 'reference': must be a reference goal name"),
    # layouts are checked against the task's arena and radius when the suite is parsed, as the env checks them
    (lambda d: d["tasks"][0]["layouts"][0].__setitem__(1, [100.0, 0.0]),
     "task 'pair': field 'layouts': layout 1: robots [1] are outside the arena (-14.0, 6.0, -10.0, 10.0)"),
    (lambda d: d["tasks"][0].update(env={"arena": [-1.0, 2.0, -1.0, 1.0]}),
     "field 'layouts': layout 1: robots [1] are outside the arena (-1.0, 2.0, -1.0, 1.0)"),
    (lambda d: d["tasks"][0].update(env={"radius": 1.8}),
     "field 'layouts': layout 1: robots 0 and 1 overlap (3.500 m apart, bodies need 3.600 m)"),
    (lambda d: d["tasks"].append({"reference": "tree5", "env": {"arena": [-5.0, 5.0, -5.0, 5.0]}}),
     "task 'tree5': field 'layouts': layout 1: robots [0, 1] are outside the arena"),
])
def test_malformed_suite_names_file_task_and_field(tmp_path, change, message):
    data = json.loads(json.dumps(TINY))
    change(data)
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(data))
    with pytest.raises(SuiteError) as info:
        load_suite(path)
    assert message in str(info.value)


@pytest.mark.parametrize("content, message", [
    ("[" * 100_000 + "]" * 100_000, "deep.json: not valid JSON: nested too deeply"),
    (b"\xff\xfe\x00\x01binary", "deep.json: not a UTF-8 text file"),
    ("1" * 5000, "deep.json: not valid JSON"),  # Python refuses integers of more than 4300 digits
    (" " * 10_000_001, "deep.json: 10000001 bytes; a suite file may have at most 10000000"),
])
def test_unreadable_suite_files_name_the_file(tmp_path, content, message):
    path = tmp_path / "deep.json"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    with pytest.raises(SuiteError) as info:
        load_suite(path)
    assert message in str(info.value)


def test_a_folder_is_not_a_suite(tmp_path):
    (tmp_path / "folder.json").mkdir()
    with pytest.raises(SuiteError, match="folder.json: is a folder, not a suite JSON file"):
        load_suite(tmp_path / "folder.json")
    with pytest.raises(SuiteError, match="is a folder"):
        load_suite(tmp_path)
    assert load_suite("reference").name == "reference"  # shipped names still load


def test_an_unrealizable_goal_is_accepted_with_a_warning_and_recorded():
    data = {**TINY, "tasks": [{"name": "star7", "goal": "star7", "rho": 3.0, "env": {"max_steps": 5}},
                              TINY["tasks"][0]]}
    with pytest.warns(UserWarning, match="goal cannot be realized: robot 0 has 6 pairwise non-adjacent"):
        suite = parse_suite(data)
    star = make_job(suite, suite.task("star7"), "stop", layout=None, seed=0)
    with pytest.warns(UserWarning, match="goal cannot be realized"):
        episode, _ = execute(star)
    assert episode["extra"]["infeasible"].startswith("robot 0 has 6 pairwise non-adjacent neighbours")
    pair, _ = execute(make_job(suite, suite.task("pair"), "stop", layout=1, seed=0))
    assert pair["extra"] == {"truncated": True}  # the record of a realizable goal is unchanged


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


@pytest.mark.parametrize("kwargs, message", [
    ({"limit": 0}, "limit must be None or an integer >= 1, got 0"),
    ({"limit": -1}, "limit must be None or an integer >= 1, got -1"),
    ({"jobs": 0}, "jobs must be an integer >= 1, got 0"),
    ({"noise_levels": []}, "noise_levels must be None or a non-empty list"),
    ({"noise_levels": [True]}, "noise_levels must be None or a non-empty list"),
    ({"trajectories": -1}, "trajectories must be an integer >= 0"),
    ({"max_steps": 4}, r"hold_steps \(5\) exceeds max_steps \(4\)"),
    ({"controllers": ["law", "nope"]}, "unknown controller 'nope'"),
    ({"controllers": ["law:k=abc"]}, "controller spec 'law:k=abc': k must be a finite number > 0 or 'auto', got 'abc'"),
    ({"controllers": ["planner:margin=1.3"]}, "controller spec 'planner:margin=1.3' cannot run task 'pair': margin"),
])
def test_run_suite_refuses_bad_arguments_before_any_episode(tmp_path, tiny_path, kwargs, message):
    results = tmp_path / "out" / "results.json"
    controllers = kwargs.pop("controllers", ["law"])
    with pytest.raises(ValueError, match=message):
        run_suite(tiny_path, controllers, results_path=results, progress=False, **kwargs)
    assert not results.parent.exists()  # nothing ran, nothing was written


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
    log = results.with_suffix(".jsonl")
    first = run_suite(tiny_path, "law", results_path=results, progress=False)
    again = run_suite(tiny_path, "law", results_path=results, progress=False)
    assert again.computed == 0 and again.episodes == first.episodes  # same wall_s: nothing recomputed
    for path in (results, log):  # the log and the snapshot written at the end hold the same episodes
        data = load_results(path)
        assert data["suite"] == "tiny" and data["schema_version"] == 1 and data["episodes"] == first.episodes
    lines = log.read_text().splitlines()
    assert len(lines) == 5 and json.loads(lines[0]) == {"format": "minik-results", "suite": "tiny",
                                                         "schema_version": 1}
    # drop the second episode from both files: only it is run again
    log.write_text("\n".join(lines[:2] + lines[3:]) + "\n")
    data = load_results(results)
    data["episodes"].pop(1)
    results.write_text(json.dumps(data))
    third = run_suite(tiny_path, "law", results_path=results, progress=False)
    assert third.computed == 1 and strip_wall(third.episodes) == strip_wall(first.episodes)
    assert len(load_results(results)["episodes"]) == 4 and len(load_results(log)["episodes"]) == 4


def test_a_legacy_results_json_is_resumed_and_copied_into_the_log(tmp_path, tiny_path):
    # what earlier versions wrote: results.json alone, {"suite", "schema_version", "episodes"}, rewritten per episode
    results = tmp_path / "out" / "results.json"
    first = run_suite(tiny_path, "law", results_path=results, progress=False)
    results.with_suffix(".jsonl").unlink()
    legacy = first.episodes[:1] + first.episodes[2:]
    results.write_text(json.dumps({"suite": "tiny", "schema_version": 1, "episodes": legacy}))
    again = run_suite(tiny_path, "law", results_path=results, progress=False)
    assert again.computed == 1 and strip_wall(again.episodes) == strip_wall(first.episodes)
    assert [e["key"] for e in load_results(results.with_suffix(".jsonl"))["episodes"]] == (
        [e["key"] for e in legacy] + [first.episodes[1]["key"]])  # the legacy episodes first, then the new one


def test_a_torn_last_line_is_ignored_on_resume_and_cut_off(tmp_path, tiny_path):
    results = tmp_path / "out" / "results.json"
    log = results.with_suffix(".jsonl")
    first = run_suite(tiny_path, "law", results_path=results, progress=False)
    text = log.read_text()
    log.write_text(text[:len(text) - 40])  # killed while writing the last episode
    results.unlink()
    assert len(load_results(log)["episodes"]) == 3  # the torn line does not count
    again = run_suite(tiny_path, "law", results_path=results, progress=False)
    assert again.computed == 1 and strip_wall(again.episodes) == strip_wall(first.episodes)
    lines = log.read_text().splitlines()
    assert len(lines) == 5 and all(json.loads(line) for line in lines)  # the fragment was cut, not glued on
    # a log killed while writing its header is started afresh
    log.write_text('{"format": "minik-res')
    assert run_suite(tiny_path, "law", results_path=results, progress=False).computed == 0  # results.json has all
    assert len(load_results(log)["episodes"]) == 4


@pytest.mark.parametrize("content, message", [
    ('{"format": "minik-results", "suite": "tiny", "schema_version": 1}\n{"key": "a"\n{"key": "b"}\n',
     "results.jsonl: line 2 is not valid JSON"),
    ('{"suite": "tiny"}\n', "results.jsonl: line 1 is not a minik results header"),
    ('{"format": "minik-results", "suite": "tiny", "schema_version": 1}\n[1, 2]\n',
     "results.jsonl: line 2 is not an episode record"),
    ('{"format": "minik-results", "suite": "tiny", "schema_version": 9}\n', "schema_version 9 is newer"),
    ('{"format": "minik-results", "suite": "other", "schema_version": 1}\n',
     "holds results of suite 'other', not 'tiny'; write to another folder"),
])
def test_a_malformed_log_is_an_error_naming_the_file_and_line(tmp_path, tiny_path, content, message):
    log = tmp_path / "out" / "results.jsonl"
    log.parent.mkdir()
    log.write_text(content)
    with pytest.raises(ValueError, match=message):
        run_suite(tiny_path, "law", results_path=log.with_suffix(".json"), progress=False)
    assert log.read_text() == content and not log.with_suffix(".json").exists()  # nothing was written


def test_job_key_and_episode_seed_are_stable():
    # results files are resumed by key: the key hashes the resolved EnvConfig, the controller's resolved parameters
    # and the package version, so it changes with a new EnvConfig field or default (then old episodes are rerun);
    # the episode seed (the start and random stream every controller meets) must never change
    suite = parse_suite(TINY)
    job = make_job(suite, suite.tasks[0], "law", layout=1, seed=0)
    onboard = make_job(suite, suite.tasks[1], "discovery+law", layout=2, seed=3, sensor="onboard", noise=0.05)
    assert (job.key, job.episode_seed) == ("b259e6061f5de20f", 596523194)
    assert (onboard.key, onboard.episode_seed) == ("2a87ae1f125bb072", 2884663425)


def test_job_key_follows_what_the_discovery_takes_from_its_task_controller(monkeypatch):
    """discovery+planner turns at the planner's discovery_omega (its discovery_poor_link_omega on a poor link) and
    waits its discovery_min_time (the discovery's own defaults are None): a change of any is a new key (the law's is
    as before, when omega was pi/6: see test_job_key_and_episode_seed_are_stable)."""
    from controllers.planner import RelabelPlanner

    suite = parse_suite(TINY)

    def key(spec: str) -> str:
        return make_job(suite, suite.tasks[1], spec, layout=2, seed=3, sensor="onboard", noise=0.05).key

    planner, safe = key("discovery+planner"), key("discovery+safe+planner")
    monkeypatch.setattr(RelabelPlanner, "discovery_omega", 0.5)
    assert key("discovery+planner") != planner and key("discovery+safe+planner") != safe
    monkeypatch.undo()
    monkeypatch.setattr(RelabelPlanner, "discovery_min_time", 1.0)
    assert key("discovery+planner") != planner
    monkeypatch.undo()
    monkeypatch.setattr(RelabelPlanner, "discovery_poor_link_omega", 0.4)
    assert key("discovery+planner") != planner and key("discovery+safe+planner") != safe


def test_job_key_follows_resolved_defaults(monkeypatch):
    import dataclasses

    import evaluation.runner as runner
    from controllers.law import RealizationLaw

    suite = parse_suite(TINY)
    job = make_job(suite, suite.tasks[0], "discovery+law", layout=1, seed=0)
    again = make_job(suite, suite.tasks[0], "discovery+law", layout=1, seed=0)
    assert again.key == job.key
    # a controller default changes (law's k, inside the discovery wrapper): a new key, the same episode seed
    defaults = RealizationLaw.__init__.__defaults__
    monkeypatch.setattr(RealizationLaw.__init__, "__defaults__", (7,) + defaults[1:])
    patched = make_job(suite, suite.tasks[0], "discovery+law", layout=1, seed=0)
    assert patched.key != job.key and patched.episode_seed == job.episode_seed
    monkeypatch.setattr(RealizationLaw.__init__, "__defaults__", defaults)
    assert make_job(suite, suite.tasks[0], "discovery+law", layout=1, seed=0).key == job.key

    # an EnvConfig default changes (one the job's overrides do not set)
    @dataclasses.dataclass(frozen=True)
    class Patched(EnvConfig):
        success_bonus: float = 11.0

    assert "success_bonus" not in job.env
    monkeypatch.setattr(runner, "EnvConfig", Patched)
    assert make_job(suite, suite.tasks[0], "discovery+law", layout=1, seed=0).key != job.key
    monkeypatch.undo()
    monkeypatch.setattr(minik_env, "__version__", "9.9.9")  # the package version is keyed too
    assert make_job(suite, suite.tasks[0], "discovery+law", layout=1, seed=0).key != job.key


def test_ppo_key_hashes_the_model_files(tmp_path):
    import shutil

    from controllers.base import resolved_spec

    model = tmp_path / "model"
    shutil.copytree(Path(__file__).resolve().parent.parent / "models" / "ppo3-dagger", model,
                    ignore=shutil.ignore_patterns("checkpoints", "tb", "*.csv"))
    first = resolved_spec(f"discovery+ppo:{model}")
    config = json.loads((model / "config.json").read_text())
    (model / "config.json").write_text(json.dumps(config, indent=1))  # other bytes, same meaning
    assert resolved_spec(f"discovery+ppo:{model}") != first
    with pytest.raises(ValueError, match="ppo model"):
        resolved_spec(f"ppo:{tmp_path / 'missing'}")


def test_resume_refuses_episodes_of_other_code_unless_allow_mixed(tmp_path, tiny_path, capsys):
    results = tmp_path / "out" / "results.json"
    first = run_suite(tiny_path, "law", results_path=results, progress=False)
    assert all(e["package_version"] == minik_env.__version__ and "git_commit" in e for e in first.episodes)
    log = results.with_suffix(".jsonl")
    lines = log.read_text().splitlines()
    episodes = [json.loads(line) for line in lines[1:]]
    episodes[0]["git_commit"] = "0" * 40
    del episodes[1]["package_version"], episodes[1]["git_commit"]  # a legacy episode: unknown code
    log.write_text("\n".join(lines[:1] + [json.dumps(e) for e in episodes]) + "\n")
    results.unlink()
    with pytest.raises(ValueError, match=r"2 stored episode\(s\).*1 by package version .*git commit 0000000000.*"
                                         r"1 by unknown code.*--allow-mixed"):
        run_suite(tiny_path, "law", results_path=results, progress=False)
    assert run_suite(tiny_path, "law", results_path=results, progress=False, allow_mixed=True).computed == 0
    command = ["bench", "--suite", str(tiny_path), "--controllers", "law", "--out", str(results.parent), "--quiet"]
    assert main(command) != 0 and "rerun with --allow-mixed" in capsys.readouterr().err.lower()
    assert main(command + ["--allow-mixed"]) == 0


def test_records_carry_the_resolved_fault_and_noise_settings():
    suite = parse_suite(TINY)
    faults = {"dropout_rate": 0.3, "outlier_rate": 0.05, "comm_drop_rate": 0.5, "comm_delay_steps": 20,
              "odometry_noise": 0.05, "heading_noise": 0.1}
    task = SuiteTask("pair", suite.tasks[0].task, suite.tasks[0].layouts, faults)
    job = make_job(suite, task, "discovery+law", layout=1, seed=0, sensor="onboard", max_steps=20)
    episode, _ = execute(job)
    assert episode["settings"] == {"observation": "onboard", "sensor": "marker", "noise_model": "gaussian_relative",
                                   "noise_level": 0.016, **faults, "oracle_noise": 0.0, "estimator": "lsq",
                                   "provisional_lever": 2.0}
    oracle, _ = execute(make_job(suite, suite.tasks[0], "law", layout=1, seed=0, sensor="oracle", noise=0.05))
    assert (oracle["settings"]["observation"], oracle["settings"]["oracle_noise"]) == ("oracle", 0.05)
    assert oracle["settings"]["dropout_rate"] == 0.0


def test_the_faults_suite_sets_one_fault_per_task():
    suite = load_suite("faults")
    assert suite.controllers == ("discovery+law", "discovery+planner") and suite.seeds == (0,)
    seen = set()
    for task in suite.tasks:
        job = make_job(suite, task, "discovery+law", layout=1, seed=0)
        settings = episode_settings(EnvConfig.from_kwargs(**job.env))
        active = {k: v for k, v in settings.items() if k in FAULT_FIELDS and v}
        assert len(active) <= 1 and (settings["observation"], settings["sensor"]) == ("onboard", "marker")
        goal = task.name.split("-")[0]
        assert task.task == tasks.reference_task(goal)
        seen.add((goal, *active.items()))
    assert len(seen) == len(suite.tasks) == 22  # tree5 and cycle5, no fault and 5 faults at 2 levels each
    assert {f for _, *fault in seen for f, _ in fault} == FAULT_FIELDS


FAULT_FIELDS = {"dropout_rate", "outlier_rate", "comm_drop_rate", "comm_delay_steps", "odometry_noise"}


def test_ray_backend_runs_the_same_episodes_as_the_process_backend(tmp_path, tiny_path):
    pytest.importorskip("ray")
    results = tmp_path / "ray" / "results.json"
    local = run_suite(tiny_path, ["law", "random:seed=3"], progress=False)
    on_ray = run_suite(tiny_path, ["law", "random:seed=3"], jobs=2, backend="ray", results_path=results,
                       progress=False)
    assert on_ray.computed == 8 and strip_wall(on_ray.episodes) == strip_wall(local.episodes)
    logged = sorted(load_results(results.with_suffix(".jsonl"))["episodes"], key=lambda e: e["key"])
    assert strip_wall(logged) == strip_wall(sorted(local.episodes, key=lambda e: e["key"]))  # in finishing order
    again = run_suite(tiny_path, ["law", "random:seed=3"], backend="ray", results_path=results, progress=False)
    assert again.computed == 0 and again.episodes == on_ray.episodes  # resumed (no Ray is started for nothing)


@pytest.mark.parametrize("extra, message", [
    (["--address", "auto"], "an address is for the ray backend only (got backend 'process', address 'auto')"),
    (["--backend", "ray"], "the ray backend needs Ray: pip install 'minik[ray]'"),
    (["--backend", "dask"], "argument --backend: invalid choice: 'dask'"),
])
def test_cli_bench_checks_the_backend_before_running(tmp_path, tiny_path, capsys, monkeypatch, extra, message):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed: import ray raises ImportError
    out = tmp_path / "bench"
    code, err = run_cli(["bench", "--suite", str(tiny_path), "--out", str(out), "--quiet", *extra], capsys)
    assert code == 2 and message in err and "Traceback" not in err
    assert not out.exists()


# --- interrupts: Ctrl-C and kills of a parallel bench --------------------------------------------------------------
#: "stop" never realizes a pair started 3.5 m or 4 m apart: 8 short episodes (pair, 100 steps), then 4 of path3
#: from layout 1 that would run for minutes (200,000 steps), which a signal finds in flight (from layout 2, path3
#: is realized at the start: 4 short ones).
SLOW = {**TINY, "name": "slow", "env": {"observation": "oracle", "max_steps": 100, "hold_steps": 5},
        "tasks": [TINY["tasks"][0], {**TINY["tasks"][1], "env": {"max_steps": 200_000}}], "seeds": [0, 1, 2, 3]}
SHORT_EPISODES = 8
needs_proc = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads processes from /proc (Linux)")


@pytest.fixture
def bench_process():
    """Starts ``minik bench`` subprocesses; kills what is left of them (their process groups) after the test."""
    started: list[subprocess.Popen] = []
    yield started
    for process in started:
        try:  # the group outlives its leader while orphaned workers are in it
            os.killpg(process.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        process.communicate()


def start_bench(tmp_path: Path, started: list[subprocess.Popen]) -> tuple[subprocess.Popen, Path]:
    """``minik bench --jobs 2`` on the SLOW suite in its own session (so that a signal to its process group is what
    Ctrl-C in a terminal sends), and the path of its log; returns once the short episodes are written, when both
    workers run long ones."""
    suite = tmp_path / "slow.json"
    suite.write_text(json.dumps(SLOW))
    out = tmp_path / "bench"
    # SIGINT as a terminal's foreground job has it: a test run started in the background by a script ignores SIGINT
    # (POSIX shells do that to asynchronous commands), and an ignored signal stays ignored across exec
    code = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
            "from minik_cli import main; sys.exit(main())")
    command = [sys.executable, "-c", code, "bench", "--suite", str(suite), "--controllers", "stop", "--jobs", "2",
               "--out", str(out), "--quiet"]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               start_new_session=True)
    started.append(process)
    log = out / "results.jsonl"
    deadline = time.monotonic() + 180
    while not (log.exists() and log.read_text().count("\n") >= 1 + SHORT_EPISODES):  # the header, the short ones
        assert process.poll() is None, f"the bench ended early: {process.communicate()}"
        assert time.monotonic() < deadline, "the short episodes took more than 180 s"
        time.sleep(0.05)
    time.sleep(0.5)  # both workers are in long episodes now
    return process, log


def state(pid: int) -> str | None:
    """The state letter of a process (None: gone)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return None


def children(pid: int) -> list[int]:
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rpartition(")")[2].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def wait_gone(pids: list[int], timeout: float) -> list[int]:
    """The pids still running (zombies count as gone) after waiting up to ``timeout`` s for them to end."""
    deadline = time.monotonic() + timeout
    while True:
        alive = [pid for pid in pids if state(pid) not in (None, "Z")]
        if not alive or time.monotonic() > deadline:
            return alive
        time.sleep(0.1)


@needs_proc
@pytest.mark.parametrize("group", [True, False], ids=["ctrl-c", "kill-int"])
def test_ctrl_c_stops_a_parallel_bench_keeps_its_episodes_and_says_so_in_one_line(tmp_path, bench_process, group):
    process, log = start_bench(tmp_path, bench_process)
    workers = children(process.pid)
    assert len(workers) >= 2  # the two workers (and the multiprocessing resource tracker)
    # Ctrl-C in a terminal signals the bench and its workers; kill -INT the bench alone
    (os.killpg if group else os.kill)(process.pid, signal.SIGINT)
    start = time.monotonic()
    _, err = process.communicate(timeout=60)  # the episodes in flight would run for minutes
    stopped = time.monotonic() - start
    assert process.returncode == 130
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("minik bench: interrupted: ") and f"in {log}; rerun the same command" in lines[0]
    kept = load_results(log)["episodes"]
    assert SHORT_EPISODES <= len(kept) < 16 and f"{len(kept)} of 16 episodes finished ({len(kept)} in this run)" in (
        lines[0])
    assert load_results(log.with_suffix(".json"))["episodes"] == kept  # the snapshot too
    assert stopped < 5, f"took {stopped:.1f} s to stop"  # about 0.5 s on a loaded 2-core machine
    assert wait_gone(workers, timeout=5) == []


@needs_proc
def test_workers_die_with_a_killed_bench(tmp_path, bench_process):
    process, log = start_bench(tmp_path, bench_process)
    workers = children(process.pid)
    assert len(workers) >= 2
    process.kill()  # SIGKILL to the bench alone: no cleanup of its own runs
    process.communicate(timeout=30)
    assert wait_gone(workers, timeout=5) == []  # else they finish their episodes first: minutes
    assert len(load_results(log)["episodes"]) >= SHORT_EPISODES  # what was written stays readable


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
    assert main(["run", "--task", "path3", "--sensor", "oracle", "--max-steps", "100", "--video", str(video)]) == 0
    assert video.stat().st_size > 0 and "random start" in capsys.readouterr().out
    # every output of the bench lies under --out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bench", "run.gif", "tiny.json"]


def test_suite_subset_keeps_the_named_tasks_of_at_most_m_robots():
    suite = parse_suite(TINY)
    assert [t.name for t in suite.subset(max_robots=2).tasks] == ["pair"]
    assert [t.name for t in suite.subset(["path3", "pair", "path3"]).tasks] == ["path3", "pair"]
    assert [t.name for t in suite.subset(["path3", "pair"], max_robots=2).tasks] == ["pair"]
    assert suite.subset(max_robots=3).tasks == suite.tasks and suite.subset(max_robots=2).name == "tiny"
    for names, max_robots, message in ((["nope"], None, "suite 'tiny' has no task 'nope'"),
                                       ([], None, "no task names given"),
                                       (["path3"], 2, "no task of ['path3'] has at most 2 robots (the fewest: 3)"),
                                       (None, 1, "no task of suite 'tiny' has at most 1 robots (the fewest: 2)"),
                                       ("pair", None, "names must be a list of task names, got the string 'pair'"),
                                       (None, 0, "max_robots must be None or an integer >= 1, got 0"),
                                       (None, True, "max_robots must be None or an integer >= 1, got True")):
        with pytest.raises(ValueError, match=re.escape(message)):
            suite.subset(names, max_robots)


def test_cli_bench_runs_only_the_chosen_tasks(tmp_path, tiny_path, capsys):
    out = tmp_path / "bench"
    assert main(["bench", "--suite", str(tiny_path), "--controllers", "law", "--out", str(out), "--quiet",
                 "--max-robots", "2", "--trajectories", "0"]) == 0
    assert {e["task"] for e in load_results(out / "results.json")["episodes"]} == {"pair"}
    assert "--max-robots 2" in (out / "summary.md").read_text()  # the header's command reruns the subset
    out2 = tmp_path / "named"
    assert main(["bench", "--suite", str(tiny_path), "--controllers", "law", "--out", str(out2), "--quiet",
                 "--tasks", " path3, path3", "--limit", "1", "--trajectories", "0"]) == 0
    assert [e["task"] for e in load_results(out2 / "results.json")["episodes"]] == ["path3"]
    assert "--tasks path3 " in (out2 / "summary.md").read_text()
    code, err = run_cli(["bench", "--suite", str(tiny_path), "--tasks", "pair,nope", "--out", str(tmp_path / "b2"),
                         "--quiet"], capsys)
    assert code == 2 and "suite 'tiny' has no task 'nope'" in err and not (tmp_path / "b2").exists()


def test_env_overrides_beat_the_suite_and_the_task_env_and_key_the_jobs_apart(tmp_path, tiny_path, capsys):
    data = {**TINY, "tasks": [{**TINY["tasks"][0], "env": {"v_max": 0.3}}, TINY["tasks"][1]]}
    suite = parse_suite(data)
    assert suite.with_env({}) is suite
    changed = suite.with_env({"v_max": 0.25, "odometry": "exact"})
    for name in ("pair", "path3"):
        before = make_job(suite, suite.task(name), "law", layout=1, seed=0)
        after = make_job(changed, changed.task(name), "law", layout=1, seed=0)
        config = EnvConfig.from_kwargs(**after.env)
        assert (config.v_max, config.odometry, config.hold_steps) == (0.25, "exact", 5)  # the rest stays
        assert after.key != before.key and after.episode_seed == before.episode_seed
    out = tmp_path / "bench"
    assert main(["bench", "--suite", str(tiny_path), "--controllers", "law", "--out", str(out), "--quiet",
                 "--tasks", "pair", "--limit", "1", "--trajectories", "0", "--env", "v_max=0.25"]) == 0
    assert "--env v_max=0.25" in (out / "summary.md").read_text()  # the header's command reruns it
    code, err = run_cli(["run", "--task", f"{tiny_path}:pair", "--env", "radius=2.0"], capsys)
    assert code == 2 and "layout 1: robots 0 and 1 overlap" in err


def test_trajectory_plots_stay_in_their_folder(tmp_path):
    suite = parse_suite(TINY)
    episode = {"task": "pair", "layout": 1, "seed": 0, "controller": "discovery+ppo:../../../../evil", "sensor": "/x",
               "realized": False, "time_to_realize": None, "trajectory": {"poses": np.zeros((3, 2, 3)).tolist()}}
    folder = tmp_path / "out" / "trajectories"
    [path] = plot_episode_trajectories([episode], suite, folder)
    assert path.parent == folder and path.name == "pair_pos1_discovery+ppo-..-..-..-..-evil_-x.png"
    assert [p for p in tmp_path.rglob("*") if p.is_file()] == [path]
    assert plot_name("..", "x") == "-.._x.png" and plot_name("a b", "c:d") == "a-b_c-d.png"


def run_cli(args: list[str], capsys) -> tuple[int, str]:
    """Exit code and stderr of ``minik ARGS``; argparse errors exit 2 too."""
    try:
        code = main(args)
    except SystemExit as exc:
        code = exc.code
    return code, capsys.readouterr().err


@pytest.mark.parametrize("extra, message", [
    (["--controllers", "law,nope"], "minik bench: error: unknown controller 'nope' in spec 'nope'"),
    (["--controllers", "law:k=abc"], "minik bench: error: controller spec 'law:k=abc': k must be a finite number"),
    (["--controllers", "law:v_max=-1"], "v_max must be a finite number > 0 or None, got -1"),
    (["--limit", "-1"], "argument --limit: expected an integer >= 1, got '-1'"),
    (["--limit", "0"], "argument --limit: expected an integer >= 1, got '0'"),
    (["--noise", ""], "argument --noise: expected comma-separated noise levels, got ''"),
    (["--noise", "0.1,nan"], "argument --noise: expected comma-separated finite numbers >= 0"),
    (["--jobs", "0"], "argument --jobs: expected an integer >= 1, got '0'"),
    (["--trajectories", "-2"], "argument --trajectories: expected an integer >= 0"),
    (["--max-steps", "4"], "minik bench: error: hold_steps (5) exceeds max_steps (4)"),
    (["--env", "foo=1"], "argument --env: unknown EnvConfig field 'foo'; valid fields: ['arena',"),
    (["--env", "hold_steps"], "argument --env: expected KEY=VALUE (an EnvConfig field), got 'hold_steps'"),
    (["--env", "noise_level=0.1"], "argument --env: set noise_level with --noise, not --env"),
    (["--env", "dt=-1"], "env overrides {'dt': -1} on task 'pair' of suite 'tiny': dt must be"),
    (["--env", "hold_steps=80"], "hold_steps (80) exceeds max_steps (50)"),
    (["--env", "arena=[-1, 1, -1, 1]"], "on task 'pair' of suite 'tiny': layout 1: robots [1] are outside the arena"),
])
def test_cli_bench_refuses_bad_input_before_running(tmp_path, tiny_path, capsys, extra, message):
    out = tmp_path / "bench"
    code, err = run_cli(["bench", "--suite", str(tiny_path), "--controllers", "law", "--out", str(out), "--quiet",
                         *extra], capsys)
    assert code == 2 and message in err and "Traceback" not in err
    assert not out.exists()


def test_cli_checks_output_paths_and_rho_before_running(tmp_path, tiny_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    for out, message in ((blocker, "is a file, not a folder"), (blocker / "sub", "a-file' is a file, not a folder")):
        code, err = run_cli(["bench", "--suite", str(tiny_path), "--out", str(out), "--quiet"], capsys)
        assert code == 2 and message in err
    task = ["run", "--task", f"{tiny_path}:pair", "--sensor", "oracle"]
    for video, message in (("x.avi", "video path must end in .gif or .mp4, got 'x.avi'"),
                           (str(blocker / "x.gif"), "a-file' is a file, not a folder"),
                           (str(tmp_path), "video path must end in .gif or .mp4")):
        code, err = run_cli([*task, "--video", video], capsys)
        assert code == 2 and message in err
    code, err = run_cli(["run", "--task", "tree5", "--rho", "2"], capsys)
    assert code == 2 and "--rho applies to a named goal such as cycle6; task 'tree5' has its own rho (3 m)" in err
    code, err = run_cli([*task, "--rho", "2"], capsys)
    assert code == 2 and "has its own rho" in err
    code, err = run_cli(["run", "--task", "cycle6", "--rho", "-1"], capsys)
    assert code == 2 and "argument --rho: expected a finite number > 0, got '-1'" in err
    code, err = run_cli([*task, "--controller", "law:k=inf"], capsys)
    assert code == 2 and "k must be a finite number > 0, got inf" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file", "tiny.json"]  # nothing was written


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


def test_a_team_that_never_connects_says_so_in_the_record():
    import minik_env
    from controllers import make_controller
    from evaluation.episode import run_episode

    # two groups 12 m apart, beyond the 4 m camera range, and a discovery that only turns in place
    env = minik_env.parallel_env([[0, 1, 0], [1, 0, 1], [0, 1, 0]], 3.0, max_steps=100)
    record, _ = run_episode(env, make_controller("discovery:explore=False+stop"), seed=0,
                            initial_poses=[[-12.0, 0.0, 0.0], [-11.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    assert not record.realized and record.known_fraction < 1.0
    assert record.extra["unconnected"] == (f"the team never connected: {record.known_fraction:.0%} of the robot "
                                           f"pairs known after 10 s")
    connected, _ = run_episode(minik_env.parallel_env([[0, 1], [1, 0]], 3.0, max_steps=100),
                               make_controller("discovery+stop"), seed=0, initial_poses=[[0.0, 0.0], [1.5, 0.0]])
    assert "unconnected" not in connected.extra
    # with connect_limit_s the episode ends there, says why, and a connected team is not cut short
    limited = minik_env.parallel_env([[0, 1, 0], [1, 0, 1], [0, 1, 0]], 3.0, max_steps=1000, connect_limit_s=5.0)
    record, _ = run_episode(limited, make_controller("discovery:explore=False+stop"), seed=0,
                            initial_poses=[[-12.0, 0.0, 0.0], [-11.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    assert record.steps == 50 and record.extra["truncated"]
    assert record.extra["unconnected"].endswith("known after 5 s (ended by connect_limit_s)")
    together = minik_env.parallel_env([[0, 1], [1, 0]], 3.0, max_steps=150, connect_limit_s=8.0)
    record, _ = run_episode(together, make_controller("discovery+stop"), seed=0,
                            initial_poses=[[0.0, 0.0], [1.5, 0.0]])  # they know each other at 5 s
    assert record.steps > 80 and "unconnected" not in record.extra  # it ran past the 8 s limit


def test_last_step_infos_say_why_the_episode_ended():
    import minik_env

    for limits, reason in (({"max_steps": 3}, "max_steps"), ({"max_steps": 50, "connect_limit_s": 0.2},
                                                              "unconnected")):
        env = minik_env.parallel_env([[0, 1], [1, 0]], 3.0, **limits)
        env.reset(seed=0, options={"initial_poses": [[-12.0, 0.0, 0.0], [0.0, 0.0, 0.0]]})
        steps = []
        while env.agents:
            _, _, _, truncations, infos = env.step({a: np.zeros(2, np.float32) for a in env.agents})
            steps.append(infos["robot_0"].get("end_reason"))
        assert steps[-1] == reason and all(r is None for r in steps[:-1]) and all(truncations.values())
    env = minik_env.parallel_env([[0, 1], [1, 0]], 3.0, observation="oracle", hold_steps=2)
    env.reset(seed=0, options={"initial_poses": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]})
    infos = [env.step({a: np.zeros(2, np.float32) for a in env.agents})[4] for _ in range(2)]
    assert infos[-1]["robot_1"]["end_reason"] == "realized" and not env.agents
    with pytest.raises(ValueError, match="connect_limit_s must be a finite number > 0"):
        minik_env.parallel_env([[0, 1], [1, 0]], 3.0, connect_limit_s=0.0)


def test_sensor_and_noise_labels_of_every_sensor():
    from evaluation.runner import SENSOR_SETTINGS, noise_label, noise_level, sensor_label

    labels = {name: EnvConfig(**settings) for name, settings in SENSOR_SETTINGS.items()}
    assert {name: sensor_label(config) for name, config in labels.items()} == {name: name for name in labels}
    assert [noise_label(labels[name]) for name in ("onboard", "oracle", "aruco_image", "matched")] == [
        "gaussian_relative", "none", "image", "matched"]
    assert noise_level(labels["onboard"]) == EnvConfig().sensor_config().noise_level
    assert noise_level(labels["matched"]) == noise_level(labels["aruco_image"]) == 0.0
