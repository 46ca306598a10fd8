"""What a real discrete controller measures and when its voltage arrives: encoders, noise,
delay; and the voltage's chatter. Each checked by a property a user can check, or by the
controller's law computed again here in NumPy from the run's traces."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from helpers import run_cli, short_trajectory
from maryland import Controller, Motor, ParameterError, PIDGains, RunSettings, Sampling, simulate
from maryland.runtime.loop.structure import MAX_DELAY_SAMPLES, needs_general
from maryland.runtime.sim.execution.executor import execute
from maryland.runtime.sim.execution.inputs import prepare_batch, prepare_run, reference_inputs
from maryland.runtime.sim.execution.noise import (
    loop_draws,
    noise_inputs,
    standard_draws,
    variant_seeds,
)

GAINS = PIDGains(10.0, 16.78, 3.0)
#: A 1 kHz controller on the 1 ms step with a filtered derivative: every row a sample.
RATE, FILTER = 1000.0, 0.002


def _settings(gains=GAINS, motor=None, seed=0, **sensing) -> RunSettings:
    controller = Controller(gains, Sampling(RATE, FILTER, **sensing))
    return RunSettings(short_trajectory(), controller, motor or Motor(), seed=seed)


def _replayed_voltage(result, settings: RunSettings) -> np.ndarray:
    """The discrete PID of derive/CONVENTIONS.md section 5 run again on the run's own
    angles: the encoder's rounding of theta1 plus the seed's draws (the loop's own, which
    `test_the_loops_draws_are_the_definitions_in_every_build` checks), the filtered
    difference, the anti-windup, the delay line; the voltage at each row, (N + 1, 3)."""
    controller, sampling = settings.controller, settings.controller.sampling
    gains = controller.gains
    period, filter_time = 1.0 / RATE, sampling.derivative_filter
    counts, sigma = sampling.encoder_counts, sampling.noise_std
    draws = loop_draws(settings.seed, len(result.t)) if sigma else np.zeros((len(result.t), 3))
    integral, derivative, previous = np.zeros(3), np.zeros(3), np.zeros(3)
    pending = [np.zeros(3)] * sampling.delay_samples
    applied = []
    zero = np.array(result.params.zero_offset)
    for k in range(len(result.t)):
        angle = result.theta1[k] + sigma * draws[k]
        if counts:  # the encoder counts the angle less its zero; the controller adds it
            angle = (
                np.floor((angle - zero) * (counts / (2 * math.pi)) + 0.5) * (2 * math.pi / counts)
                + zero
            )
        error = result.theta_ref[k] - angle
        derivative = (filter_time * derivative + gains.K_d * (error - previous)) / (
            filter_time + period
        )
        without_integral = gains.K_p * error + derivative
        raw = gains.K_i * (integral + period * error) + without_integral
        winding = (np.abs(raw) > controller.voltage_limit) & (error * raw > 0)
        integral = integral + period * np.where(winding, 0.0, error)
        computed = np.clip(gains.K_i * integral + without_integral, -controller.voltage_limit,
                           controller.voltage_limit)  # fmt: skip
        previous = error
        pending.append(computed)
        applied.append(pending.pop(0))
    return np.array(applied)


@pytest.mark.parametrize(
    "sensing",
    [{"encoder_counts": 4096}, {"noise_std": 3e-4}, {"delay_samples": 2},
     {"encoder_counts": 16384, "noise_std": 1e-4, "delay_samples": 1}],
    ids=["encoder", "noise", "delay", "all"],
)  # fmt: skip
def test_the_voltage_is_the_pid_of_the_measured_angles(maryland, sensing):
    settings = _settings(seed=5, **sensing)
    result = simulate(maryland, settings)
    assert np.abs(result.voltage - _replayed_voltage(result, settings)).max() < 1e-9
    ideal = simulate(maryland, _settings())
    assert np.abs(result.voltage - ideal.voltage).max() > 1e-3  # the effect is there


def test_an_encoders_zero_shifts_its_counts_and_nothing_else(maryland):
    """Zeros of a third and two thirds of a count: the voltage is the replayed PID's of
    counts taken from the zeros (1e-9 V), the run not the zero robot's; without an
    encoder the zeros change nothing, to the bit (the controller knows them)."""
    from maryland import Robot

    count = 2 * math.pi / 4096
    shifted = Robot(maryland.params.replace(zero_offset=(count / 3, -2 * count / 3, 0.0)))
    settings = _settings(seed=5, encoder_counts=4096)
    result = simulate(shifted, settings)
    assert np.abs(result.voltage - _replayed_voltage(result, settings)).max() < 1e-9
    assert np.abs(result.voltage - simulate(maryland, settings).voltage).max() > 1e-3
    in_counts = (result.measured_theta1() - np.array(shifted.params.zero_offset)) / count
    assert np.abs(in_counts - np.round(in_counts)).max() < 1e-6
    without = _settings(seed=5, noise_std=1e-4, delay_samples=1)
    assert np.array_equal(simulate(shifted, without).voltage, simulate(maryland, without).voltage)


def test_the_controller_reads_whole_counts_of_the_encoder(maryland):
    """With K_p alone (no delay), V = K_p (theta_ref - theta_measured): the measured angle
    theta_ref - V / K_p is a whole number of counts, 2 pi / N each."""
    counts = 2**12
    settings = _settings(PIDGains(0.0, 16.78, 0.0), encoder_counts=counts)
    result = simulate(maryland, dataclasses.replace(settings, duration=0.3))
    measured = result.theta_ref - result.voltage / 16.78
    in_counts = measured * counts / (2 * math.pi)
    assert np.abs(in_counts - np.round(in_counts)).max() < 1e-6
    assert len(np.unique(np.round(in_counts[:, 0]))) > 1  # it moves through counts


def test_the_measured_angles_are_what_the_controller_read(maryland):
    """With K_p alone and no delay, V = K_p (theta_ref - theta_measured) at each sample
    (500 Hz on the 1 ms step: every other row), the reading held between: what
    results.csv's theta1_measured columns hold."""
    settings = _settings(PIDGains(0.0, 16.78, 0.0), seed=2, encoder_counts=2**14,
                         noise_std=2e-4)  # fmt: skip
    sampling = dataclasses.replace(settings.controller.sampling, rate=500.0)
    settings = dataclasses.replace(
        settings, controller=dataclasses.replace(settings.controller, sampling=sampling),
        duration=0.3,
    )  # fmt: skip
    result = simulate(maryland, settings)
    measured = result.measured_theta1()
    samples = slice(0, None, 2)
    expected = result.theta_ref[samples] - result.voltage[samples] / 16.78
    assert np.abs(measured[samples] - expected).max() < 1e-12
    assert np.array_equal(measured[1::2], measured[0:-1:2])  # held to the next sample
    assert np.abs(measured - result.theta1).max() > 1e-4  # the noise is in it


def test_a_delay_of_k_samples_shifts_the_voltage_by_k_periods_open_loop(maryland_params):
    """A motor too weak to move the robot (K_m 1e-12, no gravity) opens the loop: the
    measurements are the same whatever the delay, and the voltage K samples late."""
    from maryland import Robot

    robot = Robot(maryland_params.replace(gravity=(0.0, 0.0, 0.0)))
    runs = {
        k: simulate(robot, _settings(motor=Motor(K_m=1e-12), delay_samples=k)).voltage
        for k in (0, 1, 3)
    }
    for k in (1, 3):
        assert np.all(runs[k][:k] == 0.0)  # nothing arrives before the first sample's
        assert np.abs(runs[k][k:] - runs[0][:-k]).max() < 1e-9
    assert np.abs(runs[0]).max() > 0.1


def test_the_delay_line_holds_the_longest_delay(maryland):
    result = simulate(maryland, _settings(delay_samples=MAX_DELAY_SAMPLES))
    assert np.all(result.voltage[:MAX_DELAY_SAMPLES] == 0.0)
    with pytest.raises(ParameterError, match=f"from 0 to {MAX_DELAY_SAMPLES}"):
        _settings(delay_samples=MAX_DELAY_SAMPLES + 1)


def test_the_noise_is_the_seeds_in_any_lane_and_build(maryland):
    """Five noisy runs (two seeds, twice and thrice, beside a quiet one) in the 4-, 2- and
    8-lane builds and each alone in the scalar build: each run's numbers are its seed's,
    bit for bit (the exact step calls the same maths routines in every build)."""
    settings = _settings(noise_std=2e-4, encoder_counts=16384)
    reference = reference_inputs(maryland, settings)
    params = np.tile(maryland.params.vector(), (6, 1))
    seeds = np.array([3, 4, 3, 9, 4, 3])
    noise = np.array([2e-4, 2e-4, 2e-4, 0.0, 2e-4, 2e-4])
    batch = prepare_batch([reference], np.zeros(6, dtype=int), params, settings,
                          {"noise_std": noise}, seeds=seeds)  # fmt: skip
    lanes = execute(batch, lanes=4, traces=False).metrics
    assert np.array_equal(lanes[0], lanes[2]) and np.array_equal(lanes[0], lanes[5])
    assert np.array_equal(lanes[1], lanes[4]) and not np.array_equal(lanes[0], lanes[1])
    assert np.array_equal(execute(batch, lanes=2, traces=False).metrics, lanes)
    # 8 lanes (without AVX-512 its own maths are libm's, its exact calls still the 4-lane ones)
    assert np.array_equal(execute(batch, lanes=8, traces=False).metrics, lanes)
    for run in (0, 1):
        alone = dataclasses.replace(settings, seed=int(seeds[run]))
        single = execute(prepare_run(reference, maryland.params, alone), lanes=1, traces=False)
        assert np.array_equal(single.metrics[0], lanes[run])
    casadi = execute(prepare_run(reference, maryland.params, settings), "casadi", traces=False)
    assert casadi.metrics[0] == pytest.approx(
        execute(prepare_run(reference, maryland.params, settings), lanes=1).metrics[0],
        rel=1e-6,
    )


def test_the_encoder_reads_one_formula_in_numpy_and_in_the_graph():
    """At exact half counts, where one rounding more or less flips the count."""
    import casadi as ca

    from maryland.runtime.loop.graph import encoder_reading

    angle, counts = ca.SX.sym("angle"), ca.SX.sym("counts")
    graph = ca.Function("reading", [angle, counts], [encoder_reading(angle, counts)])
    for n in range(2, 3000):
        halves = (np.arange(-7, 8) + 0.5) * (2 * math.pi / n)
        expected = encoder_reading(halves, float(n))
        assert np.array_equal(np.array(graph(halves[None, :], n)).ravel(), expected), n


def test_a_batchs_variants_draw_their_own_seeds(maryland):
    from maryland import Variant, simulate_batch

    settings = _settings(noise_std=3e-4)
    outcomes = simulate_batch(
        [Variant(maryland.params, seed=1), Variant(maryland.params, seed=2),
         Variant(maryland.params)], settings,
    )  # fmt: skip
    rms = [o.metrics.rms_error_rad for o in outcomes]
    assert rms[0] != rms[1] and rms[2] == simulate(maryland, settings).metrics.rms_error_rad
    alone = simulate(maryland, dataclasses.replace(settings, seed=2)).metrics.rms_error_rad
    assert rms[1] == alone


def test_a_run_without_an_encoder_gives_back_its_settings(maryland):
    from maryland.runtime.sim.setup.settings import setting_values, with_settings

    settings = _settings(noise_std=1e-4, delay_samples=2)
    assert with_settings(settings, setting_values(settings)) == settings
    coded = _settings(encoder_counts=1024)
    assert with_settings(coded, {"K_p": 15.0}).controller.sampling.encoder_counts == 1024


def test_the_draws_are_standard_normal_and_independent_across_variants():
    seeds = variant_seeds(7, np.arange(4))
    assert len(set(seeds.tolist())) == 4 and (seeds >= 0).all()
    assert np.array_equal(variant_seeds(7, np.array([2])), seeds[2:3])  # alone or in a group
    draws = [standard_draws(int(seed), 20000) for seed in seeds]
    assert np.array_equal(draws[1], standard_draws(int(seeds[1]), 20000))
    assert np.array_equal(standard_draws(int(seeds[1]), 100), draws[1][:100])  # a prefix
    for d in draws:
        assert abs(d.mean()) < 0.03 and d.std() == pytest.approx(1.0, abs=0.02)
    first = draws[0][:, 0]
    for other in (draws[0][:, 1], draws[1][:, 0], draws[2][:, 2]):
        assert abs(np.corrcoef(first, other)[0, 1]) < 0.03  # joints and variants apart
    ticks = np.zeros(7, dtype=bool)
    ticks[::3] = True  # a controller every 3 steps: its draws at its samples, 0 between
    rows = noise_inputs(5, ticks)
    assert np.array_equal(rows[ticks], loop_draws(5, 3)) and not rows[~ticks].any()


def _philox4x64(counter: int, key: int) -> list[int]:
    """Philox4x64-10 of counter (counter, 0, 0, 0) under key (key, 0), from Salmon et al.
    (SC'11) in Python's integers: the block a sample's draws come from."""
    mask, c, k = 2**64 - 1, [counter, 0, 0, 0], [key, 0]
    for _ in range(10):
        p0, p2 = 0xD2E7470EE14C6C93 * c[0], 0xCA5A826395121157 * c[2]
        c = [(p2 >> 64) ^ c[1] ^ k[0], p2 & mask, (p0 >> 64) ^ c[3] ^ k[1], p0 & mask]
        k = [(k[0] + 0x9E3779B97F4A7C15) & mask, (k[1] + 0xBB67AE8584CAA73B) & mask]
    return c


def test_the_loops_draws_are_the_definitions_in_every_build():
    """The whole-run C's draws (its exported `maryland_noise_draws`) against the
    definition in NumPy (`standard_draws`: within a few single-precision ulps, NumPy's
    log, sin and cos being others), NumPy's Philox against the generator's own definition
    (the words, bit for bit), and the builds against each other (bit for bit)."""
    from scipy import stats

    from maryland.runtime.sim.execution.whole_run_c import load_run_library

    seed, samples = 2**63 - 25, 5003  # an odd count: the last block half used
    words = np.random.Philox(key=seed).random_raw(4 * 3).reshape(3, 4)
    for j in range(3):
        assert words[j].tolist() == _philox4x64(j + 1, seed)
    builds = {w: load_run_library(w) for w in (1, 2, 4, 8)}  # (8 without AVX-512: libm's
    # own maths for its steps, the noise still libmvec's wherever the CPU runs it)
    loop = builds[1].noise_draws(seed, samples)
    ulp = 2.0**-23  # single precision's
    assert np.abs(loop - standard_draws(seed, samples)).max() < 8 * ulp * np.abs(loop).max()
    for library in builds.values():
        assert np.array_equal(library.noise_draws(seed, samples), loop)
    assert np.array_equal(builds[4].noise_draws(seed, 7), loop[:7])  # a prefix
    assert np.array_equal(loop_draws(seed, samples), loop)
    for joint in range(3):  # normal: Kolmogorov-Smirnov (fixed draws: passes or not, always)
        assert stats.kstest(loop[:, joint], "norm").pvalue > 0.01


def test_the_loop_draws_a_sample_at_each_of_its_controllers_ticks(maryland):
    """A 250 Hz controller on the 1 ms step samples every fourth row: the whole-run C's
    own draws (a lane's next sample at each tick) give the voltage that CasADi's engine
    gives from the definition's draws placed at the ticks (`noise_inputs`)."""
    controller = Controller(GAINS, Sampling(250.0, 0.01, noise_std=3e-4))  # fmt: skip
    settings = RunSettings(short_trajectory(), controller, Motor(), seed=11)
    reference = reference_inputs(maryland, settings)
    run = prepare_run(reference, maryland.params, settings)
    voltages = [
        execute(run, engine, traces=True).traces[0].outputs["voltage"]
        for engine in ("generated", "casadi")
    ]
    assert np.abs(voltages[0] - voltages[1]).max() < 1e-9
    silent = dataclasses.replace(controller.sampling, noise_std=0)
    quiet = dataclasses.replace(
        settings, controller=dataclasses.replace(controller, sampling=silent)
    )
    assert np.abs(voltages[0] - simulate(maryland, quiet).voltage).max() > 1e-3


def test_a_sweep_resumed_or_split_keeps_each_variants_noise(tmp_path):
    """The unit of work (a group of variants, what a resume or a Dask worker runs): a
    variant's row is the same in any group."""
    from maryland.runtime.studies.sweep import SweepSpec, evaluate_group

    (tmp_path / "sweep.toml").write_text(
        '[base]\nmode = "discrete"\nrate = 1000.0\nduration = 0.3\nnoise_std = 2e-4\n'
        'seed = 5\n[design]\nkind = "grid"\n[[factor]]\nname = "K_p"\n'
        "values = [14.0, 15.0, 16.0, 17.0, 18.0]\n"
    )
    spec = SweepSpec.from_toml(tmp_path / "sweep.toml")
    whole = evaluate_group(spec, np.arange(5)).to_pylist()
    part = evaluate_group(spec, np.array([1, 3])).to_pylist()
    assert part == [whole[1], whole[3]]
    assert whole[1]["seed"] == int(variant_seeds(5, np.array([1]))[0])


def test_the_chatter_is_the_rms_change_per_sample(maryland):
    for rate in (1000.0, 250.0):  # (250 Hz: the voltage held 4 steps, counted per sample)
        sampling = Sampling(rate, FILTER, encoder_counts=4096)
        settings = dataclasses.replace(_settings(), controller=Controller(GAINS, sampling))
        result = simulate(maryland, settings)
        changes = np.diff(result.voltage[:: settings.period_steps], axis=0)
        samples = settings.steps // settings.period_steps
        expected = np.sqrt(np.sum(changes**2, axis=0) / samples)
        assert result.metrics.rms_voltage_change_V == pytest.approx(expected, rel=1e-12)
        casadi = simulate(maryland, settings, engine="casadi").metrics.rms_voltage_change_V
        assert casadi == pytest.approx(expected, rel=1e-6)


def test_sensing_needs_the_general_step_and_nothing_the_ideal(maryland):
    for settings, general in ((_settings(), False), (_settings(noise_std=1e-4), True),
                              (_settings(encoder_counts=1024), True),
                              (_settings(delay_samples=1), True)):  # fmt: skip
        batch = prepare_run(reference_inputs(maryland, settings), maryland.params, settings)
        assert needs_general(batch.structure, batch.params, batch.constants)[0] == general


def test_the_gradient_holds_the_draws_and_passes_through_the_counts(maryland):
    """Noise enters as fixed draws, so the cost is smooth in the gains: the exact gradient
    is the central difference's. An encoder's rounding passes the gradient straight
    through (its derivative, 0, would cut the feedback): with fine counts the gradient is
    the encoder-free run's, and the cost is the run's own metric."""
    from helpers import cost_from_metrics
    from maryland.runtime.sim.analysis.gradients import run_cost

    settings = _settings(noise_std=2e-4, seed=3)
    exact = run_cost(maryland, settings).d_gains["K_p"]
    h = 1e-4

    def cost(K_p: float) -> float:
        gains = PIDGains(GAINS.K_i, K_p, GAINS.K_d)
        return run_cost(maryland, _settings(gains, noise_std=2e-4, seed=3)).value

    central = (cost(GAINS.K_p + h) - cost(GAINS.K_p - h)) / (2 * h)
    assert exact == pytest.approx(central, rel=1e-5)
    fine = _settings(encoder_counts=2**22)
    through = run_cost(maryland, fine)
    free = run_cost(maryland, _settings())
    for name in ("K_i", "K_p", "K_d"):
        assert through.d_gains[name] == pytest.approx(free.d_gains[name], rel=1e-3)
    assert through.d_params["e_1"] == pytest.approx(free.d_params["e_1"], rel=1e-3)
    coarse = _settings(encoder_counts=4096)
    assert run_cost(maryland, coarse).value == pytest.approx(
        cost_from_metrics(maryland, coarse), rel=1e-9
    )


@pytest.mark.parametrize(
    "words, message",
    [
        (["--encoder-counts", "1"], "encoder_counts = 1 counts/rev must be a whole number >= 2"),
        (["--encoder-counts", "4096.5"], "encoder_counts = 4096.5"),
        (["--delay-samples", "-1"], "delay_samples = -1 periods must be a whole number from 0"),
        (["--delay-samples", "9"], f"from 0 to {MAX_DELAY_SAMPLES}"),
        (["--noise-std", "-0.001"], "noise_std = -0.001 rad must be a finite number >= 0"),
        (["--noise-std", "nan"], "noise_std = nan rad"),
        (["--seed", "-3"], "seed = -3 must be a whole number from 0 to 2**63 - 1"),
        (["--seed", "1.5"], "'1.5' must be a whole number from 0 to 2**63 - 1"),
    ],
)
def test_bad_sensing_is_refused_in_one_line(tmp_path, words, message):
    out = tmp_path / "out"
    result = run_cli("simulate", "--mode", "discrete", "--rate", "1000", *words, "--out", str(out))
    assert result.returncode == 2
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize(
    "option, value, named",
    [("--encoder-counts", "4096", "encoder_counts = 4096 counts/rev"),
     ("--noise-std", "1e-4", "noise_std = 0.0001 rad"),
     ("--delay-samples", "1", "delay_samples = 1 periods")],
)  # fmt: skip
def test_sensing_in_continuous_mode_is_refused(tmp_path, option, value, named):
    result = run_cli("simulate", option, value, "--out", str(tmp_path / "out"))
    assert result.returncode == 2 and f"{named} is for mode = discrete" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not (tmp_path / "out").exists()


def test_the_sampled_loop_with_the_delay_predicts_the_divergence(maryland):
    """A second formulation of the delay: the frozen-pose sampled loop (linearisation's
    matrices, the delay line as K more voltage states) says which gains two samples of
    delay destabilise, and the nonlinear run agrees, with the diagnosis naming the delay."""
    from maryland import DivergenceError, paper_gains, paper_trajectory
    from maryland.runtime.sim.analysis.linearisation import sampled_loop_radius

    def paper_run(gains, delay):
        controller = Controller(gains, sampling=Sampling(rate=RATE, delay_samples=delay))
        return RunSettings(paper_trajectory(), controller)

    paper = paper_gains(maryland.params)
    assert sampled_loop_radius(maryland, paper_run(paper, 0))[0] < 1.0
    assert sampled_loop_radius(maryland, paper_run(paper, 2))[0] > 1.1
    with pytest.raises(DivergenceError, match=r"the delay of 2 controller period\(s\)") as failed:
        simulate(maryland, paper_run(paper, 2))
    assert "without it the same run does not diverge" in str(failed.value)
    softer = PIDGains(paper.K_i, paper.K_p, 3.0)
    assert sampled_loop_radius(maryland, paper_run(softer, 2))[0] < 1.0
    assert simulate(maryland, paper_run(softer, 2)).metrics.max_position_distance_m < 0.02


def test_the_c_exports_loop_refuses_noise(tmp_path):
    out = tmp_path / "c"
    result = run_cli("export-c", "--mode", "discrete", "--rate", "1000", "--noise-std", "1e-4",
                     "--out", str(out))  # fmt: skip
    assert result.returncode == 2 and "leave out --noise-std" in result.stderr
    assert not out.exists()
