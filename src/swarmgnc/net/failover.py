"""The simulator's failover of a robot whose process is gone (issue 12, item 5): its body fails safe, the run
goes on.

A drone's flight controller (PX4 on its Pixhawk) runs its own estimator and keeps flying when its companion
computer dies; swarmgnc's robot process holds both, so the simulator stands in for what survives:

* **its autopilot's estimator, all along.** While the robot process flies it, the simulator runs a second copy
  of that robot's onboard parts (``SplitTeam``'s onboard side, disarmed) on the very records it sends, one
  row behind (a batch's last row — a control tick whose reply the robot computes — is run with the next
  batch). The estimator reads only the records, so the copy holds, bit for bit, the estimate the robot
  process holds; it never touches the plant, so a run without a loss is unchanged.
* **on the loss** (the robot's ready token gone while its reply is awaited: ``lockstep.Inbox``'s
  ``tolerate``), the copy takes over at that control tick: armed as the plant is, its reference model reset
  to its estimate, flying ``mission.failsafe.CompanionLossTask`` (brake and hold, then PX4's landing, then
  disarm; a ground robot's command is a stop) through its own reference model — no guidance, no safety
  layer: the others keep clear of it (``MissionEngine.robot_lost`` makes it non-responsive).
* **what the others need of it**: at each guidance tick its estimate, on ``<d>/sim/<id>/estimate`` (the
  simulator's own key prefix, which the access control gives it), which every receiver files under the
  robot's own estimate key (``Inbox``'s ``alias``), and as nav_msgs/Odometry on ``/sim/<id>/odometry``, which
  the neighbour links of a real-time team file under the robot (``FailoverOdometry``). A robot killed between sending its estimate and its
  reply may have reached some receivers and not others (Zenoh sends to each peer apart): the simulator
  sends that tick's estimate too, the same numbers (the copy's estimator is the robot's), and a receiver
  that has both drops the second (``out_of_step``).
* **the notice**: appended to the next plant state the simulator sends the coordinator (``<d>/sim/plant``,
  after the plants' values; none in a run without a loss), ``NOTICE`` values each ``[robot index, control tick
  of the takeover, s since its last reply, Unix time the token went, 0]``: the coordinator's mission reacts at
  that guidance tick (``MissionEngine.robot_lost``), whatever the order Zenoh delivers other keys in.
* **in real time** (``net.realtime.serve``) the same: the copy follows every batch sent, the loss is noticed
  at the next control period of any robot (``Inbox.take_lost``), and a restarted process gets its body back
  at the next guidance tick its plant reaches.
* **rejoin**: a robot process started again (its ready token back) gets its body back at the next guidance
  tick G: the simulator sends it, on its records key, the batch of ticks up to G (not yet run) followed by the
  copy's whole onboard state (``parts_state``: every array of its parts, in field order), and follows it again;
  the robot loads that state — its estimator, reference model, controller and arming as the autopilot had them —
  and carries on in lockstep. Its notice ends with 1 (``MissionEngine.robot_rejoined``).
"""

from __future__ import annotations

import math
import time

import numpy as np

from swarmgnc.net import lockstep as ls

# the failsafe's position loop on its reference model: critically damped at 1 rad/s, velocity fed forward
K_P, K_V = 1.0, 2.0
A_MAX_Z = 2.0  # m/s², vertical (PX4's MPC_ACC_DOWN_MAX / MPC_ACC_UP_MAX order)
NOTICE = 5  # values per notice


def failover_estimate_key(rid: str, d: int = ls.DOMAIN) -> str:
    return ls.topic_key(f"/sim/{rid}/estimate", d)


def estimate_aliases(ids) -> dict:
    """The ``Inbox`` aliases under which a robot's failover estimate stands for its own."""
    return {failover_estimate_key(r): ls.estimate_key(r) for r in ids}


def estimate_width(side) -> int:
    return 13 + 4 + side.nav_out.size


def estimate_row(team, i: int, side, recs, last: int, team_est) -> np.ndarray:
    """(13 + 4 + EST.size): what robot ``i``'s onboard ``side`` believes at guidance tick ``last``, as the team
    reports it (p, v, q, ω; a ground robot's pose; the navigation output). ``recs``: the batch ending at
    ``last``; ``team_est``: (p, v, q, ω) team arrays to write the ground robot's row through."""
    from swarmgnc.sim.fleet import ground_fleet_estimates

    est = np.full(estimate_width(side), np.nan)
    est[17:] = side.nav_out
    if team.kinds[i] == "quadrotor":
        est[0:13] = side.estimate(recs[recs.shape[0] - 1])
        return est
    fleet, j = team._refs[i]
    pose = side.pose4() if last > 0 else None
    if pose is not None:
        fleet.est[j] = pose
        est[13:17] = pose
    rows = np.array([i], dtype=np.int64)
    ground_fleet_estimates(fleet.est[j:j + 1], side.controller.out[None], fleet.z[j:j + 1], rows, *team_est)
    est[0:13] = np.concatenate([a[i] for a in team_est])
    return est


def part_arrays(parts) -> list:
    """Every numpy array of a tree of parts (namedtuples), in field order: the same list in every process that
    built the same scenario."""
    if isinstance(parts, np.ndarray):
        return [parts]
    if isinstance(parts, tuple):
        return [a for p in parts for a in part_arrays(p)]
    return []


def parts_of(team, i: int):
    side = team.onboard[i]
    return side.parts if team.kinds[i] == "quadrotor" else (side.source, side.controller)


def parts_state(parts) -> np.ndarray:
    return np.concatenate([np.asarray(a, dtype=float).reshape(-1) for a in part_arrays(parts)])


def load_parts_state(parts, values) -> None:
    """Write ``parts_state``'s values back into ``parts``' arrays; a one-line error if the sizes differ."""
    arrays = part_arrays(parts)
    need = sum(a.size for a in arrays)
    if need != values.size:
        from swarmgnc.core.errors import UserError

        raise UserError(f"handover: {values.size} state values for parts of {need} (not the same scenario?)")
    c = 0
    for a in arrays:
        a.reshape(-1)[...] = values[c:c + a.size]
        c += a.size


class _Body:
    """A lost robot's body on its autopilot."""

    def __init__(self, task, t0: float):
        self.task = task
        self.t0 = t0
        self.first = None  # the takeover's reply, until the simulator steps the plant on it


class Failover:
    """The simulator's side: ``follow`` each batch a live robot gets, ``take_over`` when it is lost, then ``fly``
    its control periods; ``notices`` go out with the next plant state."""

    def __init__(self, session, engine, team, period: int):
        from swarmgnc.mission.failsafe import CompanionLoss

        self.engine, self.team, self.period = engine, team, int(period)
        self.config = CompanionLoss.of(engine.scenario)
        n = team.n
        self.pending = [None] * n  # (records, base) of the last batch whose last row the copy has not run
        self.bodies: dict[int, _Body] = {}
        self.replied = np.full(n, time.monotonic())  # when each robot's last reply came
        self._team_est = [np.zeros((n, w)) for w in (3, 3, 4, 3)]
        self._stop_ref = np.zeros((1, 5))
        self._notes = []
        self._est_pubs = {}
        self._odometry = {}
        self._session = session
        for k, side in enumerate(team.onboard):
            if team.kinds[k] == "quadrotor":
                side.set_armed(False)  # a follower only: its rotor commands go nowhere

    def flies(self, i: int) -> bool:
        return i in self.bodies

    @property
    def lost(self) -> list[str]:
        return [self.team.ids[i] for i in sorted(self.bodies)]

    # ------------------------------------------------------------------------------------ the copy
    def _run(self, i, recs, i0, i1, base):
        side = self.team.onboard[i]
        if self.team.kinds[i] == "quadrotor":
            return side.run(recs, i0, i1, base)
        k_ref = base + recs.shape[0] - 1  # the batch's one controller tick
        if i1 == recs.shape[0] and not self.flies(i):
            self._stop_ref[0, 0:3] = side.source.pose[0:3]  # the follower's controller: a stop where it is
        return side.run(recs, i0, i1, base, self._stop_ref, k_ref)

    def follow(self, i: int, recs, base: int) -> None:
        """The batch ``recs`` (ticks base …) just went to live robot ``i`` in answer to its reply."""
        self.replied[i] = time.monotonic()
        e = recs.shape[0]
        prev = self.pending[i]
        if prev is not None:
            self._run(i, prev[0], e - 1, e, prev[1])
        self._run(i, recs, max(0, -base), e - 1, base)
        self.pending[i] = (recs.copy(), base)

    # ------------------------------------------------------------------------------------ the takeover
    def take_over(self, i: int, gone_unix: float | None) -> int:
        """Robot ``i``'s process is gone, its reply to the pending batch not come: the copy flies it from that
        control tick (returned); its reply waits for ``reply``."""
        from swarmgnc.mission.failsafe import CompanionLossTask

        recs, base = self.pending[i]
        self.pending[i] = None
        e = recs.shape[0]
        tick = base + e - 1
        rid = self.team.ids[i]
        quad = self.team.kinds[i] == "quadrotor"
        side = self.team.onboard[i]
        if quad:
            from swarmgnc.onboard.quadrotor import GROUND

            gnd = self.team.sims[i].robot.plant.ground
            side.parts.status[GROUND.armed] = gnd[GROUND.armed]
            side.parts.status[GROUND.recover] = gnd[GROUND.recover]
            side.parts.status[GROUND.recoveries] = gnd[GROUND.recoveries]
        est = estimate_row(self.team, i, side, recs, tick, self._team_est)
        if quad:
            model = side.parts.reference.model
            model[:] = 0.0
            model[0], model[1] = est[0:3], est[3:6]
        t = tick / self.engine.scenario.run.physics_hz
        body = _Body(CompanionLossTask(rid, self.config, flies=quad, ground_z=self.engine.ground_z), t)
        body.task.start(t, self._me(i, t, est))
        self.bodies[i] = body
        if i not in self._est_pubs:
            self._est_pubs[i] = ls.publisher(self._session, failover_estimate_key(rid))
            self._odometry[i] = FailoverOdometry(self._session, rid)
        silent = time.monotonic() - self.replied[i]
        self._notes.append([i, tick, silent, gone_unix if gone_unix is not None else math.nan, 0.0])
        self._guide(i, t, est)
        body.first = self.fly(i, recs, base, resume=True).copy()
        return tick

    def reply(self, i: int, recs, base: int):
        """Lost robot ``i``'s reply to the batch ``recs`` (the takeover's, then ``fly``'s)."""
        body = self.bodies[i]
        if body.first is not None:
            out, body.first = body.first, None
            return out
        return self.fly(i, recs, base)

    def _me(self, i, t, est):
        from swarmgnc.comms.messages import StateEstimate
        from swarmgnc.onboard.quadrotor import GROUND

        side = self.team.onboard[i]
        if self.team.kinds[i] != "quadrotor":
            return StateEstimate(self.team.ids[i], t, est[0:3], est[3:6], est[6:10], est[10:13])
        status = side.parts.status
        crashed = self.team.sims[i].robot.plant.ground[GROUND.crashed] != 0.0
        return StateEstimate(self.team.ids[i], t, est[0:3].copy(), est[3:6].copy(), est[6:10].copy(),
                             est[10:13].copy(), armed=status[GROUND.armed] != 0.0, landed=status[GROUND.landed] != 0.0,
                             crashed=crashed)

    def _guide(self, i, t, est) -> None:
        """The failsafe task's target this guidance tick → the autopilot's reference command and arming."""
        body = self.bodies[i]
        side = self.team.onboard[i]
        me = self._me(i, t, est)
        p_tar, v_tar = body.task.target(t, self.engine.dt, me, {}, _drop)
        if self.team.kinds[i] != "quadrotor":
            return
        side.set_armed(bool(body.task.wants_armed) and not me.crashed)
        ref = side.parts.reference
        a = K_P * (np.asarray(p_tar) - ref.model[0]) + K_V * (np.asarray(v_tar) - ref.model[1])
        h = math.hypot(a[0], a[1])
        if h > self.config.brake_mps2:
            a[0:2] *= self.config.brake_mps2 / h
        a[2] = min(A_MAX_Z, max(-A_MAX_Z, a[2]))
        ref.command[:] = a

    def fly(self, i: int, recs, base: int, resume: bool = False):
        """One control period of lost robot ``i`` on its autopilot (the batch ``recs`` of ticks base …);
        returns its reply. ``resume``: the batch's rows before its last were run already (``follow``)."""
        e = recs.shape[0]
        last = base + e - 1
        i0 = e - 1 if resume else max(0, -base)
        if last % self.period == 0:
            self._run(i, recs, i0, e - 1, base)
            est = estimate_row(self.team, i, self.team.onboard[i], recs, last, self._team_est)
            self._est_pubs[i].put(ls.encode(last, est))
            t = (last // self.period) * self.engine.dt
            self._odometry[i].publish(t, est)
            self._guide(i, t, est)
            i0 = e - 1
        reply = self._run(i, recs, i0, e, base)
        if self.team.kinds[i] != "quadrotor":
            from swarmgnc.control.ugv_kanayama import OUT

            reply[OUT.v] = 0.0  # a ground robot without its computer stops
            reply[OUT.w] = 0.0
            self.team.onboard[i].controller.out[OUT.v] = 0.0
            self.team.onboard[i].controller.out[OUT.w] = 0.0
        return reply

    def hand_back(self, i: int, records_pub) -> int:
        """Lost robot ``i``'s process is back: at this guidance tick (its pending batch not yet run) send it the
        batch and the copy's onboard state on ``records_pub``; follow it again from here. Returns the tick."""
        plant = self.team.plants[i]
        recs = plant.recs
        e = recs.shape[0]
        base = plant.step - e + 1
        state = parts_state(parts_of(self.team, i))
        records_pub.put(ls.encode(base, np.concatenate([recs.reshape(-1), state])))
        del self.bodies[i]
        if self.team.kinds[i] == "quadrotor":
            self.team.onboard[i].set_armed(False)  # a follower again
        self.pending[i] = None
        self._run(i, recs, 0, e - 1, base)
        self.pending[i] = (recs.copy(), base)
        self.replied[i] = time.monotonic()
        self._notes.append([i, plant.step, math.nan, time.time(), 1.0])
        return plant.step

    # ------------------------------------------------------------------------------------ the notices
    def notices(self) -> np.ndarray:
        """The takeovers and hand-backs since the last plant state, flat (``NOTICE`` values each), cleared."""
        out = np.array(self._notes, dtype=float).reshape(-1)
        self._notes = []
        return out


class FailoverOdometry:
    """What the neighbours' links hear of a lost robot: its autopilot's estimate as nav_msgs/Odometry on
    ``/sim/<id>/odometry`` (the simulator's namespace, which the access control gives it; ``NeighbourLink``
    files it under the robot), so that a real-time team keeps seeing the body it must keep clear of."""

    def __init__(self, session, rid: str):
        from swarmgnc.net import ros2_messages as rm
        from swarmgnc.net.ros2_names import RELIABLE_10
        from swarmgnc.net.ros2_node import Ros2Context

        self.child_frame_id = f"{rid}/base_link"
        node = Ros2Context.of(session).node_once("/sim", "failover")
        self._pub = node.publisher(f"/sim/{rid}/odometry", rm.ODOMETRY, RELIABLE_10)

    def publish(self, t: float, est) -> None:
        from swarmgnc.net import ros2_messages as rm

        if np.all(np.isfinite(est[0:13])):
            self._pub.publish(rm.odometry_msg(rm.seconds_to_ns(t), "map", self.child_frame_id, est[0:3], est[3:6],
                                              est[6:10], est[10:13]))


def _drop(event) -> None:
    """The simulator keeps no events: the coordinator's mission reports the failsafe's."""


def split_notices(values, n_state: int) -> list:
    """The notices after the first ``n_state`` values of a plant message."""
    return list(np.asarray(values[n_state:]).reshape(-1, NOTICE))


def notice_info(values, ids, tick_dt: float) -> tuple[str, bool, dict]:
    """(robot id, rejoined, event data) of a ``failover_key`` notice."""
    i, tick, silent, when, back = (float(x) for x in values[:5])
    if back:
        return ids[int(i)], True, {"handed_back_t": round(tick * tick_dt, 6), "rejoined_unix_s": round(when, 3)}
    info = {"by": "liveliness", "takeover_t": round(tick * tick_dt, 6), "silent_s": round(silent, 3)}
    if math.isfinite(when):
        info["detected_unix_s"] = round(when, 3)
    return ids[int(i)], False, info


class PlantClock:
    """The simulated time of a running simulator, read from its plant messages (what the failover tests and
    benchmarks kill a robot against): ``t`` in s, -1 before the first; ``close()``."""

    def __init__(self, hub: str, physics_hz: float):
        from swarmgnc.net.loopback import open_peer

        self.t = -1.0
        self._session = open_peer(connect=[hub])
        self._sub = self._session.declare_subscriber(ls.plant_key(), self._on)
        self._hz = float(physics_hz)

    def _on(self, sample) -> None:  # Zenoh's thread
        got = ls.decode(bytes(sample.payload))
        if got is not None:
            self.t = got[0] / self._hz

    def close(self) -> None:
        self._sub.undeclare()
        self._session.close()
