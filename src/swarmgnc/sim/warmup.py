"""A cold kernel cache compiled on two cores: a second process compiles the guidance's kernels while this one
compiles the robots'.

numba compiles one function at a time in a process, and a first run (after installing, upgrading or editing
swarmgnc) spends most of its time there (docs/dev/kernels.md, "Cold start"). The kernels fall into two sets
that share little: the robots' fleet kernels (``Team.compile``) and what one guidance tick calls (the tasks,
the potential field, the safety filter, the fleets' estimate and reference kernels). ``CompileAlongside``
starts ``python -m swarmgnc.sim.warmup`` on the same scenario: it builds the same engine, compiles the ground
robots' fleets when this process has quadrotors to compile, and runs one guidance tick with no robot advanced
(a run of zero ticks), which writes those kernels to the shared on-disk cache. This process meanwhile compiles
its fleets and then waits for it; its own first tick then loads the guidance's kernels from the cache.

Only the cache is shared: the numbers of the run are those of a run without it (the same machine code). Used
when the cache is cold and at least two cores are free to this process; ``SWARMGNC_COMPILE_JOBS=1`` turns it
off, ``=2`` forces it. If the second process fails, this one compiles what it would have (only slower).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile

from swarmgnc.core import jit

ENV_JOBS = "SWARMGNC_COMPILE_JOBS"
GROUND_IN_CHILD = "--ground"


def _free_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def wanted() -> bool:
    """Whether a run should compile with a second process (cold cache, two cores, not turned off)."""
    if jit.CACHE_DIR is None:
        return False
    jobs = os.environ.get(ENV_JOBS, "").strip()
    if jobs:
        try:
            return int(jobs) >= 2
        except ValueError:
            return False
    return _free_cores() >= 2 and jit.cache_is_cold()


class CompileAlongside:
    """The second compiling process for ``scenario`` (a validated ``Scenario``); ``ground``: it also compiles
    the ground robots' fleet kernels (this process then compiles the quadrotors')."""

    def __init__(self, scenario, seed: int | None, ground: bool):
        self._file = tempfile.NamedTemporaryFile("w", suffix=".json", prefix="swarmgnc-warmup-", delete=False)
        with self._file:
            self._file.write(scenario.model_dump_json())
        args = [sys.executable, "-m", "swarmgnc.sim.warmup", self._file.name, str(seed if seed is not None else "")]
        if ground:
            args.append(GROUND_IN_CHILD)
        self.proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, env=os.environ.copy())

    def wait(self) -> bool:
        """Wait for it; True if it compiled what it was given (else this process compiles it on its own)."""
        try:
            _, err = self.proc.communicate()
        finally:
            try:
                os.unlink(self._file.name)
            except OSError:
                pass
        return self.proc.returncode == 0 and not err.strip()

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.wait()


def precompile(engine) -> bool:
    """Compile ``engine``'s kernels on two processes when ``wanted()``; True if it did."""
    if not wanted():
        return False
    kinds = {kind for _, kind, _ in engine.team.fleets}
    mine = {"quadrotor"} if "quadrotor" in kinds else kinds
    helper = CompileAlongside(engine.scenario, engine.seed, ground="quadrotor" in kinds and "ground" in kinds)
    try:
        engine.team.compile(mine)
    except BaseException:
        helper.close()
        raise
    helper.wait()
    return True


def compile_guidance(scenario, seed: int | None, ground: bool = False) -> None:
    """Compile (or load from the cache) what the guidance ticks of ``scenario`` call: one tick run on an engine
    of its own with no robot advanced, and ``compile_route_kernels``; ``ground``: the ground robots' fleet kernels
    too."""
    from swarmgnc.sim.engine import MissionEngine

    engine = MissionEngine(scenario, seed=seed)
    if ground:
        engine.team.compile({"ground"})
    engine.n_ticks = 0
    engine.run()
    compile_route_kernels(engine)


def compile_route_kernels(engine) -> None:
    """Compile (or load) the kernels of ``engine``'s route tasks (waypoints, patrols, go-to) and of the altitude
    layers of drones on them, if it has any: they start later, after a takeoff, and a compile then stalls the
    run mid-flight (a real-time or companion run's vehicles fly on meanwhile)."""
    from swarmgnc.mission.tasks import batchable, compile_route_kernel
    from swarmgnc.sim.safety_layer import compile_crossing_kernel

    queues = [*engine.queues.values(), *getattr(engine, "_finished", {}).values()]  # (before or after a run)
    if any(batchable(tk) for queue in queues for tk in queue):
        compile_route_kernel()
        if engine.safety is not None:
            compile_crossing_kernel()


def compile_processes(scenario, seed: int | None) -> bool:
    """``launch`` on a cold cache: compile once what its processes run before any of them starts — the split
    team's kernels (the simulator's plants and sensors, each robot's onboard GNC: ``sim.split``) in this
    process, one guidance tick's in a second one (``CompileAlongside``, with two cores) — else every robot
    process compiles the same kernels at the same time. True if it compiled."""
    from swarmgnc.sim.engine import MissionEngine
    from swarmgnc.sim.split import SplitTeam

    if jit.CACHE_DIR is None or not jit.cache_is_cold():
        return False
    helper = CompileAlongside(scenario, seed, ground=False) if _free_cores() >= 2 else None
    try:
        engine = MissionEngine(scenario, seed=seed, team_class=SplitTeam)  # builds (compiles) the split's kernels
    except BaseException:
        if helper is not None:
            helper.close()
        raise
    if helper is not None:
        helper.wait()
    engine.n_ticks = 1  # a period of every robot split in two, and the guidance (from the cache if the helper ran)
    engine.run()
    compile_route_kernels(engine)
    return True


def _child(argv: list[str]) -> int:
    from pathlib import Path

    from swarmgnc.mission.schema import Scenario

    scenario = Scenario.model_validate_json(Path(argv[0]).read_text())
    seed = int(argv[1]) if len(argv) > 1 and argv[1] else None
    compile_guidance(scenario, seed, ground=GROUND_IN_CHILD in argv)
    return 0


if __name__ == "__main__":
    sys.exit(_child(sys.argv[1:]))
