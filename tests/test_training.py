"""The SB3 adapter (MinikVecEnv), a smoke training run, and loading models through ``ppo:PATH``."""

import dataclasses
import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("torch")

import minik_env  # noqa: E402
from controllers import make_controller  # noqa: E402
from controllers.ppo import load_model  # noqa: E402
from evaluation.episode import run_episode  # noqa: E402
from minik_env import tasks  # noqa: E402
from training.train import TrainConfig, train  # noqa: E402
from training.vec_env import Base, BatchedVecEnv, MinikVecEnv, TaskDistribution  # noqa: E402

ORACLE = TaskDistribution(robots=(3, 2), observation="oracle", noise=(0.0, 0.05), episode_s=2.0)
ONBOARD = TaskDistribution(robots=(3,), episode_s=20.0, warmup_max_s=18.0)


@dataclasses.dataclass(frozen=True)
class RealizedAtStart(TaskDistribution):
    """Goals that every start realizes (complete graph, rho 50 m) and a one-step hold: every episode succeeds."""

    def episode_env(self, episode):
        n = len(episode.A)
        return minik_env.parallel_env(np.ones((n, n)) - np.eye(n), 50.0, 0.5, observation="oracle", hold_steps=1,
                                      max_steps=5, goal_in_observation=True, max_robots=self.slots)


def rollout(venv, steps, seed=0):
    venv.seed(seed)
    obs = [venv.reset()]
    rng = np.random.default_rng(seed)
    rewards, dones, infos = [], [], []
    for _ in range(steps):
        o, r, d, i = venv.step(rng.uniform(-1, 1, (venv.num_envs, 2)).astype(np.float32))
        obs.append(o)
        rewards.append(r)
        dones.append(d)
        infos.append(i)
    return np.stack(obs), np.stack(rewards), np.stack(dones), infos


def test_slots_shapes_and_time_outs_marked_truncated():
    venv = MinikVecEnv(ORACLE, copies=3)
    assert venv.num_envs == 3 + 2 + 3 and venv.observation_space.shape == (ORACLE.feature_size,)
    obs, rewards, dones, infos = rollout(venv, 45)
    assert obs.shape == (46, 8, ORACLE.feature_size) and rewards.shape == dones.shape == (45, 8)
    assert np.isfinite(obs).all()
    # 2 s episodes: every copy ends at steps 20 and 40, all its robots at once, by the time limit
    ended = np.flatnonzero(dones.any(axis=1))
    assert list(ended) == [19, 39] and dones[ended].all()
    for step in ended:
        for info, first in zip(infos[step], obs[step + 1]):
            assert info["TimeLimit.truncated"] is True and info["is_success"] is False
            assert info["terminal_observation"].shape == (ORACLE.feature_size,)
            assert info["time"] == pytest.approx(2.0)  # the final step's info, not the next episode's reset info
            assert not np.array_equal(info["terminal_observation"], first)
    assert all(not info.get("TimeLimit.truncated") for step in range(45) if step not in ended for info in infos[step])
    assert venv.reset_infos[0]["time"] == 0.0
    venv.close()


def test_success_is_terminal_not_truncated():
    venv = MinikVecEnv(RealizedAtStart(robots=(3,), observation="oracle"), copies=1)
    venv.seed(0)
    venv.reset()
    _, rewards, dones, infos = venv.step(np.zeros((3, 2), dtype=np.float32))
    assert dones.all() and all(i["is_success"] and not i["TimeLimit.truncated"] for i in infos)
    assert rewards[0] == pytest.approx(10.0)  # the success bonus


def test_seeding_reproduces_a_rollout_and_subprocesses_match_in_process():
    first, second = rollout(MinikVecEnv(ORACLE, copies=3), 30, seed=4), rollout(MinikVecEnv(ORACLE, copies=3), 30, 4)
    other = rollout(MinikVecEnv(ORACLE, copies=3), 30, seed=5)
    for a, b in zip(first[:3], second[:3]):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(first[0], other[0])
    sub = MinikVecEnv(ORACLE, copies=3, subprocess=True, workers=2)
    try:
        remote = rollout(sub, 30, seed=4)
    finally:
        sub.close()
    for a, b in zip(first[:3], remote[:3]):
        np.testing.assert_array_equal(a, b)
    for local_infos, remote_infos in zip(first[3], remote[3]):
        flags = [[i.get("TimeLimit.truncated") for i in infos] for infos in (local_infos, remote_infos)]
        assert flags[0] == flags[1]


def test_a_distribution_that_never_gets_past_the_warm_up_fails_clearly():
    venv = MinikVecEnv(RealizedAtStart(robots=(3,)), copies=1)  # on board: 5-step episodes end during discovery
    with pytest.raises(RuntimeError, match="draws in a row were not ready"):
        venv.reset()


def test_onboard_episodes_start_after_discovery():
    venv = MinikVecEnv(ONBOARD, copies=1)
    venv.seed(1)
    venv.reset()
    copy = venv.copies[0]
    assert copy.env.time > 0  # the discovery motion ran first
    known = [copy.env.team_spec().index]  # every robot knows every other when learning starts
    assert all(info["known"] == 2 for info in venv.reset_infos) and known
    venv.close()


def test_ppo_runs_on_the_adapter_with_a_seed():
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", MinikVecEnv(ORACLE, copies=2), n_steps=32, batch_size=80, n_epochs=1, seed=0,
                device="cpu")
    model.learn(total_timesteps=64 * 5)
    assert model.num_timesteps >= 64 * 5


def test_the_batched_sampler_gives_each_copys_episode_in_its_slots_in_process_and_in_two_workers():
    from controllers.ppo import policy_features

    task = minik_env.Task(tasks.path(3), 3.0)
    config = minik_env.EnvConfig(max_steps=12, goal_in_observation=True)
    venv = BatchedVecEnv(task, config, copies=4)
    in_process = rollout(venv, 25, seed=3)
    workers = BatchedVecEnv(task, config, copies=4, workers=2)
    try:
        split = rollout(workers, 25, seed=3)
    finally:
        workers.close()
    for a, b in zip(in_process[:3], split[:3]):
        np.testing.assert_array_equal(a, b)
    obs, rewards, dones, infos = in_process
    assert obs.shape == (26, 12) + venv.observation_space.shape
    # copy 2 is the env reset with seed 3 + 2: its features and rewards are in slots 6..8
    env = minik_env.parallel_env(tasks.path(3), 3.0, max_steps=12, goal_in_observation=True)
    raw, _ = env.reset(seed=5)
    rng = np.random.default_rng(3)
    for step in range(12):
        np.testing.assert_array_equal(obs[step, 6:9], policy_features(np.stack([raw[f"robot_{i}"] for i in range(3)])))
        actions = rng.uniform(-1, 1, (12, 2)).astype(np.float32)
        raw, reward, _, truncated, _ = env.step({f"robot_{i}": actions[6 + i] for i in range(3)})
        np.testing.assert_array_equal(rewards[step, 6:9], np.float32(reward["robot_0"]))
    assert truncated["robot_0"] and dones[11].all() and not dones[:11].any()
    info = infos[11][7]
    assert info["TimeLimit.truncated"] and not info["is_success"] and info["episode"]["l"] == 12
    np.testing.assert_array_equal(info["terminal_observation"],
                                  policy_features(np.stack([raw[f"robot_{i}"] for i in range(3)]))[1])
    with pytest.raises(ValueError, match="workers"):
        BatchedVecEnv(task, config, copies=2, workers=3)
    with pytest.raises(ValueError, match="copies must be"):
        BatchedVecEnv(task, config, copies=0)
    with pytest.raises(ValueError, match="use workers >= 2"):
        BatchedVecEnv(task, config, copies=40)


@dataclasses.dataclass(frozen=True)
class QuickHold(TaskDistribution):
    """Random goals with a one-step hold: some episodes end by success inside a short run."""

    def env_kwargs(self, radius, noise, extent=None):
        return {**super().env_kwargs(radius, noise, extent), "hold_steps": 1}


@pytest.mark.parametrize("observation, workers, copies, steps", [("oracle", 1, 6, 100), ("onboard", 2, 4, 65)])
def test_the_batched_sampler_over_a_distribution_is_the_env_sampler_bit_for_bit(observation, workers, copies, steps):
    """Same distribution, same seed: BatchedVecEnv.from_distribution (in-process, or over 2 workers) and MinikVecEnv
    give the same features, rewards, dones and end infos, through successes and time-outs with new goals."""
    dist = QuickHold(robots=(3,), observation=observation, noise=(0.05, 0.05), episode_s=2.0, warmup=False)
    reference = rollout(MinikVecEnv(dist, copies=copies), steps, seed=1)
    batched = BatchedVecEnv.from_distribution(dist, copies=copies, workers=workers)
    try:
        fast = rollout(batched, steps, seed=1)
    finally:
        batched.close()
    for a, b in zip(reference[:3], fast[:3]):
        np.testing.assert_array_equal(a, b)
    dones, outcomes = reference[2], []
    for step in np.flatnonzero(dones.any(axis=1)):
        for slot in np.flatnonzero(dones[step]):
            slow, quick = reference[3][step][slot], fast[3][step][slot]
            np.testing.assert_array_equal(slow["terminal_observation"], quick["terminal_observation"])
            for key in ("is_success", "TimeLimit.truncated", "episode"):
                assert slow[key] == quick[key], key
            outcomes.append(slow["is_success"])
    assert len(outcomes) >= 3 * copies * 3  # every copy's robots ended 3 episodes or more
    assert observation == "onboard" or 0 < sum(outcomes) < len(outcomes)  # oracle: successes and time-outs


def test_the_batched_sampler_refuses_what_it_cannot_run_before_it_starts():
    base = TaskDistribution(robots=(3,), observation="oracle")
    refused = {"robots": {"robots": (3, 4)}, "rho": {"rho": (2.5, 3.0)}, "bodies": {"bodies": ((0.21, 0.5),) * 2},
               "noise": {"noise": (0.0, 0.1)}, "curriculum_timesteps": {"curriculum_timesteps": 1000},
               "warmup=False": {"observation": "onboard"}}
    for message, changes in refused.items():
        with pytest.raises(ValueError, match=message):
            BatchedVecEnv.from_distribution(dataclasses.replace(base, **changes), copies=2)
    with pytest.raises(ValueError, match="runs no base controller"):
        BatchedVecEnv.check_distribution(base, Base("law"))
    with pytest.raises(ValueError, match="use workers >= 2"):
        BatchedVecEnv.from_distribution(base, copies=33)
    dist = TaskDistribution(robots=(4,), warmup=False, proximity_penalty=0.5)  # on board without the warm-up: runs
    venv = BatchedVecEnv.from_distribution(dist, copies=2)
    assert venv.num_envs == 8 and venv.observation_space.shape == (dist.feature_size,)
    assert venv.config.proximity_penalty == 0.5 and venv.config.max_steps == 1200


def test_the_rollout_length_per_slot_defaults_by_sampler():
    """256 steps per slot with the env sampler; with the batched one 6,144 samples a rollout over its slots (at 256
    its 64 copies would gather 8x the samples a rollout, 8x fewer updates); an explicit n_steps is kept, and a
    stored config loads as it was."""
    batched = dict(sampler="batched", distribution=TaskDistribution(robots=(3,), warmup=False), copies=64)
    assert TrainConfig().n_steps == 256 and TrainConfig(copies=64).n_steps == 256
    assert TrainConfig(**batched).n_steps == 32 and TrainConfig(**{**batched, "copies": 8}).n_steps == 256
    five = TaskDistribution(robots=(5,), warmup=False)
    assert TrainConfig(**{**batched, "distribution": five}).n_steps == 6144 // 320
    ten = TaskDistribution(robots=(10,), warmup=False)  # 10,240 slots: 6144 // 10240 = 0, so 1 step
    assert TrainConfig(**{**batched, "distribution": ten, "copies": 1024, "workers": 32}).n_steps == 1
    assert TrainConfig(**batched, n_steps=64).n_steps == 64
    assert TrainConfig.from_dict(TrainConfig(**batched).to_dict()) == TrainConfig(**batched)
    with pytest.raises(ValueError, match="sampler must be one of"):
        TrainConfig(sampler="vmas")
    with pytest.raises(ValueError, match="n_steps must be an integer >= 1"):
        TrainConfig(n_steps=0)


def test_ppo_learns_on_the_batched_sampler():
    from stable_baselines3 import PPO

    venv = BatchedVecEnv(minik_env.Task(tasks.path(3), 3.0), copies=4)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=96, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=16 * 12 * 2)
    assert model.num_timesteps >= 16 * 12 * 2


@pytest.fixture(scope="module")
def smoke_model(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("models") / "smoke"
    config = TrainConfig(out=str(out), distribution=TaskDistribution(robots=(3,), observation="oracle",
                                                                      episode_s=15.0),
                         timesteps=1500, copies=2, n_steps=128, batch_size=256, n_epochs=2, eval_every=1000,
                         eval_episodes=2, init_from="planner", bc_episodes=2, bc_rounds=2, bc_epochs=3,
                         critic_warmup=1)
    train(config, command="test", log=lambda message: None)
    return out


def test_smoke_training_writes_a_model_that_loads_and_acts(smoke_model):
    saved = json.loads((smoke_model / "config.json").read_text())
    assert saved["observation"] == {"max_robots": 3, "robots": [3], "goal": True, "sensing": "oracle"}
    assert saved["training"]["config"]["timesteps"] == 1500 and saved["training"]["git_commit"]
    assert saved["training"]["warm_start"]["teacher"] == "planner"
    assert saved["training"]["total_timesteps"] >= 1500 and saved["training"]["total_wall_s"] > 0
    rows = (smoke_model / "progress.csv").read_text().splitlines()
    assert rows[0].startswith("timesteps,env_steps") and len(rows) >= 3
    assert (smoke_model / "checkpoints" / "last.zip").is_file()
    env = minik_env.parallel_env(tasks.path(3), 3.0, observation="oracle", max_steps=50)
    controller = make_controller(f"ppo:{smoke_model}")
    record, trace = run_episode(env, controller, seed=0)
    assert record.steps == 50 and np.ptp(trace.trajectory[:, :, :2], axis=0).max() > 0.01  # it moved


def test_numpy_policy_equals_the_sb3_actor(smoke_model):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    venv = MinikVecEnv(TaskDistribution(robots=(3,), observation="oracle", episode_s=15.0), copies=1)
    normalizer = VecNormalize.load(str(smoke_model / "checkpoints" / "vecnormalize.pkl"), venv)
    normalizer.training = False
    sb3 = PPO.load(str(smoke_model / "checkpoints" / "last.zip"), device="cpu")
    features = venv.reset()
    expected, _ = sb3.predict(normalizer.normalize_obs(features), deterministic=True)
    last = load_model(smoke_model)  # the best model may be an earlier one: compare with the last weights
    from training.train import export_network

    network = export_network(sb3, normalizer, last.network.activation)
    np.testing.assert_allclose(network(features.astype(np.float64)), expected, atol=1e-5)


def test_models_for_another_n_or_layout_are_refused(smoke_model, tmp_path):
    controller = make_controller(f"ppo:{smoke_model}")
    env5 = minik_env.parallel_env(tasks.reference_goal("tree5"), 3.0, observation="oracle")
    with pytest.raises(ValueError, match=r"trained for \[3\] robots \(3 observation slots\); this task has 5"):
        controller.reset(env5.team_spec())
    padded = minik_env.parallel_env(tasks.path(3), 3.0, observation="oracle", goal_in_observation=True, max_robots=4)
    controller.reset(padded.team_spec())
    obs, _ = padded.reset(seed=0)
    with pytest.raises(ValueError, match="4 robot slots"):
        controller(obs)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "config.json").write_text((smoke_model / "config.json").read_text().replace('"max_robots": 3',
                                                                                          '"max_robots": 4'))
    (broken / "policy.safetensors").write_bytes((smoke_model / "policy.safetensors").read_bytes())
    with pytest.raises(ValueError, match=r"reads 21 features, its observation layout \(4 robot slots\) gives 31"):
        make_controller(f"ppo:{broken}")
    (broken / "policy.safetensors").write_bytes(b"import os; os.system('echo pwned')")
    with pytest.raises(ValueError, match="not a readable safetensors file"):
        make_controller(f"ppo:{broken}")
    with pytest.raises(ValueError, match="config.json is missing"):
        make_controller(f"ppo:{tmp_path}")


def test_resume_refuses_changed_settings_and_fresh_runs_refuse_a_used_folder(smoke_model):
    config = TrainConfig(out=str(smoke_model), distribution=TaskDistribution(robots=(3,), observation="oracle",
                                                                              episode_s=15.0))
    with pytest.raises(ValueError, match="exists and is not empty"):
        train(config, log=lambda message: None)
    with pytest.raises(ValueError, match="the settings differ"):
        train(config, resume=True, log=lambda message: None)


def test_saved_weights_are_readable_as_the_umask_allows(tmp_path):
    """policy.safetensors gets the umask's permissions, as config.json does (safetensors' save_file wrote 0600)."""
    from controllers.ppo import PolicyNetwork, save_model

    network = PolicyNetwork(np.zeros(3), np.ones(3), ((np.ones((2, 3)), np.zeros(2)),), "tanh", 10.0, 1e-8)
    previous = os.umask(0o022)
    try:
        save_model(tmp_path / "model", network, {"observation": {"max_robots": 3, "robots": [3], "goal": False}})
    finally:
        os.umask(previous)
    modes = {p.name: p.stat().st_mode & 0o777 for p in (tmp_path / "model").iterdir()}
    assert modes == {"config.json": 0o644, "policy.safetensors": 0o644}, modes


def test_a_residual_model_with_no_correction_acts_as_its_base(tmp_path):
    from controllers.ppo import PolicyNetwork, save_model
    from controllers.ppo import residual_action as combine

    dist = TaskDistribution(robots=(5,), observation="oracle")
    size = dist.feature_size + 2
    rng = np.random.default_rng(0)
    hidden = (rng.normal(size=(8, size)), rng.normal(size=8))
    network = PolicyNetwork(np.zeros(size), np.ones(size), (hidden, (np.zeros((2, 8)), np.zeros(2))), "tanh", 10.0,
                            1e-8)
    save_model(tmp_path / "residual", network, {"observation": {"max_robots": 5, "robots": [5], "goal": True},
                                                "policy": {"base": "law", "residual_scale": 1.0}})
    env = minik_env.parallel_env(tasks.reference_goal("cycle5"), 3.0, observation="oracle", max_steps=80)
    law_env = minik_env.parallel_env(tasks.reference_goal("cycle5"), 3.0, observation="oracle", max_steps=80)
    residual, _ = run_episode(env, make_controller(f"ppo:{tmp_path / 'residual'}"), seed=3)
    law, _ = run_episode(law_env, make_controller("law"), seed=3)
    assert residual.path_length == law.path_length and residual.path_length[0] > 0.1
    np.testing.assert_allclose(combine(np.array([[0.9, -0.5]]), np.array([[0.5, -1.0]]), 0.5), [[1.0, -1.0]])
    # the adapter appends the base's action and sends base + correction
    venv = MinikVecEnv(dist, copies=1, base=Base("law"))
    venv.seed(0)
    obs = venv.reset()
    copy = venv.copies[0]
    np.testing.assert_array_equal(obs[:, -2:], copy.base_actions)
    assert venv.observation_space.shape == (size,)


def test_resume_continues_from_the_checkpoint(smoke_model, tmp_path):
    import shutil

    folder = tmp_path / "resumed"
    shutil.copytree(smoke_model, folder)
    saved = json.loads((folder / "checkpoints" / "state.json").read_text())
    config = dataclasses.replace(TrainConfig.from_dict(saved["config"]), out=str(folder), timesteps=2500)
    train(config, resume=True, log=lambda message: None)  # a copied folder resumes under its new path
    final = json.loads((folder / "config.json").read_text())["training"]
    assert final["total_timesteps"] >= 2500 > saved["timesteps"]
    rows = (folder / "progress.csv").read_text().splitlines()
    assert int(rows[-1].split(",")[0]) >= 2500
    # resuming a finished run only validates and finalizes (no SB3 logger exists then)
    done = json.loads((folder / "checkpoints" / "state.json").read_text())["timesteps"]
    train(dataclasses.replace(config, timesteps=done), resume=True, command="again", log=lambda message: None)
    final = json.loads((folder / "config.json").read_text())["training"]
    assert final["total_timesteps"] == done and final["resumed_with"] == [None, "again"]
    assert len((folder / "progress.csv").read_text().splitlines()) == len(rows) + 1


def test_minik_train_with_the_batched_sampler_trains_the_env_samplers_model_and_resumes(tmp_path, capsys):
    from minik_cli.commands import main

    out = tmp_path / "batched"
    args = ["train", "--sampler", "batched", "--sensor", "oracle", "--episode-s", "5", "--copies", "4", "--workers",
            "1", "--n-steps", "64", "--batch-size", "256", "--eval-every", "1000", "--eval-episodes", "1", "--hidden",
            "16,16", "--out", str(out)]
    assert main(args + ["--timesteps", "1536"]) == 0
    saved = json.loads((out / "config.json").read_text())["training"]
    assert saved["config"]["sampler"] == "batched" and saved["slots"] == 12 and saved["total_timesteps"] == 1536
    controller = make_controller(f"ppo:{out}")  # the model loads and drives an env of the distribution
    record, _ = run_episode(minik_env.parallel_env(tasks.path(3), 3.0, observation="oracle", max_steps=20),
                            controller, seed=0)
    assert record.steps == 20 and max(record.path_length) > 0
    # the same run with the env sampler (same copies, same seed: the same slots to the bit) trains the same weights
    env_out = tmp_path / "env"
    assert main(args[:2] + ["env"] + args[3:-1] + [str(env_out), "--timesteps", "1536"]) == 0
    assert (env_out / "policy.safetensors").read_bytes() == (out / "policy.safetensors").read_bytes()
    assert main(args + ["--timesteps", "2304", "--resume"]) == 0
    final = json.loads((out / "config.json").read_text())["training"]
    assert final["total_timesteps"] == 2304 and len(final["resumed_with"]) == 1
    capsys.readouterr()
    # what the batched sampler cannot run is refused before anything is built, naming the option to change
    for extra, message in ((["--robots", "3,4"], "needs robots: one N per batch"),
                           (["--sensor", "onboard"], r"needs warmup=False \(--no-warmup\)"),
                           (["--copies", "40", "--workers", "1"], "use workers >= 2"),
                           (["--subprocess"], "subprocess is the env sampler's option")):
        assert main(args[:-1] + [str(tmp_path / "refused")] + extra) == 2  # the last of a repeated flag counts
        assert re.search(message, capsys.readouterr().err)
        assert not (tmp_path / "refused").exists()


def test_curriculum_starts_close_and_grows_to_the_full_spread():
    dist = TaskDistribution(robots=(3,), observation="oracle", episode_s=2.0, curriculum_timesteps=1000)
    rng = np.random.default_rng(0)
    early, late = dist.make_env(3, rng, progress=0.0), dist.make_env(3, rng, progress=1.0)
    assert early.config.start_extent == pytest.approx((early.task.rho * np.sqrt(3) + 2.0) / 2)
    assert late.config.start_extent is None  # the env's default spread

    def first_observations(subprocess: bool, progress: float) -> np.ndarray:
        venv = MinikVecEnv(dist, copies=2, subprocess=subprocess)
        try:
            venv.set_progress(progress)
            venv.seed(0)
            return venv.reset()
        finally:
            venv.close()

    close = first_observations(False, 0.0)
    assert not np.array_equal(close, first_observations(False, 7.0))  # 7 is clipped to 1: the full spread
    np.testing.assert_array_equal(close, first_observations(True, 0.0))  # the workers got the progress too


def test_a_guided_policy_reads_the_planners_target_and_drives_itself(tmp_path):
    from controllers.ppo import PolicyNetwork, save_model

    dist = TaskDistribution(robots=(5,), observation="oracle", noise=(0.0, 0.0), episode_s=30.0)
    venv = MinikVecEnv(dist, copies=1, base=Base("planner", mode="target"))
    assert venv.observation_space.shape == (dist.feature_size + 4,)
    venv.seed(0)
    obs = venv.reset()
    copy = venv.copies[0]
    assert (obs[:, -2] == 0).all()  # no plan yet: robot 0 waits for the others' ready bits, over the env's radio
    for _ in range(3):  # ready bits out, plan out, plan adopted
        obs, *_ = venv.step(copy.base_actions)
    intent = np.stack([copy.base_controller.members[a].intent[a] for a in copy.agents])  # (5, 4)
    np.testing.assert_array_equal(obs[:, -4:], intent)
    assert (intent[:, 2] == 1).all()
    start = np.linalg.norm(intent[:, :2], axis=1)
    for _ in range(40):  # the env receives the action itself: the planner's own actions drive the robots home
        obs, _, dones, _ = venv.step(copy.base_actions)
    assert not dones.any() and np.linalg.norm(obs[:, -4:-2], axis=1).sum() < start.sum() - 1.0
    # a model's base must serve its mode; a guided model's network reads 4 more features
    with pytest.raises(ValueError, match="reads a planner's intent; 'law' has none"):
        Base("law", mode="target")
    with pytest.raises(ValueError, match="base mode must be one of"):
        TrainConfig(distribution=dist, base="planner", base_mode="targets")
    size = dist.feature_size + 2
    network = PolicyNetwork(np.zeros(size), np.ones(size), ((np.zeros((2, size)), np.zeros(2)),), "tanh", 10.0, 1e-8)
    save_model(tmp_path / "guided", network, {"observation": {"max_robots": 5, "robots": [5], "goal": True},
                                              "policy": {"base": "planner", "base_mode": "target"}})
    with pytest.raises(ValueError, match=r"base planner \(target\)\) gives " + str(dist.feature_size + 4)):
        load_model(tmp_path / "guided")


def test_a_guided_smoke_run_validates_and_loads(tmp_path):
    # the planner runs inside the policy, one instance per robot, in training, in validation and through ppo:PATH
    out = tmp_path / "guided"
    config = TrainConfig(out=str(out), distribution=TaskDistribution(robots=(3,), observation="oracle",
                                                                      episode_s=15.0),
                         timesteps=600, copies=1, n_steps=128, batch_size=128, n_epochs=1, eval_every=1000,
                         eval_episodes=1, init_from="planner", base="planner", base_mode="target", bc_episodes=1,
                         bc_rounds=1, bc_epochs=2, critic_warmup=0)
    train(config, command="test", log=lambda message: None)
    saved = json.loads((out / "config.json").read_text())
    assert saved["policy"] == {"base": "planner", "base_mode": "target", "residual_scale": 1.0}
    assert saved["training"]["warm_start"]["teacher"] == "planner" and saved["training"]["warm_start"]["samples"] > 0
    env = minik_env.parallel_env(tasks.complete(3), 3.0, observation="oracle", max_steps=30)
    record, _ = run_episode(env, make_controller(f"ppo:{out}"), seed=0)
    assert record.steps == 30 and max(record.path_length) > 0


def test_fine_tuning_starts_from_a_models_weights_and_refuses_another_architecture(smoke_model, tmp_path):
    dist = TaskDistribution(robots=(3,), observation="oracle", episode_s=15.0, proximity_penalty=0.5)
    with pytest.raises(ValueError, match=r"init_weights .*is \(21, \(128, 128\), .*this run trains \(21, \(16, 16\)"):
        TrainConfig(out=str(tmp_path / "x"), distribution=dist, init_weights=str(smoke_model), hidden=(16, 16))
    with pytest.raises(ValueError, match="give one"):
        TrainConfig(out=str(tmp_path / "x"), distribution=dist, init_weights=str(smoke_model), init_from="planner")
    out = tmp_path / "tuned"
    # no PPO update before the first validation: the model kept at step 0 is the one it started from
    config = TrainConfig(out=str(out), distribution=dist, init_weights=str(smoke_model), timesteps=200,
                         copies=1, n_steps=64, batch_size=64, n_epochs=1, eval_every=10_000, eval_episodes=1)
    train(config, command="test", log=lambda message: None)
    start, tuned = load_model(smoke_model).network, load_model(out).network
    for (w0, b0), (w1, b1) in zip(start.layers, tuned.layers, strict=True):
        np.testing.assert_array_equal(w0, w1)
        np.testing.assert_array_equal(b0, b1)
    np.testing.assert_allclose(start.obs_mean, tuned.obs_mean, atol=1e-4)  # the first reset moves it slightly
    assert json.loads((out / "config.json").read_text())["training"]["warm_start"] == {"weights": str(smoke_model)}
