"""A MAVSDK-Python 4 ground station flying one simulated swarmgnc drone; run as a subprocess by test_mavlink_sim.py.

Usage: python tests/mavsdk_sim_client.py PORT SPEED (survey | cross NORTH EAST | offboard) — listens on
udpin://127.0.0.1:PORT. `survey`: telemetry, parameters, a lawn-mower mission flown to completion, 5 s of offboard
velocity, return to launch. `cross`: takes off and flies straight to the point NORTH, EAST m from its launch, then
lands there. `offboard`: yaw, yaw rate, acceleration and position + velocity setpoints, a landing on a setpoint
below the ground, a LAND command in offboard, a landing on a descent velocity.
SPEED is the run's real-time factor: simulated waits are divided by it. Prints one JSON line.
"""
import asyncio
import contextlib
import math
import sys
import time

from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
from mavsdk.asyncio.plugins.offboard import (AccelerationNed, OffboardAsync, PositionNedYaw, VelocityBodyYawspeed,
                                             VelocityNedYaw)
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.telemetry import FlightMode, LandedState

from mavsdk_client import MODE_S, autopilot, first, follow_progress, item, timed, until

M_PER_DEG = 111_200.0


def offset(lat0, lon0, north, east):
    return lat0 + north / M_PER_DEG, lon0 + east / (M_PER_DEG * math.cos(math.radians(lat0)))


async def ready(tel, action, speed):
    """Wait for the drone's navigation (arming is refused before it) and arm."""
    end = time.monotonic() + 60.0
    while True:
        try:
            return await timed(action.arm())
        except Exception:
            if time.monotonic() > end:
                raise
            await asyncio.sleep(0.5 / speed)


async def survey(port: int, speed: float) -> dict:
    out = {}
    async with autopilot(port) as system:
        out["connected"] = system is not None
        tel, action, mission, param = TelemetryAsync(system), ActionAsync(system), MissionAsync(system), ParamAsync(system)
        off = OffboardAsync(system)
        pos = await first(tel.subscribe_position())
        out["position"] = [pos.latitude_deg, pos.longitude_deg, pos.relative_altitude_m, pos.absolute_altitude_m]
        att = await first(tel.subscribe_attitude_quaternion())
        out["attitude_norm"] = math.sqrt(att.w ** 2 + att.x ** 2 + att.y ** 2 + att.z ** 2)
        out["battery_percent"] = (await first(tel.subscribe_battery())).remaining_percent
        out["landed_state"] = LandedState(await first(tel.subscribe_landed_state())).name
        out["flight_mode"] = FlightMode(await first(tel.subscribe_flight_mode())).name
        for name, gen in (("position_hz", tel.subscribe_position()), ("attitude_hz", tel.subscribe_attitude_euler())):
            t0, n = time.monotonic(), 0
            async for _ in gen:
                n += 1
                if time.monotonic() - t0 > 2.0:
                    break
            out[name] = n / (time.monotonic() - t0) / speed   # per simulated second
        out["kp_default"] = await param.get_param_float("SG_KP_XY")
        await param.set_param_float("SG_KP_XY", 1.5)
        out["kp_set"] = await param.get_param_float("SG_KP_XY")
        await param.set_param_float("RTL_RETURN_ALT", 5.0)
        out["rtl_alt"] = await param.get_param_float("RTL_RETURN_ALT")

        lat0, lon0 = pos.latitude_deg, pos.longitude_deg
        photo = MissionItem.CameraAction.TAKE_PHOTO
        lanes = [(20.0, 0.0, photo), (20.0, 8.0, MissionItem.CameraAction.NONE), (0.0, 8.0, photo)]
        items = [item(*offset(lat0, lon0, n, e), 5.0, speed_m_s=4.0, camera_action=cam, acceptance_radius_m=1.0)
                 for n, e, cam in lanes]
        await mission.set_return_to_launch_after_mission(False)
        await mission.upload_mission(MissionPlan(items))
        out["downloaded"] = len((await mission.download_mission()).mission_items)
        out["arm_s"] = await ready(tel, action, speed)
        out["armed"] = await until(tel.armed, lambda x: x, MODE_S)
        await action.set_takeoff_altitude(3.0)
        out["takeoff_s"] = await timed(action.takeoff())
        out["takeoff_mode"] = FlightMode(await until(tel.flight_mode, lambda m: m == FlightMode.TAKEOFF, MODE_S)).name
        await until(tel.in_air, lambda x: x, 10.0)
        out["after_takeoff"] = FlightMode(await until(tel.flight_mode, lambda m: m == FlightMode.HOLD,
                                                      20.0 / speed + 5.0)).name
        await asyncio.sleep(1.0 / speed)
        out["takeoff_alt"] = (await tel.position()).relative_altitude_m
        await asyncio.sleep(1.0 / speed)
        await mission.start_mission()
        out["progress"] = await follow_progress(mission, 90.0 / speed + 10.0)
        out["finished"] = await mission.is_mission_finished()
        end = await tel.position()
        out["mission_end"] = [(end.latitude_deg - lat0) * M_PER_DEG, end.relative_altitude_m]

        await asyncio.sleep(3.0 / speed)   # settle where the mission ended
        await off.set_velocity_ned(VelocityNedYaw(0.0, 2.0, 0.0, 90.0))
        await asyncio.sleep(1.0 / speed)   # a live stream first, as PX4 wants
        p0 = await tel.position_velocity_ned()
        await off.start()
        out["offboard_mode"] = FlightMode(await until(tel.flight_mode, lambda m: m == FlightMode.OFFBOARD, MODE_S)).name
        await asyncio.sleep(5.0 / speed)
        p1 = await tel.position_velocity_ned()
        await off.stop()
        out["offboard_east_m"] = p1.position.east_m - p0.position.east_m
        out["offboard_north_m"] = p1.position.north_m - p0.position.north_m

        out["rtl_s"] = await timed(action.return_to_launch())
        out["rtl_mode"] = FlightMode(await until(tel.flight_mode, lambda m: m == FlightMode.RETURN_TO_LAUNCH, MODE_S)).name
        await until(tel.in_air, lambda x: not x, 90.0 / speed + 10.0)
        await until(tel.armed, lambda x: not x, 20.0 / speed + 5.0)
        home = await tel.position()
        out["landed_at"] = [(home.latitude_deg - lat0) * M_PER_DEG,
                            (home.longitude_deg - lon0) * M_PER_DEG * math.cos(math.radians(lat0)),
                            home.relative_altitude_m]
    return out


async def cross(port: int, speed: float, north: float, east: float) -> dict:
    out = {}
    async with autopilot(port) as system:
        tel, action, mission = TelemetryAsync(system), ActionAsync(system), MissionAsync(system)
        pos = await first(tel.subscribe_position())
        lat0, lon0 = pos.latitude_deg, pos.longitude_deg
        goal = offset(lat0, lon0, north, east)
        plan = [item(*offset(lat0, lon0, 0.0, 0.0), 4.0), item(*goal, 4.0, speed_m_s=3.0)]
        await mission.set_return_to_launch_after_mission(False)
        await mission.upload_mission(MissionPlan(plan))
        await ready(tel, action, speed)
        await mission.start_mission()   # on the ground: the vehicle takes off first (PX4's rule)
        await until(mission.is_mission_finished, lambda x: x, 120.0 / speed + 10.0)
        await action.land()
        await until(tel.in_air, lambda x: not x, 60.0 / speed + 10.0)
        end = await tel.position()
        out["arrived"] = [(end.latitude_deg - lat0) * M_PER_DEG - north,
                          (end.longitude_deg - lon0) * M_PER_DEG * math.cos(math.radians(lat0)) - east]
    return out


async def _pv(tel):
    pv = await tel.position_velocity_ned()
    return [pv.position.north_m, pv.position.east_m, pv.position.down_m], [pv.velocity.north_m_s,
                                                                            pv.velocity.east_m_s, pv.velocity.down_m_s]


async def _yaw(tel):
    return (await tel.attitude_euler()).yaw_deg


async def _clock(tel) -> float:
    """The vehicle's clock (simulated s): ATTITUDE's time_boot_ms, through MAVSDK."""
    return (await tel.attitude_euler()).timestamp_us / 1e6


async def offboard_flight(port: int, speed: float) -> dict:
    """Offboard setpoints of every kind MAVSDK sends, each for a few simulated seconds; every time is the
    vehicle's (simulated, read from its telemetry: a loaded machine makes the run fall behind the wall clock) and
    every position local NED (m)."""
    out = {}

    async def wait(s):
        end = await _clock(tel) + s
        while await _clock(tel) < end:
            await asyncio.sleep(0.02)

    async with autopilot(port) as system:
        tel, action, off = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
        await ready(tel, action, speed)
        await action.set_takeoff_altitude(3.0)
        await action.takeoff()
        await until(tel.in_air, lambda x: x, 10.0)
        await until(tel.flight_mode, lambda m: m == FlightMode.HOLD, 20.0 / speed + 5.0)
        await wait(1.0)
        p0, _ = await _pv(tel)
        out["yaw0"] = await _yaw(tel)
        # position + velocity with a yaw: hold here, turn to east
        await off.set_position_velocity_ned(PositionNedYaw(p0[0], p0[1], -3.0, 90.0), VelocityNedYaw(0, 0, 0, 90.0))
        await wait(1.0)
        await off.start()
        out["mode"] = FlightMode(await until(tel.flight_mode, lambda m: m == FlightMode.OFFBOARD, MODE_S)).name
        await wait(4.0)
        out["yaw_set"] = await _yaw(tel)
        out["held"] = (await _pv(tel))[0]
        # yaw rate in the body frame: 30 deg/s for 3 s, no motion
        await off.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 30.0))
        t0, y0 = await _clock(tel), await _yaw(tel)
        await wait(3.0)
        t1, y1 = await _clock(tel), await _yaw(tel)
        out["yaw_turned"] = ((y1 - y0 + 180.0) % 360.0 - 180.0) / (t1 - t0) * 3.0   # per 3 simulated s
        # acceleration alone: 1 m/s² north, towards d2 hovering 10 m north of the launch point
        await off.set_acceleration_ned(AccelerationNed(1.0, 0.0, 0.0))
        t0, (_, v0) = await _clock(tel), await _pv(tel)
        await wait(2.0)
        t1, (_, v1) = await _clock(tel), await _pv(tel)
        out["acc_dv"] = [(b - a) / (t1 - t0) * 2.0 for a, b in zip(v0, v1)]   # per 2 simulated s
        await wait(5.0)
        out["acc_end"] = (await _pv(tel))[0]
        # position + velocity feed-forward back to 4 m north of the launch, heading north
        goal = [p0[0] + 4.0, p0[1], -2.0]
        await off.set_position_velocity_ned(PositionNedYaw(*goal, 0.0), VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await wait(12.0)
        out["pv_error"] = [b - a for a, b in zip(goal, (await _pv(tel))[0])]
        out["yaw_back"] = await _yaw(tel)
        # land on a setpoint 1 m below the ground (local z 0 is the launch height): the ground row takes it down at
        # the touchdown speed, not into the ground; landed, then disarmed
        await off.set_position_ned(PositionNedYaw(goal[0], goal[1], 1.0, 0.0))
        await until(tel.landed_state, lambda s: s == LandedState.ON_GROUND, 30.0 / speed + 5.0)
        t_landed = await _clock(tel)
        out["landed_mode"] = FlightMode(await tel.flight_mode()).name
        await until(tel.armed, lambda x: not x, 10.0 / speed + 3.0)
        out["disarm_after_s"] = await _clock(tel) - t_landed
        out["landed_at"] = (await _pv(tel))[0]
        with contextlib.suppress(Exception):
            await off.stop()
        async def offboard_from_hover(down_mps):
            """Arm, take off to hover, then offboard on a velocity setpoint (down, m/s), PX4's way."""
            await ready(tel, action, speed)
            await action.takeoff()
            await until(tel.flight_mode, lambda m: m == FlightMode.HOLD, 20.0 / speed + 5.0)
            await off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, down_mps, 0.0))
            await wait(1.0)
            await off.start()

        # again, and land with the LAND command while in offboard
        await offboard_from_hover(0.0)
        await until(tel.flight_mode, lambda m: m == FlightMode.OFFBOARD, MODE_S)
        await wait(1.0)
        await action.land()
        out["land_mode"] = FlightMode(await until(tel.flight_mode, lambda m: m == FlightMode.LAND, MODE_S)).name
        await until(tel.landed_state, lambda s: s == LandedState.ON_GROUND, 30.0 / speed + 5.0)
        t_landed = await _clock(tel)
        await until(tel.armed, lambda x: not x, 10.0 / speed + 3.0)
        out["land_disarm_after_s"] = await _clock(tel) - t_landed
        # and once more down on a velocity setpoint (0.7 m/s): the ground row takes it from its 0.3 m floor to the
        # ground at the touchdown speed
        await offboard_from_hover(0.7)
        await until(tel.landed_state, lambda s: s == LandedState.ON_GROUND, 30.0 / speed + 5.0)
        await until(tel.armed, lambda x: not x, 10.0 / speed + 3.0)
        out["velocity_landed_at"] = (await _pv(tel))[0]
    return out


if __name__ == "__main__":
    import json
    port, speed, run = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
    coro = survey(port, speed) if run == "survey" else offboard_flight(port, speed) if run == "offboard" else \
        cross(port, speed, float(sys.argv[4]), float(sys.argv[5]))
    print(json.dumps(asyncio.run(coro)), flush=True)
