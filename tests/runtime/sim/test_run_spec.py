"""One description of a run: the same settings, names and checks from TOML, the CLI and Python."""

from __future__ import annotations

import argparse
import dataclasses
import tomllib

import pytest

from maryland import ParameterError, paper_gains
from maryland.runtime.choices import ControllerDesign, ControllerMode, Feedforward
from maryland.runtime.cli.options import RUN_OPTIONS, add_run_options, option_words, run_spec
from maryland.runtime.sim.run_spec import RunSpec
from maryland.runtime.sim.setup.settings import ROW_SETTINGS, SETTINGS


def _parsed(*words: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_run_options(parser)
    return parser.parse_args(list(words))


def test_the_command_line_toml_and_python_describe_a_run_alike(tmp_path):
    words = (
        "--mode", "discrete", "--rate", "500", "--derivative-filter", "0.002",
        "--voltage-limit", "24", "--K-m", "0.8", "--feedforward", "gravity",
        "--Q", "1", "2", "3", "--R", "0.02", "--initial-offset", "0", "0", "0.001",
        "--duration", "1.5", "--trajectory-scale", "0.5",
    )  # fmt: skip
    from_cli = run_spec(_parsed(*words))
    toml = """
        mode = "discrete"
        rate = 500.0
        derivative_filter = 0.002
        voltage_limit = 24.0
        K_m = 0.8
        feedforward = "gravity"
        Q = [1, 2, 3]
        R = 0.02
        initial_offset = [0, 0, 0.001]
        duration = 1.5
        trajectory_scale = 0.5
    """
    from_toml = RunSpec.from_mapping(tomllib.loads(toml), tmp_path)
    from_python = RunSpec(
        mode=ControllerMode.DISCRETE, rate=500, derivative_filter=0.002, voltage_limit=24,
        K_m=0.8, feedforward=Feedforward.GRAVITY, Q=(1, 2, 3), R=0.02,
        initial_offset=(0, 0, 0.001), duration=1.5, trajectory_scale=0.5,
    )  # fmt: skip
    assert from_cli == from_toml == from_python
    assert run_spec(_parsed(*option_words(from_cli.given()))) == from_cli  # words round-trip


def test_every_setting_is_an_option_and_every_vector_entry_has_a_name():
    fields = {f.name: f for f in dataclasses.fields(RunSpec)}
    assert set(RUN_OPTIONS) == set(fields)
    entries = {e for f in fields.values() for e in f.metadata["about"].elements}
    scalars = {name for name in fields if name in SETTINGS}
    assert set(ROW_SETTINGS) <= entries | scalars  # what a batch varies, a run can say


def test_resolving_designs_the_paper_gains_and_keeps_them_bit_for_bit():
    run = RunSpec(duration=1.0).resolve()
    assert run.settings.controller.gains == paper_gains(run.robot.params)
    assert run.design is not None and run.design.gains == run.settings.controller.gains


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"gains": (1, 2, 3), "Q": (1, 1, 1)}, "give one or the other"),
        ({"design_pose": (0, 0, 0.3)}, "design_pose is where controller = lqr-coupled"),
        ({"controller": "lqr-coupled", "c_d": 0.1}, "c_d is the single-link model's damping"),
        ({"preset": "maryland", "params": "robot.toml"}, "not both"),
        ({"preset": "marylnd"}, "unknown preset 'marylnd'"),
        ({"mode": "sampled"}, "mode = 'sampled'; valid: continuous, discrete"),
        ({"voltage_limit": 0}, "voltage_limit = 0 V must be positive (inf: no limit)"),
        ({"K_m": -1.0}, "K_m = -1 N m/V must be a positive finite number"),
        ({"gains": (1, 2)}, "gains = (1, 2) must be 3 numbers"),
        ({"dt": "often"}, "dt = 'often' must be a step in s or 'auto'"),
        ({"R": 0}, "R = 0 (weight) must be a positive finite number"),
    ],
)
def test_a_bad_setting_is_named_once_with_what_is_valid(settings, message):
    with pytest.raises(ParameterError, match=message.replace("(", r"\(").replace(")", r"\)")):
        RunSpec(**settings)


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"rate": 300.0}, "rate = 300 Hz is for mode = discrete"),
        ({"mode": "discrete"}, "a discrete controller needs its rate"),
        ({"mode": "discrete", "rate": 300.0}, "e.g. rate = 333.333333333 Hz"),
        ({"derivative_filter": 0.0}, "derivative_filter = 0 s is for mode = discrete"),
    ],
)
def test_the_controller_rules_are_the_controllers_wherever_they_are_written(settings, message):
    """A rule the resolved settings own is not re-checked in other words by the spec."""
    with pytest.raises(ParameterError, match=message):
        RunSpec(duration=0.5, **settings).resolve()


def test_a_toml_key_that_is_no_setting_is_refused_with_the_valid_ones(tmp_path):
    with pytest.raises(ParameterError, match=r"unknown key base.voltage; valid: preset, params"):
        RunSpec.from_mapping({"voltage": 24.0}, tmp_path, where="base.")


def test_the_coupled_design_and_a_chosen_step_happen_inside_the_resolution():
    coupled = RunSpec(controller=ControllerDesign.LQR_COUPLED, duration=0.5).resolve()
    assert coupled.settings.controller.coupled and coupled.design.pose[2] == pytest.approx(0.35)
    automatic = RunSpec(dt="auto", duration=2.0).resolve()
    assert automatic.step_choice is not None and automatic.settings.dt == automatic.step_choice.dt
