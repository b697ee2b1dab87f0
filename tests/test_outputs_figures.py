"""Mission figures with fixed margins (no tight_layout): every label stays inside the picture and no two
panels' labels overlap, for small indoor coordinates and for a campus-sized map (tick labels like -12000)."""

import dataclasses

import matplotlib.pyplot as plt
import numpy as np
import pytest
from test_mcap_log import synthetic_record

from swarmgnc.io.mission_figures import DPI, plot_separation, plot_states, plot_top_view


def _scaled(record, scale):
    """The synthetic record with positions, velocities and clearances multiplied by ``scale``."""
    robots = {rid: dataclasses.replace(tr, p=tr.p * scale, v=tr.v * scale, p_ref=tr.p_ref * scale,
                                       v_ref=tr.v_ref * scale, p_est=tr.p_est * scale)
              for rid, tr in record.robots.items()}
    obstacles = [dataclasses.replace(ob, p=ob.p * scale) for ob in record.obstacles]
    return dataclasses.replace(record, robots=robots, obstacles=obstacles, photos=[],
                               min_separation=record.min_separation * scale,
                               survey_areas=[a * scale for a in record.survey_areas],
                               planned_routes={k: r * scale for k, r in record.planned_routes.items()})


def _drawn(fig):
    fig.set_dpi(DPI)
    fig.canvas.draw()
    return fig.canvas.get_renderer()


@pytest.mark.parametrize("scale", [1.0, 1500.0])
@pytest.mark.parametrize("plot", [plot_top_view, plot_states, plot_separation])
def test_every_label_is_inside_the_figure(plot, scale):
    record = _scaled(synthetic_record(), scale)
    fig = plot(record)
    renderer = _drawn(fig)
    width, height = fig.get_size_inches()
    # what the draw showed: tick labels within the view, axis labels, legends, titles (inches)
    box = fig.get_tightbbox(renderer)
    assert box.x0 >= 0.0 and box.y0 >= 0.0 and box.x1 <= width and box.y1 <= height, (box, width, height)
    if scale > 1:  # the case that matters: long tick labels such as "−7500"
        assert max(len(t.get_text()) for ax in fig.axes for t in ax.get_yticklabels()) >= 5
    plt.close(fig)


@pytest.mark.parametrize("scale", [1.0, 1500.0])
@pytest.mark.parametrize("plot", [plot_states, plot_separation])
def test_panels_with_their_labels_do_not_overlap(plot, scale):
    record = _scaled(synthetic_record(), scale)
    if plot is plot_separation:  # a wide clearance range and a close approach: the zoom panel is drawn
        record = dataclasses.replace(record, min_separation=np.linspace(0.2, 40.0, len(record.separation_t)))
    fig = plot(record)
    renderer = _drawn(fig)
    assert len(fig.axes) >= 2
    boxes = [ax.get_tightbbox(renderer) for ax in fig.axes]
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            a, b = boxes[i], boxes[j]
            overlap_x = min(a.x1, b.x1) - max(a.x0, b.x0)
            overlap_y = min(a.y1, b.y1) - max(a.y0, b.y0)
            assert overlap_x <= 1 or overlap_y <= 1, (i, j)
    plt.close(fig)


def test_margins_are_the_same_in_inches_for_every_figure_size():
    record = synthetic_record()
    lefts = []
    for plot in (plot_top_view, plot_states, plot_separation):
        fig = plot(record)
        lefts.append(fig.subplotpars.left * fig.get_size_inches()[0])
        plt.close(fig)
    assert lefts == pytest.approx([lefts[0]] * 3, abs=1e-9)
