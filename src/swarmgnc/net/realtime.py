"""Real time for the networked processes (issue 12, stage 4): the simulator paced to the wall clock, robots that
guide on their neighbours' states as the link delivers them, and what each process counts.

* **The simulator** (``serve``) publishes tick 0 and waits for every robot's first reply, as lockstep does (the
  start-up), then steps each plant's control period when the wall clock reaches its end: at wall time
  ``t0 + k·dt/speed`` it steps the plants whose period ends at physics tick k with the newest reply each has
  sent, and sends their records of tick k. It never waits for a robot: a reply that has not come by then leaves
  the last one in force (zero-order hold), counted per robot in ``held``. A step that starts more than one
  control period after its wall time is ``late``: the clock then slips by that much (the simulator does not
  skip physics, nor rush the robots through a backlog to catch up), so the run falls behind the wall clock,
  ``slipped_s`` in all, and ``achieved_speed`` (simulated s per wall s) drops below ``--speed``.
* **A robot** (``RobotNet``) publishes its estimate as nav_msgs/Odometry on ``/<id>/odometry`` and its health
  (``net.health``) at every guidance tick, in lockstep too (publishing changes no number). In real time, from
  the second guidance tick on, the team's guidance it runs takes its neighbours' states from its
  ``NeighbourLink`` (delayed, lost or reordered as the link's impairment makes them; the last one received,
  its position carried forward at its velocity by its age, up to ``PREDICT_MAX_S``), its own from its
  navigation, and the coordinator's newest targets; tick 0 is the lockstep exchange (the start-up: every robot
  then knows where the others start).
* **The coordinator** (``net.processes.NetTeam``) steps on the simulator's plant messages (every guidance tick,
  in order) and takes the newest estimate each robot has sent.

Every process writes one line ``swarmgnc realtime: {json}`` on stderr when it ends (its counts, its CPU);
``swarmgnc launch --realtime`` gathers them into ``realtime.json`` in the run folder.
With ``--speed S`` the wall clock is scaled: the simulator runs S simulated seconds per wall second and the
links' clock is ``S·wall``, so their latencies are simulated milliseconds.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from swarmgnc.net import lockstep as ls

STATS_PREFIX = "swarmgnc realtime: "
# a neighbour's position is carried forward at its velocity by its state's age, for at most this long (s): a
# robot turns or brakes within a second, so a longer straight line says less than the state itself
PREDICT_MAX_S = 1.0


def report(who: str, stats: dict) -> None:
    sys.stderr.write(STATS_PREFIX + json.dumps({"process": who, **stats}) + "\n")
    sys.stderr.flush()


def worst_held(sim: dict, skip=()) -> float:
    """The largest share of its control periods that any robot (but those in ``skip``) had its reply held, from
    the simulator's counts (``report("sim", ...)``); 0.0 with no robot."""
    return max((h / max(h + sim["fresh"][r], 1) for r, h in sim["held"].items() if r not in skip), default=0.0)


def _quantiles(values) -> dict:
    if not len(values):
        return {"p50": None, "p99": None, "max": None}
    a = np.asarray(values, float)
    return {"p50": float(np.median(a)), "p99": float(np.quantile(a, 0.99)), "max": float(a.max())}


class Pacer:
    """Wall time of physics tick k: ``t0 + k·dt/speed`` (t0: ``start``). ``wait(k)`` sleeps until then and returns
    how late it is (s of wall time, 0 when on time)."""

    def __init__(self, dt: float, speed: float):
        self.dt, self.speed = dt, speed
        self.t0 = None

    def start(self) -> None:
        self.t0 = time.monotonic()

    def wall(self, k: int) -> float:
        return self.t0 + k * self.dt / self.speed

    def wait(self, k: int) -> float:
        left = self.wall(k) - time.monotonic()
        if left > 0:
            time.sleep(left)
            return 0.0
        return -left

    def slip(self, s: float) -> None:
        """Move the clock's origin ``s`` later: the ticks after this one keep their full wall time."""
        self.t0 += s


# ---------------------------------------------------------------------------------------------- the simulator
def serve(team, period: int, dt: float, speed: float, inbox, records, publish_tick, start_timeout: float,
          failover) -> None:
    """The simulator's real-time loop, until ``ls.Stopped``. ``records[i]`` robot i's records publisher;
    ``publish_tick(k)`` sends the plants' states (and ``failover``'s notices) and /clock at a guidance tick.
    A robot whose process goes (its ready token) is flown by ``failover`` (``net.failover``) from the next
    moment the loop looks, its body's control periods computed here; one started again gets its body back at
    the next guidance tick its plant reaches."""
    ids, plants = team.ids, team.plants
    widths = [side.reply.size for side in team.onboard]
    spans = [p.recs.shape[0] for p in plants]
    cpu0, wall0 = time.process_time(), time.monotonic()
    publish_tick(0)
    replies = [inbox.get(ls.reply_key(r), 0, start_timeout, f"robot {r}", w).copy() for r, w in zip(ids, widths)]
    reply_step = [0] * team.n
    held, fresh, flown = [0] * team.n, [0] * team.n, [0] * team.n
    takeovers, back = [], set()
    late, periods, lateness, slipped = 0, 0, [], 0.0
    late_after = min(spans) * dt / speed  # one control period of wall time
    pacer = Pacer(dt, speed)
    pacer.start()
    started = pacer.t0  # (the pacer's origin moves when it slips)
    k = 0
    try:
        while True:
            k = min(p.step + s for p, s in zip(plants, spans))
            behind = pacer.wait(k)
            if behind > late_after:  # fallen behind: slip rather than rush the robots to catch up
                pacer.slip(behind)
                slipped += behind
            due = [i for i, plant in enumerate(plants) if plant.step + spans[i] == k]
            # the replies first: the coordinator's stop may come while taking them, before this period is counted
            arrived = [inbox.latest(ls.reply_key(ids[i]), widths[i]) for i in due]
            for rid in inbox.take_lost():
                i = ids.index(rid)
                if not failover.flies(i):
                    at = failover.take_over(i, inbox.gone_at.get(rid))
                    takeovers.append({"robot": rid, "step": at, "wall_s": time.monotonic() - started})
                    sys.stderr.write(f"swarmgnc sim: robot {rid}'s process is gone; its autopilot flies it from "
                                     f"step {at} (docs/network.md, Failover)\n")
            back.update(r for r in inbox.take_back() if failover.flies(ids.index(r)))
            for i, got in zip(due, arrived):
                plant = plants[i]
                base = plant.step - spans[i] + 1
                if failover.flies(i):
                    replies[i], reply_step[i] = failover.reply(i, plant.recs, base).copy(), plant.step
                    flown[i] += 1
                else:
                    if got is not None:
                        reply_step[i], replies[i] = got[0], got[1].copy()
                    if reply_step[i] == plant.step:
                        fresh[i] += 1
                    else:
                        held[i] += 1  # this control tick's reply has not come: the last one holds
                recs = plant.span(replies[i])
                base = plant.step - spans[i] + 1
                if not failover.flies(i):
                    records[i].put(ls.encode(base, recs))
                    failover.follow(i, recs, base)
                elif ids[i] in back and plant.step % period == 0:  # its process is back: its body from here
                    back.discard(ids[i])
                    at = failover.hand_back(i, records[i])
                    sys.stderr.write(f"swarmgnc sim: robot {ids[i]}'s process is back; it flies its body from step "
                                     f"{at}\n")
            if k % period == 0:
                publish_tick(k)
            periods += 1
            lateness.append(behind)
            late += behind > late_after
    except ls.Stopped:
        wall = time.monotonic() - wall0
        run_wall = time.monotonic() - started
        report("sim", {
            "speed": speed, "simulated_s": k * dt, "run_wall_s": run_wall, "achieved_speed": k * dt / max(run_wall, 1e-9),
            "periods": periods, "late": late, "late_threshold_s": late_after, "lag_s": _quantiles(lateness),
            "slipped_s": slipped,
            "kept_up": late == 0, "held": dict(zip(ids, held)), "fresh": dict(zip(ids, fresh)),
            "flown": {r: f for r, f in zip(ids, flown) if f}, "takeovers": takeovers,
            "cpu_s": time.process_time() - cpu0, "wall_s": wall, "cpu_share": (time.process_time() - cpu0) / wall})
        raise


# ---------------------------------------------------------------------------------------------- a robot
class RobotNet:
    """A robot process's ROS side: its Odometry and health out, its neighbours' Odometry in (``NeighbourLink``
    with the scenario's ``network:`` impairments under the options' ``--latency-ms`` …)."""

    def __init__(self, session, args, engine, i: int, onboard, quad: bool):
        from swarmgnc.net.health import HealthPublisher
        from swarmgnc.comms.impairments import NetworkConfig
        from swarmgnc.net.neighbours import NeighbourLink
        from swarmgnc.net.realtime_options import network_overrides

        from swarmgnc.net.link_loss import LinkWatch

        self.team, self.i, self.onboard, self.quad = engine.team, i, onboard, quad
        self.link = LinkWatch(engine, i)  # its radio link to the coordinator (net.link_loss)
        self.id = engine.team.ids[i]
        self.realtime = bool(getattr(args, "realtime", False))
        speed = float(getattr(args, "speed", 1.0))
        raw = {**(engine.scenario.network or {}), **network_overrides(args)}
        self.network = NetworkConfig.from_dict(raw)
        self.neighbours = NeighbourLink(session, self.id, network=self.network, clock=lambda: time.monotonic() * speed)
        self.health = HealthPublisher(self.neighbours.node, self.id)
        self.skipped = 0  # estimates not published: not finite (no pose yet)
        self.ages = []  # simulated age of each neighbour state the guidance used (s)
        self.guidance_age = []
        self.ticks = 0
        self._g = None
        if self.realtime:
            self.link.connect(session)
        self._cpu0, self._wall0 = time.process_time(), time.monotonic()

    def publish(self, t: float, est, rec):
        """At a guidance tick: the estimate (13: p, v, q, ω) as Odometry, the health; returns the robot's
        ``StateEstimate`` (what its own failsafe reads: ``net.link_loss``)."""
        from swarmgnc.comms.messages import StateEstimate
        from swarmgnc.net import ros2_messages as rm
        from swarmgnc.sim import estimated_state as es
        from swarmgnc.sim.quad_loop import GROUND
        from swarmgnc.sim.split import QUAD_HEADER

        t_ns = rm.seconds_to_ns(t)
        try:
            self.neighbours.publish(t_ns, est[0:3], est[3:6], est[6:10], est[10:13])
        except Exception:  # UserError of a NaN or non-unit estimate: nothing to tell the neighbours yet
            self.skipped += 1
        nav = self.onboard.nav_out
        ob = self.onboard
        flags = {"armed": bool(ob.parts.status[GROUND.armed]) if self.quad else True,
                 "landed": bool(rec[QUAD_HEADER.landed]) if self.quad else False,
                 "crashed": bool(rec[QUAD_HEADER.crashed]) if self.quad else False,
                 "nav_ready": ob.kind != "estimated" or bool(nav[es.EST.nav_ready])}
        ages = self.neighbours.ages()
        others = len(self.team.ids) - 1
        counts = {"neighbours_heard": len(ages), "neighbour_oldest_s": max(ages.values()) if ages else 0.0,
                  "neighbours_received": self.neighbours.received, "neighbours_lost": self.neighbours.lost,
                  "neighbours_stale": self.neighbours.stale, "neighbours_malformed": self.neighbours.malformed}
        if not others:
            counts["neighbour_oldest_s"] = 0.0
        counts["coordinator_silent_s"] = max(t - self.link.heard_t, 0.0)
        self.health.update(t, flags, counts)
        return StateEstimate(self.id, t, est[0:3].copy(), est[3:6].copy(), est[6:10].copy(), est[10:13].copy(),
                             armed=flags["armed"], landed=flags["landed"], crashed=flags["crashed"],
                             nav_ready=flags["nav_ready"])

    def team_inputs(self, inbox, t: float, step: int, dt: float, team_est, g, timeout: float):
        """Real time, at guidance tick ``step`` (time ``t``): the team's estimate rows of the others from the link
        (its own row is already there) and the coordinator's newest guidance message (else ``g``, the last).
        A process that joined the run under way (``g`` None: no tick-0 exchange) starts from the others' newest
        exchanged estimates where the link has none yet, and waits up to ``timeout`` s for a guidance message."""
        self.ticks += 1
        self.neighbours.poll()
        p, v, q, w = team_est
        states = self.neighbours.states()
        n = len(self.team.ids)
        for k, rid in enumerate(self.team.ids):
            exchanged = inbox.latest(ls.estimate_key(rid))  # the lockstep exchange goes on (the coordinator's)
            s = None if k == self.i else states.get(rid)
            if s is not None:  # carried forward over the link's delay at its velocity (dead reckoning)
                p[k], v[k], q[k], w[k] = s.position_at(t, PREDICT_MAX_S), s.velocity, s.attitude, s.rates
                self.ages.append(t - s.t_ns * 1e-9)
            elif g is None and k != self.i and exchanged is not None:
                e = exchanged[1]
                p[k], v[k], q[k], w[k] = e[0:3], e[3:6], e[6:10], e[10:13]
        got = inbox.latest(ls.guidance_key(), n * 10)
        if got is None and g is None:
            got = inbox.get(ls.guidance_key(), None, timeout, "the coordinator", n * 10)
        got = self.link.arrived(t, got)  # (a link_lost fault: it never arrived)
        if got is not None:
            g = got[1].reshape(n, 10).copy()
            self._g = got[0]
        if self._g is not None:
            self.guidance_age.append((step - self._g) * dt)
        return g

    def close(self) -> None:
        if self.realtime:
            wall = time.monotonic() - self._wall0
            cpu = time.process_time() - self._cpu0
            report(f"robot {self.id}", {
                "ticks": self.ticks, "neighbour_age_s": _quantiles(self.ages),
                "guidance_age_s": _quantiles(self.guidance_age), "received": self.neighbours.received,
                "lost": self.neighbours.lost, "stale": self.neighbours.stale, "malformed": self.neighbours.malformed,
                "health_sent": self.health.sent, "odometry_skipped": self.skipped, **self.link.stats(),
                "cpu_s": cpu, "wall_s": wall,
                "cpu_share": cpu / max(wall, 1e-9),
                "network": {"latency_ms": self.network.default.latency_ms, "jitter_ms": self.network.default.jitter_ms,
                            "loss": self.network.default.loss, "seed": self.network.seed}})
        self.link.close()
        self.neighbours.close()


# ---------------------------------------------------------------------------------------------- launch
def gather(logs, names, out, speed: float) -> str:
    """``launch --realtime``: every process's counts from its log into ``out/realtime.json``; a simulator that
    did not keep up says so first, on stderr. Returns the mode's words for launch's last line."""
    from pathlib import Path

    procs = {}
    for name in names:
        path = Path(logs) / (name.replace(" ", "-") + ".log")
        for line in path.read_text(errors="replace").splitlines() if path.exists() else []:
            if line.startswith(STATS_PREFIX):
                got = json.loads(line[len(STATS_PREFIX):])
                procs[got.pop("process")] = got
    sim = procs.get("sim")
    if sim is not None and not sim["kept_up"]:
        sys.stderr.write(f"real time NOT kept up at {speed:g}x: {sim['late']} of {sim['periods']} control periods "
                         f"started more than {sim['late_threshold_s'] * 1e3:.1f} ms late (worst "
                         f"{sim['lag_s']['max']:.3f} s behind, {sim['slipped_s']:.1f} s slipped in all; achieved "
                         f"{sim['achieved_speed']:.2f}x)\n")
    if Path(out).is_dir():
        (Path(out) / "realtime.json").write_text(json.dumps({"speed": speed, "processes": procs}, indent=2) + "\n")
    return f"in real time at {speed:g}x" + ("" if sim is None or sim["kept_up"] else " (NOT kept up)")
