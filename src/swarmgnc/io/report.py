"""The run folder's readable outputs: ``report.html`` (self-contained) and ``summary.md`` (the tables).

``write_report(record, out_dir, figures)`` writes one HTML file with inline CSS and the PNG figures
embedded as base64 data URIs, so it opens anywhere with no network and no other files: the outcome's
headline first (UNSAFE / FAILED / OK, from metrics.json's ``outcome``), title, scenario, seed and status, the mission metrics, the per-robot metrics, any further metric groups of the payload
(e.g. the paper's values), the figures, and the events (counts by kind and the first events).
``summary_markdown(record)`` gives the same tables as markdown; its first line is the outcome's headline.
"""

from __future__ import annotations

import base64
import html
import json
from collections import Counter
from pathlib import Path

from swarmgnc.core.serialize import json_safe
from swarmgnc.io.tables import markdown_table
from swarmgnc.mission.record import RunRecord

MAX_EVENTS_LISTED = 50
MAX_ROBOT_ROWS = 200  # larger teams: the first rows here, all of them in metrics.json
ROBOT_COLUMN_ORDER = ("kind", "task", "distance_m", "mission_time_s", "mse_xy", "mse_z", "mse_vxy",
                      "rmse_xy", "rmse_z", "rmse_vxy", "cross_track_rmse_m", "min_separation_m",
                      "repulsion_active_s", "photos", "collisions")
FIGURE_CAPTIONS = {
    "top_view.png": "Top view (East →, North ↑): robot paths, planned routes (dashed), obstacles, "
                    "survey areas, photo points and footprints.",
    "states.png": "Positions and velocities against time (North, East, Altitude up); dashed: reference.",
    "separation.png": "Clearance of the closest pair of bodies (distance minus the sum of radii) against "
                      "time; the dashed line is contact; shaded: repulsion active.",
}

_CSS = """
body { font-family: -apple-system, 'Segoe UI', Helvetica, Arial, sans-serif; margin: 2em auto;
       max-width: 1100px; color: #222; line-height: 1.4; padding: 0 1em; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { font-size: 1.2em; margin-top: 1.6em;
     border-bottom: 1px solid #ddd; padding-bottom: 0.2em; }
.meta { color: #555; } .note { padding: 0.6em 1em; border-radius: 4px; margin: 1em 0; }
.interrupted { background: #fff3cd; border: 1px solid #e0c36a; }
.incomplete { background: #f8d7da; border: 1px solid #e4a3aa; }
.unsafe { background: #d9302c; color: #fff; font-size: 1.15em; } .failed { background: #f8d7da; border: 1px solid #c0392b; font-size: 1.15em; }
.ok { background: #d4edda; border: 1px solid #8fc89b; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th { background: #f2f2f2; } td.key, th.key { text-align: left; font-family: monospace; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { color: #555; font-size: 0.9em; }
"""


def format_value(value) -> str:
    """A metric value as text: 4 significant digits, yes/no for booleans, – for missing or NaN."""
    value = json_safe(value)  # numpy → Python, NaN/inf → None
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if value == 0.0:
            return "0"
        if 1e-3 <= abs(value) < 1e5:
            return f"{value:.4g}" if abs(value) < 1e4 else f"{value:.1f}"
        return f"{value:.3e}"
    if isinstance(value, (dict, list, tuple)):
        return json.dumps(value, separators=(", ", ": "))
    return str(value)


def _shorten(text: str, limit: int = 120) -> str:
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _last_time(record: RunRecord) -> float:
    ends = [float(tr.t[-1]) for tr in record.robots.values() if len(tr.t)]
    return max(ends) if ends else 0.0


def _mission_rows(record: RunRecord) -> list[tuple[str, str]]:
    mission = dict(record.metrics.get("mission", {}))
    return [(k, format_value(v)) for k, v in mission.items()]


def _robot_columns(robots: dict) -> list[str]:
    keys = []
    for m in robots.values():
        for k in m:
            if k not in keys:
                keys.append(k)
    ordered = [k for k in ROBOT_COLUMN_ORDER if k in keys]
    return ordered + sorted(k for k in keys if k not in ordered)


def _robot_metrics(record: RunRecord) -> dict:
    robots = dict(record.metrics.get("robots", {}))
    if not robots:  # no metrics yet (e.g. an interrupted run): at least list the robots
        robots = {rid: {"kind": tr.kind, "task": tr.task} for rid, tr in record.robots.items()}
    return robots


def _extra_groups(record: RunRecord) -> dict:
    """Metric groups beyond scenario/seed/mission/robots (e.g. "paper": the paper's values)."""
    return {k: v for k, v in record.metrics.items() if k not in ("scenario", "seed", "mission", "robots", "outcome")}


def _outcome(record: RunRecord) -> dict:
    """metrics.json's outcome, or one made from the record alone (no metrics yet)."""
    out = record.metrics.get("outcome")
    if out:
        return out
    mission = record.metrics.get("mission", {})
    hits = sum(int(mission.get(k) or 0) for k in ("collisions", "obstacle_collisions"))
    hits = max(hits, sum(1 for e in record.events if e.kind in ("collision", "crash")))
    if record.interrupted:
        return {"status": "interrupted", "headline": "INTERRUPTED"}
    if hits:
        return {"status": "unsafe", "headline": f"UNSAFE: {hits} collision or crash event{'s' if hits > 1 else ''}"}
    if not record.completed:
        return {"status": "failed", "headline": "FAILED: not completed"}
    return {"status": "ok", "headline": "OK: completed"}


OUTCOME_ROWS = ("success", "status", "exit_status", "collisions", "obstacle_collisions", "crashes", "below_ground",
                "blocked", "deadlocks", "completed")


def _status(record: RunRecord) -> str:
    if record.interrupted:
        return f"interrupted at t = {_last_time(record):.2f} s"
    return "completed" if record.completed else "not completed"


def _event_counts(record: RunRecord) -> list[tuple[str, int, float, float]]:
    counts = Counter(e.kind for e in record.events)
    rows = []
    for kind, n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])):
        ts = [e.t for e in record.events if e.kind == kind]
        rows.append((kind, n, min(ts), max(ts)))
    return rows


def summary_markdown(record: RunRecord) -> str:
    """summary.md: status, the mission table, the per-robot table, further metric groups, event counts."""
    outcome = _outcome(record)
    lines = [outcome["headline"], "", f"# {record.scenario}", ""]
    if record.description:
        lines += [record.description, ""]
    lines += [f"seed {record.seed} · {len(record.robots)} robots · {_status(record)}", ""]
    if record.interrupted:
        lines += ["> Interrupted: the metrics and figures cover only what ran.", ""]
    rows = [{"k": k, "v": format_value(outcome[k])} for k in OUTCOME_ROWS if k in outcome]
    if rows:
        lines += ["## Outcome", "", markdown_table(rows, [("k", "metric", ""), ("v", "value", "")]), ""]
    mission = _mission_rows(record)
    lines += ["## Mission", ""]
    if mission:
        lines += [markdown_table([{"k": k, "v": v} for k, v in mission], [("k", "metric", ""), ("v", "value", "")]),
                  ""]
    else:
        lines += ["(no mission metrics)", ""]
    robots = _robot_metrics(record)
    cols = _robot_columns(robots)
    rows = [{"robot": rid, **{c: format_value(m.get(c)) for c in cols}} for rid, m in robots.items()]
    lines += ["## Robots", "", markdown_table(rows, [("robot", "robot", "")] + [(c, c, "") for c in cols]), ""]
    for name, group in _extra_groups(record).items():
        lines += [f"## {name}", ""]
        if isinstance(group, dict):
            lines += [markdown_table([{"k": k, "v": format_value(v)} for k, v in group.items()],
                                     [("k", "metric", ""), ("v", "value", "")]), ""]
        else:
            lines += [format_value(group), ""]
    counts = _event_counts(record)
    if counts:
        lines += ["## Events", "", markdown_table(
            [{"kind": k, "n": n, "first": f"{a:.2f}", "last": f"{b:.2f}"} for k, n, a, b in counts],
            [("kind", "kind", ""), ("n", "count", ""), ("first", "first t (s)", ""), ("last", "last t (s)", "")]),
            ""]
    return "\n".join(lines)


def _table(header: list[str], rows: list[list[str]], key_columns: int = 1) -> str:
    def cell(tag, text, i):
        cls = ' class="key"' if i < key_columns else ""
        return f"<{tag}{cls}>{html.escape(str(text))}</{tag}>"

    out = ["<table>", "<tr>" + "".join(cell("th", h, i) for i, h in enumerate(header)) + "</tr>"]
    out += ["<tr>" + "".join(cell("td", v, i) for i, v in enumerate(row)) + "</tr>" for row in rows]
    out.append("</table>")
    return "\n".join(out)


def _figure_html(path: Path) -> str:
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    name = Path(path).name
    caption = FIGURE_CAPTIONS.get(name, name)
    return (f'<figure><img src="data:image/png;base64,{data}" alt="{html.escape(name)}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>")


def report_html(record: RunRecord, figures=()) -> str:
    """The report as one HTML string (see ``write_report``)."""
    e = html.escape
    kinds = Counter(tr.kind for tr in record.robots.values())
    team = ", ".join(f"{n} {k}" for k, n in sorted(kinds.items())) or "no robots"
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>swarmgnc run: {e(record.scenario)}</title>", f"<style>{_CSS}</style></head><body>",
             f"<h1>swarmgnc run: {e(record.scenario)}</h1>"]
    outcome = _outcome(record)
    if outcome["status"] != "interrupted":  # the interrupted note below says it
        parts.append(f'<div class="note {e(outcome["status"])}" id="outcome"><b>{e(outcome["headline"])}</b></div>')
    if record.description:
        parts.append(f"<p>{e(record.description)}</p>")
    parts.append(f'<p class="meta">scenario <b>{e(record.scenario)}</b> · seed <b>{record.seed}</b> · {e(team)} · '
                 f"{len(record.obstacles)} obstacles · {len(record.photos)} photos · "
                 f"simulated {_last_time(record):.2f} s · <b>{e(_status(record))}</b></p>")
    if record.interrupted:
        parts.append(f'<div class="note interrupted"><b>Interrupted.</b> The run was stopped at t = '
                     f"{_last_time(record):.2f} s, before its end: the metrics, figures and log cover only "
                     "what it ran.</div>")
    elif not record.completed:
        parts.append('<div class="note incomplete"><b>Not completed.</b> The run reached its time limit '
                     "before every task was done.</div>")

    rows = [[k, format_value(outcome[k])] for k in OUTCOME_ROWS if k in outcome]
    if rows:
        parts.append("<h2>Outcome</h2>")
        parts.append(_table(["metric", "value"], rows))
    parts.append("<h2>Mission</h2>")
    mission = _mission_rows(record)
    parts.append(_table(["metric", "value"], [list(r) for r in mission]) if mission
                 else "<p>(no mission metrics)</p>")

    parts.append("<h2>Robots</h2>")
    robots = _robot_metrics(record)
    cols = _robot_columns(robots)
    rows = [[rid] + [format_value(m.get(c)) for c in cols] for rid, m in list(robots.items())[:MAX_ROBOT_ROWS]]
    parts.append(_table(["robot"] + cols, rows))
    if len(robots) > MAX_ROBOT_ROWS:
        parts.append(f"<p>The first {MAX_ROBOT_ROWS} of {len(robots)} robots; all are in metrics.json.</p>")

    for name, group in _extra_groups(record).items():
        parts.append(f"<h2>{e(str(name))}</h2>")
        if isinstance(group, dict):
            parts.append(_table(["metric", "value"], [[k, format_value(v)] for k, v in group.items()]))
        else:
            parts.append(f"<p>{e(format_value(group))}</p>")

    if figures:
        parts.append("<h2>Figures</h2>")
        parts += [_figure_html(p) for p in figures]

    parts.append("<h2>Events</h2>")
    counts = _event_counts(record)
    if counts:
        parts.append(_table(["kind", "count", "first t (s)", "last t (s)"],
                            [[k, str(n), f"{a:.2f}", f"{b:.2f}"] for k, n, a, b in counts]))
        listed = sorted(record.events, key=lambda ev: ev.t)[:MAX_EVENTS_LISTED]
        parts.append(f"<p>The first {len(listed)} of {len(record.events)} events:</p>")
        parts.append(_table(["t (s)", "robot", "kind", "data"],
                            [[f"{ev.t:.2f}", ev.robot_id, ev.kind, _shorten(format_value(dict(ev.data))) if ev.data else ""]
                             for ev in listed], key_columns=0))
    else:
        parts.append("<p>No events.</p>")
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(record: RunRecord, out_dir, figures=()) -> Path:
    """Write ``out_dir/report.html`` (self-contained: inline CSS, figures as data URIs); return its path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "report.html"
    path.write_text(report_html(record, [Path(p) for p in figures]), encoding="utf-8")
    return path


def write_summary(record: RunRecord, out_dir) -> Path:
    """Write ``out_dir/summary.md`` (``summary_markdown``); return its path."""
    path = Path(out_dir) / "summary.md"
    path.write_text(summary_markdown(record) + "\n", encoding="utf-8")
    return path


__all__ = ["format_value", "report_html", "summary_markdown", "write_report", "write_summary"]
