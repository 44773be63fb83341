#!/usr/bin/env python3
"""A user's own ground station in a page of pymavlink, flying several of our vehicles without
our ground: one mavutil connection per vehicle (as to several PX4 SITL instances), OFFBOARD
position setpoints streamed to each at 20 Hz, each armed, flown to its own point, its
telemetry read, then landed until it disarms itself.

    python pymavlink_own_ground.py --vehicle 127.0.0.1:18570:1 --vehicle 127.0.0.1:18571:2 --speed 3

Prints one JSON line per vehicle with what it saw, then `{"ok": true}`; exits non-zero (with
the reason on stderr) if any step fails.
"""

import argparse
import json
import math
import os
import sys
import time

os.environ["MAVLINK20"] = "1"  # PX4 speaks MAVLink 2; pymavlink wants this before import
from pymavlink import mavutil  # noqa: E402

mavlink = mavutil.mavlink
# PX4's OFFBOARD custom mode (main mode << 16), from pymavlink's PX4 numbers.
OFFBOARD = mavutil.PX4_CUSTOM_MAIN_MODE_OFFBOARD << 16
# Position and yaw, velocity, acceleration and yaw rate ignored.
POSITION_ONLY = (
    mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)


class Failed(Exception):
    pass


class Drone:
    def __init__(self, spec, index):
        host, port, sysid = spec.rsplit(":", 2)
        self.sysid = int(sysid)
        self.conn = mavutil.mavlink_connection(f"udpout:{host}:{port}", source_system=255, source_component=190)
        self.conn.target_system, self.conn.target_component = self.sysid, 1
        self.index = index
        self.latest = {}
        self.acks = {}
        self.target = None  # (x, y, z) NED while streaming
        self.started = time.monotonic()
        self.seen = {"modes": [], "landed_states": []}

    def poll(self):
        while True:
            m = self.conn.recv_match(blocking=False)
            if m is None:
                return
            if m.get_type() == "BAD_DATA" or m.get_srcSystem() != self.sysid:
                continue
            self.latest[m.get_type()] = m
            if m.get_type() == "COMMAND_ACK":
                self.acks[m.command] = m
            if m.get_type() == "HEARTBEAT" and self.seen["modes"][-1:] != [m.custom_mode]:
                self.seen["modes"].append(m.custom_mode)
            if m.get_type() == "EXTENDED_SYS_STATE" and self.seen["landed_states"][-1:] != [m.landed_state]:
                self.seen["landed_states"].append(m.landed_state)

    def send_setpoint(self):
        x, y, z = self.target
        self.conn.mav.set_position_target_local_ned_send(
            int((time.monotonic() - self.started) * 1000) + 1, self.sysid, 1,
            mavlink.MAV_FRAME_LOCAL_NED, POSITION_ONLY, x, y, z, 0, 0, 0, 0, 0, 0, 0, 0)

    def command(self, command, *params):
        self.acks.pop(command, None)
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.sysid, 1, command, 0, *p)

    def armed(self):
        hb = self.latest.get("HEARTBEAT")
        return hb is not None and bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


class Ground:
    def __init__(self, drones, speed):
        self.drones = drones
        self.speed = speed
        self.next_stream = 0.0
        self.last_hello = 0.0

    def spin(self, seconds_sim, done=None, what="a step"):
        """Services every connection (heartbeat at 1 Hz, setpoints at 20 Hz) until done(),
        or for `seconds_sim` if there is no done()."""
        deadline = time.monotonic() + seconds_sim / self.speed
        while True:
            now = time.monotonic()
            if now - self.last_hello >= 1.0:
                for d in self.drones:
                    d.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                self.last_hello = now
            if now >= self.next_stream:
                for d in self.drones:
                    if d.target is not None:
                        d.send_setpoint()
                self.next_stream = now + 0.05
            for d in self.drones:
                d.poll()
            if done is not None and done():
                return
            if now >= deadline and done is None:
                return
            if now >= deadline:
                raise Failed(f"{what}: not done within {seconds_sim} s of sim time")
            time.sleep(0.005)

    def command_all(self, command, *params, expect=(mavlink.MAV_RESULT_ACCEPTED,)):
        for d in self.drones:
            d.command(command, *params)
        self.spin(1.0 * self.speed, lambda: all(command in d.acks for d in self.drones), f"ACK of {command}")
        for d in self.drones:
            if d.acks[command].result not in expect:
                raise Failed(f"vehicle {d.sysid}: command {command} result {d.acks[command].result}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--vehicle", action="append", required=True, help="HOST:PORT:SYSID of a GCS link")
    parser.add_argument("--speed", type=float, default=1.0, help="the vehicles' --speed")
    args = parser.parse_args()
    drones = [Drone(spec, i) for i, spec in enumerate(args.vehicle)]
    ground = Ground(drones, args.speed)
    try:
        ground.spin(5.0 * args.speed, lambda: all("LOCAL_POSITION_NED" in d.latest and "HEARTBEAT" in d.latest for d in drones), "first telemetry")
        for d in drones:
            if d.latest["HEARTBEAT"].autopilot != mavlink.MAV_AUTOPILOT_PX4:
                raise Failed(f"vehicle {d.sysid} is not a PX4: {d.latest['HEARTBEAT']}")
        ground.command_all(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        ground.spin(2.0 * args.speed, lambda: all("AUTOPILOT_VERSION" in d.latest for d in drones), "AUTOPILOT_VERSION")

        # Hold where each one stands, switch to OFFBOARD, arm, then fly to a point each.
        for d in drones:
            p = d.latest["LOCAL_POSITION_NED"]
            d.start = (p.x, p.y, p.z)
            d.target = d.start
        ground.spin(1.0)
        ground.command_all(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
        ground.command_all(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        for d in drones:
            x, y, _ = d.start
            d.target = (x + 1.0, y + 0.5 * d.index, -(1.5 + d.index))

        def arrived():
            for d in drones:
                p = d.latest["LOCAL_POSITION_NED"]
                if math.dist((p.x, p.y, p.z), d.target) > 0.15 or math.hypot(p.vx, p.vy, p.vz) > 0.1:
                    return False
            return True

        flight_started = time.monotonic()
        ground.spin(20.0, arrived, "flying to the targets")
        flight_s = (time.monotonic() - flight_started) * args.speed
        ground.spin(0.5)
        report = []
        for d in drones:
            p, g = d.latest["LOCAL_POSITION_NED"], d.latest["GLOBAL_POSITION_INT"]
            report.append({
                "sysid": d.sysid,
                "uid": d.latest["AUTOPILOT_VERSION"].uid,
                "armed_in_offboard": d.armed() and d.latest["HEARTBEAT"].custom_mode == OFFBOARD,
                "target_ned": [round(c, 3) for c in d.target],
                "reached_ned": [round(c, 3) for c in (p.x, p.y, p.z)],
                "relative_alt_m": g.relative_alt / 1000.0,
                "lat_lon_1e7": [g.lat, g.lon],
                "battery_remaining": getattr(d.latest.get("SYS_STATUS"), "battery_remaining", None),
                "flight_s_sim": round(flight_s, 2),
            })
        # Land both (NAV_LAND ends OFFBOARD), stop streaming, wait for the automatic disarm.
        ground.command_all(mavlink.MAV_CMD_NAV_LAND, *([float("nan")] * 7))
        for d in drones:
            d.target = None
        ground.spin(40.0, lambda: all(not d.armed() for d in drones), "landing and disarming")
        for d, r in zip(drones, report):
            r["modes_seen"] = d.seen["modes"]
            r["landed_states_seen"] = d.seen["landed_states"]
            print(json.dumps(r), flush=True)
        print(json.dumps({"ok": True}), flush=True)
        return 0
    except Failed as why:
        print(f"own ground failed: {why}", file=sys.stderr)
        for d in drones:
            print(f"vehicle {d.sysid}: modes {d.seen['modes']}, latest {d.latest.get('LOCAL_POSITION_NED')}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
