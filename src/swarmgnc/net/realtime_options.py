"""The command-line options of real time (net.realtime): pacing and the neighbour links' impairments. A module of
its own, light to import, beside ``process_options``."""

from __future__ import annotations


def add_realtime_options(p, impairments: bool = True) -> None:
    """``--realtime`` and ``--speed`` (every process); ``impairments``: the neighbour-state link's latency, jitter
    and loss (the robots, and ``launch`` which passes them on)."""
    from swarmgnc.core.argtypes import positive_float

    g = p.add_argument_group("real time (docs/network.md, Real time)")
    g.add_argument("--realtime", action="store_true",
                   help="pace the simulator to the wall clock; robots use their neighbours' states as the link "
                        "delivers them (default: lockstep)")
    g.add_argument("--speed", type=positive_float, default=1.0,
                   help="simulated seconds per wall second in real time (as PX4_SIM_SPEED_FACTOR; latencies are "
                        "then simulated milliseconds; default 1)")
    if impairments:
        g.add_argument("--latency-ms", type=_nonneg, default=None,
                       help="added latency on every neighbour-state link (default: the scenario's network:, else 0)")
        g.add_argument("--jitter-ms", type=_nonneg, default=None, help="± uniform jitter on those links")
        g.add_argument("--loss", type=_nonneg, default=None, help="probability of losing each neighbour state (0–1)")
        g.add_argument("--network-seed", type=int, default=None, help="seed of the links' draws (default: the "
                       "scenario's network seed, else 0)")


def _nonneg(text: str) -> float:
    import argparse
    import math

    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(v) or v < 0:
        raise argparse.ArgumentTypeError(f"must be a finite number ≥ 0, got {text!r}")
    return v


def network_overrides(args) -> dict:
    """The ``network:`` fields the options set (to lay over the scenario's)."""
    out = {}
    for opt, key in (("latency_ms", "latency_ms"), ("jitter_ms", "jitter_ms"), ("loss", "loss"),
                     ("network_seed", "seed")):
        v = getattr(args, opt, None)
        if v is not None:
            out[key] = v
    return out


def forwarded(args, impairments: bool) -> list[str]:
    """The options ``launch`` passes on to a process."""
    out = ["--realtime", "--speed", repr(args.speed)] if args.realtime else []
    if impairments:
        for opt in ("latency_ms", "jitter_ms", "loss", "network_seed"):
            v = getattr(args, opt, None)
            if v is not None:
                out += ["--" + opt.replace("_", "-"), str(v)]
    return out
