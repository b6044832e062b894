"""env.comm, the controllers' radio: delay, drops, limits, and the planner's messages through it."""

import numpy as np
import pytest

import minik_env
from controllers import make_controller
from evaluation.episode import run_episode
from minik_env import tasks

ZERO = np.zeros(2, dtype=np.float32)


def step_all(env):
    return env.step({a: ZERO for a in env.agents})


def test_messages_arrive_after_the_delay_and_never_at_the_sender():
    env = minik_env.parallel_env(np.ones((3, 3)) - np.eye(3), 3.0, observation="oracle", comm_delay_steps=2)
    _, infos = env.reset(seed=0)
    assert all(info["messages"] == [] for info in infos.values())
    env.comm.send("robot_1", [1.0, 2.0])
    received = [step_all(env)[4] for _ in range(3)]
    assert all(r["robot_0"]["messages"] == [] for r in received[:2])
    (sender, payload), = received[2]["robot_0"]["messages"]
    assert sender == "robot_1" and payload.dtype == np.float32 and payload.tolist() == [1.0, 2.0]
    assert received[2]["robot_1"]["messages"] == [] and len(received[2]["robot_2"]["messages"]) == 1


def test_drops_are_independent_per_receiver_at_the_configured_rate():
    env = minik_env.parallel_env(np.ones((3, 3)) - np.eye(3), 3.0, observation="oracle", comm_drop_rate=0.3)
    env.reset(seed=1)
    got = 0
    for _ in range(400):
        env.comm.send("robot_0", [0.0])
        infos = step_all(env)[4]
        got += len(infos["robot_1"]["messages"]) + len(infos["robot_2"]["messages"])
    assert 0.65 < got / 800 < 0.75


def test_bad_messages_are_refused():
    env = minik_env.parallel_env(np.ones((2, 2)) - np.eye(2), 3.0, observation="oracle", comm_message_size=4)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="at most 4 numbers"):
        env.comm.send("robot_0", np.zeros(5))
    with pytest.raises(ValueError, match="non-finite"):
        env.comm.send("robot_0", [np.nan])
    with pytest.raises(ValueError, match="unknown agent 'robot_7'"):
        env.comm.send("robot_7", [1.0])
    env.comm.send("robot_0", [1.0])
    with pytest.raises(ValueError, match="already sent a message this step"):
        env.comm.send("robot_0", [2.0])


@pytest.mark.parametrize("link", [{"comm_drop_rate": 0.9}, {"comm_delay_steps": 50}])
def test_the_planner_realizes_a_reference_goal_over_a_bad_link(link):
    env = minik_env.parallel_env(tasks.reference_goal("cycle5"), 3.0, observation="oracle", max_steps=3000, **link)
    record, _ = run_episode(env, make_controller("planner"), seed=0, initial_poses=tasks.reference_layout(1))
    assert record.realized and record.collisions == 0


def test_without_the_radio_each_robot_waits_out_the_silence_then_plans_alone():
    # broadcasts never delivered: nobody hears the others' ready bits, so for silence_s (10 s) nobody plans; then
    # each robot hears nobody, leads itself and plans from its own view; on identical (oracle) views the
    # equivariant plans agree and the goal is realized
    env = minik_env.parallel_env(tasks.reference_goal("cycle5"), 3.0, observation="oracle", max_steps=3000)
    ctrl = make_controller("planner")
    obs, _ = env.reset(seed=0, options={"initial_poses": tasks.reference_layout(1)})
    ctrl.reset(env.team_spec())
    moved_at = {}
    while env.agents:
        obs, *_ = env.step(ctrl(obs))  # no send_messages / receive_messages
        for i in np.flatnonzero(env.path_length > 0):
            moved_at.setdefault(int(i), env.step_count)
    assert min(moved_at.values()) > 100
    assert all(m.leader == int(a[-1]) for a, m in ctrl.members.items()) and env.realized


@pytest.mark.parametrize("spec", ["discovery+planner", "discovery+law"])
def test_robots_share_no_state_but_messages(spec):
    # a run in which, mid-episode, every robot's controller object is replaced by its own deep copy (which cuts any
    # object two robots shared) acts exactly as the run without copies
    import copy

    from controllers.base import receive_messages, send_messages

    def run(copy_at: int | None) -> list[np.ndarray]:
        env = minik_env.parallel_env(tasks.reference_goal("cycle5"), 3.0, max_steps=400)
        ctrl = make_controller(spec)
        obs, _ = env.reset(seed=0, options={"initial_poses": tasks.reference_layout(1)})
        ctrl.reset(env.team_spec())
        actions = []
        while env.agents:
            if env.step_count == copy_at:
                ctrl.members = {agent: copy.deepcopy(member) for agent, member in ctrl.members.items()}
            act = ctrl(obs)
            actions.append(np.stack([act[a] for a in env.agents]))
            send_messages(ctrl, env.comm)
            obs, _, _, _, infos = env.step(act)
            receive_messages(ctrl, infos)
        return actions

    plain, copied = run(None), run(150)
    assert len(plain) == len(copied) and all(np.array_equal(a, b) for a, b in zip(plain, copied))
    assert np.abs(np.stack(plain[150:])).max() > 0  # the robots were moving when their controllers were copied


def test_the_team_converges_when_the_planning_robot_is_never_heard():
    # robot 0 (the leader by default) drives and listens, but none of its broadcasts reaches anyone: after
    # silence_s robot 1 leads, robot 0 hears robot 1's plan and follows it, and the goal is realized
    from controllers.base import receive_messages

    env = minik_env.parallel_env(tasks.reference_goal("cycle5"), 3.0, observation="oracle", max_steps=3000)
    ctrl = make_controller("planner")
    obs, _ = env.reset(seed=0, options={"initial_poses": tasks.reference_layout(1)})
    ctrl.reset(env.team_spec())
    while env.agents:
        actions = ctrl(obs)
        for agent, payload in ctrl.outbox().items():
            if agent != "robot_0":
                env.comm.send(agent, payload)
        obs, _, _, _, infos = env.step(actions)
        receive_messages(ctrl, infos)
    assert env.realized and not env.contacts().any()
    assert all(m.leader == 1 and m.follow[0] == 1 for m in ctrl.members.values())


def test_a_team_refuses_agents_it_was_not_reset_for():
    ctrl = make_controller("law")
    with pytest.raises(ValueError, match=r"no controller for \['robot_0'\]: call reset"):
        ctrl({"robot_0": np.zeros(11, dtype=np.float32)})


@pytest.mark.parametrize("link, poor", [({}, False), ({"comm_drop_rate": 0.5}, False),
                                        ({"comm_delay_steps": 20}, False), ({"comm_drop_rate": 0.9}, True),
                                        ({"comm_delay_steps": 50}, True)])
def test_the_planners_discovery_turns_slower_where_the_robot_hears_a_poor_link(link, poor):
    # each robot judges the link from the statuses it hears: none in the first 3 s (a delay beyond), or under a
    # quarter of those sent over 2 s, is poor, and its discovery turn drops from pi/3 to the planner's pi/6 (more
    # sightings per pass for the estimator's rarer or later messages); a link that loses half or delays 2 s is not
    from controllers.base import receive_messages, send_messages

    env = minik_env.parallel_env(tasks.reference_goal("cycle5"), 3.0, max_steps=60, **link)
    ctrl = make_controller("discovery+planner")
    obs, _ = env.reset(seed=0, options={"initial_poses": tasks.reference_layout(10)})  # pos10: two far groups
    ctrl.reset(env.team_spec())
    turning = []
    while env.agents:
        actions = ctrl(obs)
        turning.append([actions[a][1] for a in env.agents if ctrl.members[a].phases[a] != "task"])
        send_messages(ctrl, env.comm)
        obs, _, _, _, infos = env.step(actions)
        receive_messages(ctrl, infos)
    assert [m.controller.poor_link for m in ctrl.members.values()] == [poor] * 5
    assert turning[0] == [1.0] * 5  # everyone starts at pi/3 = omega_max
    assert turning[-1] and set(turning[-1]) == {0.5 if poor else 1.0}  # the robots still turning, at pi/6 if poor
    # an omega given is kept whatever the link
    given = make_controller("discovery:omega=1.0+planner")
    obs, _ = env.reset(seed=0, options={"initial_poses": tasks.reference_layout(10)})
    given.reset(env.team_spec())
    while env.agents:
        actions = given(obs)
        last = [actions[a][1] for a in env.agents if given.members[a].phases[a] != "task"]
        send_messages(given, env.comm)
        obs, _, _, _, infos = env.step(actions)
        receive_messages(given, infos)
    assert last and np.allclose(last, 1.0 / env.config.omega_max)
