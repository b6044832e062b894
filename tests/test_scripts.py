"""The scripts under scripts/: by default they write under out/, never into docs/ (the docs are regenerated on
purpose, by passing the docs paths explicitly)."""

from __future__ import annotations

import ast
import importlib.util
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted([*(ROOT / "scripts").glob("*.py"), *(ROOT / "benchmarks").glob("*.py")])


# the estimator settings of minik_v5 (both off), before the far-pair defaults
V5 = (("trust_range_factor", 0.0), ("still_window_s", 0.0))

def argparse_defaults(path: Path) -> dict[str, str]:
    """``{option: source of its default}`` of every ``add_argument(..., default=...)`` call in a script."""
    defaults = {}
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "add_argument":
            for keyword in node.keywords:
                if keyword.arg == "default":
                    name = node.args[0].value if node.args and isinstance(node.args[0], ast.Constant) else "?"
                    defaults[name] = ast.unparse(keyword.value)
    return defaults


def test_the_scan_sees_output_defaults():
    # the scan must find the output options of the scripts that write figures, or the test below proves nothing
    defaults = {path.stem: argparse_defaults(path) for path in SCRIPTS}
    assert "out/figures/img/sensor_calibration.png" in defaults["calibrate_sensor"]["--png"]
    assert "out/figures" in defaults["onboard_noise_study"]["--out"]
    assert "out/figures/data/estimator_noise.json" in defaults["estimator_noise_experiment"]["--out"]


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.name)
def test_no_script_writes_into_docs_by_default(path):
    into_docs = {name: source for name, source in argparse_defaults(path).items() if "docs" in source}
    assert not into_docs, f"{path.name}: defaults point into docs/ (use out/): {into_docs}"


PROJECT_PACKAGES = ("minik_env", "controllers", "evaluation", "training", "minik_cli")


@pytest.fixture(scope="module")
def shadow_packages(tmp_path_factory) -> Path:
    """A folder of same-named packages that refuse to import: another checkout's installed copy, say."""
    folder = tmp_path_factory.mktemp("shadow")
    for name in PROJECT_PACKAGES:
        (folder / name).mkdir()
        (folder / name / "__init__.py").write_text(f"raise ImportError('the shadow {name}, not the checkout')\n")
    return folder


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.name)
def test_every_script_runs_the_code_of_its_own_checkout(path, shadow_packages):
    # a script run as `python scripts/X.py` has scripts/ first on sys.path, not the checkout: without its own
    # sys.path entry it imports whatever minik is installed (the rerun of a worktree once ran main's code so)
    env = {**os.environ, "PYTHONPATH": str(shadow_packages)}
    ran = subprocess.run([sys.executable, str(path), "--help"], cwd=shadow_packages, env=env, capture_output=True,
                         text=True, timeout=120)
    assert ran.returncode == 0 and "shadow" not in ran.stderr, f"{path.name}: {ran.stderr[-500:]}"


def load_script(name: str):
    """A script under scripts/ as a module (they are not a package)."""
    path = Path(__file__).resolve().parents[1] / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"script_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_soak_reports_memory_and_speed_across_resets(tmp_path):
    out = tmp_path / "soak.json"
    script = Path(__file__).resolve().parents[1] / "scripts" / "soak.py"
    subprocess.run([sys.executable, str(script), "--steps", "250", "--every", "100", "--max-steps", "60", "--out",
                    str(out)], check=True, capture_output=True)
    report = json.loads(out.read_text())
    assert (report["steps"], report["n_robots"], report["episodes"]) == (250, 5, 5)  # 60-step episodes: 4 resets
    assert [s["step"] for s in report["rss"]] == [0, 100, 200, 250]
    assert all(s["rss_mib"] > 0 for s in report["rss"]) and report["peak_rss_mib"] >= report["rss"][0]["rss_mib"]
    assert report["steps_per_s"] > 0 and report["command"].endswith(f"--out {out}")


def test_faults_table_reads_the_fault_from_the_record():
    faults_table = load_script("faults_table")
    base = {"settings": {name: 0 for name in faults_table.FAULTS}, "collisions": 0, "estimate_error": 0.01}

    def episode(task, controller, realized, **fault):
        return {**base, "key": task + controller, "task": task, "controller": controller, "realized": realized,
                "settings": {**base["settings"], **fault}}

    episodes = [episode("tree5-x", "law", True), episode("cycle5-x", "law", False),
                episode("tree5-y", "law", True, comm_drop_rate=0.9), episode("cycle5-y", "law", True,
                                                                              comm_drop_rate=0.9)]
    rows = faults_table.table(episodes, ["law"]).splitlines()[2:]
    assert rows == ["| none | - | law | 1/1 | 0/1 | 1/2 | 0.00 | 0.010 |",
                    "| message drop | 0.9 | law | 1/1 | 1/1 | 2/2 | 0.00 | 0.010 |"]  # the task names say nothing
    with pytest.raises(ValueError, match="several faults"):
        faults_table.fault_of(episode("tree5-z", "law", True, comm_drop_rate=0.5, dropout_rate=0.3))


def test_speed_benchmark_times_the_sb3_slots_over_worker_processes():
    path = ROOT / "benchmarks" / "speed.py"
    spec = importlib.util.spec_from_file_location("bench_speed_module", path)
    speed = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(speed)
    run, agents, envs = speed.slots_runner(2, 2, 3)  # 2 copies, one in each of 2 worker processes, 3 steps
    assert (agents, envs) == (speed.PEER_N, 2) and run() > 0.0 and run() > 0.0  # steps on past the first call


def test_speed_benchmark_parts_add_up_to_the_step(tmp_path):
    out = tmp_path / "speed.json"
    # one step, so the check does not depend on the machine's load: every part was timed (> 0) and none twice (a
    # part counted inside another, through nested wrappers, would make the rest of the step negative)
    subprocess.run([sys.executable, str(ROOT / "benchmarks" / "speed.py"), "--steps", "1", "--repeats", "1",
                    "--sizes", "3,4", "--skip", "peers,sampler,image,planning", "--json", str(out)], check=True,
                   capture_output=True, text=True, timeout=300)
    rows = json.loads(out.read_text())["scaling"]
    assert [r["n"] for r in rows] == [3, 4]
    for r in rows:
        parts = [r[f"{p}_ms"] for p in ("physics", "sensing", "estimation", "observations")]
        assert all(p > 0 for p in parts) and r["discovery+law_ms_per_robot"] > 0
        assert r["rest of step_ms"] >= 0.0 and sum(parts) <= r["total_ms"]
    bad = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "speed.py"), "--skip", "peer"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "unknown --skip parts ['peer']" in bad.stderr


def test_estimates_stay_right_while_a_small_team_sees_itself():
    # issue target on a small case: while the team is connected by sight within window_s, the median
    # placement error stays under 0.1 m at every step (random-3's first goal, the planner, noise 0.05)
    health = load_script("estimate_health")
    assert health.connected(np.array([[0, 1, 0], [1, 0, 0], [0, 0, 0]], dtype=bool)) is False
    assert health.connected(np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], dtype=bool)) is True
    result = health.episode(3, "discovery+planner", 0, 1500)
    assert result["realized"] and result["connected_steps"] > 100
    assert result["max_median"] < health.TARGET and result["share_over"] == 0.0


def test_estimates_stay_right_while_a_team_of_seven_in_random_motion_sees_itself():
    # the case the rank lever fixed: random-7 from reset(seed=1). With fits ranked at the gate's 3 m the chains
    # followed a fresh fit 0.026 rad off in rotation and the median error reached 0.117 m on 94 % of the 83 steps
    # connected by sight (0.060 m at most with the 10 m rank lever)
    result = load_script("estimate_health").episode(7, "discovery+random:seed=0", 0, 1500, seed=1)
    assert result["connected_steps"] > 50 and result["max_median"] < 0.1 and result["wrong_fresh"] == 0


@pytest.mark.parametrize("script", ["estimate_health", "time_split"])
def test_the_gate_experiments_refuse_a_bad_knob_before_any_episode(script, tmp_path, monkeypatch):
    from minik_env import estimation

    module = load_script(script)
    out = tmp_path / "out.md"
    gate = estimation._TRUST_FLOOR, estimation._LEVER_ARM
    for knob in ("--trust-floor", "--lever-arm"):
        for bad in ("0", "-0.1", "nan", "inf"):
            monkeypatch.setattr(sys, "argv", [f"{script}.py", knob, bad, "--out", str(out)])
            with pytest.raises(SystemExit) as stop:
                module.main()
            assert stop.value.code == 2 and not out.exists()
    assert (estimation._TRUST_FLOOR, estimation._LEVER_ARM) == gate


def test_fit_calibration_measures_the_fits_against_the_true_frames(monkeypatch, capsys):
    # random-3 from seeds 0-5 and 13 under the law: pooled, the fits' rotation errors are of the size their variances
    # say (rms z 1.18 over 459 samples; 0.89 in minik_v5); a fit's own variance ten times too small would read rms z
    # near 3. One episode can read far from 1: at seed 13 the first fit of pair 0-2, at 66 s, is 2.3 degrees off at
    # a standard deviation of 0.68 (3.3) and is kept for 14 s of samples (rms z 1.78 for the episode)
    calibration = load_script("fit_calibration")
    z = np.concatenate([calibration.rotation_z(3, "discovery+law", seed=seed, steps=1000)["z"]
                        for seed in (0, 1, 2, 3, 4, 5, 13)])
    assert z.size > 200 and 0.5 < np.sqrt(np.mean(z**2)) < 1.5
    monkeypatch.setattr(sys, "argv", ["fit_calibration.py", "--size", "11"])
    with pytest.raises(SystemExit) as stop:
        calibration.main()
    assert stop.value.code == 2


@pytest.mark.parametrize("seed", ["-1", "0-", "a", "3,,4", "", "2.5", "5-3"])
def test_estimate_health_refuses_a_bad_seed_before_any_episode(tmp_path, monkeypatch, seed):
    health = load_script("estimate_health")
    out = tmp_path / "health.md"
    monkeypatch.setattr(sys, "argv", ["estimate_health.py", "--seed", seed, "--out", str(out)])
    with pytest.raises(SystemExit) as stop:
        health.main()
    assert stop.value.code == 2 and not out.exists()


def test_estimate_health_reads_seed_ranges_and_gives_its_verdict_over_every_episode(tmp_path):
    health = load_script("estimate_health")
    assert health.parse_seeds("4") == [4] and health.parse_seeds("0-3") == [0, 1, 2, 3]
    assert health.parse_seeds("7, 2-3") == [7, 2, 3]
    rows = [{"seed": s, "goal": 0, "n": n, "controller": c, "connected_steps": k, "max_median": m}
            for s, n, c, k, m in ((0, 3, "discovery+law", 200, 0.071), (1, 3, "discovery+law", 150, 0.113),
                                  (1, 10, "discovery+planner", 0, None), (2, 5, "discovery+planner", 90, 0.099))]
    lines = health.verdict(rows)
    assert lines[0].startswith("Episodes whose team connected by sight: 3 of 4;") and lines[0].endswith(": 1.")
    assert lines[1:] == ["- seed 1, N = 3, `discovery+law`: 0.113 m"]
    for r, steps, done in zip(rows, (400, 500, 1500, 801), (True, True, False, True)):
        r.update(steps=steps, realized=done)
    assert health.realized(rows) == ["- `discovery+law` realized 2 of 2, median 45.0 s",
                                     "- `discovery+planner` realized 1 of 2, median 80.1 s"]
    health.plot(rows, tmp_path / "plot" / "health.png")
    assert (tmp_path / "plot" / "health.png").stat().st_size > 1000


def test_the_gate_knobs_set_the_weighting_the_env_builds(monkeypatch):
    import argparse

    from minik_env import estimation
    from minik_env.config import SensorConfig

    monkeypatch.setattr(estimation, "_TRUST_FLOOR", estimation._TRUST_FLOOR)  # restored after the test
    monkeypatch.setattr(estimation, "_LEVER_ARM", estimation._LEVER_ARM)
    knobs = load_script("estimator_knobs")
    parser = argparse.ArgumentParser()
    knobs.add_arguments(parser)
    assert estimation.Weighting.from_sensor(SensorConfig()).lever_arm == 3.0  # the env's default
    knobs.apply(parser, parser.parse_args(["--lever-arm", "1.5", "--trust-floor", "0.1"]))
    weighting = estimation.Weighting.from_sensor(SensorConfig())
    assert weighting.lever_arm == 1.5 and weighting.trusted_variance() == pytest.approx(0.1 ** 2)
    with pytest.raises(SystemExit):  # one bad knob: neither is set
        knobs.apply(parser, parser.parse_args(["--lever-arm", "2", "--trust-floor", "0"]))
    assert estimation._LEVER_ARM == 1.5 and estimation._TRUST_FLOOR == 0.1


def test_discovery_table_times_teams_within_their_bound():
    from minik_env.config import EnvConfig

    discovery = load_script("discovery_table")
    in_sight = discovery.connect(3, 1, 60.0)  # random-3 seed 1: starts within 4 m, connected by the first turn
    assert in_sight["spread"] < 4.0 and in_sight["time"] < 15.0 and in_sight["known"] == 1.0
    assert discovery.connect(3, 1) == in_sight  # by default a team is given twice its bound, here far beyond 15 s
    # random-3 seed 3: one robot 5 m from the other two; the search before the anchored one never connected it
    split = discovery.connect(3, 3, 120.0)
    assert split["time"] is not None and 12.0 < split["time"] <= split["bound"] and split["known"] == 1.0
    assert "| 3 | 2/2 | 2 |" in discovery.row(3, [in_sight, split])
    assert "| 3 | 2/2 | 1 |" in discovery.row(3, [in_sight, {**split, "bound": split["time"] - 1.0}])
    # --corners: the anchor at the arena's centre, the others in the four corners in turn, 0.3-3 m from the walls
    config = EnvConfig()
    starts = discovery.corner_starts(5, 0, config)
    xmin, xmax, ymin, ymax = config.arena
    np.testing.assert_allclose(starts[0], [(xmin + xmax) / 2, (ymin + ymax) / 2, 0.0])
    corners = np.array([(xmin, ymin), (xmax, ymin), (xmin, ymax), (xmax, ymax)])
    gaps = np.abs(starts[1:, :2] - corners)
    assert np.all((gaps >= 0.3) & (gaps <= discovery.CORNER_M))
    # the planner's turn, pi/3: the same team connects sooner, within its own (shorter) bound
    fast = discovery.connect(3, 3, 120.0, omega=math.pi / 3)
    assert fast["bound"] < split["bound"] and fast["time"] is not None and fast["time"] <= fast["bound"]
    # a searcher that may stay six turns while it is seen (the default): its bound counts that stop, 4 turns of 12 s
    # longer than the two turns of seen_turns=2
    brief = discovery.connect(3, 3, 120.0, seen_turns=2.0)
    assert split["bound"] == pytest.approx(brief["bound"] + 4 * 12.0) and brief["time"] <= brief["bound"]


def test_time_split_adds_up_to_the_time_to_realize():
    from evaluation.runner import make_job
    from evaluation.suite import load_suite

    time_split = load_script("time_split")
    suite = load_suite("reference")
    task = next(t for t in suite.tasks if t.name == "tree5")
    rows = {}
    for spec in ("discovery+planner", "discovery+law"):
        job = make_job(suite, task, spec, layout=2, seed=0, sensor="onboard", noise=0.05)
        rows[spec] = row = time_split.split(job, spec)
        assert row["realized"] and row["first known"] <= row["known"] and row["placed"] <= row["known"]
        assert row["placed"] <= row["discovery"] < row["first"] < row["done"]
        assert abs((row["done"] - row["first"]) - 9.9) < 1e-6  # the 10 s hold: 100 steps, counted from the first
    planner, law = rows["discovery+planner"], rows["discovery+law"]
    # the planner hands over once everyone is placed (provisional estimates, the default), the law once known
    assert planner["placed"] < planner["known"] and planner["discovery"] <= planner["placed"] + 0.1 + 1e-9
    assert law["known"] <= law["discovery"]
    assert law["discovery"] >= 12.0 - 1e-9  # the law turns at least one full turn at pi/6 rad/s
    assert 0.0 < planner["bound"] < 60.0 and law["bound"] is None  # metres of planned displacement at 0.2 m/s


def test_time_split_writes_every_episode_row(tmp_path, monkeypatch):
    """--episodes: one JSON line per episode, with its goal and layout, whose times are the table's inputs."""
    import json
    import sys

    time_split = load_script("time_split")
    table, episodes = tmp_path / "split.md", tmp_path / "episodes.jsonl"
    monkeypatch.setattr(sys, "argv", ["time_split.py", "--controllers", "discovery+planner", "--limit", "1",
                                      "--out", str(table), "--episodes", str(episodes)])
    assert time_split.main() == 0
    rows = [json.loads(line) for line in episodes.read_text().splitlines()]
    assert [(r["task"], r["layout"]) for r in rows] == [("cycle5", 1), ("path5", 1), ("edge_plus_path3", 1),
                                                        ("tree5", 1)]
    assert all(r["controller"] == "discovery+planner" and r["realized"] for r in rows)
    done = sorted(r["done"] for r in rows)
    row = table.read_text().splitlines()[2].split("|")  # the planner's row; its 8th column: time to realize
    assert row[8].strip() == f"{(done[1] + done[2]) / 2:.1f}"


@pytest.mark.parametrize("script", ["time_split", "estimate_health"])
def test_a_spec_with_several_parameters_reaches_the_episodes_whole(script, tmp_path, monkeypatch):
    """``planner:margin=0.3,slow_radius=0.1`` is one spec (``evaluation.cli.split_specs``), not two."""
    import sys

    module = load_script(script)
    seen = []

    def stop(*args):
        seen.append(args[1])  # split(job, spec), episode(n, spec, ...)
        raise KeyboardInterrupt  # the first episode is enough

    monkeypatch.setattr(module, "split" if script == "time_split" else "episode", stop)
    monkeypatch.setattr(sys, "argv", [f"{script}.py", "--controllers", "discovery+planner:margin=0.3,slow_radius=0.1",
                                      "--out", str(tmp_path / "out.md")])
    with pytest.raises(KeyboardInterrupt):
        module.main()
    assert seen == ["discovery+planner:margin=0.3,slow_radius=0.1"]


def test_time_split_refuses_a_bad_noise_level_before_any_episode(monkeypatch, capsys):
    import sys

    time_split = load_script("time_split")
    monkeypatch.setattr(time_split, "split", lambda *a: pytest.fail("an episode ran"))
    for bad in ("-0.01", "nan", "inf"):
        monkeypatch.setattr(sys, "argv", ["time_split.py", "--noise", bad])
        with pytest.raises(SystemExit) as exit_info:
            time_split.main()
        assert exit_info.value.code == 2 and "--noise must be a finite level >= 0" in capsys.readouterr().err


def test_trust_gate_errors_reach_the_looser_gates_first_and_refuse_bad_gates(tmp_path, monkeypatch, capsys):
    """One layout per goal: every pair that reaches the estimator's own gate (0.07 m) reached the looser ones no
    later, with finite errors; bad gates are refused before any episode runs."""
    import sys

    script = load_script("trust_gate_errors")
    table = tmp_path / "gates.md"
    monkeypatch.setattr(sys, "argv", ["trust_gate_errors.py", "--limit", "1", "--out", str(table)])
    assert script.main() == 0
    rows = [line.split("|")[1:-1] for line in table.read_text().splitlines()[2:]]
    (loose, mid, strict) = [(float(r[0]), int(r[1]), float(r[2]), float(r[5])) for r in rows]
    assert loose[0] == 0.1 and strict[0] == 0.07
    assert strict[1] > 0 and loose[1] >= mid[1] >= strict[1]  # a pair under 0.07 m passed 0.085 and 0.10 m
    assert loose[2] <= mid[2] <= strict[2] < 8.0  # and no later (median time, s)
    assert all(0.0 < r[3] < 0.5 for r in (loose, mid, strict))  # 90th percentile of the errors, m
    monkeypatch.setattr(script, "first_passes", lambda *a: pytest.fail("an episode ran"))
    for bad in ("0.1,x", "0,0.07", "-0.1", "nan"):
        monkeypatch.setattr(sys, "argv", ["trust_gate_errors.py", "--gates", bad])
        with pytest.raises(SystemExit) as exit_info:
            script.main()
        assert exit_info.value.code == 2 and "--gates must be" in capsys.readouterr().err


def test_image_matched_fit_recovers_the_parameters_it_was_given():
    """fit_image_matched on synthetic samples drawn from the image-matched model's own formulas (not from renders)."""
    from minik_env.config import CameraConfig
    from minik_env.sensing.noise import logistic, perspective_cue

    calibrate = load_script("calibrate_sensor")
    camera, rng, n = CameraConfig(), np.random.default_rng(0), 3000
    side_px = camera.fx * camera.marker_side
    truth = {"min_pixel_size": 11.0, "detection_softness_px": 2.0, "range_bias_px": 0.4, "flip_cue_px": 0.4,
             "flip_softness_px": 0.1, "noise_level": 0.008, "heading_noise_rad": 0.05}
    distance, bearing = rng.uniform(0.5, 5.5, n), np.radians(rng.uniform(-30.0, 30.0, n))
    view = np.radians(rng.uniform(0.0, 85.0, n))
    pixels = side_px * np.cos(view) / (distance * np.cos(bearing))
    chance = logistic((pixels - truth["min_pixel_size"]) / truth["detection_softness_px"])
    detected = (rng.random(n) < chance) & (distance <= 5.0) & (view <= np.radians(80.0))
    along = truth["range_bias_px"] * distance ** 2 / side_px  # (n,) m of outward bias
    noise = rng.normal(size=(n, 2)) * truth["noise_level"] * distance[:, None]
    cue = perspective_cue(side_px / distance, np.sin(view), camera.fx)
    flipped = rng.random(n) < 0.5 * logistic((truth["flip_cue_px"] - cue) / truth["flip_softness_px"])
    data = {"distance": distance, "bearing": bearing, "view_angle": view, "pixels": pixels, "detected": detected,
            "error_x": along * np.cos(bearing) + noise[:, 0], "error_y": along * np.sin(bearing) + noise[:, 1],
            "error_radial": along / distance + rng.normal(scale=0.002, size=n), "flipped": flipped & detected,
            "error_normal": np.where(flipped, -2 * view, 0.0) + rng.normal(scale=truth["heading_noise_rad"], size=n)}
    fit = calibrate.fit_image_matched(data, camera, calibrate.fit_gates(data, camera))
    assert (fit["max_range"], fit["max_view_angle_deg"]) == (5.0, 80.0)
    assert abs(fit["min_pixel_size"] - 11.0) <= 0.5 and abs(fit["detection_softness_px"] - 2.0) <= 0.5
    assert fit["range_bias_px"] == pytest.approx(0.4, rel=0.1)
    assert abs(fit["flip_cue_px"] - 0.4) <= 0.1 and fit["flip_softness_px"] <= 0.3
    assert fit["noise_level"] == pytest.approx(0.008, rel=0.1)
    assert fit["heading_noise_rad"] == pytest.approx(0.05, rel=0.15)
    assert fit["binned_rate_rms_soft"] < fit["binned_rate_rms_hard"]


def test_episode_hashes_repeat_and_tell_a_changed_episode(tmp_path, capsys):
    hashes = load_script("episode_hashes")
    tree5 = hashes.tasks.reference_task("tree5")
    first = hashes.episode_hash(tree5.A, tree5.rho, 30)
    assert first == hashes.episode_hash(tree5.A, tree5.rho, 30)  # deterministic
    assert first[0] == 30 and first[1] != hashes.episode_hash(tree5.A, tree5.rho, 30, seed=1)[1]
    assert first[1] != hashes.episode_hash(tree5.A, tree5.rho, 30, noise_level=0.05)[1]  # the sensor noise shows
    # --check exits 1 on a difference and names the case; a missing file is refused before anything runs
    # (the one-machine layout of before is read as it was)
    here, stale = hashes.machine_line(), {"random-5": {"steps": 600, "hash": "0" * 16}}
    stored = tmp_path / "hashes.json"
    stored.write_text(json.dumps({"machine": here, "cases": stale}))
    with pytest.raises(SystemExit) as missing:
        hashes.main(["--check", str(tmp_path / "absent.json")])
    assert missing.value.code == 2 and "no such file" in capsys.readouterr().err
    cases = hashes.cases()
    hashes.cases = lambda: {"random-5": {**cases["random-5"], "steps": 20}}
    assert hashes.main(["--check", str(stored)]) == 1
    assert "differ from" in capsys.readouterr().out and "random-5" in stored.read_text()
    # a file without this machine's set is refused before any episode runs, naming the machines it has
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"machines": {"another CPU": {"cases": stale}}}))
    hashes.cases = lambda: pytest.fail("ran episodes for a file it cannot check against")
    with pytest.raises(SystemExit) as unknown:
        hashes.main(["--check", str(other)])
    assert unknown.value.code == 2 and "no hashes for this machine" in capsys.readouterr().err
    # --write adds this machine's set beside the others; the check then passes
    hashes.cases = lambda: {"random-5": {**cases["random-5"], "steps": 20}}
    assert hashes.main(["--write", str(other)]) == 0
    assert set(hashes.stored_sets(other)) == {"another CPU", here}
    assert hashes.stored_sets(other)["another CPU"] == stale
    # a case dropped from this machine's set is named as not checked; the others still are
    hashes.cases = lambda: {"random-5": {**cases["random-5"], "steps": 20}, "gone": {**cases["random-5"], "steps": 20}}
    assert hashes.main(["--check", str(other)]) == 0
    out = capsys.readouterr().out
    assert "not stored for this machine, so not checked: gone" in out and "all 1 stored cases the same" in out
    hashes.cases = lambda: {"random-5": {**cases["random-5"], "steps": 21}, "gone": {**cases["random-5"], "steps": 20}}
    assert hashes.main(["--check", str(other)]) == 1  # a stored case that changed still fails beside one not stored
    capsys.readouterr()
    hashes.cases = lambda: {"random-5": {**cases["random-5"], "steps": 20}}
    assert hashes.main(["--check", str(other)]) == 0 and not list(tmp_path.glob("*.partial"))
    # a file that is not a hashes file, or a folder to write to, is refused before any episode runs
    hashes.cases = lambda: pytest.fail("ran episodes for a path it cannot use")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"machines": {here: {"cases": ["not", "a", "set"]}}}))
    for argv, message in ((["--check", str(bad)], "not a hashes file"), (["--write", str(bad)], "not a hashes file"),
                          (["--write", str(tmp_path)], "is not a file")):
        with pytest.raises(SystemExit) as refused:
            hashes.main(argv)
        assert refused.value.code == 2 and message in capsys.readouterr().err


def test_travel_floor_bounds_and_orders_the_farthest_travels():
    floor = load_script("travel_floor")
    A = np.array([[0, 1, 0], [1, 0, 0], [0, 0, 0]])
    start = np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 1.0]])  # the pair (0, 1) 2 m too far; (1, 2) 2 m too near
    assert floor.pairwise_bound(A, start, 3.0) == pytest.approx(1.0)
    assert floor.pairwise_bound(A, np.array([[0.0, 0.0], [1.0, 0.0], [10.0, 0.0]]), 3.0) == 0.0
    task = floor.tasks.reference_task("cycle5")
    start = floor.tasks.reference_layout(4)[:, :2]
    travel = [floor.farthest(task.A, start, task.rho, task.collision_distance, c) for c in floor.CONFIGS.values()]
    assert floor.pairwise_bound(task.A, start, task.rho) <= travel[2] <= travel[1] < travel[0]
    pytest.importorskip("scipy")  # the SLSQP column's (the bench extra)
    at_thresholds = floor.checked_plan(task.A, start, task.rho, task.collision_distance,
                                       floor.CONFIGS["at the thresholds"])
    least = floor.least_farthest(task.A, start, task.rho, task.collision_distance, at_thresholds[None])
    # from the plan at the thresholds SLSQP ends below it (3.38 m) and above the pairwise bound
    assert floor.pairwise_bound(task.A, start, task.rho) < least < travel[2] - 0.02
    plan = floor.checked_plan(task.A, start, task.rho, task.collision_distance, floor.CONFIGS["minimax"])
    margin = floor.PlanConfig().margin
    with_margin = floor.least_farthest(task.A, start, task.rho, task.collision_distance, plan[None], margin)
    # keeping the planner's margin costs travel, and SLSQP from the plan ends at or below the plan's farthest travel
    assert least < with_margin <= travel[1] + 1e-6


def test_know_then_go_floor_adds_the_all_known_time_the_least_travel_and_the_hold(tmp_path):
    floor = load_script("travel_floor")
    rows = [{"controller": "p", "task": "cycle5", "layout": 1, "realized": True, "known": 6.0, "done": 28.5},
            {"controller": "p", "task": "cycle5", "layout": 2, "realized": True, "known": 5.0, "done": 30.0},
            {"controller": "p", "task": "tree5", "layout": 3, "realized": False, "known": None, "done": None},
            {"controller": "q", "task": "cycle5", "layout": 1, "realized": True, "known": 12.0, "done": 55.0}]
    floors = {("cycle5", 1): 2.0, ("cycle5", 2): 3.0}  # m: 10 s and 15 s at 0.2 m/s
    lines = floor.know_then_go(rows, floors, floor.EnvConfig())
    # p: 6 + 10 + 9.9 and 5 + 15 + 9.9, the median 27.9 s; the unrealized episode is left out; q: 12 + 10 + 9.9
    assert lines[2] == "| `p` | 2 | 5.5 | 27.90 | 29.2 |" and lines[3] == "| `q` | 1 | 12.0 | 31.90 | 55.0 |"
    assert floor.know_then_go(rows[2:3], floors, floor.EnvConfig())[2] == "| `p` | 0 | - | - | - |"
    # a run on provisional estimates: the team could plan once everyone was placed, before all were known (or never)
    placed = [{**rows[0], "placed": 3.0, "known": None}, {**rows[1], "placed": 3.5, "known": 21.0}]
    assert floor.know_then_go(placed, floors, floor.EnvConfig())[2] == "| `p` | 2 | 3.2 | 25.65 | 29.2 |"
    path = tmp_path / "split.jsonl"
    path.write_text("\n".join(json.dumps(r) for r in rows))
    assert floor.read_split(path) == rows
    for text, message in (("", "has no rows"), ('{"controller": "p"}', "is not time_split.py --episodes output"),
                          (json.dumps({**rows[0], "known": None}), "its all-known"),
                          (json.dumps({**rows[0], "layout": 11}), "of no reference start: cycle5 pos11"),
                          ("{", "cannot read")):
        path.write_text(text)
        with pytest.raises(SystemExit, match=message):
            floor.read_split(path)


def test_planner_table_times_an_episode_and_counts_its_plans():
    table = load_script("planner_table")
    row = table.episode(("oracle", "planner", "tree5", 3))
    # one leader plans for the team, which hears it through the proxy (alone, each of the 5 robots would plan)
    assert row["realized"] and row["plans"] == 1 and len(row["plan_ms"]) == row["plans"]
    assert len(row["call_us"]) + row["plans"] == round(row["time_to_realize"] / 0.1)


def test_lost_scan_reports_an_episode_with_no_robot_lost():
    scan = load_script("lost_scan")
    suite = scan.load_suite("reference")
    job = next(j for j in scan.plan(suite, [scan.CONTROLLER], sensor="onboard", noise_levels=[0.05])
               if j.task == "tree5" and j.layout == 3)
    result = scan.lost_in(job)
    assert result["realized"] and result["lost_at"] is None and result["collisions"] == 0
    assert (result["task"], result["layout"]) == ("tree5", 3) and 10.0 < result["time_to_realize"] < 60.0


def test_the_episode_trace_ends_where_the_benchmark_episode_ends(capsys):
    from evaluation.runner import execute, make_job
    from evaluation.suite import load_suite

    suite = load_suite("reference")
    job = make_job(suite, suite.task("cycle5"), "discovery+planner", layout=1, seed=0, sensor="onboard", noise=0.05)
    episode, _ = execute(job)
    assert load_script("trace_episode").main(["reference", "cycle5", "--layout", "1", "--every", "10"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[-1] == f"# end at {episode['time_to_realize']:.1f} s: realized"
    rows = [line.split("|") for line in lines if not line.startswith("#")]
    assert [float(row[0]) for row in rows] == pytest.approx(10.0 * np.arange(1, len(rows) + 1))
    median, largest = map(float, rows[-1][1].split("/"))
    assert 0 < median <= largest < 0.3  # every robot places every other, on board at noise 0.05
    assert rows[-1][3].strip() == "0 / 0" and float(rows[-1][4].split("(")[0]) < 0.01  # no contact, no odometry error
    assert float(rows[-1][6].split(",")[0]) == 1.0  # realized: everyone places everyone (knows, or provisionally)
    with pytest.raises(SystemExit):
        load_script("trace_episode").main(["reference", "cycle5", "--layout", "1", "--every", "0"])
    # on provisional estimates (the default): the placed fraction and the largest provisional error, from the first
    # lines (everyone placed after about 3 s, before everyone is known); without them no such column
    for env, columns in (("provisional_lever=2", 7), ("provisional_lever=null", 6)):
        args = ["reference", "cycle5", "--layout", "1", "--every", "1", "--until", "4", "--env", env]
        assert load_script("trace_episode").main(args) == 0
        rows = [line.split("|") for line in capsys.readouterr().out.splitlines() if not line.startswith("#")]
        assert len(rows[-1]) == columns
        if env == "provisional_lever=2":
            placed, guess = rows[-1][6].split(",")
    assert float(placed) == 1.0 > float(rows[-1][5]) and 0 < float(guess) < 0.6
    with pytest.raises(SystemExit):
        load_script("trace_episode").main(["reference", "cycle5", "--env", "provisional_lever=0"])


def test_estimate_health_sets_env_fields_and_refuses_bad_ones_before_any_episode(tmp_path, monkeypatch):
    health = load_script("estimate_health")
    assert health.make_env(3, 0, 10, (("window_s", 30.0), ("odometry", "exact"))).config.window_s == 30.0
    out = tmp_path / "health.md"
    ran = []
    monkeypatch.setattr(health, "episode", lambda *job: ran.append(job))
    for bad in ("window_s=-1", "bogus=1", "noise_level=0.1", "max_steps=10", "window_s"):
        monkeypatch.setattr(sys, "argv", ["estimate_health.py", "--env", bad, "--out", str(out)])
        with pytest.raises(SystemExit) as stop:
            health.main()
        assert stop.value.code == 2 and not out.exists() and not ran


def test_time_split_refuses_a_bad_env_setting_before_any_episode(tmp_path, monkeypatch):
    time_split = load_script("time_split")
    out = tmp_path / "split.md"
    monkeypatch.setattr(time_split, "split", lambda *job: pytest.fail("an episode ran"))
    for bad in ("still_window_s=5", "bogus=1", "noise_level=0.1"):
        monkeypatch.setattr(sys, "argv", ["time_split.py", "--env", bad, "--out", str(out)])
        with pytest.raises(SystemExit) as stop:
            time_split.main()
        assert stop.value.code == 2 and not out.exists()


def test_far_pairs_held_to_their_range_and_still_robots_keep_seed_13_under_the_target():
    # issue 11, section 1: random-3 from reset(seed=13) under the law broke 0.1 m (0.113 m at 57.1 s, two fits
    # 2 standard deviations off); with a gate at the pair's range and the sightings of robots that stay put,
    # 0.084 m (scripts/estimate_health.py --seed 0-24 --env trust_range_factor=1 --env still_window_s=60)
    health = load_script("estimate_health")
    settings = (("trust_range_factor", 1.0), ("still_window_s", 60.0))
    before, after = (health.episode(3, "discovery+law", 0, 1000, seed=13, settings=s) for s in (V5, settings))
    assert before["max_median"] > health.TARGET
    assert after["realized"] and after["connected_steps"] > 100 and after["max_median"] < health.TARGET



def test_a_stricter_range_factor_removes_the_tail_of_a_searchers_far_join():
    # random-3 from reset(seed=0) under the law: at trust_range_factor 1 the searcher's pair, 4.27 m long, is trusted
    # with a centroid 0.13 m off (3.8 of its standard deviations) and the median error reaches 0.135 m; at 1.25 the
    # pair waits for more sightings: 0.037 m
    health = load_script("estimate_health")
    medians = [health.episode(3, "discovery+law", 0, 1200, seed=0,
                              settings=(("trust_range_factor", factor), ("still_window_s", 60.0)))["max_median"]
               for factor in (1.0, 1.25)]
    assert medians[0] > health.TARGET > medians[1]


def test_a_searcher_that_stays_while_it_is_seen_joins_a_far_pair_under_the_far_pair_settings():
    # random-3 from reset(seed=23), the planner, trust_range_factor 1.25 and still_window_s 60: the searcher, found
    # 4.2 m from the anchor, drives on after its two turns before the pair is sure enough and never comes back
    # within 150 s; staying while it is seen (seen_turns=6, the default) the pair is trusted, and the team realizes
    # the goal. Measured without provisional estimates (minik_v6): on them the planner hands over and drives before
    # the far pair is trusted, and this team connects with two turns as well
    health = load_script("estimate_health")
    two, six = (health.episode(3, spec, 0, 1500, seed=23, settings=(("provisional_lever", None),))
                for spec in ("discovery:seen_turns=2+planner", "discovery+planner"))
    assert two["connected_steps"] == 0 and not two["realized"]
    assert six["realized"] and six["max_median"] < health.TARGET


def test_discovery_table_sets_env_fields_and_refuses_bad_ones_before_any_team(tmp_path, monkeypatch):
    table = load_script("discovery_table")
    # random_feasible(3, 3, 1) from reset(seed=1): connected at 1.7 s in minik_v5; its far pair waits at the
    # default trust_range_factor, 1.25: 3.0 s
    times = [table.connect(3, 1, limit_s=30.0, settings=s, seen_turns=t)["time"] for s, t in ((V5, 2.0), ((), 6.0))]
    assert times == pytest.approx([1.7, 3.0])
    monkeypatch.setattr(table, "connect", lambda *args: pytest.fail("a team ran"))
    out = tmp_path / "discovery.md"
    for bad in (["--env", "still_window_s=5"], ["--env", "bogus=1"], ["--env", "max_steps=10"],
                ["--env", "start_extent=4"], ["--seen-turns", "1"], ["--seen-turns", "nan"]):
        monkeypatch.setattr(sys, "argv", ["discovery_table.py", *bad, "--out", str(out)])
        with pytest.raises(SystemExit) as stop:
            table.main()
        assert stop.value.code == 2 and not out.exists()


def test_rerun_results_refuses_an_unknown_step_runs_one_and_skips_it_once_done(tmp_path):
    import os

    script, root = str(ROOT / "scripts" / "rerun_results.sh"), tmp_path / "results"
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}  # this python

    def rerun(*steps: str) -> subprocess.CompletedProcess:
        return subprocess.run(["bash", script, str(root), *steps], capture_output=True, text=True, env=env,
                              timeout=300)

    bad = rerun("hashes", "bogus")
    assert bad.returncode == 2 and "no step 'bogus'" in bad.stderr and not root.exists()
    first = rerun("hashes")  # the episode-hash check: 15 short episodes, its verdict in the log
    assert "random-5-oracle" in (root / "hashes.log").read_text()  # one line per case
    assert (root / "hashes.done").exists() == ("hashes: done (" in first.stdout)
    (root / "hashes.done").touch()
    assert "hashes: done before" in rerun("hashes").stdout
