"""`swarmgnc run SCENARIO --mavlink`: a mission run paced to the wall clock, every drone a MAVLink 2 vehicle.

``prepare_scenario`` adapts the scenario to a live run (it runs for ``--duration`` or an hour, does not stop
when its tasks are done, has an origin for latitude and longitude); ``MavlinkBridge`` is the engine's
``tick_hook``: at each guidance tick it hands each drone's ``SimVehicle`` the tick's estimates and events,
waits for the wall clock (serving the sockets meanwhile, so a command is answered at once and acts from the
next tick), then polls every endpoint. Drone k (k-th robot that flies, in the scenario's order) is PX4 SITL
instance k: system id k+1, ports as ``ports.sitl_ports``. Times on the wire are simulated seconds, so at
``--speed`` s the telemetry rates and the protocol's timeouts are s times faster on the wall clock, as in
PX4 SITL with a speed factor.
"""
from __future__ import annotations

import json
import sys

from swarmgnc.core.errors import UserError
from swarmgnc.mavlink.endpoint import VehicleEndpoint
from swarmgnc.mavlink.fake import ZURICH_HOME
from swarmgnc.mavlink.pacing import MAX_LAG_S, WallPacer
from swarmgnc.mavlink.ports import LINKS, sitl_ports
from swarmgnc.mavlink.sim_params import FLIGHT
from swarmgnc.mavlink.sim_vehicle import SimVehicle
from swarmgnc.mission.schema import Origin

DEFAULT_DURATION_S = 3600.0
# a live run keeps less in memory than a batch run may (the record is preallocated for the whole duration)
LIVE_RECORD_MB = 256.0
# the guidance's horizontal speed limit of a drone is at least this times the default cruise speed
V_LIM_MARGIN = 1.25


def prepare_scenario(scenario, duration_s: float | None = None):
    """The scenario as a live run: its duration, no stop when done, an origin (PX4 SITL's home if it has
    none), and for each drone with no task of its own a guidance speed limit large enough for the cruise speed
    a ground station uses (a drone with tasks keeps the limit its scenario gives it: its flight stays the same)."""
    run = scenario.run.model_copy(update={
        "duration_s": float(duration_s) if duration_s is not None else max(scenario.run.duration_s, DEFAULT_DURATION_S),
        "stop_when_done": False, "record_mb": min(scenario.run.record_mb, LIVE_RECORD_MB)})
    world = scenario.world
    if world.origin is None:
        lat, lon, alt = ZURICH_HOME
        world = world.model_copy(update={"origin": Origin(lat_deg=lat, lon_deg=lon, alt_m=alt)})
    robots = []
    busy = {rid for tk in scenario.tasks for rid in tk.robots}
    for spec in scenario.robots:
        if spec.kind_info.flies and spec.id not in busy and "v_lim_xy" not in spec.guidance:
            v_lim = V_LIM_MARGIN * FLIGHT["MPC_XY_CRUISE"][0]
            spec = spec.model_copy(update={"guidance": {**spec.guidance, "v_lim_xy": v_lim}})
        robots.append(spec)
    return scenario.model_copy(update={"run": run, "world": world, "robots": robots})


class MavlinkBridge:
    """The engine's tick hook: one endpoint per drone, pacing at ``speed`` × real time."""

    def __init__(self, engine, link: str = "api", speed: float = 1.0, port_base: int | None = None,
                 remote_base: int | None = None, host: str = "127.0.0.1", signing_key: bytes | None = None,
                 out=sys.stdout):
        if link not in LINKS:
            raise UserError(f"--mavlink-link must be one of {', '.join(LINKS)}, got {link!r}")
        if not speed > 0:
            raise UserError(f"--speed must be > 0, got {speed!r}")
        o = engine.scenario.world.origin
        origin = (o.lat_deg, o.lon_deg, o.alt_m)
        drones = [i for i, flies in enumerate(engine.flies) if flies]
        if not drones:
            raise UserError("--mavlink: the scenario has no drone")
        self.engine, self.speed, self.out = engine, float(speed), out
        self.vehicles, self.endpoints = [], []
        try:
            for k, i in enumerate(drones):
                v = SimVehicle(engine, i, origin)
                ports = sitl_ports(k, link)
                local = ports.local if port_base is None else (0 if port_base == 0 else port_base + k)
                remote = None if remote_base is None else (host, remote_base + k)
                ep = VehicleEndpoint(v, k, link, local_port=local, remote=remote, host=host, signing_key=signing_key,
                                     link_id=k)
                v.endpoint = ep
                self.vehicles.append(v)
                self.endpoints.append(ep)
        except OSError as exc:
            self.close()
            raise UserError(f"--mavlink: cannot bind a UDP port ({exc})") from None
        self._by_sock = {ep.sock: ep for ep in self.endpoints}
        self._ev_k = 0
        self.pacer = WallPacer(self.speed)
        self.ticks = 0
        for v, ep in zip(self.vehicles, self.endpoints):
            self._say(f"mavlink: {v.rid} sysid {ep.sysid} udp {host}:{ep.port} -> {ep.peer[0]}:{ep.peer[1]}")

    def _say(self, line: str) -> None:
        if self.out is not None:
            print(line, file=self.out, flush=True)

    def __call__(self, engine, t: float, states) -> None:
        new = engine.events[self._ev_k:]
        self._ev_k = len(engine.events)
        by_robot = {}
        for ev in new:
            by_robot.setdefault(ev.robot_id, []).append(ev)
        for v in self.vehicles:
            v.tick(t, states, by_robot.get(v.rid, ()))
        if self.ticks == 1:   # the first tick compiled what a cold cache lacked: from here, real time
            self._say("mavlink: ready")
        self.ticks += 1
        self._pace(t)
        for ep in self.endpoints:
            ep.poll(t)

    def _pace(self, t: float) -> None:
        """Wait until the wall clock reaches simulated time t / speed, answering the sockets meanwhile."""
        self.pacer.wait(t, list(self._by_sock), lambda s: self._by_sock[s].poll(t))

    @property
    def overruns(self) -> int:
        return self.pacer.overruns

    def counts(self) -> dict:
        """Per drone: the endpoint's counts (datagrams, commands, malformed, …) and, when signing, its refusals."""
        out = {}
        for v, ep in zip(self.vehicles, self.endpoints):
            out[v.rid] = dict(ep.counts)
            if ep.signer is not None:
                out[v.rid].update(signed_accepted=ep.signer.accepted, ignored_unsigned=ep.signer.ignored_unsigned,
                                  ignored_bad=ep.signer.ignored_bad)
        return out

    def close(self) -> None:
        """Close the sockets; says each drone's counts (one JSON line) and the pacing overruns."""
        if self.endpoints and self.endpoints[0].sock.fileno() >= 0:
            self._say("mavlink: counts " + json.dumps(self.counts()))
            self._say(f"mavlink: {self.ticks} ticks, {self.overruns} times behind the wall clock by > {MAX_LAG_S} s")
        for ep in self.endpoints:
            ep.close()
