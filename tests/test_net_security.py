"""swarmgnc.net security: the project CA and per-identity certificates, the Zenoh router/client configs and
their access control, checked live on 127.0.0.1 with eclipse-zenoh when it is installed."""

import datetime as dt
import json
import socket
import stat
import threading
import time

import pytest
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from swarmgnc.cli import main
from swarmgnc.core.errors import UserError
from swarmgnc.net import certs
from swarmgnc.net import zenoh_config as zc

ROBOTS = ["robot_a", "robot_b"]


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    """A project CA with certificates for two robots, the processes and an observer; and a foreign CA that
    issued its own 'robot_a'."""
    d = tmp_path_factory.mktemp("pki")
    certs.init_ca(d)
    for name in [*ROBOTS, "coordinator", "sim", "router", "observer", "intruder"]:
        certs.issue(d, name)
    foreign = tmp_path_factory.mktemp("foreign")
    certs.init_ca(foreign)
    certs.issue(foreign, "robot_a")
    return d, foreign


def _cert(path):
    return x509.load_pem_x509_certificate(path.read_bytes())


# ---- certificates -----------------------------------------------------------------------------------------------
def test_certificate_names_validity_and_key_modes(pki):
    d, _ = pki
    leaf, ca = _cert(d / "robot_a.pem"), _cert(d / "ca.pem")
    assert leaf.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == "robot_a"
    assert leaf.issuer == ca.subject
    san = leaf.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.DNSName) == ["localhost"]
    assert [str(ip) for ip in san.get_values_for_type(x509.IPAddress)] == ["127.0.0.1"]
    eku = leaf.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
    assert {ExtendedKeyUsageOID.CLIENT_AUTH, ExtendedKeyUsageOID.SERVER_AUTH} <= set(eku)
    assert not leaf.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    now = dt.datetime.now(dt.timezone.utc)
    life = leaf.not_valid_after_utc - now
    assert dt.timedelta(days=364.9) < life < dt.timedelta(days=365.1)
    assert leaf.not_valid_before_utc < now
    assert ca.not_valid_after_utc - now > dt.timedelta(days=3649)
    for key in ["ca.key", "robot_a.key", "router.key"]:
        assert stat.S_IMODE((d / key).stat().st_mode) == 0o600


def test_chain_verifies_against_own_ca_only(pki):
    d, foreign = pki
    ca_pem = (d / "ca.pem").read_bytes()
    certs.verify((d / "robot_a.pem").read_bytes(), ca_pem)
    with pytest.raises(UserError, match="'robot_a' does not verify against the CA"):
        certs.verify((foreign / "robot_a.pem").read_bytes(), ca_pem)
    later = dt.datetime.now(dt.timezone.utc) + dt.timedelta(days=400)
    with pytest.raises(UserError, match="does not verify"):  # expired
        certs.verify((d / "robot_a.pem").read_bytes(), ca_pem, at=later)


def test_issue_days_and_hosts(tmp_path):
    certs.init_ca(tmp_path, days=30)
    made = certs.issue(tmp_path, "router", days=7, hosts=["10.0.0.5", "gs.local"])
    leaf = _cert(made.cert)
    san = leaf.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.DNSName) == ["localhost", "gs.local"]
    assert [str(ip) for ip in san.get_values_for_type(x509.IPAddress)] == ["127.0.0.1", "10.0.0.5"]
    assert abs((leaf.not_valid_after_utc - leaf.not_valid_before_utc) - dt.timedelta(days=7, minutes=5)) \
        < dt.timedelta(seconds=5)
    with pytest.raises(UserError, match="'bad host' is neither an IP address nor a DNS name"):
        certs.issue(tmp_path, "x", hosts=["bad host"])
    assert not (tmp_path / "x.pem").exists() and not (tmp_path / "x.key").exists()
    # never outlives its CA
    long = _cert(certs.issue(tmp_path, "d1", days=1000).cert)
    assert long.not_valid_after_utc == _cert(tmp_path / "ca.pem").not_valid_after_utc


def test_cli_errors_are_one_line_and_force_replaces(tmp_path, capsys):
    d = str(tmp_path / "c")
    assert main(["certs", "issue", "d1", "--dir", d]) == 2
    assert "no CA in" in capsys.readouterr().err
    assert main(["certs", "init", "--dir", d]) == 0
    assert main(["certs", "init", "--dir", d]) == 2
    assert "already exists" in capsys.readouterr().err
    assert main(["certs", "issue", "2fast", "--dir", d]) == 2
    err = capsys.readouterr().err
    assert "id '2fast'" in err and err.count("\n") == 1
    assert main(["certs", "issue", "d1", "--dir", d]) == 0
    before = (tmp_path / "c" / "d1.pem").read_bytes()
    assert main(["certs", "issue", "d1", "--dir", d]) == 2
    assert "use --force" in capsys.readouterr().err
    assert (tmp_path / "c" / "d1.pem").read_bytes() == before
    assert main(["certs", "issue", "d1", "--dir", d, "--force"]) == 0
    assert (tmp_path / "c" / "d1.pem").read_bytes() != before
    assert stat.S_IMODE((tmp_path / "c" / "d1.key").stat().st_mode) == 0o600
    capsys.readouterr()
    assert main(["certs", "zenoh-config", "paper-survey-3", "--as", "d1", "--dir", d]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["connect"]["endpoints"] == ["tls/127.0.0.1:7447"]
    assert out["transport"]["link"]["tls"]["connect_certificate"].endswith("d1.pem")
    assert main(["certs", "zenoh-config", "paper-survey-3", "--as", "router", "--dir", d]) == 2
    assert "no certificate for 'router'" in capsys.readouterr().err


# ---- configurations ---------------------------------------------------------------------------------------------
def test_access_control_rejects_reserved_and_repeated_ids():
    with pytest.raises(UserError, match="'coordinator' is reserved"):
        zc.access_control(["d1", "coordinator"])
    with pytest.raises(UserError, match="repeat"):
        zc.access_control(["d1", "d1"])
    with pytest.raises(UserError, match="id 'a/b'"):
        zc.access_control(["a/b"])


def test_access_control_rules_per_identity():
    acl = zc.access_control(["d1", "d2"], observers=["logger"])
    rules = {r["id"]: r for r in acl["rules"]}
    policies = {p["id"]: p["rules"] for p in acl["policies"]}
    assert acl["default_permission"] == "deny"
    assert {s["id"] for s in acl["subjects"]} == {"d1", "d2", "coordinator", "sim", "logger"}
    written = {who: {k for r in rs if rules[r]["permission"] == "allow" and "put" in rules[r]["messages"]
                     and rules[r]["flows"] == ["ingress"] for k in rules[r]["key_exprs"]}
               for who, rs in policies.items()}
    assert written["d1"] == {"*/d1/**"} and written["d2"] == {"*/d2/**"} and written["logger"] == set()
    assert written["coordinator"] == {"*/coordinator/**"}
    assert "*/d1/imu/**" in written["sim"] and "*/d2/truth/**" in written["sim"] and "*/d1/**" not in written["sim"]
    assert set(rules["d1_not_sim"]["key_exprs"]) == {f"*/d1/{t}/**" for t in zc.SIM_TOPICS}
    assert zc.mission_key("d1") == "0/coordinator/mission/d1"


def test_configs_are_valid_zenoh(pki):
    zenoh = pytest.importorskip("zenoh")
    d, _ = pki
    configs = [zc.router_config(ROBOTS, d, observers=["observer"]), zc.router_config(ROBOTS, d, host="0.0.0.0"),
               zc.client_config("robot_a", d, router_host="10.0.0.5"), zc.client_config("sim", d),
               zc.peer_config(), zc.peer_config(listen_port=7447, connect_port=None), zc.plain_router_config()]
    for config in configs:
        cfg = zenoh.Config.from_json5(zc.dumps(config))
        assert json.loads(cfg.get_json("mode")) == config["mode"]
    acl = json.loads(zenoh.Config.from_json5(zc.dumps(configs[0])).get_json("access_control"))
    assert acl["enabled"] and len(acl["policies"]) == 5


# ---- live on 127.0.0.1 ------------------------------------------------------------------------------------------
def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Observer:
    """Everything an observer session receives: samples and liveliness tokens."""

    def __init__(self, session):
        self.samples, self.tokens, self.changed = [], [], threading.Event()
        self._subs = [session.declare_subscriber("**", self._on_sample),
                      session.liveliness().declare_subscriber("@ros2_lv/**", self._on_token),
                      session.liveliness().declare_subscriber("**", self._on_token)]

    def _on_sample(self, s):
        self.samples.append((str(s.key_expr), bytes(s.payload)))
        self.changed.set()

    def _on_token(self, s):
        self.tokens.append(str(s.key_expr))
        self.changed.set()

    def wait_for(self, seen, timeout=5.0):
        deadline = time.monotonic() + timeout
        while not seen() and time.monotonic() < deadline:
            self.changed.clear()
            self.changed.wait(0.05)
        return seen()


def _put_until_seen(session, observer, key, payload):
    """Put until the observer gets it: the routes through the router come up after the sessions open."""
    deadline = time.monotonic() + 5.0
    while (key, payload) not in observer.samples and time.monotonic() < deadline:
        session.put(key, payload)
        observer.wait_for(lambda: (key, payload) in observer.samples, timeout=0.1)
    assert (key, payload) in observer.samples, f"{key} never arrived"


def test_live_mtls_router_enforces_access_control(pki):
    zenoh = pytest.importorskip("zenoh")
    d, foreign = pki
    port = _free_port()

    def client(name, cert_dir=d):
        cfg = zc.client_config(name, cert_dir, port=port)
        cfg["transport"]["link"]["tls"]["root_ca_certificate"] = str(d / certs.CA_CERT)  # trusts our router
        return zenoh.open(zenoh.Config.from_json5(zc.dumps(cfg)))

    router = zenoh.open(zenoh.Config.from_json5(zc.dumps(zc.router_config(ROBOTS, d, port=port,
                                                                           observers=["observer"]))))
    opened = [router]
    try:
        a, coord, sim, obs, intruder = (client(n) for n in ["robot_a", "coordinator", "sim", "observer", "intruder"])
        opened += [a, coord, sim, obs, intruder]
        seen = _Observer(obs)
        _put_until_seen(a, seen, "0/robot_a/odometry", b"ready")
        forged = [("0/robot_b/odometry", b"a as b"), (zc.mission_key("robot_a"), b"a's own mission"),
                  (zc.mission_key("robot_b"), b"a commands b"), ("0/robot_a/imu", b"a fakes its imu"),
                  ("0/robot_a/truth/odometry", b"a fakes its truth")]
        for key, payload in forged:
            a.put(key, payload)
        forged += [("0/robot_a/cmd/wrench", b"sim commands a"), ("0/robot_b/odometry", b"sim as b"),
                   (zc.mission_key("robot_b"), b"sim commands b")]
        for key, payload in forged[-3:]:
            sim.put(key, payload)
        intruder.put("0/intruder/odometry", b"unknown CN")
        intruder.put("0/robot_a/odometry", b"unknown CN as a")
        a.put("0/robot_a/odometry", b"own")  # after the forged ones on the same links: arrives last
        coord.put(zc.mission_key("robot_a"), b"mission")
        sim.put("0/robot_b/imu", b"b's imu")
        sim.put("0/clock", b"tick")
        allowed = {("0/robot_a/odometry", b"own"), (zc.mission_key("robot_a"), b"mission"),
                   ("0/robot_b/imu", b"b's imu"), ("0/clock", b"tick")}
        assert seen.wait_for(lambda: allowed <= set(seen.samples)), allowed - set(seen.samples)
        assert not set(forged) & set(seen.samples)
        assert not [p for _, p in seen.samples if p.startswith(b"unknown CN")]

        tok = "@ros2_lv/0/{zid}/0/{n}/NN/%/%{ns}/{node}"
        bad = [tok.format(zid=a.zid(), n=1, ns="robot_b", node="onboard"),
               tok.format(zid=a.zid(), n=2, ns="robot_a", node="sim_bridge"),
               tok.format(zid=a.zid(), n=3, ns="coordinator", node="mission"),
               "0/robot_b/swarmgnc/ready", "0/sim/swarmgnc/running"]  # (the lockstep processes' plain tokens)
        good = [tok.format(zid=a.zid(), n=0, ns="robot_a", node="onboard"), "0/robot_a/swarmgnc/ready"]
        tokens = [a.liveliness().declare_token(t) for t in [*bad, *good]]
        assert seen.wait_for(lambda: set(good) <= set(seen.tokens))
        time.sleep(0.2)  # declared before the good one, but give them a chance anyway
        assert not set(bad) & set(seen.tokens)
        for t in tokens:
            t.undeclare()

        # a certificate from another CA (even with CN robot_a), or none at all, cannot connect
        with pytest.raises(zenoh.ZError):
            opened.append(client("robot_a", cert_dir=foreign))
        no_cert = zc.client_config("robot_a", d, port=port)
        del no_cert["transport"]["link"]["tls"]["connect_certificate"]
        del no_cert["transport"]["link"]["tls"]["connect_private_key"]
        with pytest.raises(zenoh.ZError):
            opened.append(zenoh.open(zenoh.Config.from_json5(zc.dumps(no_cert))))
        with pytest.raises(zenoh.ZError):  # nor plain TCP to the TLS-only router
            opened.append(zenoh.open(zenoh.Config.from_json5(json.dumps(
                {"mode": "client", "connect": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
                 "scouting": {"multicast": {"enabled": False}}}))))
    finally:
        for s in reversed(opened):
            s.close()
