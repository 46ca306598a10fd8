"""One self-contained HTML page of a run: metrics, settings, parameters and the plots.

The PNG plots are embedded (base64), so the page is one file that can be
mailed or attached to an issue. Everything shown comes from the run itself:
its `..sim.execution.result.Metrics`, its settings (with units; "none" and "unlimited"
where a setting is off), the robot's parameters in its file's units, the
PNG plots, the package version and the command line that reproduces it.
"""

from __future__ import annotations

import base64
import html
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from ..loop.settings import GAIN_UNITS, CoupledGains, PIDGains, options
from ..model.params import FIELD_UNITS, FRICTION_KEYS, LENGTH_KEYS
from ..sim.execution.result import SimulationResult
from ..sim.setup.settings import held, holders
from ..sim.setup.trajectory import trajectory_label
from ..version import PACKAGE_VERSION

_STYLE = """
body { font-family: sans-serif; max-width: 60em; margin: 2em auto; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; }
td, th { border: 1px solid #ccc; padding: 0.2em 0.6em; text-align: right; }
th { background: #f0f0f0; } td.key { text-align: left; font-family: monospace; }
img { max-width: 100%; border: 1px solid #ddd; margin: 0.5em 0; }
.note { color: #666; }
"""


def _table(rows: Sequence[tuple[str, ...]], header: tuple[str, ...]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join(
        "<tr>"
        + f'<td class="key">{html.escape(row[0])}</td>'
        + "".join(f"<td>{html.escape(cell)}</td>" for cell in row[1:])
        + "</tr>"
        for row in rows
    )
    return f"<table><tr>{head}</tr>{body}</table>"


def _number(value: float, unit: str = "") -> str:
    """A value for people: 4 significant digits, "unlimited" for inf, with its unit."""
    if value is None:
        return "none"
    if isinstance(value, float) and math.isinf(value):
        return "unlimited"
    text = f"{value:.4g}" if isinstance(value, float) else str(value)
    return f"{text} {unit}".rstrip()


def _gain_rows(gains: PIDGains | CoupledGains) -> list[tuple[str, str]]:
    """The PID gains with units, or the coupled law's matrices (rows: motors) row by row."""
    if isinstance(gains, PIDGains):
        return [(name, _number(getattr(gains, name), unit)) for name, unit in GAIN_UNITS.items()]
    rows = []
    for (name, matrix), unit in zip(gains.record().items(), GAIN_UNITS.values(), strict=True):
        text = "; ".join(", ".join(_number(v, "") for v in row) for row in matrix)  # type: ignore[attr-defined]
        rows.append((f"{name} (rows: motors)", f"[{text}] {unit}"))
    return rows


def settings_rows(result: SimulationResult) -> list[tuple[str, str]]:
    """The run's settings, each with its unit ("none" where a setting is off): the
    trajectory, the duration, the controller and its gains, then every labelled setting
    the run has (`..loop.settings.setting`'s ``label``), the motor and the engine."""
    settings, controller = result.settings, result.settings.controller
    gains, motor = controller.gains, settings.motor
    rows = [
        ("trajectory", trajectory_label(settings.trajectory.name)),
        ("duration", _number(settings.steps * settings.dt, "s")),
        ("controller", f"{controller.mode} {'coupled ' if controller.coupled else ''}PID"),
        *_gain_rows(gains),
        ("motor", "ideal, tau = K_m V" if motor.armature is None else "armature"),
    ]
    for declaration, value in held(settings):
        entries = value if declaration.vector else (value,)
        rows += [(s.label, _number(v, s.unit)) for s, v in zip(declaration.settings, entries,
                                                               strict=True) if s.label]  # fmt: skip
    for holder in holders(settings):
        rows += [(o.label, str(getattr(holder, o.field))) for o in options(type(holder))
                 if o.label]  # fmt: skip
    rows.append(("engine", result.engine))
    return rows


def parameter_rows(result: SimulationResult) -> list[tuple[str, str, str]]:
    """The robot's parameters in the units of its parameter file (angles in deg)."""
    params, rows = result.params, []
    for key, unit in FIELD_UNITS.items():
        value = getattr(params, key)
        if value is None:
            continue
        if key == "phi":  # the file gives phi_deg
            rows.append(("phi_deg", ", ".join(f"{math.degrees(v):.6g}" for v in value), "deg"))
        elif isinstance(value, tuple | list):  # a length per limb: one number if they agree
            shown = value[:1] if key in LENGTH_KEYS and len(set(value)) == 1 else value
            rows.append((key, ", ".join(f"{v:.6g}" for v in shown), unit))
        else:
            rows.append((key, f"{value:.6g}", unit))
    if not params.friction.is_zero:  # the [friction] table's entries, per joint
        friction = params.friction
        for key, (unit, _) in FRICTION_KEYS.items():
            values = friction.breakaway if key == "static" else getattr(friction, key)
            rows.append((key, ", ".join(f"{v:.6g}" for v in values), unit))
    return rows


def render_report(
    result: SimulationResult, pictures: Mapping[str, bytes], command: str | None = None
) -> str:
    """The HTML page (str) of ``result`` with the PNG ``pictures`` (file name -> bytes).

    ``command`` is the command line that reproduces the run, shown as given.
    """
    metrics, params = result.metrics, result.params
    limb_rows = [
        (f"limb {limb + 1}", f"{rms:.4g}", f"{worst:.4g}")
        for limb, (rms, worst) in enumerate(
            zip(metrics.rms_error_rad, metrics.max_error_rad, strict=True)
        )
    ]
    axis_rows = [
        (f"{axis}", f"{rms * 1e3:.4g}", f"{worst * 1e3:.4g}")
        for axis, rms, worst in zip(
            "xyz", metrics.rms_position_error_m, metrics.max_position_error_m, strict=True
        )
    ]
    axis_rows.append(
        (
            "distance |p_ref - p|",
            f"{metrics.rms_position_distance_m * 1e3:.4g}",
            f"{metrics.max_position_distance_m * 1e3:.4g}",
        )
    )
    scalar_rows = [
        ("max |V|", _number(metrics.max_abs_voltage_V, "V")),
        (
            "voltage chatter (RMS change per sample), motors 1-3",
            ", ".join(f"{v:.4g}" for v in metrics.rms_voltage_change_V) + " V",
        ),
        ("longest stretch at the voltage limit", _number(metrics.longest_saturation_s, "s")),
        ("max |tau|", _number(metrics.max_abs_tau_Nm, "N m")),
        ("max constraint residual", f"{metrics.max_constraint_residual_m2:.2g} m^2"),
        ("RK4 steps", str(metrics.steps)),
        ("simulation call", _number(metrics.simulation_call_wall_time_s * 1e3, "ms")),
    ]
    trajectory = result.settings.trajectory.name
    images = "".join(
        f"<h3>{html.escape(Path(name).stem.replace('_', ' '))}</h3>"
        f"<img alt='{html.escape(name)}' "
        f"src='data:image/png;base64,{base64.b64encode(data).decode()}'>"
        for name, data in pictures.items()
    )
    title = f"maryland run: {params.name}, {trajectory_label(trajectory)}"
    reproduce = (
        f"<p>Reproduce with <code>{html.escape(command)}</code> (from "
        f"<code>{html.escape(os.getcwd())}</code>).</p>"
        if command
        else ""
    )
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>"
        f"<h1>{html.escape(title)}</h1>"
        f"<p>{result.t[-1]:.3f} s simulated in {metrics.steps} RK4 steps by maryland "
        f"{html.escape(PACKAGE_VERSION)}.</p>"
        + reproduce
        + "<h2>Metrics</h2>"
        + _table(limb_rows, ("joint error theta_ref - theta1", "RMS [rad]", "max [rad]"))
        + _table(axis_rows, ("platform error p_ref - p", "RMS [mm]", "max [mm]"))
        + _table(scalar_rows, ("quantity", "value"))
        + "<h2>Settings</h2>"
        + _table(settings_rows(result), ("setting", "value"))
        + "<h2>Robot parameters</h2>"
        + _table(parameter_rows(result), ("parameter", "value", "unit"))
        + f"<h2>Plots</h2>{images}</body></html>\n"
    )
