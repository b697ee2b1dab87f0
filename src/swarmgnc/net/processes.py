"""The networked simulator's processes (issue 12, stage 2), in lockstep over Zenoh:

* ``swarmgnc sim serve SCENARIO``: the world — every robot's plant, wind, ground and sensors (``sim.split``'s
  plant sides); per control period it sends each robot its sensor records and steps its plant on the reply;
  at each guidance tick it sends the plants' states to the coordinator (for the record) and ROS's /clock;
* ``swarmgnc robot ID --scenario SCENARIO``: one robot's onboard GNC (``sim.split``'s onboard side: navigation,
  reference model, controller, allocator) on its own records; at each guidance tick it reports its estimate
  and takes its guidance reference;
* ``swarmgnc coordinator SCENARIO --out DIR``: the mission engine — tasks, guidance (potential field and
  safety layer, for the whole team), events — on the robots' estimates; writes the run folder of
  ``swarmgnc run``;
* ``swarmgnc launch SCENARIO --out DIR``: all of them on 127.0.0.1 (Zenoh peers), stopped at the end, on an
  error or Ctrl-C.

Each process builds the scenario's robots as ``swarmgnc run`` does (same seeds), and the exchange
(``net.lockstep``) carries the very records and replies the one-process split (``sim.split.SplitTeam``)
passes, so a launch writes the metrics.json of ``swarmgnc run`` (tests/test_net_processes.py).
"""

from __future__ import annotations

import json
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.net import lockstep as ls
from swarmgnc.net.process_options import DEFAULT_START_TIMEOUT_S, DEFAULT_TIMEOUT_S, add_process_options
from swarmgnc.net.realtime_options import add_realtime_options
from swarmgnc.sim.agents import Team

# the coordinator's exit statuses that are a mission's verdict (`swarmgnc run`'s: success, unsafe, failed)
MISSION_STATUS = (0, 3, 4)


# ---------------------------------------------------------------------------------------------- helpers
def scenario_for(name: str, duration: float | None):
    from swarmgnc.mission.schema import load_scenario

    sc = load_scenario(name)
    if duration is not None:
        sc = sc.model_copy(update={"run": sc.run.model_copy(update={"duration_s": float(duration)})})
    return sc


def _engine(args, team_class):
    from swarmgnc.net.link_loss import refuse_in_lockstep
    from swarmgnc.sim.engine import MissionEngine

    sc = scenario_for(args.scenario, args.duration)
    if not getattr(args, "realtime", False):
        refuse_in_lockstep(sc)
    return MissionEngine(sc, seed=args.seed, team_class=team_class)


def _period(engine) -> int:
    run = engine.scenario.run
    return int(run.physics_hz // run.guidance_hz)


def _session(args):
    """The process's Zenoh session: ``--config FILE`` (e.g. a TLS client's, from ``swarmgnc certs zenoh-config``)
    with ``--listen`` / ``--connect`` over it if given; else a peer on 127.0.0.1, multicast scouting off."""
    import zenoh

    listen, connect = args.listen, args.connect
    try:
        if args.config:
            cfg = zenoh.Config.from_file(args.config)
        else:
            cfg = zenoh.Config()
            cfg.insert_json5("mode", '"peer"')
            cfg.insert_json5("scouting/multicast/enabled", "false")
            listen = listen or ["tcp/127.0.0.1:0"]
        if listen:
            cfg.insert_json5("listen/endpoints", json.dumps(listen))
        if connect:
            cfg.insert_json5("connect/endpoints", json.dumps(connect))
        return zenoh.open(cfg)
    except Exception as exc:  # zenoh.ZError: a bad file, a bad or busy endpoint
        raise UserError(f"zenoh: cannot open a session (config {args.config}, listen {listen}, connect "
                        f"{connect}): {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None


def _plant_arrays(team, i: int) -> list:
    """The arrays of robot ``i``'s plant the coordinator mirrors (views: written in place)."""
    sim = team.sims[i]
    if team.kinds[i] == "quadrotor":
        return [sim.x, sim.gnd]
    return [sim.parts.plant.state, sim.parts.controller.out]


def _plant_state(team) -> np.ndarray:
    return np.concatenate([a.reshape(-1) for i in range(team.n) for a in _plant_arrays(team, i)])


def _mirror_plants(team, values) -> None:
    c = 0
    for i in range(team.n):
        for a in _plant_arrays(team, i):
            a[...] = values[c:c + a.size].reshape(a.shape)
            c += a.size


# ---------------------------------------------------------------------------------------------- the simulator
def serve(args) -> int:
    from swarmgnc.net import ros2_messages as rm
    from swarmgnc.net.failover import Failover
    from swarmgnc.net.ros2_names import RELIABLE_10
    from swarmgnc.net.ros2_node import Ros2Context
    from swarmgnc.sim.split import SplitTeam

    engine = _engine(args, SplitTeam)
    team, period = engine.team, _period(engine)
    dt = 1.0 / engine.scenario.run.physics_hz
    session = _session(args)
    inbox = ls.Inbox(session, [ls.reply_key(r) for r in team.ids], stop=ls.stop_key(),
                     watch=["coordinator"], tolerate=team.ids)
    records = [ls.publisher(session, ls.records_key(r)) for r in team.ids]
    plant_pub = ls.publisher(session, ls.plant_key())
    failover = Failover(session, engine, team, period)  # a robot whose process is gone: its autopilot flies it
    ctx = Ros2Context.of(session)
    clock = ctx.node("/sim", "clock").publisher("/clock", rm.CLOCK, RELIABLE_10)
    token = session.liveliness().declare_token(ls.ready_token("sim"))
    widths = [side.reply.size for side in team.onboard]
    try:
        ls.wait_for_tokens(session, ["coordinator", *team.ids], args.start_timeout)
        running = session.liveliness().declare_token(ls.running_token())  # (a restarted robot process looks)
        for i, (pub, plant) in enumerate(zip(records, team.plants)):
            e = plant.recs.shape[0]
            pub.put(ls.encode(plant.step - e + 1, plant.recs))  # tick 0, sampled when the team was built
            failover.follow(i, plant.recs, plant.step - e + 1)
        if args.realtime:
            from swarmgnc.net import realtime

            def publish_tick(k):
                plant_pub.put(ls.encode(k, np.concatenate([_plant_state(team), failover.notices()])))
                clock.publish(rm.clock_msg(rm.seconds_to_ns(k * dt)))

            realtime.serve(team, period, dt, args.speed, inbox, records, publish_tick, args.start_timeout, failover)
        step = 0
        timeout = args.start_timeout  # the first replies wait for the coordinator's first guidance tick
        while True:
            for rid in inbox.take_back():  # a robot's process started again: its body back, from this guidance tick
                if failover.flies(team.ids.index(rid)):
                    at = failover.hand_back(team.ids.index(rid), records[team.ids.index(rid)])
                    sys.stderr.write(f"swarmgnc sim: robot {rid}'s process is back; it flies its body from step {at}\n")
            plant_pub.put(ls.encode(step, np.concatenate([_plant_state(team), failover.notices()])))
            clock.publish(rm.clock_msg(rm.seconds_to_ns(step * dt)))
            end = step + period
            active = list(range(team.n))
            while active:
                # the robots the simulator flies first: they wait for nobody, and the others wait for their estimates
                for i in sorted(active, key=lambda k: not failover.flies(k)):
                    plant = team.plants[i]
                    rid = team.ids[i]
                    base = plant.step - plant.recs.shape[0] + 1
                    if failover.flies(i):
                        reply = failover.reply(i, plant.recs, base)
                    else:
                        try:
                            reply = inbox.get(ls.reply_key(rid), plant.step, timeout, f"robot {rid}", widths[i],
                                              lost=True).copy()
                        except ls.Lost as gone:  # any robot's process: the others may be waiting for it
                            inbox.settle(0.25)  # one that ends with the run may be heard of before the stop
                            at = failover.take_over(team.ids.index(gone.who), inbox.gone_at.get(gone.who))
                            sys.stderr.write(f"swarmgnc sim: robot {gone.who}'s process is gone; its autopilot "
                                             f"flies it from step {at} (docs/network.md, Failover)\n")
                            continue
                    recs = plant.span(reply)
                    if not failover.flies(i):
                        records[i].put(ls.encode(plant.step - recs.shape[0] + 1, recs))
                        failover.follow(i, recs, plant.step - recs.shape[0] + 1)
                    if plant.step >= end:
                        active.remove(i)
            timeout = args.timeout
            step = end
    except ls.Stopped:
        return 0
    finally:
        _report_drops("sim", inbox)
        token.undeclare()
        inbox.close()
        ctx.close()
        session.close()


def _die(rid: str, step: int) -> None:
    """A scenario's ``robot_lost`` fault: this process ends as a killed one does (no goodbye, no stop)."""
    import os

    sys.stderr.write(f"swarmgnc robot {rid}: killed by the scenario's fault at step {step}\n")
    sys.stderr.flush()
    os.kill(os.getpid(), signal.SIGKILL)


def _report_drops(who: str, inbox) -> None:
    if inbox.malformed or inbox.out_of_step:
        sys.stderr.write(f"swarmgnc {who}: dropped {inbox.malformed} malformed and {inbox.out_of_step} "
                         f"out-of-step messages\n")


# ---------------------------------------------------------------------------------------------- a robot
def robot(args) -> int:
    from types import SimpleNamespace

    from swarmgnc.comms.messages import References
    from swarmgnc.net import failover as fo
    from swarmgnc.sim.split import SplitTeam

    engine = _engine(args, SplitTeam)
    team, period = engine.team, _period(engine)
    if args.id not in team.ids:
        raise UserError(f"robot {args.id!r}: not in {args.scenario} (robots: {', '.join(team.ids)})")
    i = team.ids.index(args.id)
    n = team.n
    onboard, plant = team.onboard[i], team.plants[i]
    quad = team.kinds[i] == "quadrotor"
    e, width = plant.recs.shape
    refs, k_ref = None, 0
    if not quad:
        fleet, j = team._refs[i]
        refs = fleet.refs[j]
    session = _session(args)
    keys = [ls.records_key(args.id), ls.guidance_key(), *(ls.estimate_key(r) for r in team.ids)]
    others = [r for r in team.ids if r != args.id]
    # a neighbour whose process goes is flown by the simulator, which then sends its estimate (net.failover)
    inbox = ls.Inbox(session, keys, stop=ls.stop_key(), watch=["sim", "coordinator"], tolerate=others,
                     alias=fo.estimate_aliases(others))
    reply_pub = ls.publisher(session, ls.reply_key(args.id))
    estimate_pub = ls.publisher(session, ls.estimate_key(args.id))
    from swarmgnc.net.realtime import RobotNet

    net = RobotNet(session, args, engine, i, onboard, quad)
    if ls.run_under_way(session):  # a process started again: ready once every other process can reach it
        unheard = inbox.wait_heard([ls.guidance_key(), *(ls.estimate_key(r) for r in others)], args.start_timeout)
        if unheard:
            raise UserError(f"robot {args.id}: joining the run under way, nothing heard on {', '.join(unheard)} "
                            f"in {args.start_timeout:g} s")
    token = session.liveliness().declare_token(ls.ready_token(args.id))
    est_width = fo.estimate_width(onboard)
    team_est = [np.zeros((n, w)) for w in (3, 3, 4, 3)]
    # a scenario fault that loses this robot: its process kills itself at that guidance tick
    dies_at = min((f.at_s for f in engine.scenario.faults if f.robot == args.id and f.type == "robot_lost"),
                  default=None)

    def run(recs, i0, i1, base):
        if quad:
            return onboard.run(recs, i0, i1, base)
        return onboard.run(recs, i0, i1, base, refs, k_ref)

    timeout = args.start_timeout
    g = None  # the coordinator's guidance message in force (tick 0's exchange, or the newest in real time)
    try:
        # the first batch: tick 0 alone in its last row (base 1 − e); or, for a process started again while the
        # run goes on, the batch up to a guidance tick followed by the onboard state its autopilot had (net.failover)
        base, first = inbox.get(ls.records_key(args.id), None, timeout, "the simulator")
        if first.size < e * width:
            raise UserError(f"robot {args.id}: a first batch of {first.size} values, expected {e * width} or more")
        if first.size > e * width:
            fo.load_parts_state(fo.parts_of(team, i), first[e * width:])
            dies_at = None  # it is the restarted process
            sys.stderr.write(f"swarmgnc robot {args.id}: rejoined the run at step {base + e - 1}\n")
        while True:
            if first is not None:
                recs, first = first[:e * width].reshape(e, width).copy(), None
            else:
                recs = inbox.get(ls.records_key(args.id), base, timeout, "the simulator",
                                 e * width).reshape(e, width).copy()
            last = base + e - 1
            i0 = max(0, -base)
            if last % period == 0:  # a guidance tick: the team's guidance on every robot's estimate, then the tick
                run(recs, i0, e - 1, base)
                if dies_at is not None and (last // period) * engine.dt >= dies_at - 1e-9:
                    _die(args.id, last)
                est = fo.estimate_row(team, i, onboard, recs, last, team_est)
                t = (last // period) * engine.dt  # as the engine forms its guidance tick's time
                if not net.link.cut(t):  # (a link_lost fault: the coordinator hears nothing of it)
                    estimate_pub.put(ls.encode(last, est))
                me = net.publish(t, est, recs[e - 1])
                p, v, q, w = team_est
                if args.realtime and last > 0:  # the neighbours as the link delivers them (net.realtime)
                    p[i], v[i], q[i], w[i] = est[0:3], est[3:6], est[6:10], est[10:13]
                    g = net.team_inputs(inbox, t, last, 1.0 / engine.scenario.run.physics_hz, team_est, g, timeout)
                    g = net.link.override(t, engine.dt, me, g)  # the link-loss failsafe, once nothing came for long
                else:
                    for k, rid in enumerate(team.ids):
                        got = inbox.get(ls.estimate_key(rid), last, timeout, f"robot {rid}", est_width)
                        p[k], v[k], q[k], w[k] = got[0:3], got[3:6], got[6:10], got[10:13]
                    g = inbox.get(ls.guidance_key(), last, timeout, "the coordinator", n * 10).reshape(n, 10)
                    net.link.heard(t)
                timeout = args.timeout
                obstacles, _ = engine.world.obstacles_at(t)
                states = SimpleNamespace(position=p.copy(), velocity=v.copy(), attitude=q.copy())
                out = engine.team_guidance(states, g[:, 0:3].copy(), g[:, 3:6].copy(), obstacles, g[:, 6] != 0.0,
                                           g[:, 7] != 0.0, g[:, 8].astype(np.int8))
                mine = References(team.ids, t, out.p_ref, out.v_ref, out.a_ref, out.a_cmd, out.psi_d, out.omega_d)
                if quad:
                    onboard.set_armed(g[i, 9] != 0.0)
                    onboard.set_reference(mine.position[i], mine.velocity[i], mine.acceleration_command[i])
                else:
                    fleet.apply(team._fleet_rows(fleet), mine)  # this robot's row is the one it uses
                    k_ref = last
                reply = run(recs, e - 1, e, base)
            else:
                reply = run(recs, i0, e, base)
            reply_pub.put(ls.encode(last, reply))
            base += e
    except ls.Stopped:
        return 0
    finally:
        _report_drops(f"robot {args.id}", inbox)
        net.close()
        token.undeclare()
        inbox.close()
        session.close()


# ---------------------------------------------------------------------------------------------- the coordinator
class NetTeam(Team):
    """The coordinator's ``Team``: the robots are elsewhere. Their estimates come from the robot processes,
    their plants' states (for the record and the safety metrics) from the simulator, mirrored into the local
    robots' arrays so that every read of ``Team`` works unchanged; references and arming go out to the robots.
    ``connect`` before the run."""

    def __init__(self, ids, kinds, sims, poses, threads: int = 1):
        super().__init__(ids, kinds, sims, poses, threads=1)
        self.sims = list(sims)
        self._nav = None
        self._armed_of = {}
        self.realtime = False  # real time (net.realtime): the newest estimates, no wait after tick 0

    def connect(self, session, period: int, timeout: float, start_timeout: float) -> None:
        from swarmgnc.sim import estimated_state as es

        self.period, self.timeout, self._wait = period, timeout, start_timeout
        self.step = 0
        self._nav = np.zeros((self.n, es.EST.size))
        self._plant_size = _plant_state(self).size
        from swarmgnc.net import failover as fo

        # a robot whose process goes is flown by the simulator, which says so and sends its estimate
        self.inbox = ls.Inbox(session, [ls.plant_key(), *(ls.estimate_key(r) for r in self.ids)],
                              watch=["sim"], tolerate=self.ids, alias=fo.estimate_aliases(self.ids))
        self.notices = []  # the simulator's takeovers not yet given to the mission
        self.silent = []  # (robot, s) not heard for link_loss.timeout_s in real time, not yet given to the mission
        self._heard_t = np.zeros(self.n)  # simulated time of each robot's last estimate
        self._guidance = ls.publisher(session, ls.guidance_key())
        self._stop = ls.publisher(session, ls.stop_key())
        self._beats, self._heartbeat = {}, None
        if self.realtime:  # the link's own pulse, both ways (net.link_loss.Heartbeat)
            from swarmgnc.net.link_loss import BeatListener, Heartbeat

            self._beats = {rid: BeatListener(session, rid) for rid in self.ids}
            self._heartbeat = Heartbeat(session, "coordinator")
        self.token = session.liveliness().declare_token(ls.ready_token("coordinator"))
        self._mirror()

    def _mirror(self) -> None:
        from swarmgnc.net import failover as fo

        values = self.inbox.get(ls.plant_key(), self.step, self._wait, "the simulator")
        _mirror_plants(self, values)
        self.notices += fo.split_notices(values, self._plant_size)  # the simulator's takeovers, after the plants

    def _nav_out(self, fleet, kind, rows):
        return self._nav[rows]

    def estimates(self, t: float):
        from swarmgnc.comms.messages import StateEstimates

        p, v, q, w = self._est
        for i, rid in enumerate(self.ids):
            width = 13 + 4 + self._nav.shape[1]
            if self.realtime and self.step > 0:
                got = self.inbox.latest(ls.estimate_key(rid), width)
                if self._beats[rid].take():  # its link is up, whether its process stalled or not
                    self._heard_t[i] = t
                if got is None:  # nothing new from it: its last estimate stands, unless it has been too long
                    silent = t - self._heard_t[i]
                    if silent >= self.engine.link_loss.timeout_s - 1e-9 and rid not in self.engine.lost:
                        self.silent.append((rid, silent))
                    continue
                got = got[1]
            else:
                got = self.inbox.get(ls.estimate_key(rid), self.step, self._wait, f"robot {rid}", width)
            self._heard_t[i] = t
            p[i], v[i], q[i], w[i] = got[0:3], got[3:6], got[6:10], got[10:13]
            self._nav[i] = got[17:]
        self._wait = self.timeout
        armed, landed, crashed = self._flags()
        ready, _ = self.nav_ready(t)
        return StateEstimates(self.ids, t, *self._est, armed=armed, landed=landed, crashed=crashed, nav_ready=ready)

    def apply(self, refs) -> None:
        """The robots compute their references themselves (the team's guidance on the same inputs): they get
        the tasks' targets, the safety inputs and the arming."""
        from swarmgnc.sim.quad_loop import GROUND

        p_tar, v_tar, hold, responsive, ground_mode = self.engine.guidance_inputs
        armed = np.ones(self.n)
        for fleet, kind, rows in self.fleets:
            if kind == "quadrotor":
                armed[rows] = fleet.block["gnd"][:, GROUND.armed]
        self._guidance.put(ls.encode(self.step, np.column_stack([p_tar, v_tar, hold, responsive, ground_mode, armed])))

    def advance(self) -> None:
        self.step += self.period
        self._mirror()

    def compile(self, kinds) -> None:
        """(Nothing runs here.)"""

    def close(self) -> None:
        self._stop.put(ls.encode(self.step, []))
        time.sleep(0.3)  # the stop on its way before the token goes (the others watch it)
        self.token.undeclare()
        for end in (self._heartbeat, *self._beats.values()):
            if end is not None:
                end.close()
        self.inbox.close()


class CoordinatorLink:
    """The coordinator's tick hook: connects its team at the start, tells the others to stop at the end
    (``swarmgnc coordinator`` is in experiments.mission_run: it writes the run folder as ``swarmgnc run``)."""

    def __init__(self, engine, args):
        self.session = _session(args)
        self.team = engine.team
        self.team.engine = engine
        self.team.realtime = bool(getattr(args, "realtime", False))
        if self.team.realtime:
            # compiled before it says it is ready: a kernel compiled mid-run in real time is seconds of
            # silence, which the robots would take for a lost link
            from swarmgnc.sim.warmup import compile_guidance

            compile_guidance(engine.scenario, engine.seed)
        self._cpu0, self._wall0 = time.process_time(), time.monotonic()
        self.team.connect(self.session, _period(engine), args.timeout, args.start_timeout)
        engine.faults_due = []  # a lost robot is the simulator's notice here (its process ends itself)

    def __call__(self, engine, t, states) -> None:
        from swarmgnc.net.failover import notice_info

        for values in self.team.notices:  # the simulator flies a robot whose process is gone, or gave it back
            rid, back, info = notice_info(values, engine.ids, 1.0 / engine.scenario.run.physics_hz)
            if back:
                engine.robot_rejoined(rid, t, **info)
            else:
                engine.robot_lost(rid, t, states, **info)
        self.team.notices = []
        for rid, silent in self.team.silent:  # its link in real time: it flies its link-loss failsafe itself
            engine.link_lost(rid, t, states, by="link_loss", silent_s=round(silent, 6))
        self.team.silent = []

    def close(self) -> None:
        try:
            self.team.close()
        finally:
            self.session.close()
        if self.team.realtime:
            from swarmgnc.net.realtime import report

            cpu, wall = time.process_time() - self._cpu0, time.monotonic() - self._wall0
            report("coordinator", {"cpu_s": cpu, "wall_s": wall, "cpu_share": cpu / max(wall, 1e-9)})


# ---------------------------------------------------------------------------------------------- launch
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _tls_router(ids, cert_dir: str, logs: Path):
    """``launch --tls``: a TLS router with the scenario's access control, in this process, on a free loopback
    port, and each process's client config written into ``logs``. Returns (the router session, the
    ``--config`` arguments by process name)."""
    import zenoh

    from swarmgnc.net import certs
    from swarmgnc.net import zenoh_config as zc

    names = [certs.SIM, *ids, certs.COORDINATOR]
    for name in [certs.ROUTER, *names]:
        certs.find_identity(cert_dir, name)  # a one-line error naming the command that issues a missing one
    port = _free_port()
    try:
        router = zenoh.open(zenoh.Config.from_json5(zc.dumps(zc.router_config(ids, cert_dir, port=port))))
    except Exception as exc:  # zenoh.ZError: a certificate it cannot load
        raise UserError(f"launch --tls: the router did not start: {str(exc).splitlines()[0]}") from None
    args = {}
    for name in names:
        path = logs / f"{name}.json5"
        path.write_text(zc.dumps(zc.client_config(name, cert_dir, port=port)))
        args[name] = ["--config", str(path)]
    return router, args


def launch(args) -> int:
    from swarmgnc.net.link_loss import refuse_in_lockstep
    from swarmgnc.sim import warmup

    sc = scenario_for(args.scenario, args.duration)
    if not args.realtime:
        refuse_in_lockstep(sc)  # before anything starts
    ids = [r.id for r in sc.robots]
    t_compile = time.perf_counter()
    if warmup.compile_processes(sc, args.seed) and not args.quiet:
        print(f"{sc.name}: compiled the processes' kernels first (a cold cache), "
              f"{time.perf_counter() - t_compile:.1f} s", flush=True)
    logs = Path(tempfile.mkdtemp(prefix="swarmgnc-launch-"))
    router = None
    if args.tls:  # every process a client of a TLS router with the access control (docs/network.md, Security)
        try:
            router, link = _tls_router(ids, args.tls, logs)
        except BaseException:  # nothing started: nothing to keep
            shutil.rmtree(logs, ignore_errors=True)
            raise
        serve_link, robot_link, coordinator_link = link["sim"], {rid: link[rid] for rid in ids}, link["coordinator"]
    else:  # peers on loopback, dialling the simulator
        hub = f"tcp/127.0.0.1:{_free_port()}"
        serve_link, coordinator_link = ["--listen", hub], ["--connect", hub]
        robot_link = {rid: ["--connect", hub] for rid in ids}
    common = ["--timeout", str(args.timeout), "--start-timeout", str(args.start_timeout)]
    if args.seed is not None:
        common += ["--seed", str(args.seed)]
    if args.duration is not None:
        common += ["--duration", str(args.duration)]
    me = [sys.executable, "-m", "swarmgnc.cli"]
    out = args.out if args.out is not None else str(Path("runs") / sc.name)
    from swarmgnc.net.realtime_options import forwarded

    rt, rt_links = forwarded(args, False), forwarded(args, True)
    plan = [("sim", [*me, "sim", "serve", args.scenario, *serve_link, *common, *rt])]
    plan += [(f"robot {rid}", [*me, "robot", rid, "--scenario", args.scenario, *robot_link[rid], *common,
                               *rt_links]) for rid in ids]
    plan += [("coordinator", [*me, "coordinator", args.scenario, "--out", out, *coordinator_link, "--quiet", *common,
                              *rt])]
    procs = []
    t0 = time.perf_counter()
    previous = signal.signal(signal.SIGTERM, _interrupt)  # a `kill` of launch stops its processes as Ctrl-C does
    try:
        status = _run_processes(plan, logs, args.timeout, procs)
    except UserError as e:  # the logs stay where they are, and the message says where
        raise UserError(f"{e} (every process's log: {logs})") from None
    except KeyboardInterrupt:
        sys.stderr.write(f"launch: interrupted; every process's log is in {logs}\n")
        raise
    finally:
        _stop(procs)
        if router is not None:
            router.close()
        signal.signal(signal.SIGTERM, previous)
    mode = "in lockstep" + (" through a TLS router" if args.tls else "")
    if args.realtime:
        from swarmgnc.net.realtime import gather

        mode = gather(logs, [name for name, _ in plan], Path(out), args.speed)
    kept = _keep_logs(logs, Path(out))
    if not args.quiet:
        print(f"{sc.name}: {len(ids)} robot processes, a simulator and a coordinator {mode}; "
              f"{time.perf_counter() - t0:.1f} s wall; wrote {out} (the processes' logs in {kept})")
    return status


def _run_processes(plan, logs: Path, timeout: float, procs: list) -> int:
    """Start ``plan``'s processes (their stderr into ``logs``), wait for the coordinator, then for the others;
    a robot process that dies is said and the run goes on (the simulator flies it); the others must stop within
    ``timeout`` s of the coordinator. The coordinator's status."""
    for name, cmd in plan:
        err = open(logs / (name.replace(" ", "-") + ".log"), "w")
        procs.append((name, subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err), err))
        if name == "sim":
            time.sleep(0.3)  # its port open before the others dial it
    coord = procs[-1][1]
    lost = set()  # robots whose process ended during the run: the simulator flies them (net.failover)
    while coord.poll() is None:
        for name, p, _ in procs[:-1]:
            if p.poll() is not None and p.returncode != 0 and name not in lost:
                if name == "sim":
                    raise UserError(f"launch: {name} exited with status {p.returncode}: {_tail(logs, name)}")
                lost.add(name)
                sys.stderr.write(f"launch: {name} exited with status {p.returncode} ({_tail(logs, name)}); "
                                 f"the run goes on without it\n")
        time.sleep(0.2)
    if coord.returncode not in MISSION_STATUS:
        raise UserError(f"launch: the coordinator exited with status {coord.returncode}: "
                        f"{_tail(logs, 'coordinator')}")
    deadline = time.monotonic() + timeout
    for name, p, _ in procs[:-1]:
        if name in lost:
            continue
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            raise UserError(f"launch: {name} did not stop after the run") from None
        if p.returncode != 0:
            raise UserError(f"launch: {name} exited with status {p.returncode}: {_tail(logs, name)}")
    return coord.returncode


def _stop(procs: list) -> None:
    """SIGTERM to every process still running, SIGKILL to one that has not stopped 5 s later."""
    for _, p, err in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for _, p, err in procs:
        try:
            p.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
        err.close()


def _keep_logs(logs: Path, out: Path) -> Path:
    """The processes' logs moved from their temporary folder into ``out/logs`` (where the run's files are), or
    left where they are if the run wrote no folder."""
    if not out.is_dir():
        return logs
    kept = out / "logs"
    if kept.exists():
        shutil.rmtree(kept)
    shutil.move(str(logs), str(kept))
    return kept


def _tail(logs: Path, name: str) -> str:
    path = logs / (name.replace(" ", "-") + ".log")
    lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()] if path.exists() else []
    return lines[-1] if lines else "(no output)"


# ---------------------------------------------------------------------------------------------- the commands
def add_commands(sub) -> None:
    common = add_process_options
    s = sub.add_parser("sim", help="the networked simulator (docs/network.md, Processes)")
    ss = s.add_subparsers(dest="sim_command", metavar="serve", required=True)
    p = ss.add_parser("serve", help="the world: plants, wind, ground, sensors; lockstep over Zenoh",
                      description="Serve a scenario's plants and sensors to its robot processes, in lockstep.")
    p.add_argument("scenario", metavar="NAME|FILE")
    common(p)
    add_realtime_options(p, impairments=False)
    p.set_defaults(handler=serve)

    r = sub.add_parser("robot", help="one robot's onboard GNC as its own process (Zenoh, lockstep)",
                       description="Run robot ID's onboard GNC against a `swarmgnc sim serve` of the same scenario.")
    r.add_argument("id", metavar="ID")
    r.add_argument("--scenario", required=True, metavar="NAME|FILE")
    common(r)
    add_realtime_options(r)
    r.set_defaults(handler=robot)

    la = sub.add_parser("launch", help="start a scenario's simulator, robot and coordinator processes here",
                        description="Start every process of a scenario on 127.0.0.1 (Zenoh peers), wait for the "
                                    "run, stop them, and leave the run folder of `swarmgnc run` in --out. Exit "
                                    "status: the mission's, as `swarmgnc run` gives it (0, 3, 4); 2: a process failed "
                                    "or bad input.")
    la.add_argument("scenario", metavar="NAME|FILE")
    la.add_argument("--out", default=None, help="output folder (default: runs/<scenario name>)")
    la.add_argument("--quiet", action="store_true")
    la.add_argument("--tls", default=None, metavar="CERT_DIR",
                    help="every process a client of a mutual-TLS router with the access control, started here; "
                         "CERT_DIR holds the CA and the certificates of router, sim, coordinator and every robot "
                         "id (swarmgnc certs init|issue)")
    common(la, zenoh=False)
    add_realtime_options(la)
    la.set_defaults(handler=launch)
