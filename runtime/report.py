"""One self-contained HTML page of a run: metrics, settings, parameters and the plots.

The PNG plots are embedded (base64), so the page is one file that can be
mailed or attached to an issue. Everything shown comes from what the run
wrote: ``metrics.json`` content, the `Params` of the robot and the PNG files.
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from maryland.runtime.params import FIELD_UNITS, Params
from maryland.runtime.simulate import SimulationResult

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


def render_report(result: SimulationResult, params: Params, plots: list[Path]) -> str:
    """The HTML page (str) of ``result`` on the robot ``params`` with the PNG files ``plots``."""
    metrics = result.metrics()
    rms, worst = np.sqrt(np.mean(result.error**2, axis=0)), np.abs(result.error).max(axis=0)
    limb_rows = [
        (f"limb {limb + 1}", f"{rms[limb]:.6g}", f"{worst[limb]:.6g}") for limb in range(3)
    ]
    scalar_rows = [
        ("max |V| [V]", _value(metrics["max_abs_voltage_V"])),
        ("max |tau| [N m]", _value(metrics["max_abs_tau_Nm"])),
        ("max constraint residual [m^2]", _value(metrics["max_constraint_residual_m2"])),
        ("steps", _value(metrics["steps"])),
        ("simulation call [ms]", f"{result.wall_time * 1e3:.2f}"),
    ]
    settings_rows = [(key, _value(value)) for key, value in result.settings.items()]
    param_rows = [
        (key, _value(getattr(params, key)), unit)
        for key, unit in FIELD_UNITS.items()
        if getattr(params, key) is not None
    ]
    trajectory = str(result.settings.get("trajectory", ""))
    note = (
        "<p class='note'>The <code>paper</code> trajectory is MODEL.md section 6's "
        "reconstruction of the paper's (garbled) trajectories.</p>"
        if trajectory == "paper"
        else ""
    )
    images = "".join(
        f"<h3>{html.escape(path.stem.replace('_', ' '))}</h3>"
        f"<img alt='{html.escape(path.name)}' "
        f"src='data:image/png;base64,{base64.b64encode(path.read_bytes()).decode()}'>"
        for path in plots
    )
    title = f"maryland run: {params.name}, trajectory {trajectory}"
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>"
        f"<h1>{html.escape(title)}</h1>{note}"
        f"<p>{result.t[-1]:.3f} s simulated in {metrics['steps']} RK4 steps.</p>"
        "<h2>Metrics</h2>"
        + _table(limb_rows, ("joint error", "RMS [rad]", "max [rad]"))
        + _table(scalar_rows, ("quantity", "value"))
        + "<h2>Settings</h2>"
        + _table(settings_rows, ("setting", "value"))
        + "<h2>Robot parameters</h2>"
        + _table(param_rows, ("parameter", "value", "unit"))
        + f"<h2>Plots</h2>{images}</body></html>\n"
    )
