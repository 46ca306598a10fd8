"""One self-contained HTML page of a run: metrics, settings, parameters and the plots.

The PNG plots are embedded (base64), so the page is one file that can be
mailed or attached to an issue. Everything shown comes from the run itself:
its `..sim.result.Metrics`, its settings, the robot's parameters and the PNG
files it wrote.
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Sequence
from pathlib import Path

from ..model.params import FIELD_UNITS
from ..sim.result import SimulationResult
from .plots import trajectory_label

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


def _value(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list | tuple):
        return ", ".join(_value(v) for v in value)
    if isinstance(value, dict):
        return json.dumps(value)
    return str(value)


def render_report(result: SimulationResult, plots: list[Path]) -> str:
    """The HTML page (str) of ``result`` with the PNG files ``plots``."""
    metrics, params = result.metrics, result.params
    limb_rows = [
        (f"limb {limb + 1}", f"{rms:.6g}", f"{worst:.6g}")
        for limb, (rms, worst) in enumerate(
            zip(metrics.rms_error_rad, metrics.max_error_rad, strict=True)
        )
    ]
    scalar_rows = [
        ("max |V| [V]", _value(metrics.max_abs_voltage_V)),
        ("max |tau| [N m]", _value(metrics.max_abs_tau_Nm)),
        ("max constraint residual [m^2]", _value(metrics.max_constraint_residual_m2)),
        ("steps", _value(metrics.steps)),
        ("simulation call [ms]", f"{metrics.simulation_call_wall_time_s * 1e3:.2f}"),
    ]
    settings_rows = [(key, _value(value)) for key, value in result.settings_record().items()]
    param_rows = [
        (key, _value(getattr(params, key)), unit)
        for key, unit in FIELD_UNITS.items()
        if getattr(params, key) is not None
    ]
    trajectory = result.settings.trajectory.name
    images = "".join(
        f"<h3>{html.escape(path.stem.replace('_', ' '))}</h3>"
        f"<img alt='{html.escape(path.name)}' "
        f"src='data:image/png;base64,{base64.b64encode(path.read_bytes()).decode()}'>"
        for path in plots
    )
    title = f"maryland run: {params.name}, {trajectory_label(trajectory)}"
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>"
        f"<h1>{html.escape(title)}</h1>"
        f"<p>{result.t[-1]:.3f} s simulated in {metrics.steps} RK4 steps.</p>"
        "<h2>Metrics</h2>"
        + _table(limb_rows, ("joint error", "RMS [rad]", "max [rad]"))
        + _table(scalar_rows, ("quantity", "value"))
        + "<h2>Settings</h2>"
        + _table(settings_rows, ("setting", "value"))
        + "<h2>Robot parameters</h2>"
        + _table(param_rows, ("parameter", "value", "unit"))
        + f"<h2>Plots</h2>{images}</body></html>\n"
    )
