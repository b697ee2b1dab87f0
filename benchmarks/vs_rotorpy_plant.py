"""swarmgnc's quadrotor plant against RotorPy's Multirotor, open loop: both fly the Hummingbird on the same
rotor-speed commands for 3 s and the position and attitude differences are printed.

Commands (1 kHz, held over each step): hover; a roll + pitch step (rotor 2 up, rotor 4 down by 1 rad/s from
0.2 s); a yaw step (±10 rad/s on the two spin pairs from 0.2 s); smooth random speeds (three sines per rotor,
0.3–3 Hz, 2 rad/s each, seeded). Each from hover at rest and from a tilted moving start (roll 10°, pitch −6°,
yaw 30°, v = (1.0, −0.5, 0.3) m/s, ω = (0.3, −0.2, 0.4) rad/s, NED/FRD).

swarmgnc: ``hummingbird`` preset, its RK4 at 1 kHz. RotorPy: ``Multirotor(quad_params)`` with aero on, its
``step`` at 1 kHz with scipy's RK45 at rtol 1e-10, atol 1e-12 (its default rtol 1e-3 would measure the
integrator, not the model). Frames: RotorPy is z-up (world) and x-forward, y-left, z-up (body); both map to
NED/FRD by a half turn about x. RotorPy's rotors 1–4 are front-left, front-right, rear-right, rear-left;
swarmgnc's 1–4 are front-right, front-left, rear-left, rear-right.

    pip install rotorpy        # or: pip install -e ".[bench]"
    python benchmarks/vs_rotorpy_plant.py [--seconds 3] [--json]
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from swarmgnc.vehicles.quadrotor import QuadrotorParams, quad_rk4_step

DT = 1e-3
STEP_AT_S = 0.2
# swarmgnc rotor i is RotorPy rotor PERM[i] (0-based); the permutation is its own inverse
PERM = (1, 0, 3, 2)
TILTED = dict(rpy_deg=(10.0, -6.0, 30.0), v=(1.0, -0.5, 0.3), w=(0.3, -0.2, 0.4))


def commands(kind: str, omega_h: float, seconds: float, seed: int = 0) -> np.ndarray:
    """Rotor-speed commands (n, 4) in swarmgnc's rotor order, one row per 1 ms step."""
    n = int(round(seconds / DT))
    t = np.arange(n) * DT
    cmd = np.full((n, 4), omega_h)
    after = (t >= STEP_AT_S)[:, None]
    if kind == "hover":
        pass
    elif kind == "roll_pitch_step":
        cmd += after * np.array([0.0, 1.0, 0.0, -1.0])
    elif kind == "yaw_step":
        cmd += after * np.array([10.0, -10.0, 10.0, -10.0])
    elif kind == "random":
        g = np.random.default_rng(seed)
        freq = g.uniform(0.3, 3.0, (3, 4))
        phase = g.uniform(0.0, 2.0 * math.pi, (3, 4))
        for k in range(3):
            cmd += 2.0 * np.sin(2.0 * math.pi * freq[k] * t[:, None] + phase[k])
    else:
        raise ValueError(f"commands: unknown kind {kind!r}")
    return cmd


def initial_state(start: str, params: QuadrotorParams) -> np.ndarray:
    """swarmgnc's 17-state: at rest and level, or tilted and moving; rotors at hover speed."""
    x = np.zeros(17)
    x[2] = -10.0
    x[6] = 1.0
    x[13:17] = params.hover_rotor_speed
    if start == "tilted":
        r, p, y = np.radians(TILTED["rpy_deg"]) / 2.0
        # ZYX Euler angles to a body→world quaternion, scalar first
        x[6:10] = (math.cos(r) * math.cos(p) * math.cos(y) + math.sin(r) * math.sin(p) * math.sin(y),
                   math.sin(r) * math.cos(p) * math.cos(y) - math.cos(r) * math.sin(p) * math.sin(y),
                   math.cos(r) * math.sin(p) * math.cos(y) + math.sin(r) * math.cos(p) * math.sin(y),
                   math.cos(r) * math.cos(p) * math.sin(y) - math.sin(r) * math.sin(p) * math.cos(y))
        x[3:6] = TILTED["v"]
        x[10:13] = TILTED["w"]
    elif start != "hover":
        raise ValueError(f"initial_state: unknown start {start!r}")
    return x


def fly_swarmgnc(x0: np.ndarray, cmd: np.ndarray, params: QuadrotorParams) -> np.ndarray:
    """States (n + 1, 17) of the plant alone on the commands, no wind."""
    P = params.to_array()
    x = x0.copy()
    zero = np.zeros(3)
    scratch = np.zeros((5, 17))
    out = np.empty((len(cmd) + 1, 17))
    out[0] = x
    for k in range(len(cmd)):
        quad_rk4_step(x, cmd[k], zero, zero, P, DT, scratch)
        out[k + 1] = x
    return out


def _flip(v):
    """NED/FRD ↔ RotorPy's z-up frames: a half turn about x."""
    return np.array([v[0], -v[1], -v[2]])


def to_rotorpy(x: np.ndarray) -> dict:
    qw, qx, qy, qz = x[6:10]
    return {"x": _flip(x[0:3]), "v": _flip(x[3:6]), "q": np.array([qx, -qy, -qz, qw]), "w": _flip(x[10:13]),
            "wind": np.zeros(3), "rotor_speeds": x[13:17][list(PERM)].copy()}


def from_rotorpy(s: dict) -> np.ndarray:
    x = np.zeros(17)
    x[0:3] = _flip(s["x"])
    x[3:6] = _flip(s["v"])
    qx, qy, qz, qw = s["q"]
    x[6:10] = (qw, qx, -qy, -qz)
    x[10:13] = _flip(s["w"])
    x[13:17] = np.asarray(s["rotor_speeds"])[list(PERM)]
    return x


def fly_rotorpy(x0: np.ndarray, cmd: np.ndarray) -> np.ndarray:
    """The same flight in RotorPy's Multirotor (Hummingbird parameters, aero on), as swarmgnc states."""
    from rotorpy.vehicles.hummingbird_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    vehicle = Multirotor(quad_params, initial_state=to_rotorpy(x0), control_abstraction="cmd_motor_speeds",
                         aero=True, integrator_kwargs={"method": "RK45", "rtol": 1e-10, "atol": 1e-12})
    state = to_rotorpy(x0)
    out = np.empty((len(cmd) + 1, 17))
    out[0] = x0
    for k in range(len(cmd)):
        state = vehicle.step(state, {"cmd_motor_speeds": cmd[k][list(PERM)]}, DT)
        out[k + 1] = from_rotorpy(state)
    return out


def attitude_difference_deg(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """Angle of the rotation between two attitudes (rows of unit scalar-first quaternions), degrees; from the
    vector part of qa⁻¹ ⊗ qb by atan2, which keeps its precision near zero (arccos of the dot does not)."""
    w = np.sum(qa * qb, axis=-1)
    vec = (qa[..., :1] * qb[..., 1:] - qb[..., :1] * qa[..., 1:] - np.cross(qa[..., 1:], qb[..., 1:]))
    return np.degrees(2.0 * np.arctan2(np.linalg.norm(vec, axis=-1), np.abs(w)))


CASES = tuple((kind, start) for start in ("hover", "tilted")
              for kind in ("hover", "roll_pitch_step", "yaw_step", "random"))


def compare(cases=CASES, seconds: float = 3.0, params: QuadrotorParams | None = None) -> list[dict]:
    """One row per (commands, start): both plants' final differences and each plant's own motion."""
    params = params or QuadrotorParams.preset("hummingbird")
    rows = []
    for kind, start in cases:
        x0 = initial_state(start, params)
        cmd = commands(kind, params.hover_rotor_speed, seconds)
        ours = fly_swarmgnc(x0, cmd, params)
        theirs = fly_rotorpy(x0, cmd)
        dp = np.linalg.norm(ours[:, 0:3] - theirs[:, 0:3], axis=1)
        datt = attitude_difference_deg(ours[:, 6:10], theirs[:, 6:10])
        rows.append({"commands": kind, "start": start, "seconds": seconds,
                     "position_diff_m": float(dp[-1]), "attitude_diff_deg": float(datt[-1]),
                     "max_position_diff_m": float(dp.max()), "max_attitude_diff_deg": float(datt.max()),
                     "rate_diff_rad_s": float(np.linalg.norm(ours[-1, 10:13] - theirs[-1, 10:13])),
                     "displacement_m": float(np.linalg.norm(theirs[-1, 0:3] - x0[0:3])),
                     "rotation_deg": float(attitude_difference_deg(theirs[-1, 6:10], x0[6:10]))})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--rotor-inertia", type=float, default=None,
                    help="override the preset's rotor inertia (RotorPy has none)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    over = {} if args.rotor_inertia is None else {"rotor_inertia": args.rotor_inertia}
    rows = compare(seconds=args.seconds, params=QuadrotorParams.preset("hummingbird", **over))
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    print(f"swarmgnc hummingbird vs RotorPy Multirotor, open loop, {args.seconds:g} s at 1 kHz")
    print(f"{'commands':<16} {'start':<7} {'Δp (m)':>10} {'Δatt (°)':>10} {'max Δp':>10} {'max Δatt':>10} "
          f"{'moved (m)':>10} {'turned (°)':>10}")
    for r in rows:
        print(f"{r['commands']:<16} {r['start']:<7} {r['position_diff_m']:10.2e} {r['attitude_diff_deg']:10.2e} "
              f"{r['max_position_diff_m']:10.2e} {r['max_attitude_diff_deg']:10.2e} {r['displacement_m']:10.3f} "
              f"{r['rotation_deg']:10.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
