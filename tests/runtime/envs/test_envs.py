"""The Gymnasium environments: Gymnasium's checker, the vector environment against N
single ones, the plant against an independent integration, the noise, the delay, the
episode's ends and bad input."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scipy.integrate import solve_ivp

import maryland.envs as envs
from maryland import Params, Robot
from maryland.runtime.envs.environment_batch import OBSERVATION, EnvironmentOptions
from maryland.runtime.errors import ParameterError
from maryland.runtime.loop.graph import build_environment_observation, build_environment_step
from maryland.runtime.model.params import Friction
from maryland.runtime.sim.execution.whole_run_c import batch_lanes, load_run_library

#: The real robot's sensing and timing, as options of an environment.
REAL_ROBOT = {"noise_std": 1e-4, "encoder_counts": 2**14, "delay_samples": 1, "torque_limit": 2.0}


@pytest.mark.parametrize(
    ("env_id", "options"),
    [("maryland/Track-v0", {}), ("maryland/Reach-v0", REAL_ROBOT)],
)
def test_gymnasium_checker_passes(env_id, options):
    env = gymnasium.make(env_id, **options)
    check_env(env.unwrapped)
    env.close()


def test_make_vec_builds_the_native_vector_environment():
    vector = gymnasium.make_vec(
        "maryland/Reach-v0", num_envs=3, vectorization_mode="vector_entry_point"
    )
    assert isinstance(vector.unwrapped, envs.MarylandVectorEnv)
    observation, _ = vector.reset(seed=0)
    assert observation.shape == (3, OBSERVATION.width)
    assert vector.observation_space.contains(observation)


@pytest.mark.parametrize("threads", [1, 2])
def test_vector_environment_agrees_with_single_ones_step_for_step(threads):
    """N = 5 (one spare lane group), the real robot's sensing, 0.25 s reach episodes so
    that every environment resets several times on the way (next-step autoreset), random
    actions, and two environments at full voltage, whose episodes end by divergence."""
    n, seed, steps = 5, 11, 600
    options = {**REAL_ROBOT, "task": "reach", "episode_duration": 0.25}
    vector = envs.MarylandVectorEnv(n, threads=threads, **options)
    singles = [envs.MarylandEnv(**options) for _ in range(n)]
    observation, _ = vector.reset(seed=seed)
    for i, single in enumerate(singles):
        np.testing.assert_array_equal(single.reset(seed=seed + i)[0], observation[i])
    info_keys = ("theta1", "p", "steps")
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (steps, n, 3))
    actions[:, 0], actions[:, 3] = 1.0, -1.0  # full voltage: out of the workspace in ~200 steps
    ended = np.zeros(n, dtype=bool)
    counts = {"terminated": 0, "truncated": 0}
    for k in range(steps):
        observation, reward, terminated, truncated, info = vector.step(actions[k])
        for i, single in enumerate(singles):
            if ended[i]:  # Gymnasium's next-step autoreset
                observed, single_info = single.reset()
                expected = (observed, 0.0, False, False)
            else:
                *expected, single_info = single.step(actions[k, i])
            np.testing.assert_array_equal(observation[i], expected[0], err_msg=f"step {k}")
            assert (reward[i], terminated[i], truncated[i]) == tuple(expected[1:]), f"step {k}"
            for key in info_keys:
                np.testing.assert_array_equal(info[key][i], single_info[key], err_msg=key)
        ended = terminated | truncated
        counts["terminated"] += int(terminated.sum())
        counts["truncated"] += int(truncated.sum())
    assert counts["truncated"] >= 3 and counts["terminated"] >= 2, counts


def _open_loop(robot, start, voltages, K_m, torque_limit, period):
    """The platform's path under voltages held over each period, the torque clipped at the
    driver's limit, integrated by SciPy's DOP853 on the model's forward dynamics (no RK4,
    no generated step)."""
    state, path = start.copy(), []
    for voltage in voltages:
        tau = np.clip(K_m * voltage, -torque_limit, torque_limit)
        solution = solve_ivp(
            lambda t, x, tau=tau: np.r_[x[3:], robot.forward_dynamics(x[:3], x[3:], tau)],
            (0.0, period), state, method="DOP853", rtol=1e-12, atol=1e-14,
        )  # fmt: skip
        state = solution.y[:, -1]
        path.append(state.copy())
    return np.array(path)


def test_environment_plant_matches_an_independent_integration():
    """The environment's plant (the loop's, RK4 in the generated C, 10 substeps of 0.1 ms)
    against DOP853 on Robot.forward_dynamics, with viscous and Coulomb friction and a
    driver's torque limit that cuts some of 0.1 s of random voltages: the platform within
    1e-9 m, the true angles within 5e-9 rad (RK4's error at 0.1 ms with the Coulomb
    term's smooth sign; measured 1.4e-10 m, 8.9e-10 rad)."""
    friction = Friction(viscous=(0.02, 0.02, 0.02), coulomb=(0.05, 0.05, 0.05))
    params = Params.preset("maryland").replace(friction=friction)
    env = envs.MarylandEnv(params, substeps=10, start_spread=0.0, torque_limit=0.8)
    env.reset(seed=0)
    start = env._batch.state[0].copy()
    actions = np.random.default_rng(1).uniform(-0.05, 0.05, (100, 3))
    positions, angles = [], []
    for action in actions:
        _, _, terminated, _, info = env.step(action)
        assert not terminated
        positions.append(info["p"])
        angles.append(info["theta1"])
    robot = Robot(params)
    voltages = actions * env.options.voltage_limit
    assert (np.abs(env.options.K_m * voltages) > 0.8).any()  # the limit cuts
    path = _open_loop(robot, start, voltages, env.options.K_m, 0.8, env.options.period)
    np.testing.assert_allclose(np.array(positions), path[:, :3], rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.array(angles), robot.ik(path[:, :3])[:, :, 0], atol=5e-9)


def test_measurement_noise_is_the_runs_noise_of_the_environments_key():
    """No encoder: the measured minus the true angle at the k-th observation (k = 0 at the
    reset) is noise_std times sample k of the run noise of the key the reset drew."""
    noise_std = 0.01
    env = envs.MarylandEnv(noise_std=noise_std, start_spread=0.0)
    observation, _ = env.reset(seed=5)
    key = int(env._batch._keys[0])
    differences = []
    for _ in range(20):
        observation, _, _, _, info = env.step(np.zeros(3))
        differences.append(observation[OBSERVATION["theta1"]] - info["theta1"])
    draws = load_run_library(batch_lanes()).noise_draws(key, 21)[1:]
    np.testing.assert_allclose(np.array(differences), noise_std * draws, rtol=0, atol=1e-15)


def test_delay_shifts_the_actions_by_whole_steps():
    actions = np.random.default_rng(2).uniform(-0.1, 0.1, (30, 3))
    delayed = envs.MarylandEnv(delay_samples=2)
    direct = envs.MarylandEnv()
    delayed.reset(seed=3)
    direct.reset(seed=3)
    shifted = np.vstack([np.zeros((2, 3)), actions[:-2]])
    for action, late in zip(actions, shifted, strict=True):
        np.testing.assert_array_equal(delayed.step(action)[0], direct.step(late)[0])


def test_an_episode_that_leaves_the_workspace_terminates_inside_the_space():
    env = gymnasium.make("maryland/Reach-v0").unwrapped
    observation, _ = env.reset(seed=0)
    for _ in range(2000):
        observation, reward, terminated, truncated, _ = env.step(np.ones(3))
        assert env.observation_space.contains(observation)
        if terminated or truncated:
            break
    assert terminated and reward == 0.0
    with pytest.raises(gymnasium.error.ResetNeeded, match="call reset"):
        env.step(np.zeros(3))


def test_a_step_before_the_reset_is_refused():
    with pytest.raises(gymnasium.error.ResetNeeded, match="call reset"):
        envs.MarylandEnv().step(np.zeros(3))
    with pytest.raises(gymnasium.error.ResetNeeded, match="call reset"):
        envs.MarylandVectorEnv(2).step(np.zeros((2, 3)))


def _pd_episode(env, steps):
    """The return of a PD on the observation (the paper's K_p, K_d, voltages over 24 V)."""
    observation, _ = env.reset(seed=1)
    total = 0.0
    for _ in range(steps):
        error = observation[OBSERVATION["theta_ref"]] - observation[OBSERVATION["theta1"]]
        rate = observation[OBSERVATION["theta_dot_ref"]] - observation[OBSERVATION["theta1_dot"]]
        action = np.clip((16.78 * error + 10.03 * rate) / env.options.voltage_limit, -1, 1)
        observation, reward, terminated, truncated, _ = env.step(action)
        total += reward
        if terminated or truncated:
            break
    return total


def test_tracking_earns_more_than_crashing():
    """Each step's reward is at most 1 and a divergent step's 0: an episode that leaves the
    workspace early forfeits the rest, so a crash at full voltage returns less than a
    plain PD's tracking of the same targets."""
    env = envs.MarylandEnv(task="reach", episode_duration=0.3)
    tracked = _pd_episode(env, 300)
    env.reset(seed=1)
    crashed, terminated, steps = 0.0, False, 0
    while not terminated and steps < 300:
        _, reward, terminated, _, _ = env.step(np.ones(3))
        crashed, steps = crashed + reward, steps + 1
    assert terminated and steps < 300
    assert crashed < 0.1 * tracked and tracked <= 300.0


def test_track_truncates_at_the_trajectorys_end(tmp_path):
    trajectory = tmp_path / "short.toml"
    trajectory.write_text(
        '[[segment]]\ntype = "line"\nstart = [0.0, 0.0, 0.25]\nend = [0.01, 0.0, 0.25]\n'
        "duration = 0.02\n"
    )
    env = envs.MarylandEnv(trajectory=str(trajectory))
    env.reset(seed=0)
    flags = [env.step(np.zeros(3))[3] for _ in range(20)]
    assert flags == [False] * 19 + [True]


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (np.zeros(2), r"action of shape \(2,\); it must be \(3,\)"),
        (np.array([0.0, np.nan, 0.0]), r"action\[1\] = nan is not finite"),
        ("up", "is not numeric"),
    ],
)
def test_bad_actions_raise_gymnasiums_invalid_action(action, message):
    env = envs.MarylandEnv()
    env.reset(seed=0)
    with pytest.raises(gymnasium.error.InvalidAction, match=message) as caught:
        env.step(action)
    assert "\n" not in str(caught.value)


def test_a_registered_id_keeps_its_task_and_resets_take_no_options():
    with pytest.raises(ParameterError, match="maryland/Track-v0 is the track task"):
        gymnasium.make("maryland/Track-v0", task="reach")
    env = envs.MarylandEnv()
    with pytest.raises(ParameterError, match=r"reset options \['foo'\]: there are none"):
        env.reset(seed=0, options={"foo": 1})
    env.reset(seed=0, options={})
    assert env.render() is None


def test_a_robot_without_masses_is_refused():
    with pytest.raises(ParameterError, match="'falcon' has no masses"):
        envs.MarylandEnv("falcon")


def test_bad_actions_and_seeds_of_the_vector_environment():
    vector = envs.MarylandVectorEnv(2)
    vector.reset(seed=0)
    with pytest.raises(gymnasium.error.InvalidAction, match=r"it must be \(2, 3\)"):
        vector.step(np.zeros(3))
    with pytest.raises(gymnasium.error.Error, match="a list of 2 ints"):
        vector.reset(seed="one")
    with pytest.raises(gymnasium.error.Error, match="a list of 2 ints"):
        vector.reset(seed=["a", "b"])
    with pytest.raises(gymnasium.error.InvalidAction, match=r"action\[1, 2\] = inf"):
        vector.step(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, np.inf]]))
    vector.reset(seed=[np.int64(3), None])  # NumPy ints are ints
    with pytest.raises(gymnasium.error.Error, match="python integer"):
        envs.MarylandEnv().reset(seed=1.5)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"task": "walk"}, "task = 'walk'; valid: track, reach"),
        ({"period": -1.0}, "period = -1 s must be"),
        ({"task": "reach", "episode_duration": 0}, "episode_duration = 0 s must be"),
        ({"voltage_limit": np.inf}, "must be finite"),
        ({"substeps": 0}, "substeps = 0 must be a whole number >= 1"),
        ({"delay_samples": 1.5}, "delay_samples = 1.5 must be a whole number"),
        ({"delay_samples": 10**9}, "must be a whole number >= 0 and <= 1000"),
        ({"substeps": 10**6}, "must be a whole number >= 1 and <= 1000"),
        ({"noise": 0.1}, "unknown option 'noise'; valid: task, trajectory"),
        ({"task": "reach", "trajectory": "paper"}, "trajectory is not an option of the reach"),
        ({"episode_duration": 1.0}, "episode_duration is not an option of the track task"),
        ({"encoder_counts": -5}, "encoder_counts = -5 counts/rev must be a whole number >= 2"),
    ],
)
def test_bad_options_are_one_line_errors(options, message):
    with pytest.raises(ParameterError, match=message):
        EnvironmentOptions.of(options)


def test_generated_environment_step_matches_casadis_graph():
    """The printed C (W lanes, 6 environments: a spare lane group, each its own voltage and
    noise) against CasADi evaluating the same graphs, friction and sensing on."""
    friction = Friction(viscous=(0.02, 0.02, 0.02), coulomb=(0.05, 0.05, 0.05))
    params = Params.preset("maryland").replace(friction=friction).vector()
    constants = EnvironmentOptions(
        torque_limit=0.8, encoder_counts=2**12, noise_std=1e-3, substeps=3
    ).constants()
    rng = np.random.default_rng(4)
    platform = rng.uniform(-0.03, 0.03, (6, 3)) + np.array([0.0, 0.0, 0.25])
    state = np.hstack([platform, rng.uniform(-0.1, 0.1, (6, 3))])
    voltage = rng.uniform(-2, 2, (6, 3))
    keys, samples = np.arange(6, dtype=np.int64) + 40, np.arange(6, dtype=np.int64) * 7
    library = load_run_library(batch_lanes())
    stepped = state.copy()
    observed = library.environment_step(stepped, voltage, params, constants, 3, (keys, samples))
    step, observe = build_environment_step(), build_environment_observation()
    for e in range(6):
        x = state[e]
        for _ in range(3):
            x = np.array(step(x, voltage[e], params, constants)).ravel()
        noise = library.noise_draws(int(keys[e]), int(samples[e]) + 1)[-1]
        expected = np.array(observe(x, noise, params, constants)).ravel()
        np.testing.assert_allclose(stepped[e], x, rtol=0, atol=1e-14)
        np.testing.assert_allclose(observed[e], expected, rtol=0, atol=1e-12)


def test_track_observes_the_trajectorys_reference_now_and_pays_its_reward():
    """Track, ideal sensing: after step k the observation's theta_ref is the independent
    NumPy IK of the paper trajectory at t = k T (to 1e-12 rad: one step late would be 1e-4
    off), its theta_dot_ref that IK's finite-difference J times p_dot (1e-6 rad/s), and
    each reward exp(-|theta_ref - theta1| / ERROR_SCALE) - effort_weight |a|^2 on the
    true angles the step reports (1e-12), for random actions clipped to [-1, 1]."""
    from helpers.independent_model import IndependentModel
    from maryland.runtime.envs.environment_batch import DEFAULT_EFFORT_WEIGHT, ERROR_SCALE
    from maryland.runtime.sim.setup.trajectory import paper_trajectory

    env = envs.MarylandEnv(task="track")
    observation, info = env.reset(seed=3)
    model = IndependentModel(Params.preset("maryland"))
    trajectory = paper_trajectory()
    period = env.unwrapped._batch.options.period
    actions = np.random.default_rng(1).uniform(-1.5, 1.5, (40, 3)) * 0.05
    actions[5] = (1.7, -2.0, 0.3)  # clipped to (1, -1, 0.3) for one period
    for k, action in enumerate(actions, start=1):
        observation, reward, terminated, _, info = env.step(action)
        assert not terminated
        p, p_dot, _ = trajectory.evaluate(np.array([k * period]))
        theta_ref = model.theta1(p[0])
        _, J, _ = model.jacobian_terms(p[0], p_dot[0])
        np.testing.assert_allclose(observation[OBSERVATION["theta_ref"]], theta_ref, atol=1e-12)
        np.testing.assert_allclose(observation[OBSERVATION["theta_dot_ref"]], J @ p_dot[0],
                                   atol=1e-6)  # fmt: skip
        clipped = np.clip(action, -1.0, 1.0)
        error = np.linalg.norm(theta_ref - info["theta1"])
        expected = np.exp(-error / ERROR_SCALE) - DEFAULT_EFFORT_WEIGHT * clipped @ clipped
        assert reward == pytest.approx(expected, abs=1e-12)
    env.close()
