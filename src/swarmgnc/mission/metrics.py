"""Per-robot and per-mission metrics of a run (the shape of metrics.json).

Tracking errors are against each robot's task target (MATH_SPEC §10's MSE, in m² and m²/s²): for a robot
tracking another (``track``, ``follow_leader``) that is the other robot's position plus the offset — the
paper's "tracking drone vs ground robot" accuracy; for route tasks it is the moving point on the route
("carrot"). Cross-track error is the horizontal distance to the planned route. Separations are clearances:
centre distance minus the two radii (a drone tracking the ground robot below it is not counted against it).

``outcome(engine, record)`` is the verdict of a run (metrics.json's top-level ``outcome``): a run with any
robot–robot or robot–obstacle collision, crash or robot below the ground is unsafe; one that did not complete
its tasks, or in which a robot said it was blocked, failed; only the rest succeeded. ``swarmgnc run`` exits
with ``EXIT_STATUS[status]``.
"""

from __future__ import annotations

import numpy as np

from swarmgnc import robot_kinds
from swarmgnc.mission import flight_tasks as F
from swarmgnc.mission import tasks as T

TRACKING_TASKS = ("track", "follow_leader")

# exit status of ``swarmgnc run`` per outcome; 2 (bad input) and 130 (interrupted) are the CLI's own
EXIT_OK, EXIT_UNSAFE, EXIT_FAILED = 0, 3, 4
EXIT_STATUS = {"ok": EXIT_OK, "unsafe": EXIT_UNSAFE, "failed": EXIT_FAILED, "interrupted": 130}
HEADLINE_ITEMS = 3  # events named in the headline per kind; the rest are counted
# companion mode (mavlink/companion.py): an external vehicle fell silent, or someone else took it over
LET_GO = ("link_lost", "taken_over")
RETAKEN = "link_retaken"   # a lost link came back and the vehicle was flown again


def let_go(events) -> list:
    """The let-go events of robots still let go of at the end: each robot's last one, unless a re-take
    followed it."""
    last = {}
    for e in events:
        if e.kind in LET_GO:
            last[e.robot_id] = e
        elif e.kind == RETAKEN:
            last.pop(e.robot_id, None)
    return list(last.values())


def _mse(a, b):
    e = a - b
    ok = np.all(np.isfinite(e), axis=1)
    e = e[ok]
    if len(e) == 0:
        return None, None
    return float(np.mean(np.sum(e[:, :2] ** 2, axis=1))), float(np.mean(e[:, 2] ** 2))


def robot_metrics(engine, record) -> dict:
    out = {}
    lost = {e.robot_id for e in let_go(record.events)}
    for i, rid in enumerate(engine.ids):
        tr = record.robots[rid]
        tasks = engine._all_tasks(rid)
        kinds = [tk.kind for tk in tasks]
        steps = np.linalg.norm(np.diff(tr.p, axis=0), axis=1) if len(tr.p) > 1 else np.zeros(0)
        m = {"kind": tr.kind, "tasks": kinds, "distance_m": float(np.sum(steps[np.isfinite(steps)]))}
        finite = [tk for tk in tasks if tk.finite]
        m["completed"] = bool(all(tk.done for tk in finite)) if finite else None
        if rid in lost:   # its tasks were ended, not done (only then: other runs' metrics stay as they were)
            m["completed"], m["lost"] = False, True
        # the mission proper: from its first task's start to its last one's end, takeoff and landing left out
        start, end = F.mission_window(tasks)
        m["mission_time_s"] = float(end - start) if start is not None and end is not None else None
        p_tar, v_tar = engine.targets[rid]
        # score while a task gives a target (not while holding), from 2 s after the start
        scored = tr.t >= 2.0
        m["mse_xy"], m["mse_z"] = _mse(tr.p[scored], p_tar[scored])
        m["mse_vxy"], m["mse_vz"] = _mse(tr.v[scored], v_tar[scored])
        if robot_kinds.kind(tr.kind).planar:
            m["mse_z"] = m["mse_vz"] = None
        m["tracks"] = next((tk.target_id if hasattr(tk, "target_id") else tk.leader_id
                            for tk in tasks if tk.kind in TRACKING_TASKS), None)
        # cross-track error to each route while the robot was flying it (a goto's straight leg excluded)
        pieces = []
        for rt in tasks:
            if isinstance(rt, T.RouteTask) and rt.route is not None and rt.kind != "goto":
                end = rt.done_t if rt.done_t is not None else np.inf
                window = (tr.t >= rt.started_t) & (tr.t <= end)
                if np.any(window):
                    pieces.append(rt.route.cross_track(tr.p[window]))
        planned = [getattr(rt, "route_length_m", rt.route.length) for rt in tasks
                   if isinstance(rt, T.RouteTask) and rt.route is not None]
        if planned:
            m["route_length_m"] = float(sum(planned))
        if pieces:
            ct = np.concatenate(pieces)
            m["cross_track_rmse_m"] = float(np.sqrt(np.mean(ct ** 2)))
            m["cross_track_max_m"] = float(np.max(ct))
        for tk in tasks:
            if isinstance(tk, T.FollowLeaderTask):
                m.update(_formation(tk, tr, record.robots[tk.leader_id], engine))
        m["min_separation_m"] = float(engine.min_clear_robot[i])
        m["min_obstacle_clearance_m"] = float(engine.min_clear_obstacle[i])
        m["repulsion_active_s"] = float(engine.repulsion_time[i])
        m["photos"] = int(sum(len(tk.photos) for tk in tasks if isinstance(tk, T.SurveyTask)))
        out[rid] = m
    return out


def _formation(task, me, leader, engine) -> dict:
    """Distance to the leader against its set value (the offset's length), once the formation has formed
    (from the first moment it stays within 10 % of it for 5 s) and while the leader is still on its way."""
    d_set = float(np.linalg.norm(task.offset))
    d = np.linalg.norm(me.p - leader.p, axis=1)
    rel = np.abs(d - d_set) / d_set
    close = rel <= 0.1
    hold = max(1, int(round(5.0 / np.median(np.diff(me.t))))) if len(me.t) > 1 else 1
    run = np.convolve(close.astype(int), np.ones(hold, dtype=int), mode="valid")  # samples close in each window
    formed = np.flatnonzero(run == hold)
    out = {"formation_distance_set_m": d_set}
    if len(formed) == 0:
        out["formation_formed_s"] = None
        return out
    leader_tasks = [tk for tk in engine._all_tasks(task.leader_id) if tk.finite and tk.kind not in F.FLIGHT_PHASE_KINDS]
    end = max((tk.done_t for tk in leader_tasks if tk.done_t is not None), default=np.inf)
    window = (np.arange(len(d)) >= formed[0]) & (me.t <= end)
    out["formation_formed_s"] = float(me.t[formed[0]])
    if not np.any(window):  # formed only after the leader's mission proper ended
        return out
    out["formation_distance_dev_max_frac"] = float(np.max(rel[window]))
    out["formation_distance_dev_rms_frac"] = float(np.sqrt(np.mean(rel[window] ** 2)))
    return out


def _mission_time(engine) -> float:
    """The team's mission proper, takeoffs and landings left out (flight_tasks.mission_span); if it did not
    end, the time simulated since it began."""
    start, end = F.mission_span([engine._all_tasks(rid) for rid in engine.ids])
    start = 0.0 if start is None else start
    return float((end if end is not None else engine.end_t) - start)


def mission_metrics(engine, record, robots: dict) -> dict:
    from shapely.geometry import Polygon
    from shapely.ops import unary_union

    m = {
        "mission_time_s": _mission_time(engine),
        "simulated_s": float(engine.end_t),
        "completed": bool(engine.completed),
        "interrupted": bool(engine.interrupted),
        "collisions": int(engine.collisions),
        "obstacle_collisions": int(engine.obstacle_collisions),
        "min_separation_m": float(np.min(engine.min_clear_robot)) if len(engine.ids) > 1 else None,
        "min_obstacle_clearance_m": float(np.min(engine.min_clear_obstacle)) if engine.world.obstacle_specs else None,
        "photos": int(len(record.photos)),
        "repulsion_active_s": float(np.sum(engine.repulsion_time)),
        "events": {},
    }
    for e in record.events:
        m["events"][e.kind] = m["events"].get(e.kind, 0) + 1
    if engine.surveys:
        fractions = []
        foot = unary_union([Polygon(p.footprint) for p in record.photos]) if record.photos else None
        for area, _ in engine.surveys:
            covered = foot.intersection(area).area if foot is not None else 0.0
            fractions.append(covered / area.area)
        m["coverage_fraction"] = float(min(fractions))
        m["survey_area_m2"] = float(sum(area.area for area, _ in engine.surveys))
    return m


def _count(value) -> int:
    """An engine count that may be absent (0), a number, or per-robot numbers/flags (robots with any)."""
    if value is None:
        return 0
    arr = np.asarray(value)
    if arr.ndim == 0:
        return int(arr) if np.isfinite(arr) else 0
    return int(np.count_nonzero(arr))


def _speed(data: dict):
    """The impact speed of a crash event's data, whatever its key ("impact_speed_m_s", "speed", ...)."""
    for key in ("impact_speed_m_s", "impact_speed", "speed_m_s", "speed"):
        if isinstance(data.get(key), (int, float)):
            return float(data[key])
    v = [data.get(k) for k in ("impact_vz", "impact_vh", "v_z", "v_xy") if isinstance(data.get(k), (int, float))]
    if v:
        return float(np.hypot(*v)) if len(v) == 2 else abs(float(v[0]))
    return None


def _listed(items: list[str]) -> str:
    shown = ", ".join(items[:HEADLINE_ITEMS])
    return shown + (f", … {len(items) - HEADLINE_ITEMS} more" if len(items) > HEADLINE_ITEMS else "")


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else ("es" if word.endswith("sh") else "s"))


def outcome(engine, record) -> dict:
    """The run's verdict: counts of every safety violation and failure, ``success``, ``status`` (ok, unsafe,
    failed, interrupted), ``exit_status`` and a one-line ``headline`` that leads the console line, summary.md
    and the report. Counts the engine does not keep yet (crashes, below ground, blocked) are 0 when absent."""
    events = list(record.events)
    robot_hits = [e for e in events if e.kind == "collision" and e.data.get("with") != "obstacle"]
    obstacle_hits = [e for e in events if e.kind == "collision" and e.data.get("with") == "obstacle"]
    crashes = [e for e in events if e.kind == "crash"]
    blocked = [e for e in events if e.kind == "blocked"]
    deadlocks = [e for e in events if e.kind == "deadlock"]
    lost = let_go(events)
    n_coll = max(int(getattr(engine, "collisions", 0) or 0), len(robot_hits))
    n_obst = max(int(getattr(engine, "obstacle_collisions", 0) or 0), len(obstacle_hits))
    n_crash = max(_count(getattr(engine, "crashes", None)), len(crashes))
    below = _count(getattr(engine, "below_ground", None))
    blocked_ids = sorted({e.robot_id for e in blocked})
    has_finite = bool(getattr(engine, "_has_finite", True))
    completed = bool(getattr(engine, "completed", record.completed)) if has_finite else None
    unsafe = n_coll + n_obst + n_crash + below > 0
    failed = completed is False or bool(blocked_ids) or bool(lost)
    interrupted = bool(getattr(engine, "interrupted", record.interrupted))
    status = "interrupted" if interrupted else ("unsafe" if unsafe else ("failed" if failed else "ok"))

    bits = []
    if lost:
        bits.append(_plural(len(lost), "robot") + " lost (" + _listed(
            [f"{e.robot_id} at {e.t:.1f} s: {e.data.get('why', e.kind)}" for e in lost]) + ")")
    if n_coll:
        bits.append(_plural(n_coll, "collision") + " (" + _listed(
            [f"{e.robot_id}–{e.data.get('with', '?')} at {e.t:.1f} s" for e in robot_hits]) + ")")
    if n_obst:
        bits.append(_plural(n_obst, "obstacle collision") + " (" + _listed(
            [f"{e.robot_id} at {e.t:.1f} s" + (f", {e.data['clearance_m']:.2f} m" if "clearance_m" in e.data else "")
             for e in obstacle_hits]) + ")")
    if n_crash:
        items = []
        for e in crashes:
            v = _speed(e.data)
            cause = e.data.get("cause")
            items.append(f"{e.robot_id} at {e.t:.1f} s" + (f", {v:.1f} m/s" if v is not None else "")
                         + (f", {str(cause).replace('_', ' ')}" if cause else ""))
        bits.append(_plural(n_crash, "crash") + (" (" + _listed(items) + ")" if items else ""))
    if below:
        bits.append(_plural(below, "robot") + " below ground")
    if blocked_ids:
        first = {}
        for e in blocked:
            first.setdefault(e.robot_id, e)
        items = [f"{rid} at {first[rid].t:.1f} s" + (f": {first[rid].data['why']}" if first[rid].data.get("why") else "")
                 for rid in blocked_ids]
        bits.append(f"{len(blocked_ids)} blocked (" + _listed(items) + ")")
    if completed is False and not interrupted:
        bits.append("not completed")
    behind = [e for e in events if e.kind == "behind_wall_clock"]  # a companion run's clock slipped (mavlink.companion)
    if status == "ok":
        done = getattr(engine, "done_at", None)
        head = "OK: " + (f"completed in {done:.1f} s" if completed and done is not None else "ran to its end") + \
            ", 0 collisions, 0 crashes"
    elif status == "interrupted":
        head = "INTERRUPTED" + (": " + ", ".join(bits) if bits else "")
    else:
        head = ("UNSAFE: " if status == "unsafe" else "FAILED: ") + ", ".join(bits)
    if behind:
        head += (f"; behind the wall clock {_plural(len(behind), 'time')} ({behind[-1].data['total_s']:.1f} s slipped"
                 ": the bound vehicles flew on)")
    out = {"success": status == "ok", "status": status, "exit_status": EXIT_STATUS[status],
           "collisions": n_coll, "obstacle_collisions": n_obst, "crashes": n_crash, "below_ground": below,
           "blocked": len(blocked_ids), "deadlocks": len(deadlocks), "completed": completed,
           "interrupted": interrupted, "headline": head}
    if lost:   # only then: the metrics of a run without bound robots stay as they were
        out["lost"] = sorted({e.robot_id for e in lost})
    if behind:
        out["behind_wall_clock_s"] = behind[-1].data["total_s"]
    return out


def compute(engine, record) -> dict:
    robots = robot_metrics(engine, record)
    mission = mission_metrics(engine, record, robots)
    # the paper's figures beside ours, as paper_<metric>
    for key, values in engine.scenario.paper.items():
        target = mission if key == "mission" else robots.get(key)
        if target is not None:
            target.update({f"paper_{k}": v for k, v in values.items()})
    out = {"outcome": outcome(engine, record), "scenario": record.scenario, "seed": record.seed, "mission": mission,
           "robots": robots}
    if getattr(engine, "lost", None):  # robots whose companion computer went (MissionEngine.robot_lost)
        out["robots_lost"] = {rid: dict(info, **_failsafe_end(engine, record, rid)) for rid, info in engine.lost.items()}
    return out


def _failsafe_end(engine, record, rid) -> dict:
    """How a lost robot's failsafe ended: its last phase (hold, land, return, landed, stop), done or not,
    crashed, its true height above the ground at the end of the run (and after a link loss its distance from
    its launch point)."""
    i = engine.index[rid]
    task = next((tk for tk in engine._all_tasks(rid) if tk.kind in ("companion_loss", "link_loss")), None)
    track = record.robots[rid]
    height = float(engine.ground_z - track.p[-1, 2]) if len(track.p) else None
    out = {"failsafe_phase": getattr(task, "phase", None), "failsafe_done": bool(task is not None and task.done),
           "crashed": bool(engine._crashed_seen[i]), "end_height_m": height}
    if getattr(task, "kind", None) == "link_loss" and len(track.p):  # where it came down against its launch point
        home = np.asarray(task.launch_position, dtype=float)
        out["end_from_launch_m"] = float(np.hypot(*(track.p[-1, :2] - home[:2])))
    return out
