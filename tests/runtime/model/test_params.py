"""Parameter sets: presets, the TOML format and its validation messages."""

from __future__ import annotations

import math

import numpy as np
import pytest

from maryland import PARAM_NAMES, ParameterError, Params

VALID = """
name = "test"
[geometry]
a = 0.2032
b = 0.254
d = 0.0159
e = 0.0159
r = 0.127
h = 0.127
phi_deg = [0, 120, 240]
[mass]
m_a = 0.184
m_b = 0.085
m_p = 0.413
I_m = 0.00434
"""


def test_maryland_preset_has_the_papers_values():
    params = Params.preset("maryland")
    assert (params.a, params.b, params.d, params.e, params.r, params.h) == tuple(
        (value,) * 3 for value in (0.2032, 0.254, 0.0159, 0.0159, 0.127, 0.127)
    )  # one number in the file: the three limbs
    assert (params.m_a, params.m_b, params.m_p, params.I_m) == (0.184, 0.085, 0.413, 0.00434)
    assert params.gravity == (0.0, 0.0, -9.81)
    assert np.degrees(params.phi) == pytest.approx([0.0, 120.0, 240.0], abs=1e-12)


def test_zero_offset_and_falcon_presets():
    zero = Params.preset("maryland-zero-offset")
    assert zero.d == zero.e == (0.0, 0.0, 0.0)
    falcon = Params.preset("falcon")
    assert not falcon.has_dynamics
    assert (falcon.s, falcon.f) == ((-0.027330909,) * 3, (-0.025,) * 3)
    expected = [
        math.pi / 2 + math.pi / 12,
        -math.pi / 6 + math.pi / 12,
        -5 * math.pi / 6 + math.pi / 12,
    ]
    assert falcon.phi == pytest.approx(expected, abs=1e-12)
    assert np.isnan(falcon.vector()[PARAM_NAMES.index("m_a")])


def test_vector_order_follows_param_names(maryland_params):
    vector = maryland_params.vector()
    assert vector.shape == (len(PARAM_NAMES),)
    assert [vector[PARAM_NAMES.index(f"b_{i}")] for i in (1, 2, 3)] == [0.254] * 3
    assert vector[PARAM_NAMES.index("g_z")] == -9.81
    assert vector[PARAM_NAMES.index("cos_phi_2")] == pytest.approx(-0.5, abs=1e-15)


def test_encoder_zeros_read_write_and_check_by_limb(maryland_params):
    """geometry.zero_offset_deg: a number or three (deg); the vector holds zero_offset_1..3
    (rad) and reads them back; readings are theta1 less them; beyond +-180 deg refused."""
    import math

    from maryland.runtime.model.params import invalid_rows

    text = maryland_params.to_toml().replace(
        "phi_deg", "zero_offset_deg = [0.5, -0.25, 0]\nphi_deg"
    )
    zeroed = Params.from_toml_string(text)
    assert zeroed.zero_offset == tuple(math.radians(x) for x in (0.5, -0.25, 0.0))
    assert "zero_offset_deg = [0.5, -0.25, 0.0]" in zeroed.to_toml()
    assert "zero_offset_deg" not in maryland_params.to_toml()
    vector = zeroed.vector()
    assert [vector[PARAM_NAMES.index(f"zero_offset_{i}")] for i in (1, 2, 3)] == list(
        zeroed.zero_offset
    )
    assert Params.from_vector(vector, name=zeroed.name) == zeroed
    theta1 = np.array([[0.6, 0.7, 0.8]])
    assert np.array_equal(zeroed.true_angles(zeroed.readings(theta1)), theta1)
    assert maryland_params.replace(zero_offset=0.01).zero_offset == (0.01,) * 3
    with pytest.raises(ParameterError, match=r"zero_offset at limb 2 = 4\.0 rad is more than half"):
        maryland_params.replace(zero_offset=(0.0, 4.0, 0.0))
    far = vector.copy()
    far[PARAM_NAMES.index("zero_offset_3")] = 4.0
    assert invalid_rows(np.array([vector, far])).tolist() == [False, True]


def test_a_length_per_limb_reads_writes_and_checks_limb_by_limb(tmp_path, maryland_params):
    """A list of three gives each limb its own; the file written back keeps the list (and one
    number where the limbs agree), the vector holds b_1 .. b_3, and a bad limb is named."""
    built = maryland_params.replace(b=(0.254, 0.2545, 0.2538))
    assert built.b == (0.254, 0.2545, 0.2538) and built.a == (0.2032,) * 3
    vector = built.vector()
    assert [vector[PARAM_NAMES.index(f"b_{i}")] for i in (1, 2, 3)] == [0.254, 0.2545, 0.2538]
    text = built.to_toml()
    assert "b = [0.254, 0.2545, 0.2538]" in text and "a = 0.2032" in text
    path = tmp_path / "built.toml"
    path.write_text(text)
    assert Params.from_toml(path) == built
    assert Params.from_vector(vector, name=built.name) == built
    with pytest.raises(
        ParameterError, match=r"geometry.b = 0.03 m must exceed d \+ e = 0.0318 m at limb 2"
    ):
        maryland_params.replace(b=(0.254, 0.03, 0.254))
    with pytest.raises(ParameterError, match=r"geometry.a at limb 3 = 203.2 m is implausible"):
        maryland_params.replace(a=(0.2032, 0.2032, 203.2))
    with pytest.raises(
        ParameterError,
        match=r"geometry.a = \[0.2, 0.2\] must be a number \(the three limbs\) or a list of three",
    ):
        maryland_params.replace(a=[0.2, 0.2])
    with pytest.raises(
        ParameterError, match=r"geometry.b = 0.254 m must exceed d \+ e = 0.3159 m at limb 2"
    ):
        maryland_params.replace(d=(0.0159, 0.3, 0.0159))
    assert maryland_params.replace(a=np.array([0.2, 0.21, 0.2])).a == (0.2, 0.21, 0.2)


def test_toml_round_trip(tmp_path, maryland_params):
    path = tmp_path / "robot.toml"
    path.write_text(maryland_params.to_toml())
    loaded = Params.from_toml(path)
    assert loaded.vector() == pytest.approx(maryland_params.vector(), abs=1e-14)
    assert loaded.name == "maryland"
    quoted = maryland_params.replace(name='rig "B", C:\\cal\tv2')  # quotes, backslash, tab
    path.write_text(quoted.to_toml())
    assert Params.from_toml(path).name == quoted.name


def test_unknown_preset_lists_the_valid_ones():
    with pytest.raises(
        ParameterError, match="valid presets: maryland, maryland-zero-offset, falcon"
    ):
        Params.preset("delta")


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("a = 0.2032", "a = -0.2032", r"geometry\.a = -0\.2032 m must be positive"),
        ("b = 0.254", "b = 0.0", r"geometry\.b = 0\.0 m must be positive"),
        ("d = 0.0159", "d = -0.001", r"geometry\.d = -0\.001 m must be zero or positive"),
        ("m_p = 0.413", "m_p = 0", r"mass\.m_p = 0\.0 kg must be positive"),
        ("b = 0.254", "b = 0.03", r"geometry\.b = 0\.03 m must exceed d \+ e = 0\.0318 m"),
        ("r = 0.127\n", "", r"geometry\.r is missing \(a length in m\)"),
        ("I_m = 0.00434\n", "", r"mass\.I_m is missing \(in kg m\^2\)"),
        (
            "h = 0.127",
            "h = 0.127\nlength = 3",
            r"unknown key geometry\.length; valid keys here: a, b",
        ),
        ("a = 0.2032", 'a = "long"', r"geometry\.a = 'long' must be a number in m"),
        ("b = 0.254", 'b = [0.254, "x", 0.254]', r"geometry\.b at limb 2 = 'x' must be a number"),
        (
            "phi_deg = [0, 120, 240]",
            'phi_deg = [0, 120, "x"]',
            r"geometry\.phi_deg at limb 3 = 'x' must be a number in deg",
        ),
        (
            "phi_deg = [0, 120, 240]",
            "phi_deg = [0, 120]",
            r"geometry\.phi_deg .* three numbers in deg",
        ),
        ('name = "test"', 'name = "test"\nrobot = 1', r"unknown key robot"),
    ],
)
def test_bad_values_name_the_key_value_and_unit(tmp_path, old, new, message):
    assert old in VALID
    path = tmp_path / "bad.toml"
    path.write_text(VALID.replace(old, new))
    with pytest.raises(ParameterError, match=message) as info:
        Params.from_toml(path)
    assert str(path) in str(info.value)


def test_partial_mass_in_python_is_refused():
    with pytest.raises(ParameterError, match=r"mass\.m_b is missing"):
        Params(a=0.2, b=0.25, d=0, e=0, r=0.1, h=0.1, m_a=0.1)


def test_unreadable_file_and_bad_toml(tmp_path):
    with pytest.raises(ParameterError, match="cannot read parameter file"):
        Params.from_toml(tmp_path / "absent.toml")
    bad = tmp_path / "broken.toml"
    bad.write_text("[geometry\na = 1")
    with pytest.raises(ParameterError, match="not valid TOML"):
        Params.from_toml(bad)
