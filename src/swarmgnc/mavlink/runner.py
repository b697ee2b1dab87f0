"""Real-time drivers: step a vehicle and poll its endpoint on the wall clock (a thread, or a process).

`python -m swarmgnc.mavlink.runner --instance 0` serves a FakeVehicle as PX4 SITL instance 0 (API link),
for MAVSDK (`udpin://0.0.0.0:14540`) or MAVProxy.
"""
from __future__ import annotations

import argparse
import threading
import time

from swarmgnc.mavlink.endpoint import VehicleEndpoint


class RealTimeLoop:
    """Calls vehicle.step(t) and endpoint.poll(t) at `rate_hz`, t in s since start; in a thread or inline."""

    def __init__(self, endpoint: VehicleEndpoint, vehicle, rate_hz: float = 200.0):
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz!r}")
        self.endpoint, self.vehicle, self.period = endpoint, vehicle, 1.0 / rate_hz
        self.lock = threading.Lock()   # hold it to read the vehicle consistently from another thread
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self.t0

    def run(self, duration: float | None = None) -> None:
        next_t = self.now()
        while not self._stop.is_set() and (duration is None or self.now() < duration):
            with self.lock:
                t = self.now()
                self.vehicle.step(t)
                self.endpoint.poll(t)
            next_t += self.period
            time.sleep(max(0.0, next_t - self.now()))

    def start(self) -> "RealTimeLoop":
        self._thread = threading.Thread(target=self.run, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)


def main(argv=None) -> None:
    from swarmgnc.mavlink.fake import FakeVehicle
    from swarmgnc.mavlink.signing import key_from_passphrase
    ap = argparse.ArgumentParser(description="Serve a FakeVehicle as a PX4 SITL instance over MAVLink 2")
    ap.add_argument("--instance", type=int, default=0)
    ap.add_argument("--link", choices=["api", "gcs"], default="api")
    ap.add_argument("--port", type=int, help="local UDP port (default: the SITL layout)")
    ap.add_argument("--remote", type=int, help="remote UDP port on 127.0.0.1 (default: the SITL layout)")
    ap.add_argument("--duration", type=float, help="seconds to run (default: until killed)")
    ap.add_argument("--passphrase", help="sign with SHA-256(passphrase) and require signed commands")
    a = ap.parse_args(argv)
    vehicle = FakeVehicle()
    ep = VehicleEndpoint(vehicle, a.instance, a.link, local_port=a.port,
                         remote=None if a.remote is None else ("127.0.0.1", a.remote),
                         signing_key=None if a.passphrase is None else key_from_passphrase(a.passphrase))
    print(f"sysid {ep.sysid} on udp 127.0.0.1:{ep.port} -> {ep.peer[0]}:{ep.peer[1]}", flush=True)
    try:
        RealTimeLoop(ep, vehicle).run(a.duration)
    except KeyboardInterrupt:
        pass
    finally:
        print(dict(ep.counts), flush=True)
        ep.close()


if __name__ == "__main__":
    main()
