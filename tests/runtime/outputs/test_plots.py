"""The run's and the sweep's pictures: units on every axis, nothing cut off or covered."""

from __future__ import annotations

import re

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from maryland import Controller, RunSettings, paper_gains, paper_trajectory, simulate
from maryland.runtime.outputs import plots

UNIT = re.compile(r"\[.+\]$")


@pytest.fixture
def figures(monkeypatch):
    """Every figure a plotting call draws, inspected just before it is saved."""
    drawn = []
    real = plots.png_bytes

    def keep(figure, tight=True):
        if tight:
            figure.tight_layout()
        drawn.append(figure)
        return real(figure, tight=False)

    monkeypatch.setattr(plots, "png_bytes", keep)
    return drawn


def _check(figure) -> None:
    renderer = FigureCanvasAgg(figure).get_renderer()
    page = figure.bbox
    assert figure.axes[-1].get_xlabel(), "the bottom axes has no x label"
    for axis in figure.axes:
        assert UNIT.search(axis.get_xlabel()) or not axis.get_xlabel(), axis.get_xlabel()
        assert UNIT.search(axis.get_ylabel()), axis.get_ylabel()
        title = axis.title.get_window_extent(renderer)
        assert page.x0 <= title.x0 and title.x1 <= page.x1, axis.get_title()  # not cut off
        legend = axis.get_legend()
        if legend is not None:
            box, frame = legend.get_window_extent(renderer), axis.get_window_extent(renderer)
            assert box.x0 >= frame.x1 or box.y1 <= frame.y0, "the legend covers the axes"
            assert box.x1 <= page.x1, "the legend is cut off"


def test_run_plots_have_units_and_uncovered_uncut_titles_and_legends(maryland, figures):
    settings = RunSettings(paper_trajectory(), Controller(paper_gains(maryland.params)))
    result = simulate(maryland, settings)
    names = plots.render_all(result, linear=result.theta1[:, 0])
    assert len(figures) == len(names) == 7
    for figure in figures:
        _check(figure)
    position = figures[list(names).index("trajectory_xyz.png")]
    assert [axis.get_ylabel() for axis in position.axes] == ["p_x [mm]", "p_y [mm]", "p_z [mm]"]
    z_drawn = position.axes[2].get_lines()[0].get_ydata()
    assert np.allclose(z_drawn, result.p_ref[:, 2] * 1e3)  # mm, not m


def test_the_sweep_summary_names_each_factors_unit(figures):
    import pyarrow as pa

    from maryland.runtime.studies.sweep_store import SweepOverview

    table = pa.table(
        {
            "variant": [0, 1],
            "m_p": [0.3, 0.4],
            "K_p": [10.0, 20.0],
            "status": ["ok", "ok"],
            **{f"rms_error_{i}": [0.01, 0.02] for i in (1, 2, 3)},
        }
    )
    plots.sweep_summary(SweepOverview(rows=3, failed=1, sample=table))
    (figure,) = figures
    assert [axis.get_xlabel() for axis in figure.axes] == ["m_p [kg]", "K_p [V/rad]"]
    assert figure.texts[0].get_text() == "2 runs, 1 failed (see the table)"
    _check(figure)
