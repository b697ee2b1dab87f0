"""The paper's experiments as functions that return tables, each with its CLI entry.

Every module listed in EXPERIMENTS defines ``add_arguments(parser)`` and ``run_cli(args) -> int``
and writes ``metrics.json`` as ``{"experiment": NAME, "rows": [...]}`` plus ``summary.md`` and figures.
"""

EXPERIMENTS = {
    # name on the command line: (module, one-line help)
    "quad-compare": ("swarmgnc.experiments.quad_compare", "Table 2: quadrotor PID vs backstepping on a circle"),
    "fan": ("swarmgnc.experiments.fan", "Fan disturbance: square path through a calibrated jet"),
    "ugv-compare": ("swarmgnc.experiments.ugv_compare", "Table 3: ground robot PID vs backstepping (and Kanayama) on a square"),
    "nav": ("swarmgnc.experiments.nav", "Quadrotor and ground robot on estimated state through a GNSS dropout"),
}
