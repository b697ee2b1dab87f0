"""The command-line options of the lockstep processes (net.processes), in a module of their own so that
registering ``swarmgnc coordinator`` beside ``swarmgnc run`` imports nothing heavy."""

from __future__ import annotations

DEFAULT_TIMEOUT_S = 30.0  # a lockstep message that does not come: its sender is gone
DEFAULT_START_TIMEOUT_S = 900.0  # the processes build their robots (compile on a cold cache) before they start


def add_process_options(p, zenoh: bool = True) -> None:
    """The options every lockstep process takes (and `launch`, without the Zenoh ones)."""
    from swarmgnc.core.argtypes import nonnegative_int, positive_float

    p.add_argument("--seed", type=nonnegative_int, default=None, help="random seed (default: the scenario's)")
    p.add_argument("--duration", type=positive_float, default=None, help="simulated seconds (default: the scenario's)")
    p.add_argument("--timeout", type=positive_float, default=DEFAULT_TIMEOUT_S,
                   help=f"seconds to wait for a lockstep message before giving up (default {DEFAULT_TIMEOUT_S:g})")
    p.add_argument("--start-timeout", type=positive_float, default=DEFAULT_START_TIMEOUT_S,
                   help=f"seconds to wait for the other processes to start (default {DEFAULT_START_TIMEOUT_S:g})")
    if zenoh:
        p.add_argument("--config", default=None, metavar="FILE",
                       help="a Zenoh config file (JSON5; e.g. a TLS client's from `swarmgnc certs zenoh-config`)")
        p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                       help="a Zenoh endpoint to listen on (default tcp/127.0.0.1:0); repeatable")
        p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                       help="a Zenoh endpoint to connect to (a peer's or a router's: tcp/HOST:PORT); repeatable")
