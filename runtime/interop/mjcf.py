"""MJCF (MuJoCo XML) model of a Maryland-type robot, Tsai's point-mass model.

Frames and angles follow derive/CONVENTIONS.md. Each limb is a branch of the kinematic
tree, in limb frame i (base frame turned by phi_i about z), rooted at A_i:

    input link   hinge about -y_i at A_i, angle theta1_i (so B_i - A_i =
                 a (cos theta1, 0, sin theta1)); a uniform rod m_a plus m_b at
                 B_i (the B_i halves of the two rods); rotor inertia I_m as
                 the joint's armature
    knee         hinge about -y_i at B_i, angle theta2_i; its x axis is the
                 parallelogram's in-plane direction u_i, its z axis n_i
    rod          hinge about n_i, d along u_i from B_i; angle beta_i =
                 pi/2 - theta3_i from u_i toward y_i
    ankle        hinge about n_i at the rod's far end (b along the rod), held
                 at -beta_i by a joint equality: the second rod of the
                 parallelogram keeps the far short side parallel to the near
                 one; C_i is e along u_i from there

Joint friction (derive/CONVENTIONS.md section 4): the viscous part is the input
hinge's ``damping`` (MuJoCo's -damping * qvel, qvel = theta1_dot). The dry part
(coulomb, static, Stribeck) is not exported: MuJoCo's ``frictionloss`` is a
constraint that sticks below its torque, not this smooth law, and has no Stribeck
hump (`unexported_friction` says so, the file carries a comment).

and the loop is closed by a ``connect`` equality between C_i on the ankle and
C_i on the platform (h along x_i, f along y_i from P). The platform only
translates (that is what the three parallelograms do), so it is one body on
three slide joints with mass m_P = m_p + 3 m_b (the C_i halves of the rods).
Knee, rod and ankle are massless in Tsai's model; MuJoCo needs a positive mass
on moving bodies, so they get `PASSIVE_MASS` (its effect on the platform path
is below the cross-validation bound, see tests/runtime/interop/test_mujoco.py).

The constraints are soft in MuJoCo: `TIME_CONSTANT_STEPS` (the time constant
in steps) and `EQUALITY_SOLIMP` set how stiff. qpos order: platform (x, y, z),
then per limb (theta1, theta2, beta, ankle); the ``home`` keyframe is the
assembled pose at `HOME`.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..fileio import atomic_write_bytes
from ..model.params import CHECK_POSE, LENGTH_KEYS, Params

#: Platform position of the ``home`` keyframe, m.
HOME = CHECK_POSE

#: Mass (kg) and principal inertia (kg m^2) of the massless passive bodies.
PASSIVE_MASS = 1e-6
PASSIVE_INERTIA = 1e-12

#: Time step (s) written into <option>. The loop closures are soft with a
#: time constant of `TIME_CONSTANT_STEPS` steps, and the platform path's
#: difference from the rigid model grows with that time constant (measured on
#: the cross-validation test: 0.12 mm at 1e-4 s, 1.5 mm at 2e-4 s over 0.5 s):
#: 1e-4 s is the step for sub-millimetre agreement.
DEFAULT_TIMESTEP = 1e-4
#: The largest step measured stable for these loop closures (the paper's geometry
#: went unstable at 5e-4 s, README "Against MuJoCo"): above it export-mjcf warns.
STABLE_TIMESTEP = 2e-4

#: Loop-closure time constant in steps (2 is MuJoCo's stiffest stable value;
#: the paper's geometry went unstable at 5e-4 s steps), damping ratio 1; the impedance
#: (`EQUALITY_SOLIMP`) is close to 1, i.e. nearly hard.
TIME_CONSTANT_STEPS = 2
EQUALITY_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)

_LINK_RADIUS = 0.006  # m, drawing only (geoms carry no mass, no contacts)


def _fmt(values: object) -> str:
    array = np.atleast_1d(np.asarray(values, dtype=float))
    return " ".join(f"{v:.17g}" for v in array)


def _rotation_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _quat_z(angle: float) -> str:
    return _fmt([math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)])


def _inertial(body: ET.Element, mass: float, pos: object, diag: object) -> None:
    ET.SubElement(body, "inertial", pos=_fmt(pos), mass=_fmt(mass), diaginertia=_fmt(diag))


def _passive(body: ET.Element) -> None:
    _inertial(body, PASSIVE_MASS, (0, 0, 0), [PASSIVE_INERTIA] * 3)


def _capsule(body: ET.Element, end: object, rgba: str) -> None:
    if not np.any(np.asarray(end, float)):
        return  # a zero offset (d = 0 or e = 0) has nothing to draw
    ET.SubElement(
        body, "geom", type="capsule", fromto=_fmt([0, 0, 0, *np.asarray(end, float)]),
        size=_fmt(_LINK_RADIUS), rgba=rgba,
    )  # fmt: skip


def home_qpos(params: Params, p: object = HOME) -> np.ndarray:
    """The assembled qpos at platform position ``p`` (m), from the compiled IK.

    Returns
    -------
    ndarray, shape (15,)
        Platform (x, y, z) in m, then per limb (theta1, theta2, beta, -beta) in rad.
    """
    from ..model.robot import Robot  # here: the CLI reads this module's defaults at start

    p = np.asarray(p, dtype=float)
    theta = Robot(params).ik(p)
    return qpos_from(p, theta)


def qpos_from(p: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """qpos from the platform position (3,) m and the IK angles (3, 3) rad (rows limbs)."""
    limbs = []
    for theta1, theta2, theta3 in theta:
        beta = math.pi / 2 - theta3
        limbs += [theta1, theta2, beta, -beta]
    return np.concatenate([p, limbs])


def unexported_friction(params: Params) -> str | None:
    """What of ``params``' joint friction the MJCF cannot carry, in a sentence, or None."""
    friction = params.friction
    if not any((*friction.coulomb, *friction.breakaway)):
        return None
    return (
        "the joints' dry friction (coulomb, static, Stribeck) is not exported: MuJoCo's "
        "frictionloss is a constraint that sticks, not this smooth law; only the viscous "
        "friction is (as joint damping)"
    )


def mjcf(
    params: Params, timestep: float = DEFAULT_TIMESTEP, time_constant: float | None = None
) -> str:
    """The MJCF text of ``params`` (masses required).

    Parameters
    ----------
    params : Params
        Geometry, masses and gravity.
    timestep : float, s
        Written into ``<option>``.
    time_constant : float, s, optional
        Of the loop-closure equalities; default `TIME_CONSTANT_STEPS` steps.

    Returns
    -------
    str
        An MJCF document; ``mujoco.MjModel.from_xml_string`` loads it.
    """
    m_a, m_b, m_p, I_m = params.masses()
    time_constant = TIME_CONSTANT_STEPS * timestep if time_constant is None else time_constant
    for key, value in (("timestep", timestep), ("time_constant", time_constant)):
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise ParameterError(f"{key} = {value!r} s must be a positive finite number")
    root = ET.Element("mujoco", model=f"maryland-{params.name}")
    note = unexported_friction(params)
    if note is not None:
        root.append(ET.Comment(f" {note} "))
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    ET.SubElement(
        root, "option", timestep=_fmt(timestep), gravity=_fmt(params.gravity), integrator="RK4"
    )
    default = ET.SubElement(root, "default")
    ET.SubElement(default, "geom", contype="0", conaffinity="0", mass="0")
    world = ET.SubElement(root, "worldbody")
    ET.SubElement(
        world, "geom", type="cylinder", size=_fmt([max(params.r) + 0.02, 0.003]),
        pos=_fmt([0, 0, -0.003]), rgba="0.5 0.5 0.5 0.4",
    )  # fmt: skip

    platform = ET.SubElement(world, "body", name="platform", pos="0 0 0")
    for axis, name in zip(np.eye(3), "xyz", strict=True):
        ET.SubElement(platform, "joint", name=f"platform_{name}", type="slide", axis=_fmt(axis))
    _inertial(platform, m_p + 3 * m_b, (0, 0, 0), [PASSIVE_INERTIA] * 3)
    ET.SubElement(
        platform, "geom", type="cylinder", size=_fmt([max(params.h), 0.004]), rgba="0.2 0.4 0.8 0.8"
    )

    equality = ET.SubElement(root, "equality")
    actuator = ET.SubElement(root, "actuator")
    for i, phi in enumerate(params.phi, start=1):
        a, b, d, e, r, h, s, f = (getattr(params, key)[i - 1] for key in LENGTH_KEYS)
        rotation = _rotation_z(phi)
        ET.SubElement(
            platform, "site", name=f"C{i}_platform", pos=_fmt(rotation @ [h, f, 0.0]),
            size="0.004",
        )  # fmt: skip
        link = ET.SubElement(
            world, "body", name=f"input_link_{i}", pos=_fmt(rotation @ [r, s, 0.0]),
            quat=_quat_z(phi),
        )  # fmt: skip
        hinge = {"name": f"theta1_{i}", "type": "hinge", "axis": "0 -1 0", "armature": _fmt(I_m)}
        viscous = params.friction.viscous[i - 1]
        if viscous:
            hinge["damping"] = _fmt(viscous)
        ET.SubElement(link, "joint", hinge)
        _inertial(link, m_a, (a / 2, 0, 0), [PASSIVE_INERTIA, m_a * a**2 / 12, m_a * a**2 / 12])
        _capsule(link, (a, 0, 0), "0.8 0.3 0.2 1")
        elbow = ET.SubElement(link, "body", name=f"elbow_mass_{i}", pos=_fmt([a, 0, 0]))
        _inertial(elbow, m_b, (0, 0, 0), [PASSIVE_INERTIA] * 3)

        knee = ET.SubElement(link, "body", name=f"knee_{i}", pos=_fmt([a, 0, 0]))
        ET.SubElement(knee, "joint", name=f"theta2_{i}", type="hinge", axis="0 -1 0")
        _passive(knee)
        _capsule(knee, (d, 0, 0), "0.3 0.3 0.3 1")
        rod = ET.SubElement(knee, "body", name=f"rod_{i}", pos=_fmt([d, 0, 0]))
        ET.SubElement(rod, "joint", name=f"beta_{i}", type="hinge", axis="0 0 1")
        _passive(rod)
        _capsule(rod, (b, 0, 0), "0.9 0.7 0.1 1")
        ankle = ET.SubElement(rod, "body", name=f"ankle_{i}", pos=_fmt([b, 0, 0]))
        ET.SubElement(ankle, "joint", name=f"ankle_{i}", type="hinge", axis="0 0 1")
        _passive(ankle)
        _capsule(ankle, (e, 0, 0), "0.3 0.3 0.3 1")
        ET.SubElement(ankle, "site", name=f"C{i}_limb", pos=_fmt([e, 0, 0]), size="0.004")

        softness = {
            "solref": _fmt([time_constant, 1.0]),
            "solimp": _fmt(EQUALITY_SOLIMP),
        }
        loop = {"name": f"loop_{i}", "site1": f"C{i}_limb", "site2": f"C{i}_platform"}
        ET.SubElement(equality, "connect", {**loop, **softness})
        parallel = {"name": f"parallelogram_{i}", "joint1": f"ankle_{i}", "joint2": f"beta_{i}"}
        ET.SubElement(equality, "joint", {**parallel, "polycoef": "0 -1 0 0 0", **softness})
        ET.SubElement(actuator, "motor", name=f"tau_{i}", joint=f"theta1_{i}", gear="1")

    keyframes = ET.SubElement(root, "keyframe")
    ET.SubElement(keyframes, "key", name="home", qpos=_fmt(home_qpos(params)))
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


def write_mjcf(params: Params, path: Path, timestep: float = DEFAULT_TIMESTEP) -> Path:
    """Write `mjcf` of ``params`` to ``path`` atomically; returns the path."""
    path = Path(path)
    text = mjcf(params, timestep)  # before touching the file: bad input writes nothing
    atomic_write_bytes(path, text.encode())
    return path
