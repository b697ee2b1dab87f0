"""``swarmgnc run``, ``swarmgnc validate`` and ``swarmgnc scenarios``."""

from __future__ import annotations

import contextlib
import json
import sys
import time
from pathlib import Path

from swarmgnc.core.errors import UserError
from swarmgnc.core.serialize import json_safe


EXIT_HELP = """exit status:
  0    success: every task completed, no collision, no crash, no robot below ground or blocked
  2    bad input (a scenario or option refused before anything ran)
  3    unsafe: a robot-robot or robot-obstacle collision, a crash, or a robot below the ground
  4    failed: the mission did not complete, or a robot was blocked (and nothing unsafe happened)
  130  interrupted (Ctrl-C); log.mcap holds what ran"""


def add_commands(sub) -> None:
    from swarmgnc.core.argtypes import nonnegative_int, positive_float, positive_int

    import argparse

    p = sub.add_parser("run", help="run a mission scenario (a shipped NAME or a FILE) and write its outputs",
                       description="Run a mission scenario and write metrics.json, summary.md, figures, "
                                   "report.html and log.mcap into the output folder.",
                       epilog=EXIT_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", metavar="NAME|FILE", help="a shipped scenario (see `swarmgnc scenarios`) or a YAML file")
    p.add_argument("--out", default=None, help="output folder (default: runs/<scenario name>)")
    p.add_argument("--seed", type=nonnegative_int, default=None, help="random seed (default: the scenario's)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary on the terminal")
    p.add_argument("--threads", type=positive_int, default=1,
                   help="threads for the robots' fast loops (default 1; results are the same for any count)")
    p.add_argument("--duration", type=positive_float, default=None,
                   help="simulated seconds to run (default: the scenario's; with --mavlink, an hour at least)")
    m = p.add_argument_group("MAVLink (docs/mavlink.md)")
    m.add_argument("--mavlink", action="store_true",
                   help="run paced to the wall clock, every drone a PX4-like MAVLink 2 vehicle (SITL ports)")
    m.add_argument("--mavlink-link", choices=["api", "gcs"], default="api",
                   help="api: MAVSDK / offboard ports (14580+i -> 14540+i); gcs: QGroundControl (18570+i -> 14550)")
    m.add_argument("--speed", type=positive_float, default=None,
                   help="real-time factor of a --mavlink run or of a run with a bound robot (default 1)")
    m.add_argument("--mavlink-port-base", type=nonnegative_int, default=None,
                   help="drone i binds UDP port BASE+i (0: any free port) instead of the SITL layout")
    m.add_argument("--mavlink-remote-base", type=positive_int, default=None,
                   help="drone i sends to 127.0.0.1:BASE+i until a ground station speaks (instead of the SITL layout)")
    m.add_argument("--mavlink-passphrase", default=None,
                   help="MAVLink 2 signing with key SHA-256(passphrase): unsigned commands are ignored, telemetry is signed")
    p.set_defaults(handler=run_cli)

    v = sub.add_parser("validate", help="check a scenario file without running it",
                       description="Check a scenario: schema, references between robots and tasks, rates, presets.")
    v.add_argument("scenario", metavar="NAME|FILE")
    v.set_defaults(handler=validate_cli)

    s = sub.add_parser("scenarios", help="list the shipped scenarios", description="List the shipped scenarios.")
    s.set_defaults(handler=scenarios_cli)

    k = sub.add_parser("kinds", help="list the robot kinds, their presets, controllers and state sources",
                       description="List the registered robot kinds (swarmgnc.robot_kinds) as a Markdown table.")
    k.set_defaults(handler=kinds_cli)

    from swarmgnc.net.process_options import add_process_options

    c = sub.add_parser("coordinator", help="the mission: tasks, guidance, events, the run folder (Zenoh, lockstep)",
                       description="Run a scenario's mission against its simulator and robot processes and write "
                                   "the run folder of `swarmgnc run` (docs/network.md, Processes).")
    c.add_argument("scenario", metavar="NAME|FILE")
    c.add_argument("--out", default=None, help="output folder (default: runs/<scenario name>)")
    c.add_argument("--quiet", action="store_true")
    add_process_options(c)
    from swarmgnc.net.realtime_options import add_realtime_options

    add_realtime_options(c, impairments=False)
    c.set_defaults(handler=coordinator_cli)


def run_scenario(scenario, out_dir: Path, seed: int | None = None, progress: bool = False, threads: int = 1,
                 attach=None, team_class=None):
    """Run a validated scenario and write every output; returns (record, metrics, files). ``attach(engine)``,
    if given, is called before the run and returns its ``tick_hook`` (an object with ``close()``);
    ``team_class``: the engine's team (default ``sim.agents.Team``)."""
    from swarmgnc.core.jit import compile_notice
    from swarmgnc.core.paths import prepare_out_dir
    from swarmgnc.io.mcap_log import McapSink
    from swarmgnc.io.mission_figures import write_figures
    from swarmgnc.io.report import write_report, write_summary
    from swarmgnc.mission import metrics as mission_metrics
    from swarmgnc.sim import warmup
    from swarmgnc.sim.engine import MissionEngine

    prepare_out_dir(out_dir)
    with compile_notice(progress):
        extra = {} if team_class is None else {"team_class": team_class}
        engine = MissionEngine(scenario, seed=seed, threads=threads, **extra)
        warmup.precompile(engine)  # a cold cache: compiled on two cores
    # states at 25 Hz are smooth in Foxglove and cost half of the guidance rate's messages
    sink = McapSink(out_dir / "log.mcap", rate_hz=min(25.0, scenario.run.log_hz))
    engine.sink = sink
    hook = None
    try:
        if attach is not None:
            hook = engine.tick_hook = attach(engine)
        record = engine.run(progress=progress)
        payload = mission_metrics.compute(engine, record)
        record.metrics = payload
        (out_dir / "metrics.json").write_text(json.dumps(json_safe(payload), indent=2) + "\n")
        sink.finish(metrics=json_safe(payload), interrupted=record.interrupted)
    finally:
        sink.finish()
        if hook is not None:
            hook.close()
    figures = write_figures(record, out_dir)
    files = [out_dir / "metrics.json", write_summary(record, out_dir), write_report(record, out_dir, figures),
             out_dir / "log.mcap", *figures]
    return record, payload, files


def coordinator_cli(args) -> int:
    """``swarmgnc coordinator``: the mission of a networked run (net.processes) and its run folder."""
    from swarmgnc.core.paths import prepare_out_dir
    from swarmgnc.net.processes import CoordinatorLink, NetTeam, scenario_for

    sc = scenario_for(args.scenario, args.duration)
    out = prepare_out_dir(args.out if args.out is not None else Path("runs") / sc.name)
    record, payload, files = run_scenario(sc, out, seed=args.seed, team_class=NetTeam,
                                          attach=lambda engine: CoordinatorLink(engine, args))
    if not args.quiet:
        print(f"{sc.name}: {payload['outcome']['headline']}")
        print("wrote " + ", ".join(str(f) for f in files))
    return 130 if record.interrupted else int(payload["outcome"]["exit_status"])  # as `swarmgnc run`


def run_cli(args) -> int:
    from swarmgnc.core.paths import prepare_out_dir
    from swarmgnc.mission.schema import load_scenario

    scenario = load_scenario(args.scenario)
    attach = _companion_attach(args, scenario) or _mavlink_attach(args)
    if attach is not None and args.mavlink:
        from swarmgnc.mavlink.sim_run import prepare_scenario

        scenario = prepare_scenario(scenario, args.duration)
    elif args.duration is not None:
        scenario = scenario.model_copy(update={"run": scenario.run.model_copy(update={"duration_s": args.duration})})
    out_dir = prepare_out_dir(args.out if args.out is not None else Path("runs") / scenario.name)
    t0 = time.perf_counter()
    with _naming(args.scenario), _terminate_as_interrupt(attach is not None):
        record, payload, files = run_scenario(scenario, out_dir, seed=args.seed,
                                               progress=not args.quiet and attach is None, threads=args.threads,
                                               attach=attach)
    wall = time.perf_counter() - t0
    verdict = payload["outcome"]
    if args.quiet and not verdict["success"] and not record.interrupted:
        # said even with --quiet, so that a script learns why the status is not 0
        sys.stderr.write(f"swarmgnc: {scenario.name}: {verdict['headline']}\n")
    if not args.quiet:
        print(f"{scenario.name}: {verdict['headline']}")
        m = payload["mission"]
        status = "interrupted" if m["interrupted"] else ("completed" if m["completed"] else "not completed")
        print(f"{scenario.name}: {status} in {m['mission_time_s']:.1f} s of mission time "
              f"({m['simulated_s']:.1f} s simulated, {wall:.1f} s wall); collisions {m['collisions']}, "
              f"min separation {_fmt(m['min_separation_m'])} m, photos {m['photos']}"
              + (f", coverage {m['coverage_fraction']:.3f}" if "coverage_fraction" in m else "")
              + (f" (paper: {m['paper_mission_time_s']:g} s" + (f", {m['paper_photos']:g} photos" if "paper_photos" in m else "")
                 + ")" if "paper_mission_time_s" in m else ""))
        for rid, r in payload["robots"].items():
            bits = [f"{r['kind']:9}", f"{r['distance_m']:8.1f} m"]
            for key, label in (("mse_xy", "MSE_xy"), ("mse_z", "MSE_z"), ("mse_vxy", "MSE_vxy")):
                if r.get(key) is not None:
                    paper = r.get("paper_" + key)
                    bits.append(f"{label} {r[key]:.3f}" + (f" (paper {paper:g})" if paper is not None else ""))
            if r.get("mission_time_s") is not None:
                paper = r.get("paper_mission_time_s")
                bits.append(f"done at {r['mission_time_s']:.1f} s" + (f" (paper {paper:g} s)" if paper else ""))
            bits.append(f"repulsion {r['repulsion_active_s']:.1f} s")
            print(f"  {rid:12} " + "  ".join(bits))
        print("wrote " + ", ".join(str(f) for f in files))
    if record.interrupted:
        sys.stderr.write(f"swarmgnc: interrupted at t = {record.robots[next(iter(record.robots))].t[-1]:.1f} s; "
                         f"{out_dir / 'log.mcap'} holds what ran\n")
        return 130
    return int(verdict["exit_status"])


def _companion_attach(args, scenario):
    """The tick hook factory of a run with robots bound to external vehicles (None when it has none): always
    paced to the wall clock, at ``--speed`` (default 1)."""
    bound = [spec.id for spec in scenario.robots if spec.link is not None]
    if not bound:
        return None
    if args.mavlink:
        raise UserError(f"robots.{bound[0]}.link: a run with a bound robot cannot also be a --mavlink run")
    try:
        from swarmgnc.mavlink.companion import CompanionRun
    except ModuleNotFoundError:
        raise UserError(f"robots.{bound[0]}.link needs pymavlink: pip install 'swarmgnc[mavlink]'") from None
    return lambda engine: CompanionRun(engine, speed=args.speed or 1.0)


def _mavlink_attach(args):
    """The engine → tick hook factory of a --mavlink run (None without --mavlink; its options alone: an error)."""
    if not args.mavlink:
        given = [name for name, v in (("--speed", args.speed), ("--mavlink-port-base", args.mavlink_port_base),
                                      ("--mavlink-remote-base", args.mavlink_remote_base),
                                      ("--mavlink-passphrase", args.mavlink_passphrase)) if v is not None]
        if given or args.mavlink_link != "api":
            raise UserError(f"{(given or ['--mavlink-link'])[0]} needs --mavlink")
        return None
    try:
        import pymavlink  # noqa: F401
    except ModuleNotFoundError:
        raise UserError("--mavlink needs pymavlink: pip install 'swarmgnc[mavlink]'") from None
    from swarmgnc.mavlink.signing import key_from_passphrase
    from swarmgnc.mavlink.sim_run import MavlinkBridge

    key = None if args.mavlink_passphrase is None else key_from_passphrase(args.mavlink_passphrase)
    return lambda engine: MavlinkBridge(engine, link=args.mavlink_link, speed=args.speed or 1.0,
                                        port_base=args.mavlink_port_base, remote_base=args.mavlink_remote_base,
                                        signing_key=key)


@contextlib.contextmanager
def _terminate_as_interrupt(on: bool):
    """A live run is ended by its operator: SIGTERM then stops it as Ctrl-C does (outputs written, status 130)."""
    if not on:
        yield
        return
    import signal

    def stop(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


@contextlib.contextmanager
def _naming(source: str):
    """Prefix the scenario's file (or name) to an error the engine finds, as the schema's errors have it."""
    try:
        yield
    except UserError as exc:
        if str(exc).startswith(f"{source}:"):
            raise
        raise UserError(f"{source}: {exc}") from None


def _fmt(v):
    return "–" if v is None else f"{v:.3f}"


def validate_cli(args) -> int:
    from swarmgnc.mission.schema import load_scenario
    from swarmgnc.sim.engine import MissionEngine

    scenario = load_scenario(args.scenario)
    with _naming(args.scenario):
        MissionEngine(scenario)  # builds robots, plans surveys and patrols: catches what the schema cannot
    print(f"{args.scenario}: valid ({len(scenario.robots)} robots, {len(scenario.tasks)} tasks, "
          f"{scenario.run.duration_s:g} s)")
    return 0


def kinds_cli(args) -> int:
    from swarmgnc import robot_kinds

    print(robot_kinds.table())
    return 0


def scenarios_cli(args) -> int:
    import yaml

    from swarmgnc.mission.schema import shipped_scenarios

    for name, path in shipped_scenarios().items():
        try:
            desc = yaml.safe_load(path.read_text()).get("description", "")
        except Exception:  # a broken shipped file still gets listed
            desc = "(unreadable)"
        print(f"{name:24} {desc}")
    return 0
