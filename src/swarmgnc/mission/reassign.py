"""A lost robot's remaining work, given to the rest of its team (issue 12, item 5).

When a robot is lost (its companion computer gone: ``MissionEngine.robot_lost``), each of its unfinished survey
and patrol tasks is handed over whole, as one new task, to one teammate of that task (the robots the scenario
gave it to). The rule, deterministic:

- the **orphan**: a survey's remaining lanes — from the start of the lane it was flying (it is flown again:
  photos are only taken along a lane) to the last lane, with the photo points not yet taken; a patrol's
  waypoints not yet reached (the remaining laps unrolled);
- the **candidates**: the teammates not lost, not crashed, whose current task is still the mission's (not a
  landing, a return or a failsafe);
- each candidate's **finish time**: what is left of its route tasks up to its own share of the same task (the
  current one partly flown, a queued one whole), then the transit from that share's end to the orphan's
  start, then the orphan, at the orphan's speed; a drone must also have the **endurance** for it and the
  descent (its pack's hover endurance, ``mission.endurance``, scaled by the charge it has left above the
  critical threshold);
- the orphan goes to the candidate that finishes first (ties: the first in the scenario's order), as a new
  task right after its own share (or its current task). It flies there from where it is, then back to its
  share's end (above its own launch point) before what followed.

If no candidate can take it, nothing is reassigned and a ``reassign_failed`` event says why (the mission then
ends without that work: coverage below 1).
"""

from __future__ import annotations

import numpy as np

from swarmgnc.comms.messages import Event
from swarmgnc.mission import flight_tasks as F
from swarmgnc.mission import tasks as T
from swarmgnc.mission.failsafe import CompanionLossTask

ENDING_TASKS = (F.LandTask, F.ReturnToLaunchTask, CompanionLossTask)


def _path_m(points) -> float:
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1))) if len(pts) > 1 else 0.0


def orphan_of(task):
    """(waypoints (K, 3), photo points (M, 3) or None) of what ``task`` has left, or None when nothing is left."""
    if task.done:
        return None
    wps = task.raw_waypoints
    if isinstance(task, T.SurveyTask):
        left = task.photo_points[task.next_photo:] if task.started else task.photo_points
        if not len(left):
            return None
        # the share runs above-launch → lanes → above-launch: keep the lanes, from the one being flown
        first = max(1, task.next_wp - 1) if task.started else 1
        return wps[first:len(wps) - 1].copy(), left.copy()
    if not task.started:
        visits = [(k, 0) for k in range(len(wps))] + [(k, lap) for lap in range(1, task.laps if task.closed else 1)
                                                      for k in range(len(wps))]
    else:
        visits = task._remaining_visits()
    if not visits:
        return None
    return np.array([wps[k] for k, _ in visits]), None


def _left_m(task) -> float:
    """Metres left of a robot's current route task (0 for another kind)."""
    if not isinstance(task, T.RouteTask):
        return 0.0
    if task.route is None or task.carrot is None:
        return _path_m(task.raw_waypoints)
    total = task.route.length * (task.laps if task.route.closed else 1)
    return max(0.0, float(total - task.carrot.s))


def _end_of(task, position) -> np.ndarray:
    if isinstance(task, T.RouteTask) and len(task.raw_waypoints):
        return task.raw_waypoints[-1]
    return np.asarray(position, dtype=float)


def endurance_left_s(engine, i: int) -> float:
    """Flight time robot ``i`` has left before its pack reaches the critical threshold (inf: no pack)."""
    from swarmgnc.mission.endurance import drone_endurance_s

    rows = engine.battery_rows.tolist()
    if i not in rows:
        return float("inf")
    j = rows.index(i)
    b = engine.battery
    full, crit = b.params[j].initial_soc, b.thresholds[j, 1]
    frac = (b.soc[j] - crit) / max(full - crit, 1e-9)
    return float(drone_endurance_s(engine.scenario.robots[i]) * max(frac, 0.0))


def own_share(engine, rid, team):
    """Robot ``rid``'s unfinished task of the team ``team`` (its share), or None."""
    return next((tk for tk in engine.queues[rid] if getattr(tk, "team", None) == team and not tk.done), None)


def _left_before(engine, rid, own) -> float:
    """Metres of route left to robot ``rid`` up to and with its share ``own`` (its current task if none)."""
    left = 0.0
    for tk in engine.queues[rid]:
        if tk.done:
            continue
        left += _left_m(tk)
        if tk is own or own is None:
            break
    return left


def choose(engine, lost: str, team, orphan_wps, speed: float, states, t: float):
    """(robot id, finish time s) of the teammate the orphan goes to, or (None, the reason)."""
    best, reasons = None, []
    for rid in team:
        i = engine.index[rid]
        if rid == lost or rid in engine.lost:
            continue
        cur = engine.current_task(rid)
        if states.crashed[i]:
            reasons.append(f"{rid} crashed")
            continue
        if cur is None or isinstance(cur, ENDING_TASKS):
            reasons.append(f"{rid} has ended its mission")
            continue
        own = own_share(engine, rid, team)
        transit = float(np.linalg.norm(orphan_wps[0] - _end_of(own or cur, states.position[i])))
        finish = (_left_before(engine, rid, own) + transit + _path_m(orphan_wps)) / speed
        if engine.flies[i]:
            need = finish + (engine.ground_z - float(orphan_wps[-1][2])) / F.DESCENT_SPEED
            have = endurance_left_s(engine, i)
            if need > have:
                reasons.append(f"{rid} needs {need:.0f} s, has {have:.0f} s of endurance")
                continue
        if best is None or finish < best[1] - 1e-9:
            best = (rid, finish)
    if best is None:
        return None, "; ".join(reasons) or "no teammate"
    return best


def reassign(engine, lost: str, t: float, states) -> list[dict]:
    """Give robot ``lost``'s unfinished survey and patrol tasks to its teammates (the module's rule); events
    ``work_reassigned`` / ``reassign_failed``. Call before the lost robot's tasks are ended."""
    out = []
    for task in [tk for tk in engine.queues[lost] if isinstance(tk, T.RouteTask) and getattr(tk, "team", None)]:
        orphan = orphan_of(task)
        if orphan is None:
            continue
        wps, photos = orphan
        rid, finish = choose(engine, lost, task.team, wps, task.speed, states, t)
        info = {"from": lost, "task": task.kind, "waypoints": int(len(wps))}
        if photos is not None:
            info["photos"] = int(len(photos))
        if rid is None:
            info["why"] = finish
            engine.bus.publish_event(Event(t, lost, "reassign_failed", info))
            out.append(info)
            continue
        own = own_share(engine, rid, task.team)
        new = _handover(task, rid, wps, photos, own or engine.current_task(rid))
        engine.insert_task(rid, new, after=own)
        info.update({"to": rid, "predicted_finish_s": round(float(finish), 1)})
        engine.bus.publish_event(Event(t, rid, "work_reassigned", info))
        out.append(info)
    return out


def _handover(task, rid, wps, photos, before):
    """The new task of teammate ``rid`` for the orphan: from where it is (the end of ``before``), the orphan,
    then back to that end (a survey share's: above its launch point)."""
    home = _end_of(before, wps[-1])[None] if isinstance(task, T.SurveyTask) else np.zeros((0, 3))
    if isinstance(task, T.SurveyTask):
        new = T.SurveyTask(rid, np.vstack([wps, home]), photos, task.speed, task.footprint_wh, task.heading,
                           photo_tolerance=task.photo_tolerance)
    else:
        new = T.RouteTask(rid, wps, task.speed, tolerance=task.tolerance, corner_radius=task.corner_radius)
        new.kind = task.kind
    new.team = task.team
    return new
