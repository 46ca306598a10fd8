"""``maryland simulate --report``: one HTML page with the run's metrics, parameters and plots."""

from __future__ import annotations

import base64
import json
from html.parser import HTMLParser

from helpers import run_cli

SHORT_RUN = '[[segment]]\ntype = "hold"\npoint = [0.0, 0.02, 0.33]\nduration = 0.5\n'


class _Page(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.images: list[bytes] = []
        self.cells: list[str] = []
        self._in_cell = False

    def handle_starttag(self, tag, attrs):
        attributes = dict(attrs)
        if tag == "img":
            source = attributes["src"]
            assert source.startswith("data:image/png;base64,")
            self.images.append(base64.b64decode(source.split(",", 1)[1]))
        self._in_cell = tag == "td"

    def handle_data(self, data):
        if self._in_cell:
            self.cells.append(data)
            self._in_cell = False


def test_report_holds_metrics_parameters_and_every_plot(tmp_path):
    trajectory = tmp_path / "hold.toml"
    trajectory.write_text(SHORT_RUN)
    out = tmp_path / "out"
    result = run_cli("simulate", "--trajectory", str(trajectory), "--out", str(out), "--report")
    assert result.returncode == 0, result.stderr
    page = _Page()
    page.feed((out / "report.html").read_text())
    pngs = sorted(out.glob("*.png"))
    assert len(page.images) == len(pngs) == 7
    assert sorted(page.images) == sorted(p.read_bytes() for p in pngs)
    metrics = json.loads((out / "metrics.json").read_text())
    assert f"{metrics['rms_error_rad'][0]:.4g}" in page.cells
    assert f"{metrics['max_abs_voltage_V']:.4g} V" in page.cells
    assert f"{metrics['max_position_distance_m'] * 1e3:.4g}" in page.cells  # in mm
    assert "distance |p_ref - p|" in page.cells
    assert "0.2032" in page.cells and "kg m^2" in page.cells  # a and I_m's unit
    assert "0, 120, 240" in page.cells and "deg" in page.cells  # phi as the file gives it
    assert "unlimited" in page.cells and "none" in page.cells  # voltage limit, feedforward
    assert "None" not in page.cells and "inf" not in page.cells
    text = (out / "report.html").read_text()
    assert f"maryland simulate --trajectory {trajectory} --out {out} --report" in text
    assert f"by maryland {run_cli('--version').stdout.split()[1]}" in text


def test_report_needs_the_plots(tmp_path):
    result = run_cli("simulate", "--report", "--no-plots", "--out", str(tmp_path))
    assert result.returncode == 2
    assert "not allowed with" in result.stderr
    assert not any(tmp_path.iterdir())
