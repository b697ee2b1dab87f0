"""A MAVSDK-Python 4 ground station flying one vehicle; run as a subprocess by test_mavlink_vehicle.py.

Usage: python tests/mavsdk_client.py PORT [mission|offboard] — listens on udpin://127.0.0.1:PORT, flies the
mission run (default) or the offboard run, and prints one JSON line.
"""
import asyncio
import contextlib
import json
import math
import sys
import time

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.telemetry import FlightMode, LandedState

# an arm or a mode seen in the 1 Hz HEARTBEAT: long for a loaded machine; the wait ends as soon as it is seen
MODE_S = 10.0


async def first(gen, timeout=10.0, cond=lambda x: True):   # BATTERY_STATUS comes at 0.5 Hz
    async def go():
        async for x in gen:
            if cond(x):
                return x
    return await asyncio.wait_for(go(), timeout)


async def until(getter, cond, timeout):
    """Poll a telemetry getter (subscriptions report changes only) until cond holds."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        x = await getter()
        if cond(x):
            return x
        await asyncio.sleep(0.1)
    raise TimeoutError(f"{getter.__name__} never satisfied the condition")


async def timed(coro):
    t0 = time.monotonic()
    await coro
    return time.monotonic() - t0


async def follow_progress(mission, timeout):
    """The mission's progress reports [current, total] until it reaches its end, within ``timeout`` s."""
    progress = []

    async def follow():
        async for p in mission.subscribe_mission_progress():
            progress.append([p.current, p.total])
            if p.current == p.total:
                return
    await asyncio.wait_for(follow(), timeout)
    return progress


def item(lat, lon, alt, **kw):
    nan = math.nan
    args = dict(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=alt, speed_m_s=nan, is_fly_through=True,
                gimbal_pitch_deg=nan, gimbal_yaw_deg=nan, camera_action=MissionItem.CameraAction.NONE,
                loiter_time_s=nan, camera_photo_interval_s=nan, acceptance_radius_m=1.0, yaw_deg=nan,
                camera_photo_distance_m=nan, vehicle_action=MissionItem.VehicleAction.NONE)
    args.update(kw)
    return MissionItem(**args)


@contextlib.asynccontextmanager
async def autopilot(port: int):
    """MAVSDK as a ground station listening on `port`; yields the first autopilot (None if none came)."""
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        yield await mavsdk.first_autopilot(30.0)   # mavsdk_server started: seconds on a loaded machine


async def main(port: int) -> dict:
    out = {}
    async with autopilot(port) as system:
        out["connected"] = system is not None
        tel, action, mission, param = TelemetryAsync(system), ActionAsync(system), MissionAsync(system), ParamAsync(system)
        pos = await first(tel.subscribe_position())
        out["position"] = [pos.latitude_deg, pos.longitude_deg, pos.relative_altitude_m]
        out["yaw_deg"] = (await first(tel.subscribe_attitude_euler())).yaw_deg
        out["battery_percent"] = (await first(tel.subscribe_battery())).remaining_percent
        out["landed_state"] = LandedState(await first(tel.subscribe_landed_state())).name
        out["flight_mode"] = FlightMode(await first(tel.subscribe_flight_mode())).name
        t0, n = time.monotonic(), 0
        async for _ in tel.subscribe_position():
            n += 1
            if time.monotonic() - t0 > 1.0:
                break
        out["position_hz"] = n / (time.monotonic() - t0)
        await param.set_param_float("MPC_XY_CRUISE", 9.0)
        out["cruise"] = await param.get_param_float("MPC_XY_CRUISE")
        await param.set_param_int("COM_OBL_RC_ACT", 3)
        out["obl_act"] = await param.get_param_int("COM_OBL_RC_ACT")

        lat0, lon0 = pos.latitude_deg, pos.longitude_deg
        d = 15.0 / 111_200.0
        items = [item(lat0 + d, lon0, 4.0, speed_m_s=9.0, camera_action=MissionItem.CameraAction.TAKE_PHOTO),
                 item(lat0 + d, lon0 + d / math.cos(math.radians(lat0)), 4.0),
                 item(lat0, lon0 + d / math.cos(math.radians(lat0)), 4.0,
                      camera_action=MissionItem.CameraAction.TAKE_PHOTO)]
        await mission.set_return_to_launch_after_mission(False)
        await mission.upload_mission(MissionPlan(items))
        out["downloaded"] = len((await mission.download_mission()).mission_items)
        out["arm_s"] = await timed(action.arm())
        await action.set_takeoff_altitude(3.0)
        out["takeoff_s"] = await timed(action.takeoff())
        await until(tel.in_air, lambda x: x, 10.0)
        await asyncio.sleep(1.0)
        await mission.start_mission()
        out["progress"] = await follow_progress(mission, 15.0)
        out["finished"] = await mission.is_mission_finished()
        out["rtl_s"] = await timed(action.return_to_launch())
        out["rtl_mode"] = FlightMode(await until(tel.flight_mode, lambda m: m == FlightMode.RETURN_TO_LAUNCH, MODE_S)).name
        await until(tel.in_air, lambda x: not x, 15.0)
        home = await first(tel.subscribe_position())
        out["landed_at"] = [(home.latitude_deg - lat0) * 111_200.0, home.relative_altitude_m]
    return out


async def offboard(port: int) -> dict:
    """Take off, fly 2 m/s north in offboard for 3 s, stop (MAVSDK then switches to Hold)."""
    out = {}
    async with autopilot(port) as system:
        tel, action, off = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
        await action.arm()
        await action.set_takeoff_altitude(3.0)
        await action.takeoff()
        p0 = await until(tel.position_velocity_ned, lambda p: p.position.down_m < -2.9, 10.0)
        await off.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 0.0))
        await asyncio.sleep(1.0)   # PX4 (and the endpoint) want a live stream before switching to OFFBOARD
        out["start_s"] = await timed(off.start())
        await asyncio.sleep(3.0)
        out["mode_during"] = FlightMode(await tel.flight_mode()).name
        out["active"] = await off.is_active()
        p1 = await tel.position_velocity_ned()
        await off.stop()
        out["mode_after"] = FlightMode(await until(tel.flight_mode, lambda m: m == FlightMode.HOLD, MODE_S)).name
        out["north_m"] = p1.position.north_m - p0.position.north_m
    return out


if __name__ == "__main__":
    run = offboard if sys.argv[2:3] == ["offboard"] else main
    print(json.dumps(asyncio.run(run(int(sys.argv[1])))), flush=True)
