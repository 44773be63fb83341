#!/usr/bin/env python3
"""docs/interop.md's user-visible behaviour checked with MAVSDK's own client code: the native
Python binding of PyPI `mavsdk` 4.x (`mavsdk.asyncio`, ctypes over libcmavsdk), with its
Action, Telemetry, Param and Offboard plugins, as a MAVSDK application would fly a PX4.

    python mavsdk_checks.py --port 14640 --sysid 1 --speed 2 --group flight

MAVSDK listens (`udpin://127.0.0.1:PORT`); the vehicles push to it (`--api-target`).
Prints one JSON line per check, `{"name": s, "ok": bool, "detail": ...}` (items are
docs/interop.md's numbers), and exits 0 only if every check passed. `--speed` must be the
vehicles' `--speed`: their timeouts are sim time, this script waits in wall time.
"""

import argparse
import asyncio
import json
import math
import sys
import time
import traceback

from mavsdk.asyncio import Autopilot, ComponentType, Configuration, Mavsdk, Vehicle
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
from mavsdk.asyncio.plugins.geofence import (
    Circle,
    FenceType,
    GeofenceAsync,
    GeofenceData,
    GeofenceError,
    Point,
    Polygon,
)
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionError, MissionPlan
from mavsdk.asyncio.plugins.mission import MissionItem as PlanItem
from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync, MissionRawError
from mavsdk.asyncio.plugins.offboard import (
    AccelerationNed,
    Attitude,
    OffboardAsync,
    OffboardError,
    PositionGlobalYaw,
    PositionNedYaw,
    VelocityNedYaw,
)
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync


def parse_args():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--port", type=int, required=True, help="the UDP port MAVSDK listens on")
    parser.add_argument("--sysid", type=int, action="append", required=True, help="a vehicle's system id (repeatable)")
    parser.add_argument("--speed", type=float, default=1.0, help="the vehicles' --speed")
    parser.add_argument("--group", choices=["flight", "several", "frames", "navigation", "mission"], required=True)
    parser.add_argument("--spawn-m", action="append", default=[],
                        help="a vehicle's --spawn, E,N,U metres (repeatable, in --sysid order; group frames)")
    parser.add_argument("--world-origin", default="47.397742,8.545594,488",
                        help="the vehicles' --origin, LAT,LON,ALT (group frames)")
    return parser.parse_args()


ARGS = parse_args()


class CheckFailed(Exception):
    pass


def expect(condition, message):
    if not condition:
        raise CheckFailed(message)


def wall(sim_seconds):
    return sim_seconds / ARGS.speed


class Drone:
    """One discovered system with the plugins a MAVSDK application uses, and a background
    record of what Telemetry reported (flight modes, landed states, latest NED position)."""

    def __init__(self, system, sysid):
        self.system = system
        self.sysid = sysid
        self.action = ActionAsync(system)
        self.telemetry = TelemetryAsync(system)
        self.param = ParamAsync(system)
        self.offboard = OffboardAsync(system)
        self.mission_raw = MissionRawAsync(system)
        self.mission = MissionAsync(system)
        self.geofence = GeofenceAsync(system)
        self.modes = []
        self.landed = []
        self.ned = None
        self.vel = None
        self.position = None
        self.armed = None
        self.global_position = None
        self.euler = None
        self.texts = []
        self.tasks = []

    def start_recording(self):
        async def modes():
            async for mode in self.telemetry.subscribe_flight_mode():
                if not self.modes or self.modes[-1] != mode:
                    self.modes.append(mode)

        async def landed():
            async for state in self.telemetry.subscribe_landed_state():
                if not self.landed or self.landed[-1] != state:
                    self.landed.append(state)

        async def ned():
            async for pv in self.telemetry.subscribe_position_velocity_ned():
                self.ned = (pv.position.north_m, pv.position.east_m, pv.position.down_m)
                self.vel = (pv.velocity.north_m_s, pv.velocity.east_m_s, pv.velocity.down_m_s)

        async def position():
            async for p in self.telemetry.subscribe_position():
                self.position = (p.latitude_deg, p.longitude_deg, p.absolute_altitude_m)

        async def armed():
            async for a in self.telemetry.subscribe_armed():
                self.armed = a

        async def global_position():
            async for p in self.telemetry.subscribe_position():
                self.global_position = p

        async def euler():
            async for e in self.telemetry.subscribe_attitude_euler():
                self.euler = e

        async def texts():
            async for t in self.telemetry.subscribe_status_text():
                self.texts.append(t.text)

        self.tasks = [asyncio.ensure_future(f()) for f in (modes, landed, ned, armed, position, global_position, euler, texts)]

    def stop_recording(self):
        for t in self.tasks:
            t.cancel()

    async def wait_for(self, what, predicate, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            await asyncio.sleep(0.02)
        raise CheckFailed(f"sysid {self.sysid}: {what} not within {timeout:.1f} s (modes {names(self.modes)}, "
                          f"landed {names(self.landed)}, ned {self.ned}, armed {self.armed})")


def names(enums):
    return [e.name for e in enums]


async def discover(mavsdk, sysids, timeout):
    """Every expected system id appears among MAVSDK's systems, each an autopilot."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = {}
        for system in await mavsdk.get_systems():
            sid = await system.get_system_id()
            if await system.has_autopilot() and await system.is_connected():
                found[sid] = system
        if set(sysids) <= set(found):
            return found
        await asyncio.sleep(0.1)
    raise CheckFailed(f"systems {sorted(found)} within {timeout} s, wanted {sorted(sysids)}")


# -- checks -------------------------------------------------------------------------------

async def check_discovered(ctx):
    systems = ctx["systems"]
    detail = {}
    for sid, system in systems.items():
        detail[sid] = {"autopilot": Autopilot(await system.autopilot_type()).name,
                       "vehicle": Vehicle(await system.vehicle_type()).name}
        expect(detail[sid] == {"autopilot": "PX4", "vehicle": "MULTICOPTER"}, f"sysid {sid}: {detail[sid]}")
    return detail


async def check_health_all_ok(ctx):
    """Telemetry.health_all_ok (gyro/accel/mag calibrated, local and global position ok,
    home position ok, armable) within 5 s of discovery."""
    out = {}
    for d in ctx["drones"]:
        started = time.monotonic()

        async def first_all_ok():
            async for ok in d.telemetry.subscribe_health_all_ok():
                if ok:
                    return True

        try:
            ok = await asyncio.wait_for(first_all_ok(), 5.0)
        except asyncio.TimeoutError:
            ok = False
        health = await d.telemetry.health()
        expect(ok, f"sysid {d.sysid}: health_all_ok false after 5 s: {vars(health)}")
        out[d.sysid] = round(time.monotonic() - started, 2)
    return {"seconds_to_all_ok": out}


async def check_takeoff_altitude_param(ctx):
    out = {}
    for d in ctx["drones"]:
        alt = await d.param.get_param_float("MIS_TAKEOFF_ALT")
        via_action = await d.action.get_takeoff_altitude()
        expect(alt > 0.5 and abs(alt - via_action) < 1e-3, f"MIS_TAKEOFF_ALT {alt}, action says {via_action}")
        d.takeoff_alt = alt
        out[d.sysid] = alt
    return {"MIS_TAKEOFF_ALT": out}


async def home_deg(d):
    """The vehicle's position (degrees), from Telemetry, while it stands at home."""
    async for p in d.telemetry.subscribe_position():
        return p.latitude_deg, p.longitude_deg


async def check_mission_raw_round_trip(ctx):
    """MissionRaw.upload_mission of four items (takeoff, two waypoints, return: frames
    GLOBAL_RELATIVE_ALT_INT and MISSION), then download_mission: the same items back."""
    out = {}
    for d in ctx["drones"]:
        lat, lon = await home_deg(d)
        x, y = round(lat * 1e7), round(lon * 1e7)
        nan = float("nan")
        sent = [
            MissionItem(0, 6, 22, 1, 1, 0.0, 0.0, 0.0, nan, x, y, 5.0, 0),
            MissionItem(1, 6, 16, 0, 1, 1.0, 2.0, 0.0, nan, x + 1000, y, 10.0, 0),
            MissionItem(2, 6, 16, 0, 1, 0.0, 2.0, 0.0, nan, x + 1000, y + 1000, 12.5, 0),
            MissionItem(3, 2, 20, 0, 1, 0.0, 0.0, 0.0, 0.0, 0, 0, 0.0, 0),
        ]
        await d.mission_raw.upload_mission(sent)
        got = await d.mission_raw.download_mission()

        def key(i):
            params = tuple("nan" if math.isnan(p) else round(p, 4) for p in (i.param1, i.param2, i.param3, i.param4))
            return (i.seq, i.frame, i.command, i.autocontinue, params, i.x, i.y, round(i.z, 3), i.mission_type)

        expect([key(i) for i in got] == [key(i) for i in sent],
               f"sysid {d.sysid}: sent {[key(i) for i in sent]}, downloaded {[key(i) for i in got]}")
        out[d.sysid] = {"items": len(got), "commands": [i.command for i in got]}
    return out


async def check_geofence_upload(ctx):
    """Geofence.upload_geofence of an inclusion polygon (about 440 m across, home inside) and
    an exclusion circle 110 m north, far from every flight that follows; the FENCE items
    downloaded by MissionRaw are those two regions."""
    out = {}
    for d in ctx["drones"]:
        lat, lon = await home_deg(d)
        r = 2e-3
        corners = [(lat - r, lon - r), (lat - r, lon + r), (lat + r, lon + r), (lat + r, lon - r)]
        polygon = Polygon([Point(a, b) for a, b in corners], FenceType.INCLUSION)
        circle = Circle(Point(lat + 1e-3, lon), 10.0, FenceType.EXCLUSION)
        await d.geofence.upload_geofence(GeofenceData([polygon], [circle]))
        items = await d.mission_raw.download_geofence()
        commands = [i.command for i in items]
        expect(commands == [5001, 5001, 5001, 5001, 5004], f"sysid {d.sysid}: fence items {commands}")
        expect(all(round(i.param1) == 4 for i in items[:4]) and abs(items[4].param1 - 10.0) < 1e-3,
               f"sysid {d.sysid}: params {[i.param1 for i in items]}")
        for i, (a, b) in zip(items, corners + [(lat + 1e-3, lon)]):
            expect(abs(i.x * 1e-7 - a) < 2e-7 and abs(i.y * 1e-7 - b) < 2e-7, f"sysid {d.sysid}: item {i.seq} at "
                   f"{i.x}, {i.y} for {a}, {b}")
        out[d.sysid] = {"items": len(items), "commands": commands}
    return out


async def check_arm_takeoff_hold_land(ctx):
    """Action.arm, Action.takeoff → TAKEOFF then HOLD at MIS_TAKEOFF_ALT; Action.land → LAND,
    on the ground, disarmed (docs/interop.md items 10 to 12 as MAVSDK sees them)."""
    out = {}
    for d in ctx["drones"]:
        await d.action.arm()
        await d.wait_for("armed", lambda: d.armed is True, 3.0)
        await d.action.takeoff()
        alt = d.takeoff_alt
        await d.wait_for("TAKEOFF mode", lambda: FlightMode.TAKEOFF in d.modes, 3.0)
        await d.wait_for("HOLD at altitude", lambda: d.modes[-1] == FlightMode.HOLD and d.ned is not None
                         and abs(-d.ned[2] - alt) < 0.3, wall(30.0))
        # EXTENDED_SYS_STATE comes at 5 Hz: IN_AIR may follow HOLD by a frame.
        await d.wait_for("IN_AIR", lambda: LandedState.IN_AIR in d.landed, 1.0)
        at_hold = d.ned
        await d.action.land()
        await d.wait_for("LAND mode", lambda: FlightMode.LAND in d.modes, 3.0)
        await d.wait_for("on the ground and disarmed", lambda: d.landed[-1] == LandedState.ON_GROUND
                         and d.armed is False, wall(40.0))
        modes = names(d.modes)
        order = [modes.index(m) for m in ("TAKEOFF", "HOLD", "LAND")]
        expect(order == sorted(order), f"modes out of order: {modes}")
        out[d.sysid] = {"modes": modes, "landed_states": names(d.landed), "hold_ned": [round(x, 2) for x in at_hold]}
    return out


async def check_offboard_pattern(ctx):
    """Offboard with position+velocity+acceleration setpoints (MAVSDK's type mask with every
    field but yaw rate used, or its variant): arm, an initial setpoint, Offboard.start → OFFBOARD; climb, then a square
    flown with velocity and acceleration feed-forward; position telemetry follows."""
    out = {}
    for d in ctx["drones"]:
        # Start from where it stands, so the pattern is relative to its own spawn point.
        await d.wait_for("a position", lambda: d.ned is not None, 3.0)
        n0, e0, _ = d.ned
        try:
            await d.offboard.start()
            raise CheckFailed("Offboard.start without a setpoint was not refused by MAVSDK")
        except OffboardError as err:
            refused = str(err)
        await d.action.arm()
        await d.wait_for("armed", lambda: d.armed is True, 3.0)

        async def fly_to(n, e, dn, de, an, ae, down, settle):
            await d.offboard.set_position_velocity_acceleration_ned(
                PositionNedYaw(n0 + n, e0 + e, down, 0.0), VelocityNedYaw(dn, de, 0.0, 0.0),
                AccelerationNed(an, ae, 0.0))
            target = (n0 + n, e0 + e, down)
            await d.wait_for(f"reach {target}", lambda: dist(d.ned, target) < 0.1, wall(settle))
            return time.monotonic()

        await d.offboard.set_position_velocity_acceleration_ned(
            PositionNedYaw(n0, e0, 0.0, 0.0), VelocityNedYaw(0, 0, 0, 0), AccelerationNed(0, 0, 0))
        t_first = time.monotonic()
        # MAVSDK's documented flow: one setpoint, then start() at once (MAVSDK resends the
        # setpoint at 20 Hz from then on), as PX4 accepts it.
        try:
            await d.offboard.start()
            immediate = (True, "started right after the first setpoint")
        except OffboardError as err:
            immediate = (False, f"Offboard.start() {1000 * (time.monotonic() - t_first):.1f} ms after the first "
                                f"setpoint: {err}")
        report("offboard_start_right_after_first_setpoint", immediate[0], immediate[1], t_first)
        expect(immediate[0], immediate[1])
        await d.wait_for("OFFBOARD mode", lambda: d.modes and d.modes[-1] == FlightMode.OFFBOARD, wall(2.0) + 1.0)
        expect(await d.offboard.is_active(), "Offboard.is_active false after start")
        leg_started = time.monotonic()
        legs = [await fly_to(0, 0, 0, 0, 0, 0, -1.5, 20.0)]
        # A 1.5 m square of held corners (zero feed-forward at a corner that MAVSDK resends at
        # 20 Hz), then a moving target with real feed-forward.
        corners = [(1.5, 0), (1.5, 1.5), (0, 1.5), (0, 0)]
        for (n, e) in corners:
            legs.append(await fly_to(n, e, 0.0, 0.0, 0.0, 0.0, -1.5, 15.0))
        # Sim seconds each leg took to come within 0.1 m.
        legs = [round((b - a) * ARGS.speed, 2) for a, b in zip([leg_started] + legs, legs)]
        # A moving target: position, velocity and acceleration of a circle, streamed at 20 Hz,
        # as our ground does; telemetry must stay close to it.
        radius, omega = 1.0, 0.6  # rad per sim second
        worst = 0.0
        started = time.monotonic()
        t = 0.0
        while t < 2 * math.pi / omega:
            t = (time.monotonic() - started) * ARGS.speed
            c, s = math.cos(omega * t), math.sin(omega * t)
            # Centre (0, radius): starts at (0, 0) moving north.
            pn, pe = radius * s, radius - radius * c
            vn, ve = radius * omega * c, radius * omega * s
            an, ae = -radius * omega**2 * s, radius * omega**2 * c
            await d.offboard.set_position_velocity_acceleration_ned(
                PositionNedYaw(n0 + pn, e0 + pe, -1.5, 0.0), VelocityNedYaw(vn, ve, 0.0, 0.0),
                AccelerationNed(an, ae, 0.0))
            await asyncio.sleep(0.05)
            if t > 1.0:
                worst = max(worst, dist(d.ned, (n0 + pn, e0 + pe, -1.5)))
        # Measured 5 to 7 cm; 3x (the Rust test bounds it so too).
        expect(worst < 0.22, f"circle tracking error up to {worst:.2f} m")
        expect(all(m == FlightMode.OFFBOARD for m in d.modes[d.modes.index(FlightMode.OFFBOARD):]),
               f"left OFFBOARD: {names(d.modes)}")
        await d.offboard.stop()
        await d.action.land()
        await d.wait_for("on the ground and disarmed", lambda: d.landed[-1] == LandedState.ON_GROUND
                         and d.armed is False, wall(40.0))
        out[d.sysid] = {"refused_without_setpoint": refused, "climb_and_square_legs_sim_s": legs,
                        "circle_worst_error_m": round(worst, 3), "modes": names(d.modes)}
    return out


async def check_offboard_global_and_attitude(ctx):
    """Offboard with MAVSDK's set_position_global (SET_POSITION_TARGET_GLOBAL_INT, altitude
    above home) and set_attitude (SET_ATTITUDE_TARGET, attitude and thrust), item 27: arm, a
    global setpoint, Offboard.start → OFFBOARD; climb to 2 m and fly 2 m north by latitude;
    roll 10° on attitude setpoints; back to a global hold; land."""
    out = {}
    earth_radius_m = 6_371_000.0
    for d in ctx["drones"]:
        await d.wait_for("a global position", lambda: d.global_position is not None and d.ned is not None, 3.0)
        lat0, lon0 = d.global_position.latitude_deg, d.global_position.longitude_deg
        n0, e0, _ = d.ned
        await d.action.arm()
        await d.wait_for("armed", lambda: d.armed is True, 3.0)
        rel_home = PositionGlobalYaw.AltitudeType.REL_HOME
        await d.offboard.set_position_global(PositionGlobalYaw(lat0, lon0, 2.0, 0.0, rel_home))
        # MAVSDK resends the setpoint at 20 Hz from now on; after the earlier flight's stream
        # the vehicle wants two within 0.5 s before OFFBOARD (item 14), as a new stream.
        await asyncio.sleep(wall(0.3))
        try:
            await d.offboard.start()
        except OffboardError as err:
            raise CheckFailed(f"Offboard.start after set_position_global: {err}; vehicle said {d.texts[-3:]}")
        await d.wait_for("OFFBOARD mode", lambda: d.modes and d.modes[-1] == FlightMode.OFFBOARD, wall(2.0) + 1.0)
        await d.wait_for("2 m above home", lambda: abs(d.global_position.relative_altitude_m - 2.0) < 0.1
                         and dist(d.ned, (n0, e0, -2.0)) < 0.1, wall(15.0))
        # 2 m north: Δlat = 2/R rad (small angles; the projection is the vehicle's business).
        lat1 = lat0 + math.degrees(2.0 / earth_radius_m)
        await d.offboard.set_position_global(PositionGlobalYaw(lat1, lon0, 2.0, 0.0, rel_home))
        await d.wait_for("2 m north", lambda: dist(d.ned, (n0 + 2.0, e0, -2.0)) < 0.1, wall(15.0))
        north_reached = [round(x, 3) for x in d.ned]
        # Roll 10° right with the thrust that keeps the weight up (hover 0.5 / cos 10°).
        roll_deg = 10.0
        await d.offboard.set_attitude(Attitude(roll_deg, 0.0, 0.0, 0.5 / math.cos(math.radians(roll_deg))))
        await asyncio.sleep(wall(1.0))
        roll_read = d.euler.roll_deg
        # Measured within 0.1°; MAVSDK reads ATTITUDE as it comes: 1° allows a sample late.
        expect(abs(roll_read - roll_deg) < 1.0 and abs(d.euler.pitch_deg) < 1.0,
               f"attitude: roll {roll_read:.2f}, pitch {d.euler.pitch_deg:.2f}, wanted {roll_deg} and 0")
        expect(d.modes[-1] == FlightMode.OFFBOARD, f"left OFFBOARD on attitude setpoints: {names(d.modes)}")
        await d.offboard.set_position_global(PositionGlobalYaw(lat1, lon0, 2.0, 0.0, rel_home))
        await d.wait_for("back at the global hold", lambda: dist(d.ned, (n0 + 2.0, e0, -2.0)) < 0.15, wall(15.0))
        await d.offboard.stop()
        await d.action.land()
        await d.wait_for("on the ground and disarmed", lambda: d.landed[-1] == LandedState.ON_GROUND
                         and d.armed is False, wall(40.0))
        out[d.sysid] = {"north_reached_ned": north_reached, "roll_deg": round(roll_read, 3), "modes": names(d.modes)}
    return out


async def check_several_fly_at_once(ctx):
    """Every vehicle on one MAVSDK instance under its own system id: arm all, take off all,
    each holds at its own altitude reading; land all (each command reaches only its target)."""
    drones = ctx["drones"]
    for d in drones:
        await d.action.arm()
    for d in drones:
        await d.wait_for("armed", lambda d=d: d.armed is True, 3.0)
    # Only system 2 (or the first, with fewer) takes off: the others must stay on the ground,
    # armed (item 6), by their own telemetry.
    first = next((d for d in drones if d.sysid == 2), drones[0])
    rest = [d for d in drones if d is not first]
    await first.action.takeoff()
    await first.wait_for("HOLD at altitude", lambda: first.modes[-1] == FlightMode.HOLD
                         and abs(-first.ned[2] - first.takeoff_alt) < 0.3, wall(30.0))
    stayed = {}
    for d in rest:
        expect(d.landed[-1] == LandedState.ON_GROUND and abs(d.ned[2]) < 0.2 and FlightMode.TAKEOFF not in d.modes,
               f"sysid {d.sysid} moved when {first.sysid} took off: {d.ned}, {names(d.landed)}, {names(d.modes)}")
        stayed[d.sysid] = round(d.ned[2], 3)
    report("takeoff_of_one_moves_only_it", True, {"flown": first.sysid, "stayed_z_m": stayed}, time.monotonic())
    for d in rest:
        await d.action.takeoff()
    for d in rest:
        await d.wait_for("HOLD at altitude", lambda d=d: d.modes[-1] == FlightMode.HOLD
                         and abs(-d.ned[2] - d.takeoff_alt) < 0.3, wall(30.0))
    for d in drones:
        await d.action.land()
    for d in drones:
        await d.wait_for("landed and disarmed", lambda d=d: d.landed[-1] == LandedState.ON_GROUND
                         and d.armed is False, wall(40.0))
    return {d.sysid: names(d.modes) for d in drones}


EARTH_RADIUS_M = 6371000.0  # PX4's projection radius


def destination_deg(lat_deg, lon_deg, north_m, east_m):
    """The point north_m, east_m from (lat, lon) along a great circle: where PX4's azimuthal
    equidistant projection puts a local (north, east), by the spherical formulas."""
    phi1, lambda1 = math.radians(lat_deg), math.radians(lon_deg)
    delta = math.hypot(north_m, east_m) / EARTH_RADIUS_M
    bearing = math.atan2(east_m, north_m)
    phi2 = math.asin(math.sin(phi1) * math.cos(delta) + math.cos(phi1) * math.sin(delta) * math.cos(bearing))
    lambda2 = lambda1 + math.atan2(math.sin(bearing) * math.sin(delta) * math.cos(phi1),
                                   math.cos(delta) - math.sin(phi1) * math.sin(phi2))
    return math.degrees(phi2), math.degrees(lambda2)


async def check_own_local_frames(ctx):
    """Item 21: vehicles spawned apart each report from their own boot point, as PX4's EKF
    does: Telemetry's position_velocity_ned about zero at spawn, and get_gps_global_origin
    (REQUEST_MESSAGE 49) the spawn point's geodetic position."""
    drones = ctx["drones"]
    expect(len(ARGS.spawn_m) == len(drones), f"{len(ARGS.spawn_m)} --spawn-m for {len(drones)} vehicles")
    lat0, lon0, alt0 = (float(v) for v in ARGS.world_origin.split(","))
    out = {}
    for d, spawn in zip(drones, ARGS.spawn_m):
        east_m, north_m, up_m = (float(v) for v in spawn.split(","))
        await d.wait_for("a NED position", lambda d=d: d.ned is not None, wall(5.0))
        # Zero but for the origin's rounding to 1e-7 deg (at most 1.1 cm).
        expect(dist(d.ned, (0.0, 0.0, 0.0)) < 0.012, f"sysid {d.sysid} at {d.ned} locally, not at its origin")
        origin = await d.telemetry.get_gps_global_origin()
        lat, lon = destination_deg(lat0, lon0, north_m, east_m)
        # GPS_GLOBAL_ORIGIN carries 1e-7 deg and mm.
        expect(abs(origin.latitude_deg - lat) < 1e-7 and abs(origin.longitude_deg - lon) < 1e-7
               and abs(origin.altitude_m - (alt0 + up_m)) < 0.01,
               f"sysid {d.sysid}: origin {origin.latitude_deg}, {origin.longitude_deg}, {origin.altitude_m}; "
               f"its spawn point is {lat}, {lon}, {alt0 + up_m}")
        out[d.sysid] = {"ned_m": [round(c, 4) for c in d.ned],
                        "origin": [origin.latitude_deg, origin.longitude_deg, round(origin.altitude_m, 3)],
                        "spawn_geodetic": [lat, lon, alt0 + up_m]}
    return out


def offset_deg(lat_deg, north_m, east_m):
    """(dlat, dlon) [deg] of a small north/east offset on a sphere: a flat approximation,
    independent of the vehicle's projection, good to millimetres over 30 m."""
    dlat = math.degrees(north_m / EARTH_RADIUS_M)
    dlon = math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat_deg))))
    return dlat, dlon


async def check_takeoff_disarmed_then_arm(ctx):
    """QGroundControl's Takeoff order with MAVSDK's calls: Action.takeoff while disarmed is
    accepted (TAKEOFF mode), then Action.arm climbs to MIS_TAKEOFF_ALT and HOLDs (item 22)."""
    d = ctx["drones"][0]
    await d.action.takeoff()
    await d.wait_for("TAKEOFF mode while disarmed", lambda: d.modes and d.modes[-1] == FlightMode.TAKEOFF
                     and d.armed is False, 3.0)
    await d.action.arm()
    await d.wait_for("HOLD at altitude", lambda: d.modes[-1] == FlightMode.HOLD and d.ned is not None
                     and abs(-d.ned[2] - d.takeoff_alt) < 0.3, wall(30.0))
    return {"modes": names(d.modes), "ned": [round(x, 2) for x in d.ned]}


async def check_goto_location(ctx):
    """Action.goto_location (DO_REPOSITION, AMSL) 15 m north and 10 m east at 3 m above the
    takeoff altitude: HOLD there within 0.3 m (item 26)."""
    d = ctx["drones"][0]
    await d.wait_for("a position", lambda: d.position is not None and d.ned is not None, 3.0)
    lat, lon, alt = d.position
    n0, e0, down0 = d.ned
    dlat, dlon = offset_deg(lat, 15.0, 10.0)
    await d.action.goto_location(lat + dlat, lon + dlon, alt + 3.0, float("nan"))
    target = (n0 + 15.0, e0 + 10.0, down0 - 3.0)
    started = time.monotonic()
    await d.wait_for(f"at {target}", lambda: dist(d.ned, target) < 0.3, wall(30.0))
    expect(d.modes[-1] == FlightMode.HOLD, f"not HOLD: {names(d.modes)}")
    return {"target_ned": [round(x, 2) for x in target], "reached_ned": [round(x, 2) for x in d.ned],
            "sim_s": round((time.monotonic() - started) * ARGS.speed, 1)}


async def check_set_current_speed(ctx):
    """Action.set_current_speed(1.5) (DO_CHANGE_SPEED), then a 25 m goto: the flown speed
    settles at 1.5 m/s, not the 3 m/s cruise (item 26)."""
    d = ctx["drones"][0]
    await d.action.set_current_speed(1.5)
    lat, lon, alt = d.position
    dlat, dlon = offset_deg(lat, -25.0, 0.0)
    await d.action.goto_location(lat + dlat, lon + dlon, alt, float("nan"))
    # Let it reach cruise (1.5 m/s at 3 m/s² takes 0.5 s), then sample for 5 sim seconds.
    await asyncio.sleep(wall(3.0))
    speeds = []
    deadline = time.monotonic() + wall(5.0)
    while time.monotonic() < deadline:
        speeds.append(math.hypot(d.vel[0], d.vel[1]))
        await asyncio.sleep(0.05)
    mean = sum(speeds) / len(speeds)
    expect(abs(mean - 1.5) < 0.1 and max(speeds) < 1.6, f"flown at {mean:.2f} m/s (max {max(speeds):.2f})")
    return {"mean_mps": round(mean, 3), "max_mps": round(max(speeds), 3)}


async def check_return_to_launch(ctx):
    """Action.set_return_to_launch_altitude (RTL_RETURN_ALT), Action.return_to_launch: the
    RETURN_TO_LAUNCH mode, then on the ground within 0.5 m of where it took off, disarmed by
    itself (item 25)."""
    d = ctx["drones"][0]
    await d.action.set_return_to_launch_altitude(6.0)
    await d.param.set_param_float("RTL_DESCEND_ALT", 3.0)
    top = 0.0
    await d.action.return_to_launch()
    await d.wait_for("RETURN_TO_LAUNCH mode", lambda: FlightMode.RETURN_TO_LAUNCH in d.modes, 3.0)
    deadline = time.monotonic() + wall(60.0)
    while time.monotonic() < deadline and not (d.landed[-1] == LandedState.ON_GROUND and d.armed is False):
        top = max(top, -d.ned[2])
        await asyncio.sleep(0.02)
    expect(d.landed[-1] == LandedState.ON_GROUND and d.armed is False,
           f"not landed and disarmed: {names(d.landed)}, armed {d.armed}, ned {d.ned}")
    expect(math.hypot(d.ned[0], d.ned[1]) < 0.5, f"landed at {d.ned}, not home")
    expect(abs(top - 6.0) < 0.5, f"returned at {top:.2f} m, RTL_RETURN_ALT 6 m")
    return {"landed_ned": [round(x, 2) for x in d.ned], "top_m": round(top, 2), "modes": names(d.modes),
            "landed_states": names(d.landed)}


async def check_mission_flight(ctx):
    """Mission.upload_mission of four items (a takeoff to 4 m over home, then three waypoints
    12 m and 10 m apart, each with a 1 m acceptance radius), Action.arm,
    Mission.start_mission: MISSION mode, subscribe_mission_progress rises to 4 of 4, every
    waypoint is passed within its radius, and the vehicle holds at the last (items 23, 24)."""
    d = ctx["drones"][0]
    await d.wait_for("a position", lambda: d.position is not None and d.ned is not None, 3.0)
    lat, lon, _ = d.position
    n0, e0, _ = d.ned
    height_m, radius_m = 4.0, 1.0
    offsets = [(0.0, 0.0), (12.0, 0.0), (12.0, 10.0), (0.0, 10.0)]
    items = []
    for i, (north, east) in enumerate(offsets):
        dlat, dlon = offset_deg(lat, north, east)
        action = PlanItem.VehicleAction.TAKEOFF if i == 0 else PlanItem.VehicleAction.NONE
        items.append(PlanItem(latitude_deg=lat + dlat, longitude_deg=lon + dlon, relative_altitude_m=height_m,
                              is_fly_through=False, acceptance_radius_m=radius_m, vehicle_action=action))
    await d.mission.upload_mission(MissionPlan(items))
    progress = []

    async def record_progress():
        async for p in d.mission.subscribe_mission_progress():
            if not progress or progress[-1] != (p.current, p.total):
                progress.append((p.current, p.total))

    recorder = asyncio.ensure_future(record_progress())
    targets = [(n0 + north, e0 + east, -height_m) for north, east in offsets]
    closest = [math.inf] * len(targets)
    try:
        await d.action.arm()
        await d.wait_for("armed", lambda: d.armed is True, 3.0)
        await d.mission.start_mission()
        await d.wait_for("MISSION mode", lambda: FlightMode.MISSION in d.modes, 3.0)
        deadline = time.monotonic() + wall(60.0)
        while time.monotonic() < deadline and not (progress and progress[-1] == (4, 4)):
            for i, t in enumerate(targets):
                closest[i] = min(closest[i], dist(d.ned, t))
            await asyncio.sleep(0.02)
    finally:
        recorder.cancel()
    expect(progress and progress[-1] == (4, 4), f"mission progress {progress}")
    currents = [c for c, _ in progress]
    expect(currents == sorted(currents), f"progress went back: {progress}")
    expect(await d.mission.is_mission_finished(), "is_mission_finished is false")
    # Telemetry samples come every few centimetres of flight at speed 2: 0.3 m over the
    # acceptance radius leaves room for the sample spacing and MAVSDK's latency.
    expect(all(c < radius_m + 0.3 for c in closest[1:]), f"closest to the waypoints {closest}")
    await d.wait_for("HOLD after the mission", lambda: d.modes[-1] == FlightMode.HOLD, wall(5.0))
    expect(dist(d.ned, targets[-1]) < radius_m + 0.3, f"holding at {d.ned}, not {targets[-1]}")
    return {"progress": progress, "closest_m": [round(c, 2) for c in closest], "modes": names(d.modes),
            "holding_ned": [round(x, 2) for x in d.ned]}


def dist(a, b):
    if a is None:
        return math.inf
    return math.sqrt(sum((x - y) ** 2 for x, y in zip(a, b)))


GROUPS = {
    "flight": [
        ("discovered", check_discovered),
        ("health_all_ok_within_5s", check_health_all_ok),
        ("takeoff_altitude_param", check_takeoff_altitude_param),
        ("mission_raw_upload_download_round_trip", check_mission_raw_round_trip),
        ("geofence_upload", check_geofence_upload),
        ("arm_takeoff_hold_land", check_arm_takeoff_hold_land),
        ("offboard_pos_vel_acc_pattern", check_offboard_pattern),
        ("offboard_global_and_attitude", check_offboard_global_and_attitude),
    ],
    "navigation": [
        ("discovered", check_discovered),
        ("takeoff_altitude_param", check_takeoff_altitude_param),
        ("takeoff_disarmed_then_arm", check_takeoff_disarmed_then_arm),
        ("goto_location", check_goto_location),
        ("set_current_speed", check_set_current_speed),
        ("return_to_launch", check_return_to_launch),
    ],
    "mission": [
        ("discovered", check_discovered),
        ("takeoff_altitude_param", check_takeoff_altitude_param),
        ("mission_upload_start_and_progress", check_mission_flight),
        ("return_to_launch", check_return_to_launch),
    ],
    "several": [
        ("discovered_each_under_its_sysid", check_discovered),
        ("health_all_ok_within_5s", check_health_all_ok),
        ("takeoff_altitude_param", check_takeoff_altitude_param),
        ("several_fly_independently", check_several_fly_at_once),
    ],
    "frames": [
        ("discovered_each_under_its_sysid", check_discovered),
        ("each_in_its_own_local_frame", check_own_local_frames),
    ],
}


def report(name, ok, detail, started, xfail=None):
    """One result line; an `xfail` result is a known vehicle deviation, reported, not failed."""
    result = {"name": name, "ok": ok, "seconds": round(time.monotonic() - started, 2), "detail": detail}
    if xfail:
        result["xfail"] = xfail
    print(json.dumps(result, default=str), flush=True)
    if not ok:
        print(f"{'XFAIL' if xfail else 'FAILED'} {name}: {detail}", file=sys.stderr, flush=True)


async def main():
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        print(json.dumps({"mavsdk_version": await mavsdk.version()}), flush=True)
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{ARGS.port}")
        started = time.monotonic()
        try:
            systems = await discover(mavsdk, ARGS.sysid, 10.0)
        except CheckFailed as err:
            report("discover", False, str(err), started)
            return 1
        ctx = {"systems": systems, "drones": [Drone(systems[s], s) for s in ARGS.sysid]}
        for d in ctx["drones"]:
            d.start_recording()
        all_ok = True
        for name, check in GROUPS[ARGS.group]:
            started = time.monotonic()
            try:
                detail, ok = await check(ctx), True
            except CheckFailed as err:
                detail, ok = str(err), False
            except (ActionError, OffboardError, MissionError, MissionRawError, GeofenceError) as err:
                detail, ok = f"{type(err).__name__}: {err}", False
            except Exception:
                detail, ok = traceback.format_exc(), False
            report(name, ok, detail, started)
            all_ok &= ok
            if not ok:
                break  # later checks build on earlier ones
        for d in ctx["drones"]:
            d.stop_recording()
        return 0 if all_ok else 1


if __name__ == "__main__":
    sys.exit(asyncio.run(main()))
