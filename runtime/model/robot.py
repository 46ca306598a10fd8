"""`Robot`: the compiled model of one parameter set, called from NumPy.

Every method takes one point (arrays of shape (3,)) or N points (shape (N, 3))
and evaluates N points in compiled code, ``BATCH_SIZE`` points per call of the
generated ``<name>_map`` function, not in a Python loop. Units are SI: m, m/s,
m/s^2, rad, rad/s, N, N m. Conventions are derive/CONVENTIONS.md's: theta1_i from x_i
toward +z, knee-out working mode.

A Robot keeps preallocated buffers, so one instance must not be shared by
threads; create one per thread.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..choices import Backend
from ..errors import (
    ForwardKinematicsError,
    InputError,
    ModelBuildError,
    UnreachableError,
)
from . import baked
from .compiled import LoadedModel, load_model
from .fastcall import BufferedFunction
from .params import Params

if TYPE_CHECKING:
    import control

#: Largest |Gamma_i| (m^2) accepted as a converged forward kinematics.
FK_RESIDUAL_TOL = 1e-12
#: Largest |IK(FK(theta1)) - theta1| (rad) accepted as the knee-out mode.
FK_MODE_TOL = 1e-7
#: cond(J) above which a pose is called singular (the arms near a line, or folded):
#: there the actuators no longer fix the platform's motion in some direction.
SINGULAR_CONDITION = 1e6


def _points(name: str, value: Any, width: int) -> tuple[np.ndarray, bool]:
    """``value`` as a float array (width,) or (N, width); returns (array, batched)."""
    if np.iscomplexobj(value):  # NumPy would drop the imaginary parts with a warning
        raise InputError(f"{name} = {value!r} is complex: give real numbers")
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be numeric, got {value!r}") from exc
    if array.shape == (width,):
        return array, False
    if array.ndim == 2 and array.shape[1] == width and array.shape[0] > 0:
        return array, True
    raise InputError(f"{name} must have shape ({width},) or (N, {width}), got shape {array.shape}")


def without_round_off(values: np.ndarray) -> np.ndarray:
    """``values`` with entries below 1e-12 of the largest finite one (and below 1e-9, so that
    a huge entry does not wipe out real ones) set to +0: round-off (1e-33 beside 0.489,
    -5e-15 beside 36) is noise, and would print as a number or as "-0"."""
    values = np.asarray(values, dtype=float)
    finite = np.abs(values[np.isfinite(values)])
    floor = min(1e-12 * float(np.max(finite, initial=0.0)), 1e-9)
    return np.where(np.abs(values) < floor, 0.0, values) + 0.0


def _format_point(x: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.6g}" for v in without_round_off(x)) + ")"


def unreachable_reason(limb: int, cos_theta3: float, cos_theta2: float, b: float) -> str | None:
    """Why limb ``limb`` (1-3) cannot reach, from its IK's reach values, or None when it can.

    ``cos_theta3`` = c_y / b and ``cos_theta2`` (derive/CONVENTIONS.md section 2):
    the point is reachable when both are in [-1, 1]; ``b`` in m.
    """
    if not abs(cos_theta3) <= 1.0:
        return (
            f"limb {limb} needs |c_y| = {abs(cos_theta3 * b):.6g} m <= b = {b:.6g} m "
            "(theta3 = acos(c_y / b) is undefined)"
        )
    if not abs(cos_theta2) <= 1.0:
        side = "too far from" if cos_theta2 > 1.0 else "too close to"
        return f"limb {limb} is {side} its base joint (cos theta2 = {_beyond_one(cos_theta2)})"
    return None


def _beyond_one(value: float) -> str:
    """A cosine outside [-1, 1], with the digits that show it is (1 + 2e-16 is not "1")."""
    text = f"{value:.6g}"
    if abs(float(text)) <= 1.0:
        return f"1 {'+' if value > 0 else '-'} {abs(value) - 1:.2g}, just outside [-1, 1]"
    return f"{text}, outside [-1, 1]"


def _select_model(params: Params, backend: Backend) -> LoadedModel:
    if backend not in (Backend.AUTO, Backend.BAKED):
        return load_model(backend)
    model = load_model(Backend.COMPILED if backend is Backend.BAKED else Backend.AUTO)
    if model.backend is not Backend.COMPILED:
        return model
    baked_model = baked.load(params, model.manifest)
    if baked_model is None and backend is Backend.BAKED:
        folder = baked.baked_dir(model.manifest, params)
        raise ModelBuildError(
            f"no baked model for parameter set {params.name!r} in {folder}: "
            "run `maryland generate --bake FILE` with its parameter file"
        )
    return baked_model or model


class _ForwardDynamicsHotPath:
    """`Robot.forward_dynamics` for one point, unrolled: the simulation hot path.

    The generic `Robot._fast` loops over its arguments; for the call that
    simulations make millions of times the loop costs as much as the
    evaluation, so the checks and copies are written out here. Returns None
    whenever the general path must decide (any other type or shape, or a
    non-finite result), so behaviour is identical, only slower, off this path.
    """

    def __init__(self, call: BufferedFunction) -> None:
        self._p, self._p_dot, self._tau, self._f_ext = call.free_inputs
        self._p_ddot = call.outputs["p_ddot"]
        self._trigger = call.trigger
        self._f_ext_is_zero = True

    def __call__(self, p: Any, p_dot: Any, tau: Any, f_ext: Any) -> np.ndarray | None:
        ndarray = np.ndarray
        if not (
            type(p) is ndarray and type(p_dot) is ndarray and type(tau) is ndarray
            and p.shape == (3,) and p_dot.shape == (3,) and tau.shape == (3,)
        ):  # fmt: skip
            return None
        if f_ext is None:
            if not self._f_ext_is_zero:
                self._f_ext.fill(0.0)
                self._f_ext_is_zero = True
        elif type(f_ext) is ndarray and f_ext.shape == (3,):
            self._f_ext[...] = f_ext
            self._f_ext_is_zero = False
        else:
            return None
        # [...] = is the cheapest NumPy copy into an existing array (no slice object).
        self._p[...] = p
        self._p_dot[...] = p_dot
        self._tau[...] = tau
        self._trigger()
        x, y, z = self._p_ddot.tolist()
        return self._p_ddot.copy() if math.isfinite(x + y + z) else None


class Robot:
    """The generated model bound to one parameter set.

    Parameters
    ----------
    params : Params
        Geometry, masses and gravity (SI).
    backend : Backend or {"auto", "baked", "compiled", "casadi-vm"}
        How the generated functions are evaluated. ``"auto"`` takes the
        variant baked for exactly these parameters (``maryland generate
        --bake``) when the cache has one, else the compiled library, else the
        CasADi VM (with a warning); the others force one of these.

    Examples
    --------
    >>> robot = Robot.preset("maryland")
    >>> robot.ik([0.0, 0.0, 0.35])[:, 0]  # theta1 of each limb, rad (35.2576 deg)
    array([0.61536..., 0.61536..., 0.61536...])
    """

    def __init__(self, params: Params, backend: Backend | str = Backend.AUTO) -> None:
        self.params = params
        try:
            chosen = Backend(backend)
        except ValueError:
            valid = ", ".join(b.value for b in Backend)
            raise InputError(f"backend = {backend!r}; valid: {valid}") from None
        self.model: LoadedModel = _select_model(params, chosen)
        self._params_vector = params.vector()
        self._single: dict[str, BufferedFunction] = {}
        self._batch: dict[str, BufferedFunction] = {}
        self._zeros = np.zeros(3)
        self._zeros.flags.writeable = False
        self._forward_hot_path: _ForwardDynamicsHotPath | None = None
        self._linearised: Robot | None = None

    @classmethod
    def preset(cls, name: str, backend: Backend | str = Backend.AUTO) -> Robot:
        """A robot with a shipped parameter set (`.params.PRESET_NAMES`)."""
        return cls(Params.preset(name), backend)

    @classmethod
    def from_toml(cls, path: str | Path, backend: Backend | str = Backend.AUTO) -> Robot:
        """A robot from a parameter file (format in `.params`)."""
        return cls(Params.from_toml(path), backend)

    @property
    def backend(self) -> Backend:
        """``compiled``, ``baked`` or ``casadi-vm``: how this robot evaluates."""
        return self.model.backend

    def __repr__(self) -> str:
        return f"Robot({self.params.name!r}, backend={self.backend!r})"

    # -- evaluation machinery -------------------------------------------------

    def _call(self, name: str, batched: bool) -> BufferedFunction:
        cache = self._batch if batched else self._single
        call = cache.get(name)
        if call is None:
            function_name = f"{name}_map" if batched else name
            call = BufferedFunction(
                self.model.functions[function_name],
                points=self.model.manifest.batch_size if batched else None,
                bound={"params": self._params_vector},
            )
            cache[name] = call
        return call

    def _fast(
        self, name: str, values: tuple[Any, ...], checked: str
    ) -> dict[str, np.ndarray] | None:
        """Single-point evaluation on the hot path, or None to take the general path.

        Taken when every value is an ndarray of exactly the single-point shape
        (so nothing can broadcast by accident) and output ``checked`` comes out
        finite; anything else (lists, batches, NaN, unreachable poses) goes
        through the general path, which validates and names the problem.
        Returns the live output buffers: the caller copies what it returns.
        """
        call = self._single.get(name) or self._call(name, batched=False)
        for buffer, value in zip(call.free_inputs, values, strict=True):
            if type(value) is not np.ndarray or value.shape != buffer.shape or value.dtype != float:
                return None
            buffer[...] = value
        call()
        out = call.outputs
        if math.isfinite(math.fsum(out[checked].reshape(-1).tolist())):
            return out
        return None

    def _evaluate(
        self, name: str, args: dict[str, np.ndarray], batched: bool
    ) -> dict[str, np.ndarray]:
        """Outputs of ``name`` (in `BufferedFunction` layout), copied out of the buffers."""
        call = self._call(name, batched)
        if not batched:
            for key, value in args.items():
                call.inputs[key][...] = value
            call()
            return {key: out.copy() for key, out in call.outputs.items()}
        for key, value in args.items():
            bad = ~np.isfinite(value).all(axis=1)
            if bad.any():
                row = int(np.argmax(bad))
                raise InputError(f"{key} (row {row}) = {_format_point(value[row])} is not finite")
        total = next(iter(args.values())).shape[0]
        size = self.model.manifest.batch_size
        results = {key: np.empty((total, *out.shape[1:])) for key, out in call.outputs.items()}
        for start in range(0, total, size):
            stop = min(start + size, total)
            count = stop - start
            for key, value in args.items():
                buffer = call.inputs[key]
                buffer[:count] = value[start:stop]
                buffer[count:] = value[stop - 1]  # pad the last chunk with a valid point
            call()
            for key, out in call.outputs.items():
                results[key][start:stop] = out[:count]
        return results

    def _check_finite(
        self, what: str, values: np.ndarray, args: dict[str, np.ndarray], batched: bool
    ) -> None:
        """Raise a clear error where an output is not finite, naming the cause."""
        if batched:
            flat = values.reshape(values.shape[0], -1)
            bad_rows = np.flatnonzero(~np.isfinite(flat).all(axis=1))
            if bad_rows.size == 0:
                return
            row: int | None = int(bad_rows[0])
            point = {key: value[row] for key, value in args.items()}
            where = f" (row {row})"
        else:
            if math.isfinite(math.fsum(values.reshape(-1).tolist())):
                return
            point, where, row = args, "", None
        for key, value in point.items():
            if not np.isfinite(value).all():
                raise InputError(f"{key}{where} = {_format_point(value)} is not finite")
        if "p" in point:
            self._raise_if_unreachable(point["p"], row)
        state = ", ".join(f"{key} = {_format_point(value)}" for key, value in point.items())
        raise InputError(f"{what}{where} is not finite at {state}: a singular configuration")

    def _require_dynamics(self) -> None:
        if not self.params.has_dynamics:
            self.params.masses()  # raises MissingDynamicsError with the remedy

    def _raise_if_unreachable(self, p: np.ndarray, row: int | None = None) -> None:
        reach = self._evaluate("ik", {"p": p}, batched=False)["reach"]
        where = "" if row is None else f" (row {row})"
        for limb, (cos_theta3, cos_theta2) in enumerate(reach, start=1):
            reason = unreachable_reason(limb, cos_theta3, cos_theta2, self.params.b[limb - 1])
            if reason is None:
                continue
            raise UnreachableError(
                f"p{where} = {_format_point(p)} m is unreachable: {reason}",
                point=tuple(float(x) for x in p),
                limb=limb,
                row=row,
                reason=reason,
            )

    # -- kinematics -----------------------------------------------------------

    def reachable(self, p: Any) -> np.ndarray:
        """Which platform positions the knee-out IK reaches (no error for the others).

        Parameters
        ----------
        p : array_like, shape (N, 3), m

        Returns
        -------
        ndarray of bool, shape (N,)
            True where every limb has |c_y| <= b and |cos theta2| <= 1.
        """
        p, _ = _points("p", p, 3)
        p = np.atleast_2d(p)
        reach = self._evaluate("ik", {"p": p}, batched=True)["reach"]  # (N, 3 limbs, 2)
        with np.errstate(invalid="ignore"):
            return np.all(np.abs(reach) <= 1.0, axis=(1, 2))

    def ik(self, p: Any) -> np.ndarray:
        """Inverse kinematics, knee out.

        Parameters
        ----------
        p : array_like, shape (3,) or (N, 3), m
            Platform centre in the base frame.

        Returns
        -------
        ndarray, shape (3, 3) or (N, 3, 3), rad
            Rows are limbs, columns (theta1, theta2, theta3).

        Raises
        ------
        UnreachableError
            Naming the limb (and row) and the reason.
        """
        fast = self._fast("ik", (p,), "theta")
        if fast is not None:
            return fast["theta"].copy()
        p, batched = _points("p", p, 3)
        theta = self._evaluate("ik", {"p": p}, batched)["theta"]
        self._check_finite("theta", theta, {"p": p}, batched)
        return theta

    def fk(self, theta1: Any) -> np.ndarray:
        """Forward kinematics: Newton on the three torus constraints, knee out.

        Parameters
        ----------
        theta1 : array_like, shape (3,) or (N, 3), rad
            Actuator angles.

        Returns
        -------
        ndarray, shape (3,) or (N, 3), m
            Platform centre.

        Raises
        ------
        ForwardKinematicsError
            No solution, no convergence, or a solution outside the knee-out
            working mode.
        """
        theta1, batched = _points("theta1", theta1, 3)
        if not batched and not np.isfinite(theta1).all():
            raise InputError(f"theta1 = {_format_point(theta1)} is not finite")
        out = self._evaluate("fk", {"theta1": theta1}, batched)  # checks batches' inputs
        rows_p = out["p"].reshape(-1, 3)
        rows_theta1 = theta1.reshape(-1, 3)
        residual = np.atleast_1d(out["residual"])
        failed = ~(np.isfinite(rows_p).all(axis=1) & (residual <= FK_RESIDUAL_TOL))
        if failed.any():
            row = int(np.argmax(failed))
            where = f" (row {row})" if batched else ""
            detail = (
                f"no platform position: Newton ended at max |Gamma| = {residual[row]:.3g} m^2 "
                f"(> {FK_RESIDUAL_TOL:g})"
            )
            raise ForwardKinematicsError(
                f"theta1{where} = {_format_point(rows_theta1[row])} rad: {detail}", detail=detail
            )
        try:
            theta_back = self.ik(out["p"]) if batched else self.ik(rows_p[0])
        except UnreachableError as exc:
            row = exc.row or 0
            point = _format_point(rows_p[row])
            detail = (
                f"the platform is on the workspace boundary there, p = {point} m, a singular "
                f"pose: {exc.reason}"
            )
            raise ForwardKinematicsError(
                f"theta1 = {_format_point(rows_theta1[row])} rad: {detail}", detail=detail
            ) from exc
        mismatch = np.abs(theta_back[..., 0] - theta1).reshape(-1, 3).max(axis=1)
        if mismatch.max() > FK_MODE_TOL:
            row = int(np.argmax(mismatch))
            detail = (
                f"the constraints are met at p = {_format_point(rows_p[row])} m, which is not "
                "the knee-out working mode"
            )
            raise ForwardKinematicsError(
                f"theta1 = {_format_point(rows_theta1[row])} rad: {detail}", detail=detail
            )
        return out["p"]

    def jacobian(self, p: Any) -> np.ndarray:
        """J with theta1_dot = J p_dot.

        Parameters
        ----------
        p : array_like, shape (3,) or (N, 3), m

        Returns
        -------
        ndarray, shape (3, 3) or (N, 3, 3), rad/m
            J = -(dGamma/dtheta1)^-1 dGamma/dp at theta1 = IK(p).
        """
        fast = self._fast("jacobian", (p,), "J")
        if fast is not None:
            return fast["J"].T.copy()
        p, batched = _points("p", p, 3)
        J_transposed = self._evaluate("jacobian", {"p": p}, batched)["J"]
        self._check_finite("J", J_transposed, {"p": p}, batched)
        return np.ascontiguousarray(np.swapaxes(J_transposed, -1, -2))

    def constraint(self, p: Any, theta1: Any) -> np.ndarray:
        """The torus constraints Gamma_i(p, theta1_i).

        Parameters
        ----------
        p : array_like, shape (3,) or (N, 3), m
        theta1 : array_like, same shape as ``p``, rad

        Returns
        -------
        ndarray, shape (3,) or (N, 3), m^2
            Zero on the mechanism's configuration manifold.
        """
        fast = self._fast("constraint", (p, theta1), "Gamma")
        if fast is not None:
            return fast["Gamma"].copy()
        args, batched = self._same_shape(p=(p, 3), theta1=(theta1, 3))
        gamma = self._evaluate("constraint", args, batched)["Gamma"]
        self._check_finite("Gamma", gamma, args, batched)
        return gamma

    # -- dynamics -------------------------------------------------------------

    def inverse_dynamics(
        self, p: Any, p_dot: Any, p_ddot: Any, f_ext: Any = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Actuator torques and constraint multipliers for a platform motion.

        Parameters
        ----------
        p, p_dot, p_ddot : array_like, shape (3,) or (N, 3), m, m/s, m/s^2
        f_ext : array_like, optional, same shape, N
            External force on the platform (default zero).

        Returns
        -------
        tau : ndarray, shape (3,) or (N, 3), N m
        lam : ndarray, shape (3,) or (N, 3), N/m
            Multipliers of the torus constraints (Gamma in m^2).
        """
        self._require_dynamics()
        fast = self._fast(
            "inverse_dynamics", (p, p_dot, p_ddot, self._zeros if f_ext is None else f_ext), "tau"
        )
        if fast is not None:
            return fast["tau"].copy(), fast["lam"].copy()
        args, batched = self._same_shape(
            p=(p, 3), p_dot=(p_dot, 3), p_ddot=(p_ddot, 3), f_ext=(f_ext, 3)
        )
        out = self._evaluate("inverse_dynamics", args, batched)
        self._check_finite("tau", out["tau"], args, batched)
        return out["tau"], out["lam"]

    def forward_dynamics(self, p: Any, p_dot: Any, tau: Any, f_ext: Any = None) -> np.ndarray:
        """Platform acceleration from the task-space ODE (closed-form IK inside).

        Parameters
        ----------
        p, p_dot : array_like, shape (3,) or (N, 3), m, m/s
        tau : array_like, same shape, N m
            Actuator torques.
        f_ext : array_like, optional, same shape, N
            External force on the platform (default zero).

        Returns
        -------
        ndarray, shape (3,) or (N, 3), m/s^2
            p_ddot. The multipliers come with `forward_dynamics_multipliers`.
        """
        if self._forward_hot_path is None and self.params.has_dynamics:
            self._forward_hot_path = _ForwardDynamicsHotPath(self._call("forward_dynamics", False))
        if self._forward_hot_path is not None:
            p_ddot = self._forward_hot_path(p, p_dot, tau, f_ext)
            if p_ddot is not None:
                return p_ddot
        return self._forward(p, p_dot, tau, f_ext)["p_ddot"]

    def forward_dynamics_multipliers(
        self, p: Any, p_dot: Any, tau: Any, f_ext: Any = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """As `forward_dynamics`, returning ``(p_ddot, lam)`` (m/s^2, N/m)."""
        out = self._forward(p, p_dot, tau, f_ext)
        return out["p_ddot"], out["lam"]

    def _forward(self, p: Any, p_dot: Any, tau: Any, f_ext: Any) -> dict[str, np.ndarray]:
        self._require_dynamics()
        args, batched = self._same_shape(p=(p, 3), p_dot=(p_dot, 3), tau=(tau, 3), f_ext=(f_ext, 3))
        out = self._evaluate("forward_dynamics", args, batched)
        self._check_finite("p_ddot", out["p_ddot"], args, batched)
        return out

    def forward_dynamics_constrained(
        self, q: Any, q_dot: Any, tau: Any, f_ext: Any = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Accelerations of all six coordinates from the constrained (KKT) form.

        Parameters
        ----------
        q : array_like, shape (6,) or (N, 6)
            (p_x, p_y, p_z in m, theta1_1, theta1_2, theta1_3 in rad).
        q_dot : array_like, same shape, m/s and rad/s
        tau : array_like, shape (3,) or (N, 3), N m
        f_ext : array_like, optional, shape (3,) or (N, 3), N

        Returns
        -------
        q_ddot : ndarray, shape (6,) or (N, 6), m/s^2 and rad/s^2
        lam : ndarray, shape (3,) or (N, 3), N/m
        """
        self._require_dynamics()
        fast = self._fast(
            "forward_dynamics_constrained",
            (q, q_dot, tau, self._zeros if f_ext is None else f_ext),
            "q_ddot",
        )
        if fast is not None:
            return fast["q_ddot"].copy(), fast["lam"].copy()
        args, batched = self._same_shape(q=(q, 6), q_dot=(q_dot, 6), tau=(tau, 3), f_ext=(f_ext, 3))
        out = self._evaluate("forward_dynamics_constrained", args, batched)
        self._check_finite("q_ddot", out["q_ddot"], args, batched)
        return out["q_ddot"], out["lam"]

    def energy(self, p: Any, p_dot: Any) -> float | np.ndarray:
        """Total energy T + V, J (V = 0 at p = 0, theta1 = 0).

        Parameters
        ----------
        p, p_dot : array_like, shape (3,) or (N, 3), m, m/s

        Returns
        -------
        float, or ndarray of shape (N,), J
        """
        self._require_dynamics()
        fast = self._fast("energy", (p, p_dot), "E")
        if fast is not None:
            return float(fast["E"])
        args, batched = self._same_shape(p=(p, 3), p_dot=(p_dot, 3))
        energy = self._evaluate("energy", args, batched)["E"]
        self._check_finite("E", np.atleast_1d(energy), args, batched)
        return energy if batched else float(energy)

    def linearize(
        self, p: Any, p_dot: Any = None, tau: Any = None, coordinates: str = "task"
    ) -> control.StateSpace:
        """The plant linearised at one state: a python-control `StateSpace`.

        Exact Jacobians of the generated forward dynamics (`.linear_plant`), no
        finite differences, of the robot without its joints' dry friction (`linearised`:
        at rest the smooth sign's slope is a device of the model, not damping; the
        viscous friction stays; derive/CONVENTIONS.md). Task space: states (p, p_dot) in
        m and m/s, inputs the motor torques tau in N m, outputs p; joint space: states
        (theta1, theta1_dot) in rad and rad/s, outputs theta1.

        Parameters
        ----------
        p : array_like, shape (3,), m
        p_dot : array_like, shape (3,), m/s, optional
            Default at rest.
        tau : array_like, shape (3,), N m, optional
            Default the torque that holds the state without acceleration
            (`inverse_dynamics` with p_ddot = 0 of the linearised robot: at rest,
            gravity balanced; a torque given is the one into that robot).
        coordinates : {"task", "joint"}

        Raises
        ------
        UnreachableError
            ``p`` is outside the workspace.
        InputError
            A bad shape or value, unknown coordinates, or a singular pose
            (cond(J) above `SINGULAR_CONDITION`), where no linearisation in
            these coordinates exists.
        """
        import control

        from .linear_plant import COORDINATES, INPUT_NAMES, STATE_NAMES, linear_matrices

        if coordinates not in COORDINATES:
            raise InputError(f"coordinates = {coordinates!r}; valid: {', '.join(COORDINATES)}")
        self._require_dynamics()
        point, batched = _points("p", p, 3)
        velocity, _ = _points("p_dot", np.zeros(3) if p_dot is None else p_dot, 3)
        if batched or velocity.ndim != 1:
            raise InputError("linearize takes one state: p and p_dot of shape (3,)")
        condition = float(np.linalg.cond(self.jacobian(point)))  # unreachable: raises here
        if not condition <= SINGULAR_CONDITION:
            raise InputError(
                f"p = {_format_point(point)} m is a singular pose (cond(J) = {condition:.3g} > "
                f"{SINGULAR_CONDITION:g}): the actuators do not fix the platform's motion there"
            )
        model = self.linearised()
        if tau is None:
            torque, _ = model.inverse_dynamics(point, velocity, np.zeros(3))
        else:
            torque, _ = _points("tau", tau, 3)
        A, B, C = linear_matrices(point, velocity, torque, model.params.vector(), coordinates)
        outputs = STATE_NAMES[coordinates][:3]
        return control.ss(
            A, B, C, np.zeros((3, 3)), states=STATE_NAMES[coordinates], inputs=INPUT_NAMES,
            outputs=outputs, name=f"{self.params.name}_{coordinates}_space",
        )  # fmt: skip

    def linearised(self) -> Robot:
        """The robot a linearisation takes: this one without its joints' dry friction
        (Coulomb and static zero, the viscous kept; itself where it has none).

        The rule of every linearisation (`linearize`, `nlsys`'s, the coupled LQR's
        design, the margins' frozen loops): at rest the smooth sign's slope, coulomb /
        smoothing_velocity, is a device of the model (hundreds of times a viscous
        term), not damping a joint has; dry friction enters a linear model as its torque
        at the operating rate, which is zero at rest (derive/CONVENTIONS.md).
        """
        friction = self.params.friction
        if not any((*friction.coulomb, *friction.breakaway)):
            return self
        if self._linearised is None:
            self._linearised = Robot(
                self.params.replace(friction=friction.linearised()), self.backend
            )
        return self._linearised

    def nlsys(
        self,
        inputs: str = "tau",
        K_m: float | None = None,
        armature: tuple[float, float, float, float] | None = None,
    ) -> control.NonlinearIOSystem:
        """The plant as a python-control `NonlinearIOSystem`: states p, p_dot (and the
        armature's currents), inputs tau_1..3 or voltage_1..3 (``K_m`` or ``armature`` =
        (R, L, K_t, K_b)), outputs theta1_1..3, theta1_dot_1..3, p_x..p_z; signals named
        as `linearize` names them (`.nonlinear_plant`). Its ``linearize`` (and
        ``control.linearize`` of it) follows the rule of `linearised`: python-control's
        differences of the same plant without dry friction."""
        from .nonlinear_plant import linearised_as, plant_nlsys

        self._require_dynamics()
        system = plant_nlsys(self, inputs, K_m, armature)
        model = self.linearised()
        if model is not self:
            linearised_as(system, plant_nlsys(model, inputs, K_m, armature))
        return system

    def _same_shape(self, **named: tuple[Any, int]) -> tuple[dict[str, np.ndarray], bool]:
        """Validate several arguments; ``None`` (optional forces) means zeros."""
        arrays: dict[str, np.ndarray] = {}
        batched_flags = []
        for name, (value, width) in named.items():
            if value is None:
                continue
            arrays[name], batched = _points(name, value, width)
            batched_flags.append(batched)
        batched = batched_flags[0]
        counts = {a.shape[0] for a in arrays.values()} if batched else set()
        if any(flag != batched for flag in batched_flags) or len(counts) > 1:
            shapes = ", ".join(f"{k}: {v.shape}" for k, v in arrays.items())
            raise InputError(
                f"arguments must all be single points or all have the same N ({shapes})"
            )
        for name, (value, width) in named.items():
            if value is None:
                zeros = np.zeros((next(iter(counts)), width)) if batched else self._zeros
                arrays[name] = zeros
        return arrays, batched
