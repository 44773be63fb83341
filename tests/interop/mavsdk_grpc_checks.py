#!/usr/bin/env python3
"""One vehicle flown with MAVSDK's classic gRPC API (PyPI `mavsdk-grpc`, module
`mavsdk_grpc`, which starts its bundled `mavsdk_server`): connect, health, arm, takeoff to
HOLD, offboard with position+velocity+acceleration setpoints, land.

    python mavsdk_grpc_checks.py --port 14640 --grpc-port 50123 --sysid 1 --speed 2

mavsdk_server listens for MAVLink on `udpin://127.0.0.1:PORT` (the vehicle's `--api-target`)
and serves gRPC on GRPC_PORT (a free port: the default 50051 would collide between tests).
Prints one JSON line per check and exits 0 only if each passed; `--speed` is the vehicle's.
"""

import argparse
import asyncio
import json
import math
import sys
import time
import traceback

from mavsdk_grpc import System
from mavsdk_grpc.offboard import AccelerationNed, OffboardError, PositionNedYaw, VelocityNedYaw
from mavsdk_grpc.telemetry import FlightMode, LandedState


def parse_args():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--port", type=int, required=True, help="MAVLink UDP port mavsdk_server listens on")
    parser.add_argument("--grpc-port", type=int, required=True, help="mavsdk_server's gRPC port")
    parser.add_argument("--sysid", type=int, required=True)
    parser.add_argument("--speed", type=float, default=1.0)
    return parser.parse_args()


ARGS = parse_args()


class CheckFailed(Exception):
    pass


def wall(sim_seconds):
    return sim_seconds / ARGS.speed


class State:
    def __init__(self, drone):
        self.drone = drone
        self.modes, self.landed, self.ned, self.armed = [], [], None, None

    def record(self):
        t = self.drone.telemetry

        async def modes():
            async for m in t.flight_mode():
                if not self.modes or self.modes[-1] != m:
                    self.modes.append(m)

        async def landed():
            async for s in t.landed_state():
                if not self.landed or self.landed[-1] != s:
                    self.landed.append(s)

        async def ned():
            async for pv in t.position_velocity_ned():
                self.ned = (pv.position.north_m, pv.position.east_m, pv.position.down_m)

        async def armed():
            async for a in t.armed():
                self.armed = a

        return [asyncio.ensure_future(f()) for f in (modes, landed, ned, armed)]

    async def wait_for(self, what, predicate, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            await asyncio.sleep(0.02)
        raise CheckFailed(f"{what} not within {timeout:.1f} s (modes {[str(m) for m in self.modes]}, "
                          f"landed {[str(s) for s in self.landed]}, ned {self.ned}, armed {self.armed})")


def dist(a, b):
    return math.inf if a is None else math.sqrt(sum((x - y) ** 2 for x, y in zip(a, b)))


async def run(drone, checks):
    st = State(drone)

    async def connects():
        async def first():
            async for state in drone.core.connection_state():
                if state.is_connected:
                    return True
        await asyncio.wait_for(first(), 10.0)
        return "connected"

    async def health():
        async def first():
            async for ok in drone.telemetry.health_all_ok():
                if ok:
                    return True
        started = time.monotonic()
        try:
            await asyncio.wait_for(first(), 5.0)
        except asyncio.TimeoutError:
            raise CheckFailed(f"health_all_ok false after 5 s: {await first_of(drone.telemetry.health())}")
        return {"seconds": round(time.monotonic() - started, 2)}

    async def takeoff_land():
        alt = await drone.action.get_takeoff_altitude()
        await drone.action.arm()
        await st.wait_for("armed", lambda: st.armed is True, 3.0)
        await drone.action.takeoff()
        await st.wait_for("HOLD at altitude", lambda: st.modes and st.modes[-1] == FlightMode.HOLD
                          and st.ned is not None and abs(-st.ned[2] - alt) < 0.3, wall(30.0))
        await drone.action.land()
        await st.wait_for("landed, disarmed", lambda: st.landed and st.landed[-1] == LandedState.ON_GROUND
                          and st.armed is False, wall(40.0))
        modes = [str(m) for m in st.modes]
        if not ("TAKEOFF" in modes and "HOLD" in modes and "LAND" in modes):
            raise CheckFailed(f"modes {modes}")
        return {"takeoff_alt": alt, "modes": modes}

    async def offboard():
        n0, e0, _ = st.ned
        await drone.action.arm()
        await st.wait_for("armed", lambda: st.armed is True, 3.0)
        await drone.offboard.set_position_velocity_acceleration_ned(
            PositionNedYaw(n0, e0, 0.0, 0.0), VelocityNedYaw(0, 0, 0, 0), AccelerationNed(0, 0, 0))
        # MAVSDK's flow: start() right after the first setpoint.
        await drone.offboard.start()
        await st.wait_for("OFFBOARD", lambda: st.modes and st.modes[-1] == FlightMode.OFFBOARD, wall(2.0) + 1.0)
        for (n, e, d) in [(0, 0, -1.5), (1.0, 1.0, -1.5)]:
            target = (n0 + n, e0 + e, d)
            await drone.offboard.set_position_velocity_acceleration_ned(
                PositionNedYaw(*target, 0.0), VelocityNedYaw(0, 0, 0, 0), AccelerationNed(0, 0, 0))
            await st.wait_for(f"reach {target}", lambda: dist(st.ned, target) < 0.1, wall(15.0))
        await drone.offboard.stop()
        await drone.action.land()
        await st.wait_for("landed, disarmed", lambda: st.landed[-1] == LandedState.ON_GROUND
                          and st.armed is False, wall(40.0))
        return {"modes": [str(m) for m in st.modes]}

    tasks = []
    for name, fn in [("connects", connects), ("health_all_ok_within_5s", health),
                     ("arm_takeoff_hold_land", takeoff_land), ("offboard_pos_vel_acc", offboard)]:
        started = time.monotonic()
        try:
            detail, ok = await fn(), True
        except CheckFailed as err:
            detail, ok = str(err), False
        except Exception:
            detail, ok = traceback.format_exc(), False
        checks.append({"name": name, "ok": ok, "seconds": round(time.monotonic() - started, 2), "detail": detail})
        print(json.dumps(checks[-1], default=str), flush=True)
        if not ok:
            print(f"FAILED {name}: {detail}", file=sys.stderr, flush=True)
            break
        if name == "connects":
            tasks = st.record()
    for t in tasks:
        t.cancel()


async def first_of(generator):
    async for value in generator:
        return value


async def main():
    drone = System(port=ARGS.grpc_port)
    await drone.connect(system_address=f"udpin://127.0.0.1:{ARGS.port}")
    checks = []
    try:
        await run(drone, checks)
    finally:
        drone._stop_mavsdk_server()
    return 0 if len(checks) == 4 and all(c["ok"] for c in checks) else 1


if __name__ == "__main__":
    sys.exit(asyncio.run(main()))
