"""The mission engine: the multi-rate scheduler of DESIGN "The two loops" for N heterogeneous robots.

Each guidance period (20–50 Hz): every robot publishes its onboard ``StateEstimate`` on the bus; each robot's
current task turns the estimates into a moving target; potential-field guidance (vectorised over all robots,
neighbours through a k-d tree) turns targets, neighbours and obstacles into one ``Reference`` per robot; the
bus hands each robot its reference; every robot's compiled fast loop advances one guidance period. The true
states are only read for the record, the separation metrics and collision detection (two bodies closer than
the sum of their radii: counted and reported, never passed through silently).
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import replace

import numpy as np

from swarmgnc.comms.bus import InProcessBus
from swarmgnc.comms.messages import Event, References, StateEstimates
from swarmgnc.core.errors import UserError, is_interrupt
from swarmgnc.core.jit import compile_notice
from swarmgnc.guidance import potential_field as pf
from swarmgnc.mission import flight_tasks as F
from swarmgnc.mission import tasks as T
from swarmgnc.mission.record import ObstacleTrack, Photo, RobotTrack, RunRecord, RunSink
from swarmgnc.mission.world import World
from swarmgnc.sim.agents import Team
from swarmgnc.sim.separation import clearances


# a few robots: checking every pair is cheaper than a spatial search each step
ALL_PAIRS_UP_TO = 16
# what a planned route keeps from the obstacles beyond the robot's radius [m]
ROUTE_CLEARANCE_M = 0.3
# how far below the ground a body's centre may be before it counts as below it (a landed drone rests on it)
BELOW_GROUND_TOLERANCE_M = 0.02


class MissionEngine:
    """Runs a validated ``Scenario``. ``sink`` (optional) receives states and events as the run goes; the
    caller finishes it (``sink.finish(...)``, from a ``finally:``) once the metrics are known. A Ctrl-C during
    ``run`` stops the run and returns the record of what ran, marked ``interrupted``."""

    def __init__(self, scenario, seed: int | None = None, sink: RunSink | None = None, threads: int = 1,
                 team_class=Team):
        self.scenario = sc = scenario
        self.seed = sc.seed if seed is None else int(seed)
        self.sink = sink or RunSink()
        self.bus = InProcessBus()
        self.world = World(sc)
        run = sc.run
        self.dt = 1.0 / run.guidance_hz
        self.n_ticks = int(round(run.duration_s * run.guidance_hz))
        self.log_every = run.guidance_hz // run.log_hz
        self.ids = [r.id for r in sc.robots]
        self.index = {rid: i for i, rid in enumerate(self.ids)}
        sims, radii, kinds, poses, turn_radii = [], [], [], [], []
        for spec in sc.robots:
            pos, yaw = self.world.initial_pose(spec)
            try:
                sim, radius = spec.kind_info.build_sim(spec, pos, yaw, self.world, self.seed, run)
            except UserError as exc:
                msg = str(exc)
                raise UserError(msg if msg.startswith("robots.") else f"robots.{spec.id}: {msg}") from None
            sims.append(sim)
            radii.append(radius)
            turn_radii.append(spec.motion().min_turn_radius_m)
            kinds.append(spec.kind)
            poses.append((np.asarray(pos, dtype=float), float(yaw)))
        self.kinds = kinds
        # team_class: how the robots are stepped (sim.split.SplitTeam: plant and onboard sides apart)
        self.team = team_class(self.ids, kinds, sims, poses, threads=threads)
        self.radii = np.array(radii, dtype=float)
        self._turn_radii = np.array(turn_radii, dtype=float)
        self.queues = {rid: [] for rid in self.ids}
        self._build_tasks()
        self._build_guidance()
        self._build_safety()
        self._build_planner()
        self.events: list[Event] = []
        self.bus.on_event(self._on_event)
        # called as tick_hook(engine, t, states) at the start of every guidance tick, before the tasks are
        # refreshed (swarmgnc.mavlink.sim_run: a ground station's commands, and pacing to the wall clock)
        self.tick_hook = None
        self._build_batteries()
        # robots whose companion computer is gone (robot_lost), and the scenario's faults still to come; a
        # networked coordinator clears ``faults_due``: it learns of a loss from the simulator (net.failover)
        self.lost: dict[str, dict] = {}
        from swarmgnc.mission.failsafe import LinkLoss

        self.link_loss = LinkLoss.of(sc)
        # (time due, robot, fault): a link loss is noticed by both ends once nothing was heard for its timeout; a
        # cut shorter than that is never noticed (the link is heard again before the timeout)
        timeout = self.link_loss.timeout_s
        self.faults_due = sorted(((f.at_s + (timeout if f.type == "link_lost" else 0.0), f.robot, f)
                                  for f in sc.faults
                                  if not (f.type == "link_lost" and f.for_s is not None and f.for_s < timeout)),
                                 key=lambda x: x[0])

    # ------------------------------------------------------------------------------------ set-up
    def _build_tasks(self):
        sc, w = self.scenario, self.world
        self.surveys = []
        gz = w.ground_z
        for k, task in enumerate(sc.tasks):
            common = dict(start_s=task.start_s, until_s=task.until_s)
            if task.type == "hover":
                pos = w.point(task.position, task.position_lla)
                for rid in task.robots:
                    self.queues[rid].append(T.HoverTask(rid, pos, **common))
            elif task.type == "goto":
                pos = w.point(task.position, task.position_lla)
                for rid in task.robots:
                    self.queues[rid].append(T.GotoTask(rid, pos, task.speed, tolerance=task.tolerance_m, **common))
            elif task.type == "waypoints":
                wps = w.points(task.waypoints, task.waypoints_lla, task.waypoints_ll)
                for rid in task.robots:
                    self.queues[rid].append(T.RouteTask(rid, wps, task.speed, closed=task.loop,
                                                        laps=task.laps if task.loop else 1,
                                                        tolerance=task.tolerance_m,
                                                        corner_radius=task.corner_radius_m, **common))
            elif task.type == "track":
                for rid in task.robots:
                    self.queues[rid].append(T.TrackTask(rid, task.target, task.offset, **common))
            elif task.type == "follow_leader":
                for rid, off in zip(task.robots, task.offsets):
                    self.queues[rid].append(T.FollowLeaderTask(rid, task.leader, off, task.heading_frame, **common))
            elif task.type == "survey":
                self._plan_survey(k, task, common)
            elif task.type == "patrol":
                self._allocate_patrol(k, task, common)
            elif task.type == "takeoff":
                for rid in task.robots:
                    self.queues[rid].append(F.TakeoffTask(rid, task.altitude_m, task.speed, task.ramp_s, ground_z=gz,
                                                          **common))
            elif task.type == "land":
                pos = w.point(task.position, task.position_lla, task.position_ll)  # None: where it is
                for rid in task.robots:
                    self.queues[rid].append(F.LandTask(rid, pos, speed=task.speed, descent_speed=task.descent_speed,
                                                       ground_z=gz, **common))
            elif task.type == "return_to_launch":
                for rid in task.robots:
                    launch = w.initial_pose(sc.robots[self.index[rid]])[0]
                    self.queues[rid].append(F.ReturnToLaunchTask(rid, launch, task.altitude_m, task.speed,
                                                                 descent_speed=task.descent_speed, ground_z=gz,
                                                                 **common))

    def _plan_survey(self, k, task, common):
        from swarmgnc.guidance.coverage import CameraSpec, SurveySpec, plan_survey, survey_polygon
        from swarmgnc.mission.endurance import check_shares

        verts = self.world.polygon(task.polygon, task.polygon_ll)
        area = survey_polygon(verts, f"tasks[{k}].polygon")
        if task.coverage_margin_m > 0:
            grown = area.buffer(task.coverage_margin_m, join_style="mitre")
            verts = np.array(grown.exterior.coords)[:-1]
        launch = np.array([self.world.initial_pose(self.scenario.robots[self.index[r]])[0] for r in task.robots])
        spec = SurveySpec(altitude_m=task.altitude_m,
                          camera=CameraSpec(task.camera.hfov_deg, task.camera.vfov_deg),
                          side_overlap=task.side_overlap, forward_overlap=task.forward_overlap,
                          lane_heading_deg=task.lane_heading_deg,
                          split="equal_area" if task.split == "equal_area" else "speed")
        weights = np.full(len(task.robots), task.speed)
        try:
            plan = plan_survey(verts, launch, spec, weights if task.split != "equal_area" else None)
            if task.split == "balanced" and len(task.robots) > 1:
                # shrink the share of a drone whose route (transit included) is longer than the others'
                for _ in range(8):
                    lengths = np.array([d.path_length_m for d in plan.drones])
                    if lengths.max() - lengths.min() < 0.03 * lengths.mean():
                        break
                    weights = weights * (lengths.mean() / lengths) ** 1.5
                    plan = plan_survey(verts, launch, spec, weights)
        except UserError as exc:
            raise UserError(f"tasks[{k}]: {exc}") from None
        check_shares(k, task, [self.scenario.robots[self.index[r]] for r in task.robots], plan)
        for rid, share in zip(task.robots, plan.drones):
            rt = T.SurveyTask(rid, share.waypoints, share.photo_points, task.speed, plan.footprint, plan.heading,
                              photo_tolerance=task.photo_tolerance_m, **common)
            rt.team = tuple(task.robots)  # who may take over its lanes (mission.reassign)
            self.queues[rid].append(rt)
        self.surveys.append((area, plan))

    def _allocate_patrol(self, k, task, common):
        from scipy.optimize import linear_sum_assignment

        w = self.world
        if task.route is not None or task.route_ll is not None:
            routes = [w.points(task.route, None, task.route_ll)] * len(task.robots)
            assign = list(range(len(task.robots)))
        else:
            routes = [w.points(r, None, None) for r in task.routes] if task.routes is not None else \
                [w.points(None, None, r) for r in task.routes_ll]
            if len(routes) < len(task.robots):
                raise UserError(f"tasks[{k}].routes: {len(routes)} routes for {len(task.robots)} robots")
            starts = np.array([w.initial_pose(self.scenario.robots[self.index[r]])[0][:2] for r in task.robots])
            cost = np.array([[np.linalg.norm(s - r[0, :2]) for r in routes] for s in starts])
            _, assign = linear_sum_assignment(cost)
        for rid, j in zip(task.robots, assign):
            route = routes[j]
            start = w.initial_pose(self.scenario.robots[self.index[rid]])[0]
            if task.return_to_start:
                route = np.vstack([route, start[None]])
            rt = T.RouteTask(rid, route, task.speed, tolerance=task.tolerance_m, corner_radius=task.corner_radius_m,
                             **common)
            rt.kind = "patrol"
            rt.team = tuple(task.robots)
            self.queues[rid].append(rt)

    def _build_guidance(self):
        sc = self.scenario
        params = []
        for spec in sc.robots:
            speeds = [getattr(t, "speed", 0.0) for t in self.queues[spec.id]] + [0.0]
            base = {"v_lim_xy": max(1.5, 1.25 * max(speeds))}
            base.update(spec.guidance)
            try:
                params.append(pf.PotentialFieldParams(**base))
            except TypeError as exc:
                raise UserError(f"robots.{spec.id}.guidance: {exc}") from None
            except UserError as exc:
                raise UserError(f"robots.{spec.id}.guidance: {exc}") from None
        exclude = set()
        for rid, queue in self.queues.items():
            for t in queue:
                if isinstance(t, T.TrackTask):
                    exclude.add((self.index[rid], self.index[t.target_id]))
        search = "brute" if len(self.ids) <= ALL_PAIRS_UP_TO else "kdtree"
        kinds = [spec.kind_info for spec in sc.robots]
        self.planar = np.array([k.planar for k in kinds], dtype=bool)
        self.flies = np.array([k.flies for k in kinds], dtype=bool)
        smooth = [k.controller(spec.controller).smooth_reference for k, spec in zip(kinds, sc.robots)]
        self.guidance = pf.PotentialFieldGuidance(params, self.planar, self.radii, exclude_pairs=sorted(exclude),
                                                  neighbour_search=search, smooth_reference=smooth)
        self.excluded = exclude

    def _build_safety(self):
        """The safety layer under the field (sim.safety_layer), unless the scenario turns it off."""
        from swarmgnc.sim.safety_layer import AltitudeLayers, GroundHold, SafetyLayer, safety_params

        sc = self.scenario
        self.ground_z = float(sc.world.ground_z_m)
        params = safety_params(dict(sc.safety))
        self.safety = None
        self.hook = GroundHold(len(self.ids), self.planar)  # the field alone: only the ground hold
        if params.enabled:
            self.safety = self.hook = SafetyLayer(params, self.guidance, self.radii,
                                                  [r.state_source for r in sc.robots], self.dt, ground_z=self.ground_z,
                                                  turn_radii=self._turn_radii)
            self.layers = AltitudeLayers(len(self.ids))
            self.team.allow_reverse()

    def _build_planner(self):
        """A global route past the world's static obstacles for every route task (guidance.route_planner):
        legs that would cross an obstacle become detours, planned from where the robot is when the task starts."""
        from swarmgnc.guidance.route_planner import RoutePlanner

        self.planner = RoutePlanner.from_world(self.world)
        if not len(self.planner):
            return
        for i, rid in enumerate(self.ids):
            for tk in self.queues[rid]:
                self._plan_with(i, tk)
        for r in sorted(set(self.radii.tolist())):  # the graphs now, not during the run
            self.planner.graph(r + ROUTE_CLEARANCE_M)

    def _plan_with(self, i, tk):
        """Give robot i's route task the world's route planner (a no-op without static obstacles)."""
        if isinstance(tk, T.RouteTask) and len(self.planner):
            tk.planner, tk.radius, tk.clearance = self.planner, float(self.radii[i]), ROUTE_CLEARANCE_M
            tk.planar = bool(self.planar[i])

    def _build_batteries(self):
        """Each drone's pack from its preset (``vehicles.battery.PRESET_BATTERIES``; a default pack otherwise)."""
        from swarmgnc.vehicles.battery import PRESET_BATTERIES, Battery, BatteryParams

        self.battery_rows = np.flatnonzero(self.flies)
        presets = [self.scenario.robots[i].preset for i in self.battery_rows]
        self.battery = Battery([PRESET_BATTERIES.get(p, BatteryParams()) for p in presets])
        self._battery_level = np.zeros(len(self.battery_rows), dtype=np.int64)

    def _step_batteries(self, t, states):
        """Drain each drone's pack by its rotors' power over the tick; on a new warning level an event, and
        PX4's failsafe (COM_LOW_BAT_ACT = 3): critical → return to launch, emergency → land where it is."""
        from swarmgnc.vehicles.battery import LEVEL_CRITICAL, LEVEL_EMERGENCY, LEVEL_NAMES

        rows = self.battery_rows
        if not len(rows):
            return
        armed = states.armed[rows]
        level = self.battery.step(self.dt, self.team.rotor_shaft_power()[rows], armed)
        for j in np.flatnonzero(level > self._battery_level):
            i = int(rows[j])
            rid = self.ids[i]
            self.bus.publish_event(Event(t, rid, "battery", {
                "level": LEVEL_NAMES[level[j]], "remaining": float(self.battery.soc[j]),
                "voltage_v": float(self.battery.voltage[j])}))
            airborne = armed[j] and not states.landed[i] and not states.crashed[i]
            if not airborne:
                continue
            current = self._current[i]
            if level[j] == LEVEL_EMERGENCY and not isinstance(current, F.LandTask):
                self.replace_tasks(rid, [F.LandTask(rid, None, ground_z=self.ground_z)], t)
            elif level[j] == LEVEL_CRITICAL and not isinstance(current, (F.LandTask, F.ReturnToLaunchTask)):
                launch = self.world.initial_pose(self.scenario.robots[i])[0]
                self.replace_tasks(rid, [F.ReturnToLaunchTask(rid, launch, ground_z=self.ground_z)], t)
        self._battery_level = np.maximum(self._battery_level, level)

    # ------------------------------------------------------------------------------------ live commands
    def current_task(self, rid):
        """The task robot ``rid`` runs at this tick (None: none, it holds or stays on the ground)."""
        return self._current[self.index[rid]]

    def replace_tasks(self, rid, tasks, t):
        """End robot ``rid``'s current and queued tasks (``task_done``, reason "replaced") and run ``tasks``
        instead, from this tick on: how a live command (a ground station's) acts, through the same tasks,
        guidance and safety layer as a scenario's own. Call it from ``tick_hook``."""
        i = self.index[rid]
        for tk in self.queues[rid]:
            tk.finish(t, self.bus.publish_event, reason="replaced")
        self._finished.setdefault(rid, []).extend(self.queues[rid])
        self.queues[rid] = list(tasks)
        for tk in tasks:
            self._plan_with(i, tk)
        self._due.add(i)
        self._tasks_changed = True

    def take_back(self, rid, tasks, t):
        """``replace_tasks`` with tasks robot ``rid`` had and that were ended early (a companion vehicle whose
        link came back): they leave its finished ones and start afresh, from their beginning."""
        kept = {id(tk) for tk in tasks}
        self._finished[rid] = [tk for tk in self._finished.get(rid, []) if id(tk) not in kept]
        for tk in tasks:
            tk.done, tk.done_t, tk.started, tk.started_t = False, None, False, None
        self.replace_tasks(rid, tasks, t)

    def insert_task(self, rid, task, after=None):
        """Run ``task`` after robot ``rid``'s task ``after`` (default: its current one) (mission.reassign)."""
        i = self.index[rid]
        queue = self.queues[rid]
        after = self._current[i] if after is None else after
        at = queue.index(after) + 1 if after is not None and after in queue else 0
        queue.insert(at, task)
        self._plan_with(i, task)
        self._due.add(i)
        self._tasks_changed = True

    def robot_lost(self, rid, t, states, **info):
        """Robot ``rid``'s companion computer is gone: a ``robot_lost`` event (``info``: how it was detected), its
        remaining survey lanes and patrol route to its teammates (mission.reassign), and its body on the
        autopilot's failsafe (mission.failsafe: hold, then land; a ground robot stops), out of the safety
        layer's responders."""
        from swarmgnc.mission import failsafe

        self._lose(rid, t, states, "robot_lost", info, failsafe.CompanionLossTask(
            rid, failsafe.CompanionLoss.of(self.scenario), flies=bool(self.flies[self.index[rid]]),
            ground_z=self.ground_z))

    def link_lost(self, rid, t, states, **info):
        """Robot ``rid`` and the coordinator have heard nothing of each other for ``link_loss.timeout_s``: a
        ``link_lost`` event, its remaining work to its teammates (mission.reassign), and on its own computer the
        link-loss failsafe (mission.failsafe.LinkLossTask: hold, then return and land); its guidance and
        safety layer still run, so it stays a responder."""
        self._lose(rid, t, states, "link_lost", dict(info, failsafe="link_loss"), self.link_loss_task(rid))

    def link_loss_task(self, rid):
        """Robot ``rid``'s link-loss failsafe (mission.failsafe.LinkLossTask), home at its launch point; the
        engine's and a real-time robot process's (net.link_loss.LinkWatch)."""
        from swarmgnc.mission import failsafe

        i = self.index[rid]
        home = self.world.initial_pose(self.scenario.robots[i])[0]
        return failsafe.LinkLossTask(rid, home, self.link_loss, flies=bool(self.flies[i]), ground_z=self.ground_z)

    def _lose(self, rid, t, states, kind, info, failsafe_task):
        from swarmgnc.mission import reassign

        if rid in self.lost:
            return
        i = self.index[rid]
        self.lost[rid] = dict(info, t=round(float(t), 6))
        self.bus.publish_event(Event(t, rid, kind, dict(info)))
        self.lost[rid]["reassigned"] = reassign.reassign(self, rid, t, states)
        for tk in self.queues[rid]:
            tk.finish(t, self.bus.publish_event, reason=kind)
        self._finished.setdefault(rid, []).extend(self.queues[rid])
        self.queues[rid] = [failsafe_task]
        self._due.add(i)
        self._tasks_changed = True

    def robot_rejoined(self, rid, t, **info):
        """Robot ``rid``'s companion is back (a restarted process: net.failover): a ``robot_rejoined`` event; it
        flies again with its own guidance and safety layer. Its work stays where it went: it finishes its
        failsafe (a drone holding lands, one landed stays there)."""
        if rid not in self.lost or "rejoined_t" in self.lost[rid]:
            return
        self.lost[rid].update(info, rejoined_t=round(float(t), 6))
        self.bus.publish_event(Event(t, rid, "robot_rejoined", dict(info)))

    def _inject_faults(self, t, states):
        """The scenario's faults whose time has come (``swarmgnc run``)."""
        while self.faults_due and self.faults_due[0][0] <= t + 1e-9:
            _, rid, fault = self.faults_due.pop(0)
            lose = self.link_lost if fault.type == "link_lost" else self.robot_lost
            lose(rid, t, states, at_s=fault.at_s, detected_after_s=round(t - fault.at_s, 6), by="scenario fault")

    def _watch_progress(self, t, states):
        """Each route task's progress watchdog (deadlock → back off and replan → blocked)."""
        # held back by something: the field's repulsion or the safety layer, at the last tick
        constrained = self._rep_active.copy()
        if self.safety is not None:
            constrained |= self.safety.constrained()
        for i, tk in self._watched:
            if tk.needs_progress(t):
                tk.note_progress(t, states.message(i), constrained=bool(constrained[i]), emit=self._emit)

    # ------------------------------------------------------------------------------------ running
    def _on_event(self, event: Event):
        self.events.append(event)
        self.sink.write_event(event)

    def _current_task(self, rid, t, me):
        queue = self.queues[rid]
        while queue:
            task = queue[0]
            if task.done or (task.until_s is not None and t >= task.until_s):
                if not task.done:
                    task.finish(t, self.bus.publish_event, reason="until_s")
                self._finished.setdefault(rid, []).append(queue.pop(0))
                continue
            if t < task.start_s:
                return None
            if not task.started:
                if not me.nav_ready:
                    self._waiting_nav.add(self.index[rid])
                    return None  # holds (or stays on the ground) until its navigation is ready
                self._waiting_nav.discard(self.index[rid])
                task.start(t, me)
                self.bus.publish_event(Event(t, rid, "task_start", {"task": task.kind}))
            return task
        return None

    def _emit(self, event: Event) -> None:
        """Tasks' events go to the bus; a finished task makes its robot pick its next one next tick."""
        self.bus.publish_event(event)
        if event.kind == "task_done":
            self._due.add(self.index[event.robot_id])
            self._tasks_changed = True

    def _refresh_tasks(self, t, states: StateEstimates):
        """Update the current task of the robots that are due (a task ended, or a start or end time came)."""
        due = self._due | self._waiting_nav | set(np.flatnonzero(self._next_check <= t + 1e-9).tolist())
        self._due = set()
        for i in sorted(due):
            rid = self.ids[i]
            task = self._current_task(rid, t, states.message(i))
            self._current[i] = task
            queue = self.queues[rid]
            if task is not None:
                self._next_check[i] = task.until_s if task.until_s is not None else np.inf
            elif queue:
                self._next_check[i] = queue[0].start_s  # waiting for its start time
            else:
                self._next_check[i] = np.inf
            self._tasks_changed = True
        if self._tasks_changed:
            self._tasks_changed = False
            self._group_tasks()

    def _group_tasks(self):
        """Robots by how their target is computed: holding, a route task (batched), or any other task."""
        current = self._current
        has_task = np.array([task is not None for task in current], dtype=bool)
        batched = np.array([task is not None and T.batchable(task) for task in current], dtype=bool)
        self._idle = np.flatnonzero(~has_task)
        self._routed = np.flatnonzero(batched)
        self._route_tasks = [current[i] for i in self._routed]
        self._single = np.flatnonzero(has_task & ~batched).tolist()
        # the tasks with a progress watchdog, and the robots whose task decides arming and the ground mode
        # (a flight task): found once per change of tasks, not per tick and robot
        # (a route task without a planner never has anything to watch or report: its needs_progress stays False)
        self._watched = [(i, current[i]) for i in self._routed.tolist() + self._single
                         if hasattr(current[i], "needs_progress")
                         and (getattr(current[i], "planner", None) is not None or current[i].needs_progress(-math.inf))]
        self._flight_rows = [i for i, task in enumerate(current) if getattr(task, "ground_mode", None) is not None
                             or getattr(task, "wants_armed", None) is not None]
        self._hold[has_task] = np.nan  # a robot with a task forgets where it held
        self._finite_left = self._count_finite_left()

    def _count_finite_left(self) -> int:
        """Tasks that can complete and have not (what mission completion waits for)."""
        return sum(1 for rid in self.ids for tk in self.queues[rid] if tk.finite and not tk.done)

    def _targets(self, t, states: StateEstimates):
        """(p_tar, v_tar) of every robot for this tick."""
        n = len(self.ids)
        p_est = states.position
        p_tar = np.array(p_est)
        v_tar = np.zeros((n, 3))
        if len(self._idle):
            idle = self._idle
            new = idle[np.isnan(self._hold[idle, 0])]  # robots that just became idle hold where they are
            self._hold[new] = p_est[new]
            p_tar[idle] = self._hold[idle]
        if len(self._routed):
            pt, vt = self._route_batch.targets(self._route_tasks, t, self.dt, p_est[self._routed], self._emit)
            p_tar[self._routed] = pt
            v_tar[self._routed] = vt
        if self._single:
            view = states.mapping()
            for i in self._single:
                rid = self.ids[i]
                p_tar[i], v_tar[i] = self._current[i].target(t, self.dt, view[rid], view, self._emit)
        return p_tar, v_tar

    def run(self, progress: bool = False) -> RunRecord:
        n = len(self.ids)
        self._finished = {}
        self._hold = np.full((n, 3), np.nan)  # where each idle robot holds (NaN: not holding)
        self._current = [None] * n
        self._route_ends, self._route_ends_of = np.full((n, 2), np.nan), [None] * n  # (_goal_distance)
        self._next_check = np.zeros(n)  # every robot picks its first task at t = 0
        self._due = set()
        self._waiting_nav = set()
        self._tasks_changed = True
        self._route_batch = T.RouteBatch()
        self._nav_ready_seen = np.zeros(n, dtype=bool)
        self._crashed_seen = np.zeros(n, dtype=bool)
        self.crashes = 0
        self._below_seen = np.zeros(n, dtype=bool)
        self.below_ground = 0
        self._rep_active = np.zeros(n, dtype=bool)
        decimated = self._bound_record(n)
        rec_n = self.n_ticks // self.log_every + 1
        buf = {key: np.full((rec_n, n, 3), np.nan) for key in ("p", "v", "p_ref", "v_ref", "p_est", "p_tar", "v_tar")}
        buf_q = np.full((rec_n, n, 4), np.nan)
        rec_t = np.full(rec_n, np.nan)
        rep = np.zeros((rec_n, n), dtype=bool)
        sep_t, sep_min = [], []
        self.min_clear_robot = np.full(n, np.inf)
        self.min_clear_obstacle = np.full(n, np.inf)
        self.repulsion_time = np.zeros(n)
        rep_prev = np.zeros(n, dtype=bool)
        emerg_prev = np.zeros(n, dtype=bool)
        in_contact = set()
        self.collisions = 0
        self.obstacle_collisions = 0
        self._obstacle_contact = np.zeros(n, dtype=bool)
        obstacle_tracks = {o["id"]: [] for o in self.world.obstacle_specs}
        self.sink.start(self.scenario.name, self.seed,
                        {rid: {"kind": self.kinds[i], "radius": float(self.radii[i])} for i, rid in enumerate(self.ids)},
                        [dict(o, position=o["centre"]) for o in self.world.obstacle_specs])
        if hasattr(self.sink, "write_static_scene"):
            planned = {rid: tk.raw_waypoints for rid in self.ids for tk in self.queues[rid]
                       if isinstance(tk, T.RouteTask) and tk.kind != "goto"}
            self.sink.write_static_scene(planned, [np.array(a.exterior.coords)[:-1] for a, _ in self.surveys])
        if decimated is not None:
            self.bus.publish_event(decimated)
        writes_states = type(self.sink).write_states is not RunSink.write_states
        bar = None
        k_rec = 0
        self.interrupted = False
        self.completed = False
        done_at = None
        t = 0.0
        ids = tuple(self.ids)
        # on a cold kernel cache the first tick compiles for a minute, before the progress bar can show
        first_tick = contextlib.ExitStack()
        first_tick.enter_context(compile_notice(progress))
        try:
            for k in range(self.n_ticks + 1):
                t = k * self.dt
                self._t = t
                self.bus.publish_states(self.team.estimates(t))
                states = self.bus.state_batch()
                if self.tick_hook is not None:
                    self.tick_hook(self, t, states)
                if self.faults_due:
                    self._inject_faults(t, states)
                self._refresh_tasks(t, states)
                p_tar, v_tar = self._targets(t, states)
                if self.safety is not None:
                    on_route = np.zeros(n, dtype=bool)
                    on_route[self._routed] = True
                    self.layers.apply(states.position, p_tar, v_tar, on_route & self.flies, self.dt,
                                      goal_m=lambda rows: self._goal_distance(states.position, rows))
                self._watch_progress(t, states)
                p_est = states.position
                obstacles, obstacle_pos = self.world.obstacles_at(t)
                self._flight_status(t, states)
                hold = self.flies & ~states.armed  # disarmed: at rest
                responsive, ground_mode = self._safety_inputs(states)
                # what the team's guidance takes besides the estimates (a networked robot gets them: net.processes)
                self.guidance_inputs = (p_tar.copy(), v_tar.copy(), hold, responsive, ground_mode)
                out = self.team_guidance(states, p_tar, v_tar, obstacles, hold, responsive, ground_mode)
                self.bus.publish_references(References(ids, t, out.p_ref, out.v_ref, out.a_ref, out.a_cmd, out.psi_d,
                                                       out.omega_d))
                self.team.apply(self.bus.references())
                # truth, for the record and the safety metrics only
                p_true, v_true, q_true = self.team.truth()
                self._separation(t, p_true, in_contact, sep_t, sep_min)
                self._below_ground(t, p_true)
                self._obstacle_clearance(p_true, obstacle_pos)
                active = out.repulsion_active
                self._rep_active = active
                self.repulsion_time += active * self.dt
                for i in np.flatnonzero(active != rep_prev):
                    kind = "repulsion_start" if active[i] else "repulsion_end"
                    self.bus.publish_event(Event(t, self.ids[i], kind, {}))
                for i in np.flatnonzero(out.emergency & ~emerg_prev):
                    self.bus.publish_event(Event(t, self.ids[i], "emergency", {"min_clearance_m": float(out.min_clearance[i])}))
                rep_prev, emerg_prev = active.copy(), out.emergency.copy()
                if k % self.log_every == 0 and k_rec < rec_n:
                    rec_t[k_rec] = t
                    buf["p"][k_rec] = p_true
                    buf["v"][k_rec] = v_true
                    buf_q[k_rec] = q_true
                    buf["p_ref"][k_rec] = out.p_ref
                    buf["v_ref"][k_rec] = out.v_ref
                    buf["p_est"][k_rec] = p_est
                    buf["p_tar"][k_rec] = p_tar
                    buf["v_tar"][k_rec] = v_tar
                    rep[k_rec] = active
                    for oid, pos in obstacle_pos.items():
                        obstacle_tracks[oid].append(pos)
                    if writes_states:
                        self.sink.write_states(t, {rid: {"p": p_true[i], "v": v_true[i], "q": q_true[i],
                                                         "p_ref": out.p_ref[i], "v_ref": out.v_ref[i],
                                                         "p_est": p_est[i]} for i, rid in enumerate(self.ids)})
                    if obstacle_pos:
                        self.sink.write_obstacles(t, obstacle_pos)
                    k_rec += 1
                if self._tasks_changed:  # a task finished during this tick
                    self._finite_left = self._count_finite_left()
                if self._finite_left == 0 and self._has_finite:
                    if done_at is None:
                        done_at = t
                        self.completed = True
                        self.bus.publish_event(Event(t, "", "mission_complete", {}))
                    if self.scenario.run.stop_when_done and t >= done_at + 1.0:
                        break
                if k == self.n_ticks:
                    break
                self.team.advance()
                self._step_batteries(t, states)
                if k == 0:
                    first_tick.close()
                    if progress:  # from here, so that its rate and time left do not count the compiling
                        from tqdm import tqdm

                        bar = tqdm(total=self.n_ticks * self.dt, unit="sim s", delay=1.0, leave=False,
                                   bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} sim s [{elapsed}<{remaining}]")
                if bar is not None and k % 50 == 0:
                    bar.update(50 * self.dt)
        except (KeyboardInterrupt, SystemError) as exc:
            if not is_interrupt(exc):
                raise
            self.interrupted = True
        finally:
            first_tick.close()
            if bar is not None:
                bar.close()
        self.end_t = t
        self.done_at = done_at
        m = k_rec
        record = RunRecord(scenario=self.scenario.name, seed=self.seed, description=self.scenario.description,
                           interrupted=self.interrupted, completed=self.completed)
        for i, rid in enumerate(self.ids):
            record.robots[rid] = RobotTrack(
                robot_id=rid, kind=self.kinds[i], radius=float(self.radii[i]), t=rec_t[:m].copy(), p=buf["p"][:m, i].copy(),
                v=buf["v"][:m, i].copy(), q=buf_q[:m, i].copy(), p_ref=buf["p_ref"][:m, i].copy(),
                v_ref=buf["v_ref"][:m, i].copy(), p_est=buf["p_est"][:m, i].copy(), repulsion=rep[:m, i].copy(),
                task=",".join(tk.kind for tk in self._all_tasks(rid)))
        self.targets = {rid: (buf["p_tar"][:m, i].copy(), buf["v_tar"][:m, i].copy()) for i, rid in enumerate(self.ids)}
        for o in self.world.obstacle_specs:
            track = np.array(obstacle_tracks[o["id"]]) if obstacle_tracks[o["id"]] else np.zeros((0, 3))
            record.obstacles.append(ObstacleTrack(o["id"], o["shape"], o["size"], o["height"], rec_t[:len(track)].copy(),
                                                  track))
        for rid in self.ids:
            for tk in self._all_tasks(rid):
                if isinstance(tk, T.SurveyTask):
                    record.photos += [Photo(tp, rid, tuple(pp), fp) for tp, pp, fp in tk.photos]
                pts = tk.route_points()
                if pts is not None and tk.kind != "goto":
                    record.planned_routes[rid] = pts
        record.survey_areas = [np.array(area.exterior.coords)[:-1] for area, _ in self.surveys]
        n_sep = min(len(sep_t), len(sep_min))  # a Ctrl-C between the two appends leaves one longer
        record.separation_t = np.array(sep_t[:n_sep])
        record.min_separation = np.array(sep_min[:n_sep])
        record.events = list(self.events)
        return record

    def _flight_status(self, t, states):
        """nav_ready and crash events (once each), crashed robots out of the mission, and arming from the tasks."""
        ready = states.nav_ready
        for i in np.flatnonzero(ready & ~self._nav_ready_seen):
            self.bus.publish_event(Event(t, self.ids[i], "nav_ready", {"after_s": round(t, 3)}))
        self._nav_ready_seen |= ready
        crashed = states.crashed
        for i in np.flatnonzero(crashed & ~self._crashed_seen):
            self.crashes += 1
            info = self.team.status()["crash_info"].get(self.ids[i], {})
            self.bus.publish_event(Event(t, self.ids[i], "crash", {k: (v.tolist() if hasattr(v, "tolist") else v)
                                                                    for k, v in dict(info).items()}))
            rid = self.ids[i]
            for task in self.queues[rid]:
                if not task.done:
                    task.finish(t, self.bus.publish_event, reason="crashed")
            self._due.add(i)
            self._tasks_changed = True
        self._crashed_seen |= crashed
        want = F.armed_wanted(self._current, states.armed, states.landed, rows=self._flight_rows)
        for i in np.flatnonzero((want != states.armed) & ~crashed & self.flies):
            self.team.set_armed(int(i), bool(want[i]))
            self.bus.publish_event(Event(t, self.ids[i], "armed" if want[i] else "disarmed", {}))

    def _goal_distance(self, p, rows):
        """Horizontal distance from robots ``rows`` to the end of each one's current route task (inf without one)."""
        ends, seen = self._route_ends, self._route_ends_of
        for i in rows.tolist():  # the end (x, y) of each robot's route, looked up again when its route changes
            task = self._current[i]
            route = None if task is None else getattr(task, "route", None)
            if route is not seen[i]:
                seen[i] = route
                ends[i] = np.nan if route is None or route.closed else route.points[-1, :2]
        d = np.hypot(p[rows, 0] - ends[rows, 0], p[rows, 1] - ends[rows, 1])
        d[np.isnan(d)] = np.inf
        return d

    def _safety_inputs(self, states):
        """Who responds to the safety layer this tick, and each robot's ground mode (from its task)."""
        responsive = ~states.crashed & states.armed & ~states.landed
        for rid, info in self.lost.items():  # its autopilot flies it alone: the others keep clear of it
            if "rejoined_t" not in info and info.get("failsafe") != "link_loss":
                responsive[self.index[rid]] = False
        ground_mode = np.asarray(F.ground_modes(self._current, states.armed, states.landed, self.planar,
                                                rows=self._flight_rows), dtype=np.int8)
        return responsive, ground_mode

    def team_guidance(self, states, p_tar, v_tar, obstacles, hold, responsive, ground_mode):
        """One tick of the team's guidance (potential field and safety layer) on the estimates ``states``
        (position, velocity, attitude) and the tasks' targets: the robots ``hold`` at rest, the ``responsive``
        ones, each one's ground mode. Its state changes only here, so processes that call it with the same
        inputs every tick compute the same references (a robot process keeps its row: net.processes)."""
        self.guidance.hold_references(hold, states.position)
        layer = self.hook
        layer.obstacles = obstacles
        layer.responsive = responsive
        q = states.attitude  # a ground robot's attitude is its heading: (cos ψ/2, 0, 0, sin ψ/2)
        layer.heading = np.where(self.planar, 2.0 * np.arctan2(q[:, 3], q[:, 0]), np.nan)
        layer.ground_mode = ground_mode
        return self.guidance.step(pf.RobotStates(states.position, states.velocity), pf.Targets(p_tar, v_tar),
                                  obstacles, self.dt, safety=self.hook)

    # bytes per robot per record row: seven 3-vectors and a quaternion (float64) and a flag
    RECORD_ROW_BYTES = (7 * 3 + 4) * 8 + 1

    def _bound_record(self, n: int) -> Event | None:
        """Decimate the record so that it fits in ``run.record_mb`` (the record is preallocated); returns the
        event that says so, if it had to."""
        run = self.scenario.run
        self.log_every = run.guidance_hz // run.log_hz
        budget = run.record_mb * 1e6
        need = (self.n_ticks // self.log_every + 1) * n * self.RECORD_ROW_BYTES
        if need > budget:
            factor = math.ceil(need / budget)
            self.log_every *= factor
            return Event(0.0, "", "record_decimated", {
                "log_hz": run.guidance_hz / self.log_every, "requested_log_hz": run.log_hz,
                "record_mb": run.record_mb, "needed_mb": round(need / 1e6, 1)})
        return None

    @property
    def _has_finite(self) -> bool:
        return any(tk.finite for rid in self.ids for tk in self._all_tasks(rid))

    def _all_tasks(self, rid):
        return self._finished.get(rid, []) + self.queues[rid]

    def _separation(self, t, p, in_contact, sep_t, sep_min):
        """Clearances between robots (``sim.separation``: a grid, N log N at worst) and collision events."""
        if len(p) < 2:
            return
        clear, pairs = clearances(p, self.radii, self.excluded)
        self.min_clear_robot = np.minimum(self.min_clear_robot, clear)
        sep_t.append(t)
        sep_min.append(float(np.min(clear)))
        touching = set(pairs)
        for a, b in touching - in_contact:
            self.collisions += 1
            self.bus.publish_event(Event(t, self.ids[a], "collision", {"with": self.ids[b],
                                                                      "distance_m": float(np.linalg.norm(p[a] - p[b]))}))
        in_contact.clear()
        in_contact.update(touching)

    def _below_ground(self, t, p):
        """Bodies below the ground (the plant never lets one go there: an event if it ever did)."""
        below = p[:, 2] > self.ground_z + BELOW_GROUND_TOLERANCE_M
        for i in np.flatnonzero(below & ~self._below_seen):
            self.below_ground += 1
            self.bus.publish_event(Event(t, self.ids[i], "below_ground", {"depth_m": float(p[i, 2] - self.ground_z)}))
        self._below_seen |= below

    def _obstacle_clearance(self, p, obstacle_pos):
        if not self.world.obstacle_specs:
            return
        clear = self.world.clearances(p, self.radii)
        self.min_clear_obstacle = np.minimum(self.min_clear_obstacle, clear)
        touching = clear < 0.0
        for i in np.flatnonzero(touching & ~self._obstacle_contact):
            self.obstacle_collisions += 1
            self.bus.publish_event(Event(self._t, self.ids[i], "collision", {"with": "obstacle",
                                                                            "clearance_m": float(clear[i])}))
        self._obstacle_contact = touching
