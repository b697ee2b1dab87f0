"""``swarmgnc certs init|issue|zenoh-config``: the project CA, a certificate per identity, Zenoh configs."""

from __future__ import annotations

import sys
from pathlib import Path

from swarmgnc.core.argtypes import positive_int
from swarmgnc.core.errors import UserError

DEFAULT_DIR = "certs"


def add_commands(sub) -> None:
    p = sub.add_parser("certs", help="the project CA, a TLS certificate per robot and process, Zenoh configs",
                       description="Mutual TLS for Zenoh (docs/network.md, Security): a project CA, one certificate "
                                   "per robot, coordinator, sim and router (CN = the id), and the router's access "
                                   "control.")
    ps = p.add_subparsers(dest="certs_command", metavar="init|issue|zenoh-config", required=True)

    def with_dir(q):
        q.add_argument("--dir", default=DEFAULT_DIR, metavar="DIR",
                       help=f"where the CA and the certificates live (default ./{DEFAULT_DIR}); keep it out of git")
        q.add_argument("--force", action="store_true", help="replace existing files")

    i = ps.add_parser("init", help="create the project CA (key + self-signed certificate)")
    with_dir(i)
    i.add_argument("--days", type=positive_int, default=3650, help="validity (default 3650)")
    i.set_defaults(handler=init_cli)
    s = ps.add_parser("issue", help="issue a certificate for a robot id, or coordinator, sim, router",
                      description="Issue DIR/ID.pem and DIR/ID.key (0600) signed by the project CA; CN = ID, "
                                  "subject alternative names localhost, 127.0.0.1 and each --host.")
    s.add_argument("id", metavar="ID")
    with_dir(s)
    s.add_argument("--days", type=positive_int, default=365, help="validity (default 365)")
    s.add_argument("--host", action="append", default=[], metavar="NAME|IP",
                   help="another name the holder is reached at (the router's address across machines); repeatable")
    s.set_defaults(handler=issue_cli)
    z = ps.add_parser("zenoh-config", help="write the Zenoh config of one identity for a scenario",
                      description="The TLS router's config with the scenario's access control (AS = router), a "
                                  "client config for a robot id, coordinator, sim or an observer, or the plain "
                                  "(no TLS) peer or router config.")
    z.add_argument("scenario", metavar="NAME|FILE")
    z.add_argument("--as", dest="who", required=True, metavar="router|ID|plain-peer|plain-router")
    z.add_argument("--dir", default=DEFAULT_DIR, metavar="DIR")
    z.add_argument("--host", default="127.0.0.1", help="the router's address (listen on it, or connect to it)")
    z.add_argument("--port", type=int, default=7447)
    z.add_argument("--observer", action="append", default=[], metavar="ID",
                   help="a read-only identity the router admits (repeatable)")
    z.add_argument("--out", default=None, metavar="FILE.json5", help="default: standard output")
    z.set_defaults(handler=zenoh_config_cli)


def init_cli(args) -> int:
    from swarmgnc.net import certs

    made = certs.init_ca(args.dir, days=args.days, force=args.force)
    print(f"CA: {made.cert} (key {made.key}, mode 0600)")
    return 0


def issue_cli(args) -> int:
    from swarmgnc.net import certs

    made = certs.issue(args.dir, args.id, days=args.days, hosts=args.host, force=args.force)
    print(f"{made.id}: {made.cert} (key {made.key}, mode 0600)")
    return 0


def zenoh_config_cli(args) -> int:
    from swarmgnc.mission.schema import load_scenario
    from swarmgnc.net import zenoh_config as zc

    robots = [r.id for r in load_scenario(args.scenario).robots]
    if args.who == "router":
        config = zc.router_config(robots, args.dir, host=args.host, port=args.port, observers=args.observer)
    elif args.who == "plain-peer":
        config = zc.peer_config(connect_port=args.port, host=args.host)
    elif args.who == "plain-router":
        config = zc.plain_router_config(host=args.host, port=args.port)
    else:
        known = [*robots, "coordinator", "sim", *args.observer]
        if args.who not in known:
            raise UserError(f"--as {args.who!r} is not router, plain-peer, plain-router, a robot of "
                            f"{args.scenario} ({', '.join(robots)}), coordinator, sim or an --observer")
        config = zc.client_config(args.who, args.dir, router_host=args.host, port=args.port)
    text = zc.dumps(config)
    if args.out is None:
        sys.stdout.write(text)
    else:
        Path(args.out).write_text(text)
        print(f"{args.who}: {args.out}")
    return 0
