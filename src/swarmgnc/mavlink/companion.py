"""Companion mode (issue 13, item 4): scenario robots bound to external MAVLink vehicles (``link: {mavlink: URL}``).

swarmgnc flies a bound robot as a companion computer flies a PX4 drone: its mission, guidance and safety layer
run as for any robot, and the reference they give it each guidance tick goes out as an offboard setpoint
(``companion_link.CompanionLink``); its telemetry is its estimate — what the other robots, the safety layer and
the run's record see of it. Two pieces, so that the engine is unchanged:

- ``CompanionTeam`` wraps the engine's ``Team``: the bound rows of the estimates and of the "truth" (the
  telemetry is the only truth there is of a real drone) come from the links; references, arming and the
  battery's load of those rows go to (or come from) the links; the rest is the team's. The team still
  simulates a bound robot's row (its plant follows the same references), but nothing reads it;
- ``CompanionRun`` is the engine's ``tick_hook``: it reads the links and lets go of a robot whose vehicle has
  sent no HEARTBEAT for ``heartbeat_timeout_s`` wall seconds (a ``link_lost`` event: it stands where it was last
  seen) or was switched out of OFFBOARD by someone else (``taken_over``: a pilot, a ground station, PX4's own
  failsafe; its telemetry is still followed) — its tasks end, it is no longer flown, the others carry on and
  keep clear of it as of a robot that does not respond —, takes a lost one back when its HEARTBEATs return and
  nobody else has chosen a mode for it meanwhile (``link_retaken``, its tasks left start again; else
  ``link_back``), reports the vehicle's own pack (a ``battery`` event
  at each PX4 warning level its BATTERY_STATUS reaches, ``"from": "vehicle"``; the failsafe on it is the
  autopilot's, and swarmgnc lets go when that switches it to RTL or LAND), and it paces the run to the
  wall clock at ``speed`` × real time (a companion run is always paced: setpoints and telemetry are wall-clock
  traffic). The external vehicle's own clock must run at the same speed (PX4 SITL's or a ``swarmgnc run
  --mavlink`` vehicle's ``--speed``; a real drone: 1), or velocities and positions would disagree. A run that
  falls over half a second behind the wall clock (a stalled or overloaded machine) slips its clock and says so
  (a ``behind_wall_clock`` event each time, named in the headline): the vehicles flew on meanwhile, so to the
  guidance they moved faster than they did, and its loop around them is no longer the one it was tuned for.
"""
from __future__ import annotations

import json
import sys

import numpy as np

from swarmgnc.comms.messages import Event
from swarmgnc.mission import flight_tasks as F
from swarmgnc.mavlink.companion_link import CompanionLink
from swarmgnc.mavlink.pacing import WallPacer
from swarmgnc.vehicles.battery import LEVEL_NAMES, BatteryParams

# wall seconds a bound vehicle has to say HEARTBEAT and send a position before the run starts
READY_TIMEOUT_S = 30.0
LANDING_PHASES = ("descend", "landed")
# the event of a tick that came over WallPacer.max_lag_s late: this run's clock slipped behind the bound vehicles'
BEHIND = "behind_wall_clock"


def bound_robots(scenario) -> list:
    """The scenario's robots that have a ``link``."""
    return [spec for spec in scenario.robots if spec.link is not None]


def vehicle_battery_level(remaining: float) -> int:
    """PX4's warning level (``vehicles.battery.LEVEL_*``) of a pack with ``remaining`` (0–1) left, at PX4's
    default BAT_LOW_THR, BAT_CRIT_THR and BAT_EMERGEN_THR."""
    p = BatteryParams()
    return sum(remaining <= thr for thr in (p.low_thr, p.critical_thr, p.emergency_thr))


class CompanionTeam:
    """``engine.team`` with rows ``links`` (robot index → ``CompanionLink``) bound to external vehicles."""

    def __init__(self, engine, team, links: dict[int, CompanionLink]):
        self.engine, self.team, self.links = engine, team, links
        self.want_armed = {i: ln.armed for i, ln in links.items()}

    def __getattr__(self, name):   # everything not bound-specific is the team's
        return getattr(self.team, name)

    def estimates(self, t: float):
        est = self.team.estimates(t)
        for i, ln in self.links.items():
            est.position[i] = ln.position()
            est.velocity[i] = 0.0 if ln.silent else ln.velocity
            est.attitude[i] = ln.attitude
            est.rates[i] = 0.0 if ln.silent else ln.rates
            # a vehicle let go of does not respond: the others treat it as one that cannot get out of their way
            est.armed[i] = ln.armed_reported() and ln.gone is None
            est.landed[i] = ln.landed and not ln.silent
            est.crashed[i] = False
            est.nav_ready[i] = ln.ready
        return est

    def truth(self):
        p, v, q = self.team.truth()
        for i, ln in self.links.items():
            p[i], v[i], q[i] = ln.position(), (0.0 if ln.silent else ln.velocity), ln.attitude
        return p, v, q

    def apply(self, refs) -> None:
        self.team.apply(refs)
        for i, ln in self.links.items():
            task = self.engine.current_task(self.engine.ids[i])
            landing = isinstance(task, (F.LandTask, F.ReturnToLaunchTask)) and task.phase in LANDING_PHASES
            ln.drive(self.want_armed[i], landing, refs.position[i], refs.velocity[i])

    def set_armed(self, i: int, armed: bool) -> None:
        if int(i) not in self.links:
            self.team.set_armed(i, armed)
            return
        self.want_armed[int(i)] = bool(armed)

    def rotor_shaft_power(self) -> np.ndarray:
        """The simulated drones' rotor power; 0 for a bound one (its pack is its autopilot's, and so is the
        low-battery failsafe)."""
        out = self.team.rotor_shaft_power()
        out[list(self.links)] = 0.0
        return out


class CompanionRun:
    """The engine's tick hook of a run with bound robots: opens their links (waits until each is up), wraps
    ``engine.team``, then at every tick reads the links, watches their heartbeats and paces the run."""

    def __init__(self, engine, speed: float = 1.0, ready_timeout_s: float = READY_TIMEOUT_S, out=sys.stdout):
        from swarmgnc.sim.warmup import compile_route_kernels

        self.engine, self.out = engine, out
        self.links: dict[int, CompanionLink] = {}
        compile_route_kernels(engine)  # before any vehicle is flown: not when its route begins
        try:
            for i, spec in enumerate(engine.scenario.robots):
                if spec.link is None:
                    continue
                home = engine.world.initial_pose(spec)[0]
                self.links[i] = CompanionLink(spec.id, spec.link.mavlink, home, spec.link.heartbeat_timeout_s)
            for ln in self.links.values():
                self._say(f"companion: {ln.rid} <- {ln.url}, waiting for its HEARTBEAT and position")
                ln.wait_ready(ready_timeout_s)
                self._say(f"companion: {ln.rid} is system {ln.target[0]} component {ln.target[1]}, "
                          f"mode {ln.mode.name if ln.mode else '?'}, {'armed' if ln.armed else 'disarmed'}")
        except BaseException:
            self.close()
            raise
        engine.team = CompanionTeam(engine, engine.team, self.links)
        self._battery_level = {i: 0 for i in self.links}
        self._resume: dict[int, list] = {}   # robot index → its tasks left when its link was lost
        self.pacer = WallPacer(speed)
        self._by_fd = {ln.fd: ln for ln in self.links.values()}

    def _say(self, line: str) -> None:
        if self.out is not None:
            print(line, file=self.out, flush=True)

    def __call__(self, engine, t: float, states) -> None:
        for i, ln in self.links.items():
            ln.poll()   # a silent link too: its HEARTBEATs may come back
            if ln.silent:
                if ln.silent_s() <= ln.timeout_s:
                    self._link_back(engine, i, ln, t)
                continue
            self._battery(engine, i, ln, t)
            if ln.gone is not None:
                continue
            if ln.silent_s() > ln.timeout_s:
                ln.lost()
                self._resume[i] = [tk for tk in engine.queues[engine.ids[i]] if not tk.done]
                self._let_go(engine, i, ln, t, "link_lost", f"no HEARTBEAT for {ln.silent_s():.1f} s")
            elif (mode := ln.taken_over()) is not None:
                self._let_go(engine, i, ln, t, "taken_over", f"switched to {mode.name} by someone else")
        overruns, slipped = self.pacer.overruns, self.pacer.slipped_s
        self.pacer.wait(t, list(self._by_fd), lambda fd: self._by_fd[fd].poll())
        if self.pacer.overruns > overruns:
            # the bound vehicles flew on in real time meanwhile: to this run they moved faster than they did
            engine.bus.publish_event(Event(t, "", BEHIND, {"behind_s": self.pacer.slipped_s - slipped,
                                                             "total_s": self.pacer.slipped_s}))

    def _link_back(self, engine, i: int, ln: CompanionLink, t: float) -> None:
        """HEARTBEATs again after a ``link_lost``: re-take the vehicle (``link_retaken``: the tasks it had left
        start again, from the first unfinished one) if ``ln.retakeable()``, else follow its telemetry only
        (``link_back``, the reason; it stays lost)."""
        rid = engine.ids[i]
        ln.silent = False
        why = ln.retakeable()
        tasks = self._resume.pop(i, [])
        if why is not None:
            engine.bus.publish_event(Event(t, rid, "link_back", {"url": ln.url, "retaken": False, "why": why}))
            self._say(f"companion: {rid} ({ln.url}): HEARTBEAT back, {why}: not taken back")
            return
        ln.retake()
        engine.team.want_armed[i] = True   # it is armed (retakeable): keep it so
        engine.take_back(rid, tasks, t)
        mode = ln.mode.name if ln.mode else "?"
        engine.bus.publish_event(Event(t, rid, "link_retaken", {"url": ln.url, "mode": mode,
                                                                "tasks": [tk.kind for tk in tasks]}))
        self._say(f"companion: {rid} ({ln.url}): HEARTBEAT back, {mode}: taken back"
                  f" ({', '.join(tk.kind for tk in tasks) or 'no tasks'} again)")

    def _battery(self, engine, i: int, ln: CompanionLink, t: float) -> None:
        """A ``battery`` event when the vehicle's reported pack reaches a new PX4 warning level (PX4's default
        thresholds: the vehicle's own are not read)."""
        if ln.battery_remaining is None:
            return
        level = vehicle_battery_level(ln.battery_remaining)
        if level <= self._battery_level[i]:
            return
        self._battery_level[i] = level
        engine.bus.publish_event(Event(t, engine.ids[i], "battery", {
            "level": LEVEL_NAMES[level], "remaining": ln.battery_remaining, "voltage_v": ln.battery_voltage,
            "from": "vehicle"}))
        self._say(f"companion: {ln.rid}: battery {LEVEL_NAMES[level]} ({100 * ln.battery_remaining:.0f} % left)")

    def _let_go(self, engine, i: int, ln: CompanionLink, t: float, kind: str, why: str) -> None:
        """Stop flying robot i: an event (``link_lost`` / ``taken_over``) that the run's verdict leads with, its
        tasks ended (reason ``kind``), no more setpoints or commands."""
        ln.gone = why
        rid = engine.ids[i]
        engine.bus.publish_event(Event(t, rid, kind, {"url": ln.url, "why": why}))
        for tk in engine.queues[rid]:
            tk.finish(t, engine.bus.publish_event, reason=kind)
        engine.replace_tasks(rid, [], t)
        self._say(f"companion: {rid} ({ln.url}): {why}: no longer flown")

    def close(self) -> None:
        if self.links:
            self._say("companion: counts " + json.dumps({ln.rid: ln.counts for ln in self.links.values()}))
            if hasattr(self, "pacer"):
                self._say(f"companion: {self.pacer.overruns} times behind the wall clock by > {self.pacer.max_lag_s} s"
                          f" ({self.pacer.slipped_s:.1f} s of wall time slipped)")
        for ln in self.links.values():
            ln.close()
        self.links = {}
