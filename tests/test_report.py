"""Mission figures, report.html and summary.md from a synthetic RunRecord."""

import base64
import dataclasses
import math
import re
from html.parser import HTMLParser

import numpy as np
import pytest
from matplotlib.collections import LineCollection
from test_mcap_log import synthetic_record

from swarmgnc.io.mission_figures import (
    MAX_POINTS_LARGE_TEAM,
    plot_separation,
    plot_top_view,
    repulsion_mask,
    write_figures,
)
from swarmgnc.io.report import format_value, report_html, summary_markdown, write_report, write_summary
from swarmgnc.mission.record import RobotTrack, RunRecord

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


class _Collector(HTMLParser):
    """Tags, attributes and visible text of an HTML page (raises nothing: we check what it found)."""

    def __init__(self):
        super().__init__()
        self.tags, self.attrs, self.text, self.stack_errors = [], [], [], 0
        self._open = []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        self.attrs.append((tag, dict(attrs)))
        if tag not in ("meta", "img", "br", "link"):
            self._open.append(tag)

    def handle_endtag(self, tag):
        if not self._open or self._open.pop() != tag:
            self.stack_errors += 1

    def handle_data(self, data):
        self.text.append(data)


@pytest.fixture(scope="module")
def record():
    return synthetic_record()


@pytest.fixture(scope="module")
def figures(record, tmp_path_factory):
    return write_figures(record, tmp_path_factory.mktemp("figs"))


def test_figures_are_written_as_png(figures):
    assert [p.name for p in figures] == ["top_view.png", "states.png", "separation.png"]
    for p in figures:
        data = p.read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 10_000


def test_top_view_is_a_map_with_every_path_and_the_obstacles(record):
    fig = plot_top_view(record)
    ax = fig.axes[0]
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("East (m)", "North (m)")
    assert ax.get_aspect() == 1.0
    paths = [c for c in ax.collections if isinstance(c, LineCollection)]
    assert len(paths) == 1 and len(paths[0].get_segments()) == 2
    # East on x: the drone's path starts at (north 3, east 0) → the first vertex is (0, 3)
    drone = paths[0].get_segments()[0]
    assert drone[0] == pytest.approx([0.0, 3.0])
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "d1 (quadrotor)" in labels and "g1 (ground)" in labels and "planned route" in labels
    # the moving obstacle: outline at start (east -5) and at the end (east +5, dashed), its path dotted
    circles = [p for p in ax.patches if type(p).__name__ == "Circle"]
    assert sorted(round(c.center[0], 6) for c in circles) == [-5.0, 5.0]
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    assert x0 <= -5.5 and x1 >= 10.0 and y0 <= -6.0 and y1 >= 10.0  # everything drawn is in view
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_large_team_top_view_has_no_legend_and_decimated_paths():
    n, samples = 150, 3000
    t = np.linspace(0.0, 60.0, samples)
    robots = {}
    for i in range(n):
        p = np.column_stack([np.full(samples, float(i)), t, np.full(samples, -5.0)])
        z = np.zeros((samples, 3))
        robots[f"r{i}"] = RobotTrack(f"r{i}", "quadrotor", 0.2, t, p, z, np.tile([1.0, 0, 0, 0], (samples, 1)),
                                     p, z, p, np.zeros(samples, dtype=bool))
    rec = RunRecord("big", 0, robots=robots)
    fig = plot_top_view(rec)
    ax = fig.axes[0]
    assert ax.get_legend() is None
    segs = [c for c in ax.collections if isinstance(c, LineCollection)][0].get_segments()
    assert len(segs) == n
    assert max(len(s) for s in segs) <= MAX_POINTS_LARGE_TEAM + 1
    assert segs[7][-1] == pytest.approx([60.0, 7.0])  # decimation keeps the last sample
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_repulsion_mask_and_separation_figure(record):
    t = record.separation_t
    mask = repulsion_mask(record, t)
    assert np.array_equal(mask, (t > 5) & (t < 7))  # only the drone's flag, on the same grid
    # on a finer grid the flag is held between samples
    fine = np.linspace(0, 20, 2001)
    assert repulsion_mask(record, fine)[np.searchsorted(fine, 6.0)]
    fig = plot_separation(record)
    ax = fig.axes[0]
    assert any(line.get_ydata()[0] == 0.0 and line.get_linestyle() == "--" for line in ax.lines)  # contact line
    assert "min 1.499 m" in fig._suptitle.get_text()
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_report_is_self_contained_and_shows_the_metrics(record, figures, tmp_path):
    path = write_report(record, tmp_path, figures)
    text = path.read_text(encoding="utf-8")
    parser = _Collector()
    parser.feed(text)
    parser.close()
    assert parser.stack_errors == 0 and parser.tags[0] == "html"
    # no external resources of any kind
    assert not re.search(r"https?://", text)
    assert not any(t in ("script", "link", "iframe") for t in parser.tags)
    imgs = [a for tag, a in parser.attrs if tag == "img"]
    assert len(imgs) == len(figures)
    for img, fig_path in zip(imgs, figures):
        prefix = "data:image/png;base64,"
        assert img["src"].startswith(prefix)
        assert base64.b64decode(img["src"][len(prefix):]) == fig_path.read_bytes()
    visible = " ".join(parser.text)
    for value in ("0.173", "0.046", "0.125", "37.7", "1.95", "0.8125", "1.499"):
        assert value in visible
    assert re.search(r"scenario <b>synthetic</b> · seed <b>7</b>", text)
    assert "collision" in visible and "Interrupted" not in visible
    # the event count table: 3 photos, 2 waypoints
    assert re.search(r"<td class=\"key\">photo</td><td>3</td>", text)
    assert re.search(r"<td class=\"key\">waypoint_reached</td><td>2</td>", text)


def test_interrupted_run_says_so_and_escapes_names(record):
    rec = dataclasses.replace(record, scenario="<b>odd & name</b>", interrupted=True, completed=False,
                              metrics={})
    text = report_html(rec)
    assert "<b>odd" not in text and "&lt;b&gt;odd &amp; name&lt;/b&gt;" in text
    assert "Interrupted." in text and "t = 20.00 s" in text
    assert "(no mission metrics)" in text
    md = summary_markdown(rec)
    assert "Interrupted" in md and "interrupted at t = 20.00 s" in md
    # without metrics the robots are still listed
    assert "| d1 | quadrotor |" in md


def test_summary_markdown_tables(record, tmp_path):
    md = summary_markdown(record)
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
            for line in md.splitlines() if line.startswith("| ")}
    header = rows["robot"]
    assert rows["d1"][header.index("mse_xy")] == "0.173"
    assert rows["g1"][header.index("mse_xy")] == "–"
    assert rows["completed"] == ["yes"] and rows["collisions"] == ["1"]
    # the outcome line comes first (a collision is the first thing a run says), then the title
    lines = write_summary(record, tmp_path).read_text().splitlines()
    assert lines[0].startswith("UNSAFE") and "1 collision" in lines[0]
    assert lines[2] == "# synthetic"
    # an extra metric group (e.g. the paper's values) gets its own table
    rec = dataclasses.replace(record, metrics={**record.metrics, "paper": {"mse_xy": 0.173}})
    assert "## paper" in summary_markdown(rec) and "## paper" not in md


def test_format_value():
    assert format_value(None) == "–" and format_value(math.nan) == "–" and format_value(np.float64("inf")) == "–"
    assert format_value(True) == "yes" and format_value(np.bool_(False)) == "no"
    assert format_value(np.float64(0.1234567)) == "0.1235"
    assert format_value(123456.0) == "1.235e+05" and format_value(2.5e-5) == "2.500e-05"
    assert format_value(np.int64(12)) == "12" and format_value(0.0) == "0"
    assert format_value({"a": 1}) == '{"a": 1}'
