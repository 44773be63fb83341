#!/usr/bin/env python3
"""docs/interop.md's observable items checked against one running `vehicle` with pymavlink's own
client code (mavutil connections, its encoders, parameter and mode helpers), as a user's
script or a ground station built on pymavlink would talk to it.

    python pymavlink_checks.py --gcs 127.0.0.1:18570 --sysid 1 --item 3 --mavlink 1

`--item N` runs the checks of docs/interop.md item N (with the checks it builds on first, such as
entering OFFBOARD before flying type masks). Prints `{"item": n, "plan": [names]}` first,
then one JSON line per check, `{"item": n, "name": s, "ok": bool, "detail": ...}` (the item a
check belongs to), and exits 0 only if every planned check ran and passed. `--speed` must be the vehicle's `--speed`:
the vehicle's rates and timeouts are in sim time, this script waits in wall time.

MAVLink 1 (`--mavlink 1`, pymavlink's default) keeps every frame we send in MAVLink 1 for
the whole run (pymavlink would otherwise switch to MAVLink 2 on the first frame it hears);
MAVLink 2 sets MAVLINK20=1 before pymavlink is imported, as pymavlink's docs say.
"""

import argparse
import json
import math
import os
import struct
import sys
import time
import traceback


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--gcs", required=True, help="the vehicle's GCS link, HOST:PORT")
    parser.add_argument("--api", default="", help="the vehicle's API link, HOST:PORT (item 28)")
    parser.add_argument("--sysid", type=int, required=True, help="the vehicle's system id")
    parser.add_argument("--item", type=int, action="append", default=[], help="a docs/interop.md item (repeatable)")
    parser.add_argument("--checks", default="", help="comma-separated check names")
    parser.add_argument("--mavlink", type=int, choices=[1, 2], default=2, help="protocol we send in")
    parser.add_argument("--speed", type=float, default=1.0, help="the vehicle's --speed")
    parser.add_argument("--list", action="store_true", help="list the checks and exit")
    return parser.parse_args(argv)


ARGS = parse_args()
if ARGS.mavlink == 2:
    os.environ["MAVLINK20"] = "1"
else:
    os.environ.pop("MAVLINK20", None)

from pymavlink import mavutil  # noqa: E402  (after MAVLINK20 is decided)

mavlink = mavutil.mavlink

GCS_SYSID, GCS_COMPID = 255, 190
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = (
    mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_TEMPORARILY_REJECTED, mavlink.MAV_RESULT_DENIED,
    mavlink.MAV_RESULT_UNSUPPORTED, mavlink.MAV_RESULT_FAILED,
)


def px4_mode(main, sub=0):
    """PX4's custom mode (docs/interop.md item 11): main << 16 | sub << 24."""
    return main << 16 | sub << 24


# PX4's modes, from pymavlink's PX4 main and sub mode numbers.
POSCTL = px4_mode(mavutil.PX4_CUSTOM_MAIN_MODE_POSCTL)
OFFBOARD = px4_mode(mavutil.PX4_CUSTOM_MAIN_MODE_OFFBOARD)
AUTO_TAKEOFF = px4_mode(mavutil.PX4_CUSTOM_MAIN_MODE_AUTO, mavutil.PX4_CUSTOM_SUB_MODE_AUTO_TAKEOFF)
AUTO_LOITER = px4_mode(mavutil.PX4_CUSTOM_MAIN_MODE_AUTO, mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LOITER)
AUTO_LAND = px4_mode(mavutil.PX4_CUSTOM_MAIN_MODE_AUTO, mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LAND)
AUTO_RTL = px4_mode(mavutil.PX4_CUSTOM_MAIN_MODE_AUTO, mavutil.PX4_CUSTOM_SUB_MODE_AUTO_RTL)
# SET_POSITION_TARGET_LOCAL_NED type masks (docs/interop.md item 15) from pymavlink's
# POSITION_TARGET_TYPEMASK_* bits, a set bit ignoring its field; named by what they use, as
# MAVSDK's setters send them.
_POSITION = (mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
             | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE)
_VELOCITY = (mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
             | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
_ACCELERATION = (mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
                 | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
_YAW, _YAW_RATE = mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE, mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
POSITION_YAW = _VELOCITY | _ACCELERATION | _YAW_RATE  # set_position_ned
VELOCITY_YAW = _POSITION | _ACCELERATION | _YAW_RATE  # set_velocity_ned
POS_VEL_YAW = _ACCELERATION | _YAW_RATE  # set_position_velocity_ned
POS_VEL_ACC_YAW = _YAW_RATE  # set_position_velocity_acceleration_ned
ACCELERATION = _POSITION | _VELOCITY | _YAW | _YAW_RATE  # set_acceleration_ned
# Position on x and y, z ignored: a partial group, flown axis by axis as PX4 flies it.
PARTIAL_POSITION = POSITION_YAW | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
# Acceleration as a force: the one combination PX4 refuses besides an empty one.
FORCE_ACCELERATION = ACCELERATION | mavlink.POSITION_TARGET_TYPEMASK_FORCE_SET
ON_GROUND, IN_AIR, TAKEOFF, LANDING = (
    mavlink.MAV_LANDED_STATE_ON_GROUND, mavlink.MAV_LANDED_STATE_IN_AIR, mavlink.MAV_LANDED_STATE_TAKEOFF,
    mavlink.MAV_LANDED_STATE_LANDING,
)
# MAV_SYS_STATUS_SENSOR bits every PX4 multicopter reports (docs/interop.md item 4).
SENSORS = {"GYRO": 1, "ACCEL": 2, "MAG": 4, "ABS_PRESSURE": 8, "GPS": 32, "PREARM_CHECK": 1 << 28}
PREARM_CHECK = 1 << 28


def int_to_float_bytewise(value):
    """An INT32 parameter's value carried in PARAM_VALUE's float field (PX4's encoding)."""
    return struct.unpack("<f", struct.pack("<i", value))[0]


def float_to_int_bytewise(value):
    return struct.unpack("<i", struct.pack("<f", value))[0]


class CheckFailed(Exception):
    pass


def expect(condition, message):
    if not condition:
        raise CheckFailed(message)


class Vehicle:
    """One pymavlink connection to the vehicle, with what it has heard so far."""

    def __init__(self, address, sysid, version, speed):
        self.sysid = sysid
        self.speed = speed
        self.conn = mavutil.mavlink_connection(
            "udpout:" + address, source_system=GCS_SYSID, source_component=GCS_COMPID
        )
        if version == 1:
            # pymavlink switches to MAVLink 2 on the first 0xFD it reads; a MAVLink-1-only
            # ground (as QGC is at first) does not: stay in v1 on the way out.
            self.conn.first_byte = False
        self.conn.target_system = sysid
        self.conn.target_component = 1
        self.started = time.monotonic()
        self.clock_offset_ms = 0
        self.last_hello = 0.0
        self.texts = []  # (wall time, severity, text)
        self.latest = {}
        self.stream = None  # callable returning a setpoint dict, sent every 1/stream_hz
        self.stream_hz = 20.0
        self.last_setpoint_sent = 0.0
        self.next_setpoint = 0.0
        self.hello()

    # -- sim time ------------------------------------------------------------------------
    def wall(self, sim_seconds):
        """Wall seconds for this many sim seconds."""
        return sim_seconds / self.speed

    def time_boot_ms(self):
        """Our clock for SET_POSITION_TARGET_LOCAL_NED.time_boot_ms (checks may shift it)."""
        return int((time.monotonic() - self.started) * 1000) + 1 + self.clock_offset_ms

    # -- sending -------------------------------------------------------------------------
    def hello(self):
        self.conn.mav.heartbeat_send(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
        )
        self.last_hello = time.monotonic()

    def send_setpoint(self, sp):
        f = dict(x=0.0, y=0.0, z=0.0, vx=0.0, vy=0.0, vz=0.0, afx=0.0, afy=0.0, afz=0.0, yaw=0.0, yaw_rate=0.0)
        f.update(sp)
        self.last_setpoint_sent = time.monotonic()
        self.conn.mav.set_position_target_local_ned_send(
            self.time_boot_ms(), f.get("target", self.sysid), 1, f.get("frame", 1), f["mask"],
            f["x"], f["y"], f["z"], f["vx"], f["vy"], f["vz"], f["afx"], f["afy"], f["afz"],
            f["yaw"], f["yaw_rate"],
        )

    def command(self, command, params=(0,) * 7, target=None, component=1, confirmation=0, kind="long"):
        p = list(params) + [0.0] * (7 - len(params))
        target = self.sysid if target is None else target
        if kind == "long":
            self.conn.mav.command_long_send(target, component, command, confirmation, *p)
        else:
            self.conn.mav.command_int_send(
                target, component, mavlink.MAV_FRAME_GLOBAL, command, 0, 0, p[0], p[1], p[2], p[3],
                int(p[4]), int(p[5]), p[6],
            )

    def ack(self, command, params=(0,) * 7, timeout=1.0, **kw):
        """Sends a command; (COMMAND_ACK or None, wall seconds it took)."""
        sent = time.monotonic()
        self.command(command, params, **kw)
        ack = self.run(timeout, lambda m: m.get_type() == "COMMAND_ACK" and m.command == command)
        return ack, time.monotonic() - sent

    # -- receiving -----------------------------------------------------------------------
    def note(self, m):
        t = m.get_type()
        self.latest[t] = m
        if t == "STATUSTEXT":
            self.texts.append((time.monotonic(), m.severity, m.text))

    def run(self, seconds, until=None):
        """Listens for `seconds` (streaming setpoints if a stream is set) and returns the
        first message for which `until` is true, or None."""
        deadline = time.monotonic() + seconds
        while True:
            now = time.monotonic()
            if now - self.last_hello >= 1.0:
                self.hello()
            if self.stream is not None and now >= self.next_setpoint:
                self.send_setpoint(self.stream())
                self.next_setpoint = max(self.next_setpoint + 1.0 / self.stream_hz, now)
            if now >= deadline:
                return None
            wake = deadline if self.stream is None else min(deadline, self.next_setpoint)
            m = self.conn.recv_match(blocking=True, timeout=max(0.002, wake - now))
            if m is None or m.get_type() == "BAD_DATA" or m.get_srcSystem() != self.sysid:
                continue
            self.note(m)
            if until is not None and until(m):
                return m

    def collect(self, seconds, types=None):
        """Every message (with its wall arrival time) heard during `seconds`."""
        got = []

        def keep(m):
            if types is None or m.get_type() in types:
                got.append((time.monotonic(), m))
            return False

        self.run(seconds, keep)
        return got

    def wait(self, seconds, type_, pred=lambda m: True):
        return self.run(seconds, lambda m: m.get_type() == type_ and pred(m))

    def heartbeat(self, seconds=None):
        return self.wait(seconds if seconds is not None else self.wall(1.5) + 0.5, "HEARTBEAT")

    def wait_mode(self, custom_mode, seconds):
        return self.wait(seconds, "HEARTBEAT", lambda m: m.custom_mode == custom_mode)

    def armed(self):
        hb = self.heartbeat()
        expect(hb is not None, "no HEARTBEAT")
        return bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def texts_since(self, since):
        return [(sev, text) for (t, sev, text) in self.texts if t >= since]

    # -- parameters ----------------------------------------------------------------------
    def param(self, name, timeout=1.0):
        self.conn.param_fetch_one(name)
        return self.wait(timeout, "PARAM_VALUE", lambda m: m.param_id == name)

    def set_param(self, name, value, ptype, timeout=1.0):
        """PARAM_SET with pymavlink's helper (INT32 values encoded bytewise); the echo."""
        wire = int_to_float_bytewise(int(value)) if ptype == mavlink.MAV_PARAM_TYPE_INT32 else float(value)
        self.conn.param_set_send(name, wire, ptype)
        return self.wait(timeout, "PARAM_VALUE", lambda m: m.param_id == name)


CHECKS = {}


def check(item, name):
    def register(fn):
        CHECKS[name] = (item, fn)
        return fn

    return register


# -- Identity and streams (items 1 to 5) -----------------------------------------------------
_BASELINE = {}


def baseline(v):
    """Four wall seconds of everything the vehicle sends, shared by items 1 to 5."""
    if "frames" not in _BASELINE:
        v.run(0.5)  # the vehicle learns of us with our first heartbeat
        seconds = 4.0
        _BASELINE["frames"] = v.collect(seconds)
        _BASELINE["seconds"] = seconds
    return _BASELINE["frames"], _BASELINE["seconds"]


@check(1, "wire_mavlink2_from_s_c_with_sequence")
def wire(v):
    frames, _ = baseline(v)
    expect(frames, "nothing heard")
    v1 = [m.get_type() for _, m in frames if m.get_msgbuf()[0] != 0xFD]
    expect(not v1, f"frames not in MAVLink 2: {v1[:5]}")
    ids = {(m.get_srcSystem(), m.get_srcComponent()) for _, m in frames}
    expect(ids == {(v.sysid, 1)}, f"senders {ids}")
    seqs = [m.get_seq() for _, m in frames]
    gaps = [(a, b) for a, b in zip(seqs, seqs[1:]) if b != (a + 1) % 256]
    expect(not gaps, f"sequence jumps {gaps[:5]} in {len(seqs)} frames")
    return {"frames": len(frames)}


@check(1, "input_in_our_protocol_version_is_accepted")
def input_version(v):
    # Encode and send by hand so the bytes on the wire are known.
    msg = v.conn.mav.command_long_encode(v.sysid, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 242, 0, 0, 0, 0, 0, 0)
    buf = msg.pack(v.conn.mav)
    magic = buf[0]
    expect(magic == (0xFD if ARGS.mavlink == 2 else 0xFE), f"we sent magic {magic:#x}")
    v.conn.write(buf)
    ack = v.wait(1.0, "COMMAND_ACK", lambda m: m.command == mavlink.MAV_CMD_REQUEST_MESSAGE)
    expect(ack is not None and ack.result == ACCEPTED, f"REQUEST_MESSAGE in v{ARGS.mavlink}: {ack}")
    v.conn.mav.ping_send(123456789, 77, 0, 0)  # PX4 answers pings addressed to all (item 13)
    ping = v.wait(1.0, "PING", lambda m: m.seq == 77)
    expect(ping is not None, f"no PING answer to a v{ARGS.mavlink} PING")
    return {"sent_magic": hex(magic), "ack": ack.result}


@check(2, "heartbeat_fields_and_rate")
def heartbeat(v):
    frames, seconds = baseline(v)
    hbs = [(t, m) for t, m in frames if m.get_type() == "HEARTBEAT"]
    rate = len(hbs) / seconds / v.speed
    expect(0.75 <= rate <= 1.25, f"{len(hbs)} heartbeats in {seconds} s at speed {v.speed}")
    h = hbs[-1][1]
    expect(h.type == mavlink.MAV_TYPE_QUADROTOR, f"type {h.type}")
    expect(h.autopilot == mavlink.MAV_AUTOPILOT_PX4, f"autopilot {h.autopilot}")
    expect(h.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, f"base_mode {h.base_mode}")
    expect(not h.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, "armed at start")
    expect(h.system_status == mavlink.MAV_STATE_STANDBY, f"system_status {h.system_status}")
    expect(h.mavlink_version == 3, f"mavlink_version {h.mavlink_version}")
    # pymavlink's own reading of the PX4 custom mode.
    expect(v.conn.flightmode == "POSCTL", f"pymavlink reads mode {v.conn.flightmode!r} ({h.custom_mode})")
    gaps = [b[0] - a[0] for a, b in zip(hbs, hbs[1:])]
    return {"rate_hz": round(rate, 2), "mode": v.conn.flightmode, "max_gap_s": round(max(gaps), 3)}


DEFAULT_RATES = {
    "LOCAL_POSITION_NED": (10, None), "ATTITUDE": (10, None), "ATTITUDE_QUATERNION": (10, None),
    "GLOBAL_POSITION_INT": (10, None), "EXTENDED_SYS_STATE": (4, 6), "SYS_STATUS": (0.7, 1.3),
    "BATTERY_STATUS": (0.7, 1.3), "HOME_POSITION": (0.7, 1.3), "GPS_RAW_INT": (0.7, 1.3),
}


def rates(frames, seconds, speed):
    counts = {}
    for _, m in frames:
        counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    return {k: n / seconds / speed for k, n in counts.items()}


@check(3, "default_stream_rates")
def default_rates(v):
    frames, seconds = baseline(v)
    measured = rates(frames, seconds, v.speed)
    bad = {}
    for name, (low, high) in DEFAULT_RATES.items():
        r = measured.get(name, 0.0)
        if r < low or (high is not None and r > high):
            bad[name] = r
    expect(not bad, f"rates out of range: {bad}")
    return {k: round(measured.get(k, 0), 2) for k in DEFAULT_RATES}


@check(3, "set_message_interval_is_honoured")
def message_interval(v):
    attitude = mavlink.MAVLINK_MSG_ID_ATTITUDE
    detail = {}
    for label, interval_us, low, high in [("5 Hz", 200_000, 4, 6), ("off", -1, 0, 0), ("default", 0, 10, None)]:
        ack, _ = v.ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (attitude, interval_us))
        expect(ack is not None and ack.result == ACCEPTED, f"{label}: {ack}")
        v.run(0.3)
        seconds = 2.0
        r = rates(v.collect(seconds, {"ATTITUDE"}), seconds, v.speed).get("ATTITUDE", 0.0)
        detail[label] = round(r, 2)
        expect(low <= r and (high is None or r <= high), f"ATTITUDE at {r} Hz after {label}: {detail}")
    return detail


@check(4, "sys_status_sensor_bits_and_prearm")
def sys_status(v):
    frames, _ = baseline(v)
    s = [m for _, m in frames if m.get_type() == "SYS_STATUS"]
    expect(s, "no SYS_STATUS")
    s = s[-1]
    missing = {}
    for field in ("onboard_control_sensors_present", "onboard_control_sensors_enabled", "onboard_control_sensors_health"):
        value = getattr(s, field)
        lacking = [n for n, bit in SENSORS.items() if not value & bit]
        if lacking:
            missing[field] = lacking
    expect(not missing, f"disarmed and ready, but missing {missing}")
    return {"present": hex(s.onboard_control_sensors_present), "health": hex(s.onboard_control_sensors_health)}


def consistency(v, frames):
    """GLOBAL_POSITION_INT against LOCAL_POSITION_NED at the same time_boot_ms, and
    HOME_POSITION (docs/interop.md item 5)."""
    local = {m.time_boot_ms: m for _, m in frames if m.get_type() == "LOCAL_POSITION_NED"}
    pairs = [(m, local[m.time_boot_ms]) for _, m in frames if m.get_type() == "GLOBAL_POSITION_INT" and m.time_boot_ms in local]
    expect(pairs, "no GLOBAL_POSITION_INT and LOCAL_POSITION_NED with one time_boot_ms")
    home = v.latest.get("HOME_POSITION")
    expect(home is not None, "no HOME_POSITION")
    worst = {"alt_m": 0.0, "vel_mps": 0.0, "north_m": 0.0, "east_m": 0.0}
    lat0 = math.radians(home.latitude * 1e-7)
    for g, l in pairs:
        worst["alt_m"] = max(worst["alt_m"], abs(g.relative_alt / 1000.0 + (l.z - home.z)))
        worst["vel_mps"] = max(worst["vel_mps"], abs(g.vx / 100.0 - l.vx), abs(g.vy / 100.0 - l.vy), abs(g.vz / 100.0 - l.vz))
        north = math.radians((g.lat - home.latitude) * 1e-7) * 6_371_000.0
        east = math.radians((g.lon - home.longitude) * 1e-7) * 6_371_000.0 * math.cos(lat0)
        worst["north_m"] = max(worst["north_m"], abs(north - (l.x - home.x)))
        worst["east_m"] = max(worst["east_m"], abs(east - (l.y - home.y)))
    expect(worst["alt_m"] <= 0.1, f"relative_alt vs -z: {worst}")
    expect(worst["vel_mps"] <= 0.02, f"velocities (cm/s vs m/s): {worst}")
    expect(worst["north_m"] <= 0.5 and worst["east_m"] <= 0.5, f"lat/lon vs x/y: {worst}")
    last_g, last_l = pairs[-1]
    return {
        "pairs": len(pairs),
        "worst": {k: round(x, 4) for k, x in worst.items()},
        "relative_alt_m": last_g.relative_alt / 1000.0,
        "z_m": round(last_l.z, 3),
    }


@check(5, "global_and_local_position_agree")
def position_consistency(v):
    frames, _ = baseline(v)
    return consistency(v, frames)


# -- Addressing (item 6) -----------------------------------------------------------------------
@check(6, "commands_for_other_targets_are_ignored")
def target_filtering(v):
    arm = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    for target, component in [(v.sysid + 1, 1), (v.sysid, 99)]:
        sent = time.monotonic()
        v.command(arm, (1,), target=target, component=component)
        ack = v.wait(1.0, "COMMAND_ACK")
        expect(ack is None, f"ARM for {target}/{component} answered: {ack}")
        expect(not v.armed(), f"ARM for {target}/{component} armed the vehicle")
        expect(not v.texts_since(sent), f"ARM for {target}/{component} said {v.texts_since(sent)}")
    # A PARAM_REQUEST_READ for another system: no PARAM_VALUE.
    v.conn.mav.param_request_read_send(v.sysid + 1, 1, b"MAV_SYS_ID", -1)
    expect(v.wait(0.7, "PARAM_VALUE") is None, "PARAM_REQUEST_READ for another system answered")
    # Broadcast (0/0) is for us.
    ack, _ = v.ack(mavlink.MAV_CMD_REQUEST_MESSAGE, (242,), target=0, component=0)
    expect(ack is not None and ack.result == ACCEPTED, f"broadcast command: {ack}")
    return {"ignored": ["ARM to sysid+1", "ARM to component 99", "PARAM_REQUEST_READ to sysid+1"], "broadcast": "answered"}


@check(7, "two_gcs_on_one_port_both_get_telemetry")
def two_gcs(v):
    other = mavutil.mavlink_connection("udpout:" + ARGS.gcs, source_system=GCS_SYSID, source_component=GCS_COMPID)
    try:
        other.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        theirs = other.recv_match(type="HEARTBEAT", blocking=True, timeout=v.wall(2.0) + 0.5)
        ours = v.heartbeat()
        expect(theirs is not None and theirs.get_srcSystem() == v.sysid, f"the second GCS heard {theirs}")
        expect(ours is not None, "the first GCS stopped hearing the vehicle")
        position = other.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=1.0)
        expect(position is not None, "the second GCS gets no LOCAL_POSITION_NED")
        return {"both_hear": True}
    finally:
        other.close()


# -- Commands (items 8, 9, 13) -----------------------------------------------------------------
@check(8, "one_ack_per_command_within_100ms_addressed_to_us")
def one_ack(v):
    cmds = [
        (mavlink.MAV_CMD_REQUEST_MESSAGE, (242,), "long"),
        (mavlink.MAV_CMD_REQUEST_MESSAGE, (148,), "int"),
        (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0,), "long"),  # disarm while disarmed: accepted
        (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, 1_000_000), "int"),
        (31_999, (), "long"),
    ]
    detail = []
    for command, params, kind in cmds:
        sent = time.monotonic()
        v.command(command, params, kind=kind)
        acks = v.collect(0.6, {"COMMAND_ACK"})
        mine = [(t, m) for t, m in acks if m.command == command]
        expect(len(mine) == 1, f"{kind} {command}: {len(mine)} ACKs")
        t, ack = mine[0]
        latency = t - sent
        expect(latency <= 0.1, f"{kind} {command}: ACK after {latency:.3f} s")
        tgt = (getattr(ack, "target_system", GCS_SYSID), getattr(ack, "target_component", GCS_COMPID))
        expect(tgt == (GCS_SYSID, GCS_COMPID), f"{kind} {command}: ACK addressed to {tgt}")
        detail.append({"command": command, "kind": kind, "result": ack.result, "latency_ms": round(latency * 1000, 1)})
    return detail


@check(8, "unknown_commands_are_unsupported")
def unknown_command(v):
    detail = {}
    for kind in ("long", "int"):
        for command in (31_999, 45_678):
            ack, took = v.ack(command, kind=kind)
            expect(ack is not None, f"{kind} {command}: silence")
            expect(ack.result == UNSUPPORTED, f"{kind} {command}: result {ack.result}")
            detail[f"{kind}:{command}"] = round(took * 1000, 1)
    return {"latency_ms": detail}


@check(8, "a_resend_is_acknowledged_again_and_acts_once")
def resend(v):
    arm = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    sent = time.monotonic()
    first, _ = v.ack(arm, (1,), confirmation=0)
    second, _ = v.ack(arm, (1,), confirmation=1)
    expect(first is not None and first.result == ACCEPTED, f"arm: {first}")
    expect(second is not None and second.result == ACCEPTED, f"resent arm: {second}")
    v.run(0.3)
    armed_texts = [t for _, t in v.texts_since(sent) if "rmed" in t]
    expect(len(armed_texts) == 1, f"STATUSTEXTs {armed_texts}: the arm acted more than once")
    ack, _ = v.ack(arm, (0,))
    expect(ack is not None and ack.result == ACCEPTED, f"disarm: {ack}")
    expect(not v.armed(), "still armed")
    return {"texts": armed_texts}


@check(9, "autopilot_version_on_request")
def autopilot_version(v):
    detail = {}
    for label, command, params in [
        ("REQUEST_MESSAGE", mavlink.MAV_CMD_REQUEST_MESSAGE, (148,)),
        ("REQUEST_AUTOPILOT_CAPABILITIES", mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, (1,)),
    ]:
        v.command(command, params)
        got = v.collect(1.0, {"COMMAND_ACK", "AUTOPILOT_VERSION"})
        acks = [m for _, m in got if m.get_type() == "COMMAND_ACK" and m.command == command]
        versions = [m for _, m in got if m.get_type() == "AUTOPILOT_VERSION"]
        expect(len(acks) == 1 and acks[0].result == ACCEPTED, f"{label}: ACKs {acks}")
        expect(len(versions) >= 1, f"{label}: no AUTOPILOT_VERSION")
        av = versions[0]
        caps = {
            "MISSION_INT": mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
            "COMMAND_INT": mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
            "PARAM_ENCODE_BYTEWISE": mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
            "SET_POSITION_TARGET_LOCAL_NED": mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
            "MAVLINK2": mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
        }
        lacking = [n for n, bit in caps.items() if not av.capabilities & bit]
        expect(not lacking, f"{label}: capabilities {av.capabilities:#x} lack {lacking}")
        sw = av.flight_sw_version
        version = (sw >> 24 & 0xFF, sw >> 16 & 0xFF, sw >> 8 & 0xFF)
        expect(version[:2] >= (1, 15), f"flight_sw_version {sw:#x} = {version}")
        expect(av.uid != 0, "uid 0")
        detail[label] = {"capabilities": hex(av.capabilities), "flight_sw": "%d.%d.%d" % version, "uid": av.uid}
    return detail


@check(9, "home_position_on_request")
def home_position(v):
    detail = {}
    for kind in ("long", "int"):
        v.run(0.2)
        sent = time.monotonic()
        v.command(mavlink.MAV_CMD_REQUEST_MESSAGE, (242,), kind=kind)
        got = v.collect(0.4, {"COMMAND_ACK", "HOME_POSITION"})
        acks = [m for _, m in got if m.get_type() == "COMMAND_ACK"]
        homes = [t - sent for t, m in got if m.get_type() == "HOME_POSITION"]
        expect(acks and acks[0].result == ACCEPTED, f"{kind}: {acks}")
        expect(homes, f"{kind}: no HOME_POSITION within 0.4 s")
        detail[kind] = round(homes[0] * 1000, 1)
    return {"home_after_ms": detail}


@check(9, "unsupported_message_requests_are_unsupported")
def unsupported_requests(v):
    detail = {}
    for message_id in (397, 395, 435, 12_345):
        ack, took = v.ack(mavlink.MAV_CMD_REQUEST_MESSAGE, (message_id,), timeout=0.5)
        expect(ack is not None and ack.result == UNSUPPORTED, f"REQUEST_MESSAGE {message_id}: {ack}")
        detail[message_id] = round(took * 1000, 1)
    return {"latency_ms": detail}


@check(13, "ping_is_answered")
def ping(v):
    detail = []
    for seq, time_usec in [(1, 1_000_001), (4242, 987_654_321_012)]:
        v.conn.mav.ping_send(time_usec, seq, 0, 0)
        p = v.wait(1.0, "PING", lambda m: m.seq == seq)
        expect(p is not None, f"no PING {seq}")
        expect(p.time_usec == time_usec, f"time_usec {p.time_usec} for {time_usec}")
        expect((p.target_system, p.target_component) == (GCS_SYSID, GCS_COMPID), f"PING to {p.target_system}/{p.target_component}")
        detail.append({"seq": p.seq, "time_usec": p.time_usec})
    return detail


# MAVFTP opcodes and error codes, from the MAVLink FTP specification.
FTP_TERMINATE_SESSION, FTP_LIST_DIRECTORY, FTP_OPEN_FILE_RO, FTP_ACK, FTP_NAK = 1, 3, 4, 128, 129
FTP_ERR_INVALID_SESSION, FTP_ERR_UNKNOWN_COMMAND, FTP_ERR_FILE_NOT_FOUND = 4, 7, 10


def ftp_send(v, seq, session, opcode, data=b"", target=None):
    """One MAVFTP request: the 12-byte header (seq u16, session, opcode, size, req_opcode,
    burst_complete, padding, offset u32), the data, zeros to 251 bytes."""
    payload = struct.pack("<HBBBBBBI", seq, session, opcode, len(data), 0, 0, 0, 0) + data
    payload = list(payload) + [0] * (251 - len(payload))
    v.conn.mav.file_transfer_protocol_send(0, v.sysid if target is None else target, 1, payload)


def ftp_reply(m):
    seq, session, opcode, size, req_opcode, _, _, offset = struct.unpack("<HBBBBBBI", bytes(m.payload[:12]))
    return {"seq": seq, "session": session, "opcode": opcode, "size": size, "req_opcode": req_opcode,
            "data": list(m.payload[12:12 + size]), "to": (m.target_system, m.target_component)}


@check(19, "mavftp_requests_get_a_nak_at_once")
def ftp_nak(v):
    v.command(mavlink.MAV_CMD_REQUEST_MESSAGE, (148,))
    av = v.wait(1.0, "AUTOPILOT_VERSION")
    expect(av is not None, "no AUTOPILOT_VERSION")
    expect(not av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_FTP, f"FTP offered: {av.capabilities:#x}")
    detail = {}
    # (label, seq, session, opcode, data, expected error): MAVProxy's parameter download
    # first, then a listing, a session that does not exist and an opcode nobody defined.
    for label, seq, session, opcode, data, error in [
        ("OpenFileRO @PARAM/param.pck", 7, 3, FTP_OPEN_FILE_RO, b"@PARAM/param.pck?withdefaults=1", FTP_ERR_FILE_NOT_FOUND),
        ("ListDirectory /", 65535, 200, FTP_LIST_DIRECTORY, b"/", FTP_ERR_FILE_NOT_FOUND),
        ("TerminateSession", 12, 5, FTP_TERMINATE_SESSION, b"", FTP_ERR_INVALID_SESSION),
        ("opcode 99", 1, 0, 99, b"", FTP_ERR_UNKNOWN_COMMAND),
    ]:
        sent = time.monotonic()
        ftp_send(v, seq, session, opcode, data)
        got = v.collect(0.5, {"FILE_TRANSFER_PROTOCOL"})
        expect(len(got) == 1, f"{label}: {len(got)} replies")
        t, m = got[0]
        r = ftp_reply(m)
        want = {"seq": (seq + 1) % 65536, "session": session, "opcode": FTP_NAK, "size": 1, "req_opcode": opcode,
                "data": [error], "to": (GCS_SYSID, GCS_COMPID)}
        expect({k: r[k] for k in want} == want, f"{label}: {r}, wanted {want}")
        detail[label] = {"error": error, "ms": round((t - sent) * 1000, 1)}
    # Not for us, or not a request: silence.
    ftp_send(v, 20, 1, FTP_OPEN_FILE_RO, b"@PARAM/param.pck", target=v.sysid + 1)
    expect(v.wait(0.5, "FILE_TRANSFER_PROTOCOL") is None, "an FTP request for another system was answered")
    ftp_send(v, 21, 1, FTP_ACK)
    expect(v.wait(0.5, "FILE_TRANSFER_PROTOCOL") is None, "an FTP ACK was answered")
    detail["ignored"] = ["OpenFileRO for sysid+1", "an ACK"]
    return detail


# -- Parameters and missions (items 17, 18) -----------------------------------------------------
_PARAMS = {}


def fetch_all(v):
    """The whole list with pymavlink's param_fetch_all; {name: PARAM_VALUE}, seconds."""
    if "values" not in _PARAMS:
        started = time.monotonic()
        v.conn.param_fetch_start = 0
        v.conn.param_fetch_all()
        values, count = {}, None

        def more(m):
            nonlocal count
            if m.get_type() == "PARAM_VALUE":
                count = m.param_count
                values[m.param_index] = m
            return count is not None and len(values) >= count

        v.run(3.0, more)
        _PARAMS["values"] = values
        _PARAMS["count"] = count
        _PARAMS["seconds"] = time.monotonic() - started
    return _PARAMS["values"], _PARAMS["count"], _PARAMS["seconds"]


@check(17, "param_request_list_count_and_indices")
def param_list(v):
    values, count, seconds = fetch_all(v)
    expect(count, "no PARAM_VALUE")
    expect(sorted(values) == list(range(count)), f"indices {sorted(values)[:10]}... of {count}")
    expect(seconds <= 2.0 / 1.0, f"the list took {seconds:.2f} s")
    counts = {m.param_count for m in values.values()}
    expect(counts == {count}, f"param_count varies: {counts}")
    names = {m.param_id for m in values.values()}
    required = ["MIS_TAKEOFF_ALT", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MAV_SYS_ID", "SYS_AUTOSTART"]
    expect(all(n in names for n in required), f"missing {[n for n in required if n not in names]}")
    # pymavlink's own parameter table filled itself from the same stream.
    expect(all(n in v.conn.params for n in required), "pymavlink's conn.params lacks some")
    return {"count": count, "seconds": round(seconds, 3)}


@check(17, "param_read_by_name_and_index")
def param_read(v):
    values, _, _ = fetch_all(v)
    by_name = {m.param_id: m for m in values.values()}
    target = by_name["MIS_TAKEOFF_ALT"]
    got = v.param("MIS_TAKEOFF_ALT")
    expect(got is not None, "no answer by name")
    expect((got.param_index, got.param_value, got.param_type) == (target.param_index, target.param_value, target.param_type),
           f"by name {got} vs list {target}")
    k = by_name["COM_OBL_RC_ACT"].param_index
    v.conn.param_fetch_one(str(k))  # pymavlink's helper reads by index when given a number
    got = v.wait(1.0, "PARAM_VALUE", lambda m: m.param_index == k)
    expect(got is not None and got.param_id == "COM_OBL_RC_ACT", f"index {k}: {got}")
    return {"MIS_TAKEOFF_ALT": target.param_value, "index_of_COM_OBL_RC_ACT": k}


@check(17, "param_set_is_echoed")
def param_set(v):
    echo = v.set_param("MIS_TAKEOFF_ALT", 3.25, mavlink.MAV_PARAM_TYPE_REAL32)
    expect(echo is not None and abs(echo.param_value - 3.25) < 1e-6, f"echo {echo}")
    expect(echo.param_type == mavlink.MAV_PARAM_TYPE_REAL32, f"type {echo.param_type}")
    again = v.param("MIS_TAKEOFF_ALT")
    expect(again is not None and abs(again.param_value - 3.25) < 1e-6, f"read back {again}")
    values, _, _ = fetch_all(v)
    original = next(m.param_value for m in values.values() if m.param_id == "MIS_TAKEOFF_ALT")
    restored = v.set_param("MIS_TAKEOFF_ALT", original, mavlink.MAV_PARAM_TYPE_REAL32)
    expect(restored is not None, "no echo on restore")
    return {"set": 3.25, "echo": echo.param_value, "restored": restored.param_value}


@check(17, "integers_are_bytewise")
def param_bytewise(v):
    detail = {}
    for name in ("MAV_SYS_ID", "SYS_AUTOSTART", "COM_OBL_RC_ACT"):
        m = v.param(name)
        expect(m is not None, f"no {name}")
        expect(m.param_type == mavlink.MAV_PARAM_TYPE_INT32, f"{name} type {m.param_type}")
        detail[name] = float_to_int_bytewise(m.param_value)
    expect(detail["MAV_SYS_ID"] == v.sysid, f"MAV_SYS_ID {detail['MAV_SYS_ID']} (bytewise)")
    expect(detail["SYS_AUTOSTART"] != 0, "SYS_AUTOSTART 0")
    echo = v.set_param("COM_OBL_RC_ACT", 4, mavlink.MAV_PARAM_TYPE_INT32)
    expect(echo is not None and float_to_int_bytewise(echo.param_value) == 4,
           f"set COM_OBL_RC_ACT 4 bytewise: echo {echo and float_to_int_bytewise(echo.param_value)}")
    back = v.set_param("COM_OBL_RC_ACT", detail["COM_OBL_RC_ACT"], mavlink.MAV_PARAM_TYPE_INT32)
    expect(back is not None and float_to_int_bytewise(back.param_value) == detail["COM_OBL_RC_ACT"], "restore")
    detail["raw_float_of_4"] = int_to_float_bytewise(4)
    return detail


MISSION_TYPES = {"MISSION": 0, "FENCE": 1, "RALLY": 2}


@check(18, "mission_protocol_per_mission_type")
def missions(v):
    detail = {}
    for label, t in MISSION_TYPES.items():
        v.conn.mav.mission_request_list_send(v.sysid, 1, t)
        count = v.wait(1.0, "MISSION_COUNT")
        expect(count is not None, f"{label}: no MISSION_COUNT")
        expect(count.mission_type == t, f"{label}: MISSION_COUNT mission_type {count.mission_type}")
        expect(count.count == 0, f"{label}: count {count.count}")
        expect((count.target_system, count.target_component) == (GCS_SYSID, GCS_COMPID), f"{label}: to {count.target_system}")
        # Closing the (empty) download: accepted silently.
        v.conn.mav.mission_ack_send(v.sysid, 1, mavlink.MAV_MISSION_ACCEPTED, t)
        noise = v.collect(0.4, {"MISSION_ACK", "MISSION_COUNT", "MISSION_REQUEST", "MISSION_REQUEST_INT"})
        expect(not noise, f"{label}: our MISSION_ACK was answered: {noise}")
        v.conn.mav.mission_clear_all_send(v.sysid, 1, t)
        ack = v.wait(1.0, "MISSION_ACK")
        expect(ack is not None, f"{label}: no MISSION_ACK to CLEAR_ALL")
        expect(ack.type == mavlink.MAV_MISSION_ACCEPTED and ack.mission_type == t, f"{label}: {ack}")
        detail[label] = {"count": count.count, "clear_all": ack.type}
    # pymavlink's own helper (mission_type left at its default, MISSION).
    v.conn.waypoint_request_list_send()
    count = v.wait(1.0, "MISSION_COUNT")
    expect(count is not None and count.mission_type == 0, f"waypoint_request_list_send: {count}")
    return detail


# -- Mission transfers (item 23) ----------------------------------------------------------------
@check(23, "float_mission_item_upload_and_download")
def float_mission_items(v):
    """An old client's upload: MISSION_ITEM (float degrees) answering whatever request the
    vehicle sends; after the first float item it asks with MISSION_REQUEST. A download with
    MISSION_REQUEST gets MISSION_ITEM back, with the degrees as sent (to float precision)."""
    gp = v.latest.get("GLOBAL_POSITION_INT") or v.wait(1.0, "GLOBAL_POSITION_INT")
    lat, lon = gp.lat * 1e-7, gp.lon * 1e-7
    items = [
        (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_CMD_NAV_TAKEOFF, lat, lon, 5.0),
        (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_CMD_NAV_WAYPOINT, lat + 1e-4, lon, 10.0),
        (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_CMD_NAV_WAYPOINT, lat + 1e-4, lon + 1e-4, 10.0),
    ]
    v.conn.mav.mission_count_send(v.sysid, 1, len(items), mavlink.MAV_MISSION_TYPE_MISSION)
    requests = []
    ack = None
    deadline = time.monotonic() + 3.0
    while ack is None and time.monotonic() < deadline:
        m = v.run(1.0, lambda m: m.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"))
        expect(m is not None, f"no request or MISSION_ACK after {requests}")
        if m.get_type() == "MISSION_ACK":
            ack = m
            break
        requests.append((m.get_type(), m.seq))
        frame, command, x, y, z = items[m.seq]
        v.conn.mav.mission_item_send(v.sysid, 1, m.seq, frame, command, 0, 1, 0, 2.0, 0, float("nan"), x, y, z,
                                     mavlink.MAV_MISSION_TYPE_MISSION)
    expect(ack is not None and ack.type == mavlink.MAV_MISSION_ACCEPTED, f"upload: {ack}")
    expect(requests == [("MISSION_REQUEST_INT", 0), ("MISSION_REQUEST", 1), ("MISSION_REQUEST", 2)],
           f"requests {requests}")
    expect((ack.target_system, ack.target_component) == (GCS_SYSID, GCS_COMPID), f"ack to {ack.target_system}")
    # The download, in the float form.
    v.conn.mav.mission_request_list_send(v.sysid, 1, mavlink.MAV_MISSION_TYPE_MISSION)
    count = v.wait(1.0, "MISSION_COUNT")
    expect(count is not None and count.count == len(items), f"MISSION_COUNT {count}")
    got = []
    for seq in range(len(items)):
        v.conn.mav.mission_request_send(v.sysid, 1, seq, mavlink.MAV_MISSION_TYPE_MISSION)
        m = v.wait(1.0, "MISSION_ITEM", lambda m: m.seq == seq)
        expect(m is not None, f"no MISSION_ITEM {seq}")
        frame, command, x, y, z = items[seq]
        # f32 degrees near 47° resolve to about 4e-6°; the vehicle keeps 1e-7° integers.
        expect((m.frame, m.command) == (frame, command) and abs(m.x - x) < 1e-5 and abs(m.y - y) < 1e-5
               and abs(m.z - z) < 1e-3 and math.isnan(m.param4), f"item {seq}: {m} for {items[seq]}")
        got.append([m.frame, m.command, round(m.x, 5), round(m.y, 5), m.z])
    v.conn.mav.mission_ack_send(v.sysid, 1, mavlink.MAV_MISSION_ACCEPTED, mavlink.MAV_MISSION_TYPE_MISSION)
    # NaN latitude in the float form: refused with INVALID_PARAM5_X, the mission kept.
    v.conn.mav.mission_count_send(v.sysid, 1, 1, mavlink.MAV_MISSION_TYPE_MISSION)
    expect(v.wait(1.0, "MISSION_REQUEST_INT") is not None, "no request for the NaN upload")
    v.conn.mav.mission_item_send(v.sysid, 1, 0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_CMD_NAV_WAYPOINT,
                                 0, 1, 0, 0, 0, 0, float("nan"), lon, 5.0, mavlink.MAV_MISSION_TYPE_MISSION)
    nack = v.wait(1.0, "MISSION_ACK")
    expect(nack is not None and nack.type == mavlink.MAV_MISSION_INVALID_PARAM5_X, f"NaN latitude: {nack}")
    v.conn.mav.mission_request_list_send(v.sysid, 1, mavlink.MAV_MISSION_TYPE_MISSION)
    kept = v.wait(1.0, "MISSION_COUNT")
    expect(kept is not None and kept.count == len(items), f"after the refused upload: {kept}")
    v.conn.mav.mission_ack_send(v.sysid, 1, mavlink.MAV_MISSION_ACCEPTED, mavlink.MAV_MISSION_TYPE_MISSION)
    return {"requests": requests, "downloaded": got, "opaque_id": getattr(ack, "opaque_id", None), "nan_latitude": nack.type}


# -- Flight: arming, modes, takeoff and landing (items 4, 5, 10, 11, 12) ------------------------
def hold_here(v, mask=POSITION_YAW):
    lp = v.latest.get("LOCAL_POSITION_NED") or v.wait(1.0, "LOCAL_POSITION_NED")
    x, y, z = lp.x, lp.y, lp.z
    return lambda: {"mask": mask, "x": x, "y": y, "z": z}


@check(10, "arm_and_disarm_show_in_the_heartbeat")
def arm_disarm(v):
    sent = time.monotonic()
    v.conn.arducopter_arm()  # pymavlink's own helper: COMMAND_LONG 400, p1 = 1
    ack = v.wait(1.0, "COMMAND_ACK", lambda m: m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    expect(ack is not None and ack.result == ACCEPTED, f"arm: {ack}")
    hb = v.heartbeat()
    expect(hb is not None and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, f"heartbeat after arm {hb}")
    expect(hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, f"base_mode {hb.base_mode}")
    expect(hb.system_status == mavlink.MAV_STATE_ACTIVE, f"armed system_status {hb.system_status}")
    expect(v.conn.motors_armed(), "pymavlink's motors_armed() says no")
    v.conn.arducopter_disarm()
    ack = v.wait(1.0, "COMMAND_ACK", lambda m: m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    expect(ack is not None and ack.result == ACCEPTED, f"disarm: {ack}")
    hb = v.heartbeat()
    expect(hb is not None and not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, "heartbeat still armed")
    expect(hb.system_status == mavlink.MAV_STATE_STANDBY, f"disarmed system_status {hb.system_status}")
    expect(not v.conn.motors_armed(), "pymavlink's motors_armed() says yes")
    return {"texts": [t for _, t in v.texts_since(sent)]}


@check(10, "refused_arming_is_rejected_with_a_reason_and_prearm_cleared")
def arm_refused(v):
    # A way to make arming refusable from outside: OFFBOARD (entered disarmed with a stream)
    # whose stream has stopped. The loss timeout is raised first so no failsafe interferes.
    old = v.param("COM_OF_LOSS_T")
    expect(old is not None, "no COM_OF_LOSS_T")
    expect(v.set_param("COM_OF_LOSS_T", 30.0, mavlink.MAV_PARAM_TYPE_REAL32) is not None, "set COM_OF_LOSS_T")
    try:
        v.stream = hold_here(v)
        v.run(0.6)
        ack, _ = v.ack(mavlink.MAV_CMD_DO_SET_MODE, (1, 6, 0))
        expect(ack is not None and ack.result == ACCEPTED, f"OFFBOARD with a stream: {ack}")
        v.stream = None
        v.run(v.wall(1.0) + 0.1)  # over 0.5 s of sim time without setpoints
        status = v.wait(v.wall(1.5) + 0.3, "SYS_STATUS")
        expect(status is not None, "no SYS_STATUS")
        expect(not status.onboard_control_sensors_health & PREARM_CHECK,
               f"arming would be refused but PREARM_CHECK health is set ({status.onboard_control_sensors_health:#x})")
        sent = time.monotonic()
        ack, _ = v.ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,))
        expect(ack is not None and ack.result in (TEMPORARILY_REJECTED, DENIED), f"arm: {ack}")
        v.run(0.3)
        why = v.texts_since(sent)
        expect(why, "no STATUSTEXT saying why")
        expect(not v.armed(), "armed anyway")
        return {"result": ack.result, "statustext": why, "health": hex(status.onboard_control_sensors_health)}
    finally:
        v.stream = None
        v.ack(mavlink.MAV_CMD_DO_SET_MODE, (1, 3, 0))
        v.set_param("COM_OF_LOSS_T", old.param_value, mavlink.MAV_PARAM_TYPE_REAL32)


# (name, main, sub): every PX4 mode a ground can ask for, and what a PX4 multicopter with
# GPS but no RC and no mission does with each.
MODES = [
    ("POSCTL", 3, 0, True), ("AUTO.LOITER", 4, 3, True), ("AUTO.TAKEOFF", 4, 2, True),
    ("AUTO.LAND", 4, 6, True), ("AUTO.RTL", 4, 5, True),
    ("MANUAL", 1, 0, False), ("ALTCTL", 2, 0, False), ("ACRO", 5, 0, False), ("STABILIZED", 7, 0, False),
    ("AUTO.MISSION", 4, 4, False), ("AUTO.READY", 4, 1, False),
    ("RATTITUDE", 8, 0, False),
]


@check(11, "every_mode_by_do_set_mode")
def set_modes(v):
    detail = {}
    for name, main, sub, accepted in MODES:
        before = v.heartbeat()
        sent = time.monotonic()
        ack, _ = v.ack(mavlink.MAV_CMD_DO_SET_MODE, (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub))
        expect(ack is not None, f"{name}: no ACK")
        if accepted:
            expect(ack.result == ACCEPTED, f"{name}: result {ack.result}")
            hb = v.wait_mode(px4_mode(main, sub), v.wall(1.0) + 0.5)
            expect(hb is not None, f"{name}: heartbeat never showed {px4_mode(main, sub)}")
            detail[name] = {"custom_mode": hb.custom_mode, "pymavlink": v.conn.flightmode}
        else:
            expect(ack.result != ACCEPTED, f"{name}: accepted without the means to fly it")
            v.run(0.2)
            hb = v.heartbeat()
            expect(hb.custom_mode == before.custom_mode, f"{name}: refused but mode became {hb.custom_mode}")
            texts = [t for _, t in v.texts_since(sent)]
            expect(texts, f"{name}: refused ({ack.result}) without a STATUSTEXT")
            detail[name] = {"result": ack.result, "why": texts[0]}
    # The same through pymavlink's PX4 mode table (its p1 has more base_mode flags set).
    for name, expected in [("LOITER", AUTO_LOITER), ("POSCTL", POSCTL)]:
        v.conn.set_mode_px4(name, None, None)
        ack = v.wait(1.0, "COMMAND_ACK", lambda m: m.command == mavlink.MAV_CMD_DO_SET_MODE)
        expect(ack is not None and ack.result == ACCEPTED, f"set_mode_px4({name}): {ack}")
        expect(v.wait_mode(expected, v.wall(1.0) + 0.5) is not None, f"set_mode_px4({name}) not shown")
        detail["pymavlink set_mode_px4 " + name] = v.conn.flightmode
    return detail


def landed_states(frames):
    states = []
    for _, m in frames:
        if m.get_type() == "EXTENDED_SYS_STATE" and (not states or states[-1] != m.landed_state):
            states.append(m.landed_state)
    return states


@check(12, "takeoff_loiter_land_and_auto_disarm")
def takeoff_land(v):
    nan = float("nan")
    detail = {}
    alt = v.param("MIS_TAKEOFF_ALT").param_value
    # QGroundControl's Takeoff: NAV_TAKEOFF while disarmed (AUTO.TAKEOFF, item 22), then arm.
    ack, _ = v.ack(mavlink.MAV_CMD_NAV_TAKEOFF, (nan,) * 7)
    expect(ack is not None and ack.result == ACCEPTED, f"takeoff disarmed: {ack}")
    t0 = time.monotonic()
    ack, _ = v.ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,))
    expect(ack is not None and ack.result == ACCEPTED, f"arm: {ack}")
    seen_modes, frames = [], []

    def until_loiter(m):
        frames.append((time.monotonic(), m))
        if m.get_type() == "HEARTBEAT" and (not seen_modes or seen_modes[-1] != m.custom_mode):
            seen_modes.append(m.custom_mode)
        return m.get_type() == "HEARTBEAT" and m.custom_mode == AUTO_LOITER

    expect(v.run(v.wall(30.0), until_loiter) is not None, f"never AUTO.LOITER; modes {seen_modes}")
    expect(AUTO_TAKEOFF in seen_modes, f"AUTO.TAKEOFF never shown: {seen_modes}")

    # The landed state turns IN_AIR as the takeoff hands over to LOITER, so the 5 Hz
    # EXTENDED_SYS_STATE that says so may come just after the HEARTBEAT that shows LOITER.
    def until_in_air(m):
        frames.append((time.monotonic(), m))
        return m.get_type() == "EXTENDED_SYS_STATE" and m.landed_state == IN_AIR

    v.run(v.wall(1.0), until_in_air)
    states = landed_states(frames)
    expect(TAKEOFF in states and IN_AIR in states[states.index(TAKEOFF):], f"landed states {states}")
    detail["takeoff_states"] = states
    detail["climb_s_sim"] = round((time.monotonic() - t0) * v.speed, 2)
    v.run(v.wall(3.0))
    hover = v.collect(v.wall(1.0) + 0.2)
    g = [m for _, m in hover if m.get_type() == "GLOBAL_POSITION_INT"][-1]
    expect(abs(g.relative_alt / 1000.0 - alt) <= 0.15, f"hovering at {g.relative_alt / 1000.0} m, MIS_TAKEOFF_ALT {alt}")
    detail["hover_m"] = g.relative_alt / 1000.0
    detail["item5_in_air"] = consistency(v, hover)  # docs/interop.md item 5 at altitude
    expect(landed_states(hover)[-1:] == [IN_AIR], f"landed_state while hovering {landed_states(hover)}")

    ack, _ = v.ack(mavlink.MAV_CMD_NAV_LAND, (nan,) * 7)
    expect(ack is not None and ack.result == ACCEPTED, f"land: {ack}")
    frames.clear()
    disarmed = v.run(v.wall(30.0), lambda m: frames.append((time.monotonic(), m)) or (
        m.get_type() == "HEARTBEAT" and not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED))
    modes = [m.custom_mode for _, m in frames if m.get_type() == "HEARTBEAT"]
    expect(AUTO_LAND in modes, f"AUTO.LAND never shown: {set(modes)}")
    states = landed_states(frames)
    expect(disarmed is not None, f"no automatic disarm; landed states {states}")
    expect(ON_GROUND in states, f"never ON_GROUND before disarming: {states}")
    expect(LANDING in states, f"never LANDING: {states}")
    detail["landing_states"] = states
    return detail


# -- Offboard (items 14, 15, 16) ----------------------------------------------------------------
@check(14, "offboard_entry_needs_a_live_stream")
def offboard_entry(v):
    set_offboard = (1, 6, 0)
    ack, _ = v.ack(mavlink.MAV_CMD_DO_SET_MODE, set_offboard)
    expect(ack is not None and ack.result == TEMPORARILY_REJECTED, f"no setpoints: {ack}")
    v.send_setpoint(hold_here(v)())
    v.run(v.wall(0.8))
    v.send_setpoint(hold_here(v)())
    v.run(v.wall(0.6))  # two setpoints, but the last one 0.6 s old
    ack, _ = v.ack(mavlink.MAV_CMD_DO_SET_MODE, set_offboard)
    expect(ack is not None and ack.result == TEMPORARILY_REJECTED, f"stale setpoints: {ack}")
    v.stream = hold_here(v)
    v.run(0.6)
    sent = time.monotonic()
    ack, _ = v.ack(mavlink.MAV_CMD_DO_SET_MODE, set_offboard)
    expect(ack is not None and ack.result == ACCEPTED, f"with a {v.stream_hz:.0f} Hz stream: {ack}")
    hb = v.wait_mode(OFFBOARD, 1.0)
    expect(hb is not None, "HEARTBEAT never showed OFFBOARD")
    took = (time.monotonic() - sent) * v.speed
    expect(took <= 1.0 + 0.4 * v.speed, f"OFFBOARD shown after {took:.2f} s of sim time")
    expect(v.conn.flightmode == "OFFBOARD", f"pymavlink reads {v.conn.flightmode}")
    return {"shown_after_s_sim": round(took, 2)}


@check(14, "a_restarted_client_can_enter_offboard")
def restarted_client(v):
    # A first client session streamed with its clock at ~8 s, then stopped ...
    v.clock_offset_ms = 8000
    v.stream = hold_here(v)
    v.run(0.5)
    v.stream = None
    v.run(0.3)
    # ... and a new one (same ids, its clock from ~1 s) streams at 20 Hz and asks for OFFBOARD.
    v.clock_offset_ms = 0
    try:
        v.stream = hold_here(v)
        v.run(0.6)
        ack, _ = v.ack(mavlink.MAV_CMD_DO_SET_MODE, (1, 6, 0))
        expect(ack is not None and ack.result == ACCEPTED,
               f"20 Hz stream with time_boot_ms {v.time_boot_ms()} after one at ~8000: {ack}")
        return {"result": ack.result}
    finally:
        v.stream = None
        v.clock_offset_ms = 20_000  # later than anything sent: the next checks start clean
        v.ack(mavlink.MAV_CMD_DO_SET_MODE, (1, 3, 0))
        v.run(v.wall(1.0))


def local(v):
    return v.latest.get("LOCAL_POSITION_NED")


def fly_until(v, seconds_sim, pred):
    """Streams whatever v.stream gives until pred(LOCAL_POSITION_NED) holds."""
    return v.run(v.wall(seconds_sim), lambda m: m.get_type() == "LOCAL_POSITION_NED" and pred(m))


def near(m, x, y, z, tol):
    return math.dist((m.x, m.y, m.z), (x, y, z)) <= tol


@check(15, "type_masks_fly")
def type_masks(v):
    detail = {}
    start = local(v) or v.wait(1.0, "LOCAL_POSITION_NED")
    x0, y0 = start.x, start.y
    ack, _ = v.ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,))
    expect(ack is not None and ack.result == ACCEPTED, f"arm in OFFBOARD: {ack}")

    # Position (POSITION_YAW): up 2 m, then 1.5 m north.
    target = (x0, y0, -2.0)
    v.stream = lambda: {"mask": POSITION_YAW, "x": target[0], "y": target[1], "z": target[2]}
    expect(fly_until(v, 15.0, lambda m: near(m, *target, 0.2)), f"POSITION_YAW climb: at {local(v)}")
    target = (x0 + 1.5, y0, -2.0)
    expect(fly_until(v, 15.0, lambda m: near(m, *target, 0.2) and abs(m.vx) < 0.2), f"POSITION_YAW north: at {local(v)}")
    detail["POSITION_YAW"] = {"reached": [round(c, 2) for c in (local(v).x, local(v).y, local(v).z)]}

    # Velocity (VELOCITY_YAW): 0.8 m/s east, level.
    v.stream = lambda: {"mask": VELOCITY_YAW, "vx": 0.0, "vy": 0.8, "vz": 0.0}
    y_before = local(v).y
    expect(fly_until(v, 6.0, lambda m: abs(m.vy - 0.8) < 0.1), f"VELOCITY_YAW: vy {local(v).vy}")
    v.run(v.wall(1.0))
    m = local(v)
    expect(abs(m.vy - 0.8) < 0.1 and abs(m.vx) < 0.15 and abs(m.vz) < 0.15, f"VELOCITY_YAW steady: {m}")
    expect(m.y - y_before > 0.5, f"VELOCITY_YAW moved only {m.y - y_before:.2f} m east")
    detail["VELOCITY_YAW"] = {"vy": round(m.vy, 3), "east_m": round(m.y - y_before, 2)}

    # Position, velocity, acceleration and yaw (POS_VEL_ACC_YAW, MAVSDK's): a point, facing east.
    here = local(v)
    target = (here.x, here.y + 0.5, -2.5)
    yaw = math.pi / 2
    v.stream = lambda: {"mask": POS_VEL_ACC_YAW, "x": target[0], "y": target[1], "z": target[2], "yaw": yaw}
    expect(fly_until(v, 15.0, lambda m: near(m, *target, 0.15) and math.hypot(m.vx, m.vy) < 0.1), f"POS_VEL_ACC_YAW: at {local(v)}")
    att = v.wait(1.0, "ATTITUDE")
    yaw_err = abs((att.yaw - yaw + math.pi) % (2 * math.pi) - math.pi)
    expect(yaw_err < 0.1, f"POS_VEL_ACC_YAW: yaw {att.yaw:.3f} for {yaw:.3f}")
    detail["POS_VEL_ACC_YAW"] = {"yaw": round(att.yaw, 3)}

    # Acceleration only (ACCELERATION), 0.5 m/s² north: accepted, and the vehicle moves north, level.
    # (How far it accelerates is the check acceleration_only_mask_accelerates.)
    v.run(v.wall(0.5))
    before, sent = local(v), time.monotonic()
    v.stream = lambda: {"mask": ACCELERATION, "afx": 0.5, "afy": 0.0, "afz": 0.0}
    v.run(v.wall(1.0))
    after = local(v)
    expect(after.vx - before.vx > 0.02, f"ACCELERATION: vx {before.vx:.3f} -> {after.vx:.3f} at +0.5 m/s^2 north")
    expect(abs(after.vz) < 0.3 and abs(after.vy) < 0.1, f"ACCELERATION: vy {after.vy:.3f} vz {after.vz:.3f}")
    expect(not v.texts_since(sent), f"ACCELERATION refused: {v.texts_since(sent)}")
    detail["ACCELERATION"] = {"vx_mps": round(after.vx, 3), "north_m": round(after.x - before.x, 3)}

    # Back to a position hold; then a partial mask flies what it sets, and a refused mask
    # and a NaN are ignored, not half-applied.
    hold = local(v)
    hold_at = (hold.x + 0.5, hold.y, -2.0)
    v.stream = lambda: {"mask": POSITION_YAW, "x": hold_at[0], "y": hold_at[1], "z": hold_at[2]}
    expect(fly_until(v, 15.0, lambda m: near(m, *hold_at, 0.15) and abs(m.vx) < 0.1), f"hold: {local(v)}")
    # x and y only (z ignored, whatever z holds): flown to x, y; the height is not held by
    # position but by damping the climb rate, so it stays near.
    moved_to = (hold_at[0] - 0.5, hold_at[1])
    v.stream = lambda: {"mask": PARTIAL_POSITION, "x": moved_to[0], "y": moved_to[1], "z": -10.0}
    expect(fly_until(v, 15.0, lambda m: math.hypot(m.x - moved_to[0], m.y - moved_to[1]) < 0.15 and abs(m.vx) < 0.1),
           f"PARTIAL_POSITION: {local(v)}")
    expect(abs(local(v).z - hold_at[2]) < 0.3, f"PARTIAL_POSITION moved the height: {local(v)}")
    detail["PARTIAL_POSITION flown"] = {"x": round(local(v).x, 3), "z": round(local(v).z, 3)}
    v.stream = lambda: {"mask": POSITION_YAW, "x": hold_at[0], "y": hold_at[1], "z": hold_at[2]}
    expect(fly_until(v, 15.0, lambda m: near(m, *hold_at, 0.15) and abs(m.vx) < 0.1), f"hold: {local(v)}")
    # A sender that switches to a mask PX4 refuses (acceleration as a force): four in
    # 0.3 s of sim time, then the valid stream again (before COM_OF_LOSS_T runs out).
    sent = time.monotonic()
    hold_stream, v.stream = v.stream, None
    for _ in range(4):
        v.send_setpoint({"mask": FORCE_ACCELERATION, "afx": 5.0, "afz": -5.0})
        v.run(v.wall(0.075))
    v.stream = hold_stream
    v.run(v.wall(1.0))
    texts = [t for _, t in v.texts_since(sent)]
    expect(len(texts) == 1, f"force mask FORCE_ACCELERATION: STATUSTEXTs {texts}")
    expect(near(local(v), *hold_at, 0.2), f"a refused mask moved the vehicle: {local(v)}")
    detail["FORCE_ACCELERATION refused"] = texts[0]
    sent = time.monotonic()
    v.stream = None
    for _ in range(4):
        v.send_setpoint({"mask": POSITION_YAW, "x": float("nan"), "y": hold_at[1], "z": hold_at[2]})
        v.run(v.wall(0.075))
    v.stream = hold_stream
    v.run(v.wall(1.0))
    expect(near(local(v), *hold_at, 0.2), f"a NaN setpoint moved the vehicle: {local(v)}")
    detail["NaN refused"] = [t for _, t in v.texts_since(sent)]
    return detail


@check(15, "acceleration_only_mask_accelerates")
def acceleration_only(v):
    expect(v.stream is not None, "not streaming (type_masks_fly must run first)")
    hold = v.stream
    try:
        v.run(v.wall(0.5))
        samples = []
        v.stream = lambda: {"mask": ACCELERATION, "afx": 0.5, "afy": 0.0, "afz": 0.0}
        for _ in range(4):
            v.run(v.wall(0.5))
            samples.append(round(local(v).vx, 3))
        # 0.5 m/s² for 2 s: about 1 m/s; drag takes a little.
        expect(samples[-1] >= 0.6, f"ACCELERATION +0.5 m/s^2 north for 2 s: vx every 0.5 s {samples}")
        return {"vx_every_0.5s": samples}
    finally:
        v.stream = hold
        v.run(v.wall(4.0))  # back at the hold point before the next check


@check(15, "position_velocity_mask_and_body_ned_frame")
def position_velocity_and_body_ned(v):
    expect(v.stream is not None, "not streaming (type_masks_fly must run first)")
    detail = {}
    # Position and velocity (+ yaw, POS_VEL_YAW): 0.8 m east, at rest there, facing east, so that
    # body axes differ from NED ones below.
    here = local(v)
    target = (here.x, here.y + 0.8, here.z)
    east = math.pi / 2
    v.stream = lambda: {"mask": POS_VEL_YAW, "x": target[0], "y": target[1], "z": target[2], "yaw": east}

    def settled(m):
        att = v.latest.get("ATTITUDE")
        return (near(m, *target, 0.15) and math.hypot(m.vx, m.vy) < 0.1 and att is not None
                and abs((att.yaw - east + math.pi) % (2 * math.pi) - math.pi) < 0.05)

    expect(fly_until(v, 15.0, settled), f"POS_VEL_YAW: at {local(v)} for {target}, {v.latest.get('ATTITUDE')}")
    detail["POS_VEL_YAW"] = {"reached_ned": [round(c, 2) for c in (local(v).x, local(v).y, local(v).z)]}

    # BODY_NED (8) velocity 0.6 m/s forward for 2 s of sim time: along the heading, level.
    yaw = v.wait(1.0, "ATTITUDE").yaw  # NED, from north, clockwise
    start = local(v)
    v.stream = lambda: {"mask": VELOCITY_YAW, "frame": 8, "vx": 0.6, "vy": 0.0, "vz": 0.0, "yaw": east}
    v.run(v.wall(2.0))
    end = local(v)
    dn, de = end.x - start.x, end.y - start.y
    along = dn * math.cos(yaw) + de * math.sin(yaw)
    across = -dn * math.sin(yaw) + de * math.cos(yaw)
    expect(0.5 <= along <= 1.4 and abs(across) <= 0.2 and abs(end.z - start.z) <= 0.2,
           f"BODY_NED 0.6 m/s forward at yaw {yaw:.2f} for 2 s: moved {along:.2f} along, {across:.2f} across, "
           f"{end.z - start.z:.2f} down")
    detail["BODY_NED VELOCITY_YAW"] = {"yaw_rad": round(yaw, 3), "along_m": round(along, 2), "across_m": round(across, 2)}

    # Position hold again; then a frame we do not support (BODY_OFFSET_NED, 9) is refused
    # with one STATUSTEXT and moves nothing.
    hold_at = (end.x, end.y, end.z)
    hold_stream = lambda: {"mask": POSITION_YAW, "x": hold_at[0], "y": hold_at[1], "z": hold_at[2], "yaw": east}  # noqa: E731
    v.stream = hold_stream
    expect(fly_until(v, 15.0, lambda m: near(m, *hold_at, 0.2) and math.hypot(m.vx, m.vy) < 0.1), f"hold: {local(v)}")
    sent = time.monotonic()
    v.stream = None
    for _ in range(4):
        v.send_setpoint({"mask": POSITION_YAW, "frame": 9, "x": 5.0, "y": 0.0, "z": 0.0})
        v.run(v.wall(0.075))
    v.stream = hold_stream
    v.run(v.wall(1.0))
    texts = [t for _, t in v.texts_since(sent)]
    expect(len(texts) == 1, f"frame 9: STATUSTEXTs {texts}")
    expect(near(local(v), *hold_at, 0.2), f"frame 9 moved the vehicle: {local(v)}")
    detail["frame 9 refused"] = texts[0]
    return detail


@check(15, "offboard_arm_and_climb")
def offboard_climb(v):
    hb = v.heartbeat()
    expect(v.stream is not None and hb.custom_mode == OFFBOARD, f"not in OFFBOARD with a stream: {hb}")
    start = local(v) or v.wait(1.0, "LOCAL_POSITION_NED")
    ack, _ = v.ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,))
    expect(ack is not None and ack.result == ACCEPTED, f"arm in OFFBOARD: {ack}")
    target = (start.x, start.y, -1.5)
    v.stream = lambda: {"mask": POSITION_YAW, "x": target[0], "y": target[1], "z": target[2]}
    expect(fly_until(v, 15.0, lambda m: near(m, *target, 0.15)), f"POSITION_YAW climb to 1.5 m: at {local(v)}")
    return {"reached_ned": [round(c, 2) for c in (local(v).x, local(v).y, local(v).z)]}


def lose_setpoints(v, action, expected_mode):
    """Sets COM_OBL_RC_ACT, stops the stream; the WARNING, when it came and the mode after."""
    echo = v.set_param("COM_OBL_RC_ACT", action, mavlink.MAV_PARAM_TYPE_INT32)
    expect(echo is not None and float_to_int_bytewise(echo.param_value) == action, f"COM_OBL_RC_ACT {action}: {echo}")
    timeout = v.param("COM_OF_LOSS_T").param_value
    v.run(0.3)
    v.stream = None
    stopped = v.last_setpoint_sent
    warning = v.run(v.wall(timeout + 2.0),
                    lambda m: m.get_type() == "STATUSTEXT" and m.severity <= mavlink.MAV_SEVERITY_WARNING)
    expect(warning is not None, f"COM_OBL_RC_ACT {action}: no WARNING on setpoint loss")
    after = (time.monotonic() - stopped) * v.speed
    expect(timeout - 0.05 <= after <= timeout + 0.6, f"failsafe after {after:.2f} s of sim time, COM_OF_LOSS_T {timeout}")
    shown = v.wait_mode(expected_mode, v.wall(1.0) + 0.5)
    expect(shown is not None, f"COM_OBL_RC_ACT {action} but the mode is not {expected_mode}: {v.latest.get('HEARTBEAT')}")
    return {"after_s_sim": round(after, 2), "warning": warning.text}


@check(16, "setpoint_loss_position_hold_and_hold")
def setpoint_loss_holds(v):
    hb = v.heartbeat()
    expect(v.stream is not None and hb.custom_mode == OFFBOARD, f"not flying in OFFBOARD: {hb}")
    here = local(v)
    target = (here.x, here.y, here.z)
    detail = {}
    for action, mode, label in [(0, POSCTL, "0 position hold"), (5, AUTO_LOITER, "5 hold")]:
        detail[label] = lose_setpoints(v, action, mode)
        v.run(v.wall(1.5))
        m = local(v)
        expect(near(m, *target, 0.3), f"{label}: did not hold, at {m} for {target}")
        expect(v.armed(), f"{label}: disarmed in the air")
        detail[label]["held_ned"] = [round(c, 2) for c in (m.x, m.y, m.z)]
        # Back to OFFBOARD for the next action.
        v.stream = lambda: {"mask": POSITION_YAW, "x": target[0], "y": target[1], "z": target[2]}
        v.run(0.6)
        ack, _ = v.ack(mavlink.MAV_CMD_DO_SET_MODE, (1, 6, 0))
        expect(ack is not None and ack.result == ACCEPTED, f"{label}: OFFBOARD again: {ack}")
        expect(v.wait_mode(OFFBOARD, v.wall(1.0) + 0.5) is not None, f"{label}: OFFBOARD not shown again")
    return detail


@check(16, "setpoint_loss_on_the_ground_with_action_7_disarms")
def setpoint_loss_disarms(v):
    expect(not v.armed(), "armed at the start (setpoint_loss_triggers_com_obl_rc_act lands first)")
    v.stream = hold_here(v)
    v.run(0.6)
    ack, _ = v.ack(mavlink.MAV_CMD_DO_SET_MODE, (1, 6, 0))
    expect(ack is not None and ack.result == ACCEPTED, f"OFFBOARD on the ground: {ack}")
    ack, _ = v.ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,))
    expect(ack is not None and ack.result == ACCEPTED, f"arm in OFFBOARD on the ground: {ack}")
    expect(v.armed(), "not armed")
    detail = lose_setpoints(v, 7, POSCTL)
    disarmed = v.wait(v.wall(1.0) + 0.5, "HEARTBEAT", lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    expect(disarmed is not None, "COM_OBL_RC_ACT 7 on the ground but still armed")
    return detail


@check(16, "setpoint_loss_triggers_com_obl_rc_act")
def setpoint_loss(v):
    hb = v.heartbeat()
    expect(v.stream is not None and hb.custom_mode == OFFBOARD, f"not flying in OFFBOARD: {hb}; {v.texts[-3:]}")
    action = v.set_param("COM_OBL_RC_ACT", 4, mavlink.MAV_PARAM_TYPE_INT32)  # land
    expect(action is not None and float_to_int_bytewise(action.param_value) == 4, f"COM_OBL_RC_ACT: {action}")
    timeout = v.param("COM_OF_LOSS_T").param_value
    v.run(0.3)
    v.stream = None
    stopped = v.last_setpoint_sent
    warning = v.run(v.wall(timeout + 2.0), lambda m: m.get_type() == "STATUSTEXT" and m.severity <= mavlink.MAV_SEVERITY_WARNING)
    expect(warning is not None, "no WARNING on setpoint loss")
    after = (time.monotonic() - stopped) * v.speed
    expect(timeout - 0.05 <= after <= timeout + 0.6, f"failsafe after {after:.2f} s of sim time, COM_OF_LOSS_T {timeout}")
    expect(v.wait_mode(AUTO_LAND, v.wall(1.0) + 0.5) is not None, "COM_OBL_RC_ACT 4 but not AUTO.LAND")
    frames = []
    disarmed = v.run(v.wall(40.0), lambda m: frames.append((0, m)) or (
        m.get_type() == "HEARTBEAT" and not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED))
    expect(disarmed is not None, f"landed states {landed_states(frames)}; never disarmed")
    return {"after_s_sim": round(after, 2), "warning": warning.text, "then": landed_states(frames)}


def stamped_rate(frames, type_, first_ms, last_ms):
    """[Hz of sim time] How many `type_` the vehicle stamped (time_boot_ms) in [first_ms,
    last_ms): a rate independent of when the datagrams were read."""
    n = sum(1 for _, m in frames if m.get_type() == type_ and first_ms <= m.time_boot_ms < last_ms)
    return n / ((last_ms - first_ms) / 1000.0)


@check(28, "message_interval_per_link")
def per_link_interval(v):
    """SET_MESSAGE_INTERVAL on the GCS link changes the GCS link's rate only; the API link,
    a second pymavlink connection, keeps its own (PX4: one stream set per mavlink instance)."""
    expect(ARGS.api, "no --api: the API link's address is needed")
    api = Vehicle(ARGS.api, ARGS.sysid, ARGS.mavlink, ARGS.speed)
    expect(api.heartbeat(3.0) is not None, f"no HEARTBEAT on the API link {ARGS.api}")
    attitude = mavlink.MAVLINK_MSG_ID_ATTITUDE
    ack, _ = v.ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (attitude, 500_000))
    expect(ack is not None and ack.result == ACCEPTED, f"SET_MESSAGE_INTERVAL 2 Hz on the GCS link: {ack}")
    v.run(0.3)
    gcs_frames = v.collect(2.0, {"ATTITUDE"})
    api_frames = api.collect(0.5, {"ATTITUDE"})  # what queued meanwhile, and more
    # The same window of the vehicle's own clock on both links: the GCS link's frames.
    stamps = [m.time_boot_ms for _, m in gcs_frames]
    expect(len(stamps) >= 2, f"GCS link: {len(stamps)} ATTITUDE in 2 s")
    first, last = stamps[0], stamps[-1]
    gcs_hz = stamped_rate(gcs_frames, "ATTITUDE", first, last)
    api_hz = stamped_rate(api_frames, "ATTITUDE", first, last)
    expect(abs(gcs_hz - 2.0) <= 0.6, f"GCS link ATTITUDE at {gcs_hz:.2f} Hz after 2 Hz was set")
    expect(api_hz >= 40.0, f"API link ATTITUDE at {api_hz:.2f} Hz: changed by the GCS link's request")
    # GET_MESSAGE_INTERVAL answers for the link it is asked on.
    intervals = {}
    for label, link in (("gcs", v), ("api", api)):
        link.command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, (attitude,))
        m = link.wait(1.0, "MESSAGE_INTERVAL", lambda m: m.message_id == attitude)
        expect(m is not None, f"{label}: no MESSAGE_INTERVAL")
        intervals[label] = m.interval_us
    expect(intervals == {"gcs": 500_000, "api": 20_000}, f"intervals {intervals}")
    ack, _ = v.ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (attitude, 0))
    expect(ack is not None and ack.result == ACCEPTED, f"back to the default: {ack}")
    return {"gcs_hz": round(gcs_hz, 2), "api_hz": round(api_hz, 2), "interval_us": intervals}


def protocol_version_fields(m):
    """(version, min_version, max_version) of a PROTOCOL_VERSION (300). pymavlink 2.4.50's
    dialect no longer has the message (deprecated upstream): it hands over the raw MAVLink 2
    frame as UNKNOWN_300, whose payload (after the 10-byte header, trailing zeros cut) is
    three uint16 then the two 8-byte hashes (MAVLink's common.xml)."""
    if m.get_type() == "PROTOCOL_VERSION":
        return m.version, m.min_version, m.max_version
    frame = bytes(m.get_msgbuf())
    payload = frame[10:10 + frame[1]].ljust(22, b"\0")
    return struct.unpack("<HHH", payload[:6])


@check(29, "protocol_version_is_answered")
def protocol_version(v):
    request = getattr(mavlink, "MAV_CMD_REQUEST_PROTOCOL_VERSION", 519)
    v.command(request, (1,))
    # Read here rather than through Vehicle.run: an UNKNOWN_300 carries no parsed header, so
    # its sender is read from the raw frame (system id at byte 5 of a MAVLink 2 frame).
    acks, versions = [], []
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        m = v.conn.recv_match(blocking=True, timeout=0.1)
        if m is None:
            continue
        if m.get_type() == "COMMAND_ACK" and m.get_srcSystem() == v.sysid and m.command == request:
            acks.append(m)
        elif m.get_type() == "PROTOCOL_VERSION" and m.get_srcSystem() == v.sysid:
            versions.append(protocol_version_fields(m))
        elif m.get_type() == "UNKNOWN_300" and bytes(m.get_msgbuf())[5] == v.sysid:
            versions.append(protocol_version_fields(m))
    expect(len(acks) == 1 and acks[0].result == ACCEPTED, f"ACKs {acks}")
    expect(versions, "no PROTOCOL_VERSION")
    expect(versions[0] == (200, 100, 200), f"PROTOCOL_VERSION (version, min, max) {versions[0]}")
    return {"version_min_max": versions[0]}


@check(29, "capabilities_include_the_setpoints_flown")
def capabilities(v):
    v.command(mavlink.MAV_CMD_REQUEST_MESSAGE, (mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,))
    av = v.wait(1.0, "AUTOPILOT_VERSION")
    expect(av is not None, "no AUTOPILOT_VERSION")
    caps = {
        "SET_ATTITUDE_TARGET": mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET,
        "SET_POSITION_TARGET_GLOBAL_INT": mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT,
        "SET_POSITION_TARGET_LOCAL_NED": mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
    }
    lacking = [n for n, bit in caps.items() if not av.capabilities & bit]
    expect(not lacking, f"capabilities {av.capabilities:#x} lack {lacking}")
    expect(not av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_FTP, "FTP claimed")
    return {"capabilities": hex(av.capabilities)}


@check(29, "set_mode_message_is_do_set_mode")
def set_mode_message(v):
    """SET_MODE (11), as pymavlink's set_mode_send sends it: custom mode flag + PX4 custom
    mode; acknowledged as DO_SET_MODE, as PX4 does."""
    detail = {}
    for label, custom_mode in (("AUTO.LOITER", AUTO_LOITER), ("POSCTL", POSCTL)):
        v.conn.mav.set_mode_send(ARGS.sysid, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode)
        ack = v.run(1.0, lambda m: m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_DO_SET_MODE)
        expect(ack is not None and ack.result == ACCEPTED, f"{label}: {ack}")
        hb = v.wait_mode(custom_mode, 2.0)
        expect(hb is not None, f"{label}: the HEARTBEAT never showed {custom_mode}")
        detail[label] = custom_mode
    return detail


# [m] PX4's Earth radius (CONSTANTS_RADIUS_OF_EARTH), for offsets a few tens of metres long.
EARTH_RADIUS_M = 6371000.0


def offset_1e7(lat_1e7, lon_1e7, north_m, east_m):
    """(lat, lon) [1e-7 deg] of a small north/east offset on a sphere: a flat approximation,
    independent of the vehicle's projection, good to millimetres over 30 m."""
    lat = lat_1e7 * 1e-7
    dlat = math.degrees(north_m / EARTH_RADIUS_M)
    dlon = math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat))))
    return round(lat_1e7 + dlat * 1e7), round(lon_1e7 + dlon * 1e7)


def take_off_as_qgc(v):
    """NAV_TAKEOFF while disarmed, then arm (QGroundControl's order, item 22): hovering in
    AUTO.LOITER at MIS_TAKEOFF_ALT. Returns the GLOBAL_POSITION_INT there."""
    nan = float("nan")
    alt = v.param("MIS_TAKEOFF_ALT").param_value
    ack, _ = v.ack(mavlink.MAV_CMD_NAV_TAKEOFF, (nan,) * 7)
    expect(ack is not None and ack.result == ACCEPTED, f"takeoff disarmed: {ack}")
    ack, _ = v.ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,))
    expect(ack is not None and ack.result == ACCEPTED, f"arm: {ack}")
    expect(v.wait_mode(AUTO_LOITER, v.wall(20.0)) is not None, "never AUTO.LOITER after the takeoff")
    v.run(v.wall(1.0))
    g = v.wait(1.0, "GLOBAL_POSITION_INT")
    expect(g is not None and abs(g.relative_alt / 1000.0 - alt) < 0.15, f"hovering at {g}")
    return g


def reposition_int(v, lat_1e7, lon_1e7, relative_alt_m, ground_speed=-1.0, flags=1):
    """DO_REPOSITION by COMMAND_INT in GLOBAL_RELATIVE_ALT_INT, as MAVSDK and QGC send it."""
    sent = time.monotonic()
    v.conn.mav.command_int_send(
        v.sysid, 1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_DO_REPOSITION, 0, 0,
        ground_speed, flags, 0, float("nan"), lat_1e7, lon_1e7, relative_alt_m,
    )
    ack = v.run(1.0, lambda m: m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_DO_REPOSITION)
    return ack, time.monotonic() - sent


@check(26, "reposition_change_speed_and_pause")
def reposition_and_speed(v):
    nan = float("nan")
    g = take_off_as_qgc(v)
    here = v.wait(1.0, "LOCAL_POSITION_NED")
    # Without the change-mode flag PX4 answers UNSUPPORTED.
    ack, _ = reposition_int(v, g.lat, g.lon, 4.0, flags=0)
    expect(ack is not None and ack.result == UNSUPPORTED, f"no change-mode flag: {ack}")
    ack, _ = v.ack(mavlink.MAV_CMD_DO_CHANGE_SPEED, (1, 2.0, -1))
    expect(ack is not None and ack.result == ACCEPTED, f"DO_CHANGE_SPEED: {ack}")
    lat, lon = offset_1e7(g.lat, g.lon, 20.0, 0.0)
    ack, _ = reposition_int(v, lat, lon, 4.0)
    expect(ack is not None and ack.result == ACCEPTED, f"DO_REPOSITION: {ack}")
    # 2 m/s reached within 1 s at MPC_ACC_HOR; sampled over the next 4 sim seconds.
    v.run(v.wall(3.0))
    speeds = [math.hypot(m.vx, m.vy) for _, m in v.collect(v.wall(4.0), ["LOCAL_POSITION_NED"])]
    mean = sum(speeds) / len(speeds)
    expect(abs(mean - 2.0) < 0.1, f"flown at {mean:.2f} m/s after DO_CHANGE_SPEED 2")
    target = (here.x + 20.0, here.y, -4.0)

    def there(m):
        return m.get_type() == "LOCAL_POSITION_NED" and math.dist((m.x, m.y, m.z), target) < 0.3

    expect(v.run(v.wall(20.0), there) is not None, f"never within 0.3 m of {target}")
    expect(v.heartbeat().custom_mode == AUTO_LOITER, "not AUTO.LOITER at the reposition target")
    # Back to the cruise speed, and a pause (every field NaN) while flying back.
    ack, _ = v.ack(mavlink.MAV_CMD_DO_CHANGE_SPEED, (1, -1, -1))
    expect(ack is not None and ack.result == ACCEPTED, f"DO_CHANGE_SPEED -1: {ack}")
    ack, _ = reposition_int(v, g.lat, g.lon, 4.0)
    expect(ack is not None and ack.result == ACCEPTED, f"DO_REPOSITION back: {ack}")
    v.run(v.wall(3.0))
    ack, _ = v.ack(mavlink.MAV_CMD_DO_REPOSITION, (-1, 1, 0, nan, nan, nan, nan))
    expect(ack is not None and ack.result == ACCEPTED, f"pause: {ack}")
    v.run(v.wall(3.0))
    still = [math.hypot(m.vx, m.vy) for _, m in v.collect(v.wall(1.0), ["LOCAL_POSITION_NED"])]
    m = v.latest["LOCAL_POSITION_NED"]
    expect(max(still) < 0.05 and m.x > here.x + 2.0, f"paused at {m.x:.2f} m north moving {max(still):.3f} m/s")
    return {"speed_after_change_mps": round(mean, 3), "paused_north_m": round(m.x - here.x, 2)}


@check(25, "return_to_launch_lands_at_home_and_disarms")
def return_to_launch(v):
    for name, value in [("RTL_RETURN_ALT", 6.0), ("RTL_DESCEND_ALT", 3.0), ("RTL_LAND_DELAY", 1.0)]:
        echo = v.set_param(name, value, mavlink.MAV_PARAM_TYPE_REAL32)
        expect(echo is not None and abs(echo.param_value - value) < 1e-6, f"{name}: {echo}")
    g = take_off_as_qgc(v)
    home = v.wait(1.0, "LOCAL_POSITION_NED")
    lat, lon = offset_1e7(g.lat, g.lon, 0.0, 15.0)
    ack, _ = reposition_int(v, lat, lon, 2.5)
    expect(ack is not None and ack.result == ACCEPTED, f"DO_REPOSITION: {ack}")
    away = v.run(v.wall(20.0), lambda m: m.get_type() == "LOCAL_POSITION_NED" and abs(m.y - home.y - 15.0) < 0.3)
    expect(away is not None, "never 15 m east")
    ack, _ = v.ack(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    expect(ack is not None and ack.result == ACCEPTED, f"NAV_RETURN_TO_LAUNCH: {ack}")
    expect(v.wait_mode(AUTO_RTL, v.wall(1.0) + 0.5) is not None, "HEARTBEAT never showed AUTO.RTL")
    top, frames = 0.0, []

    def until_disarmed(m):
        nonlocal top
        frames.append((0, m))
        if m.get_type() == "GLOBAL_POSITION_INT":
            top = max(top, m.relative_alt / 1000.0)
        return m.get_type() == "HEARTBEAT" and not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED

    expect(v.run(v.wall(60.0), until_disarmed) is not None, f"never disarmed; landed states {landed_states(frames)}")
    end = v.latest["LOCAL_POSITION_NED"]
    expect(math.hypot(end.x - home.x, end.y - home.y) < 0.5, f"landed at {end.x:.2f}, {end.y:.2f}, not home")
    expect(abs(top - 6.0) < 0.3, f"returned at {top:.2f} m, RTL_RETURN_ALT 6 m")
    states = landed_states(frames)
    expect(LANDING in states and states[-1] == ON_GROUND, f"landed states {states}")
    return {"top_m": round(top, 2), "landed_at_m": [round(end.x - home.x, 2), round(end.y - home.y, 2)],
            "landed_states": states}


# What each docs/interop.md item runs, in order: its own checks, after the ones it builds on.
ITEMS = {
    1: ["input_in_our_protocol_version_is_accepted", "wire_mavlink2_from_s_c_with_sequence"],
    2: ["heartbeat_fields_and_rate"],
    3: ["default_stream_rates", "set_message_interval_is_honoured"],
    4: ["sys_status_sensor_bits_and_prearm", "refused_arming_is_rejected_with_a_reason_and_prearm_cleared"],
    5: ["global_and_local_position_agree", "takeoff_loiter_land_and_auto_disarm"],
    6: ["commands_for_other_targets_are_ignored"],
    7: ["two_gcs_on_one_port_both_get_telemetry"],
    8: [
        "one_ack_per_command_within_100ms_addressed_to_us", "unknown_commands_are_unsupported",
        "a_resend_is_acknowledged_again_and_acts_once",
    ],
    9: ["autopilot_version_on_request", "home_position_on_request", "unsupported_message_requests_are_unsupported"],
    10: ["arm_and_disarm_show_in_the_heartbeat", "refused_arming_is_rejected_with_a_reason_and_prearm_cleared"],
    11: ["every_mode_by_do_set_mode"],
    12: ["takeoff_loiter_land_and_auto_disarm"],
    13: ["ping_is_answered"],
    14: ["a_restarted_client_can_enter_offboard", "offboard_entry_needs_a_live_stream"],
    15: [
        "offboard_entry_needs_a_live_stream", "type_masks_fly", "acceleration_only_mask_accelerates",
        "position_velocity_mask_and_body_ned_frame",
    ],
    16: [
        "offboard_entry_needs_a_live_stream", "offboard_arm_and_climb", "setpoint_loss_position_hold_and_hold",
        "setpoint_loss_triggers_com_obl_rc_act", "setpoint_loss_on_the_ground_with_action_7_disarms",
    ],
    17: [
        "param_request_list_count_and_indices", "param_read_by_name_and_index", "param_set_is_echoed",
        "integers_are_bytewise",
    ],
    18: ["mission_protocol_per_mission_type"],
    19: ["mavftp_requests_get_a_nak_at_once"],
    23: ["float_mission_item_upload_and_download"],
    25: ["return_to_launch_lands_at_home_and_disarms"],
    26: ["reposition_change_speed_and_pause"],
    28: ["message_interval_per_link"],
    29: ["protocol_version_is_answered", "capabilities_include_the_setpoints_flown", "set_mode_message_is_do_set_mode"],
}


def main():
    if ARGS.list:
        for name, (item, _) in CHECKS.items():
            print(json.dumps({"item": item, "name": name, "run_for_items": [i for i, ns in ITEMS.items() if name in ns]}))
        return 0
    names = []
    for item in ARGS.item:
        if item not in ITEMS:
            print(f"no checks for item {item}; items: {sorted(ITEMS)}", file=sys.stderr)
            return 2
        names += [n for n in ITEMS[item] if n not in names]
    names += [n for n in ARGS.checks.split(",") if n]
    unknown = [n for n in names if n not in CHECKS]
    if unknown or not names:
        print(f"unknown or no checks {unknown}; checks: {sorted(CHECKS)}", file=sys.stderr)
        return 2

    print(json.dumps({"item": ARGS.item, "plan": names}), flush=True)
    v = Vehicle(ARGS.gcs, ARGS.sysid, ARGS.mavlink, ARGS.speed)
    hb = v.heartbeat(5.0)
    if hb is None:
        print(json.dumps({"item": 2, "name": "connect", "ok": False, "detail": f"no HEARTBEAT from {ARGS.gcs}"}), flush=True)
        return 1
    all_ok = True
    for name in names:
        item, fn = CHECKS[name]
        started = time.monotonic()
        try:
            detail, ok = fn(v), True
        except CheckFailed as failure:
            detail, ok = str(failure), False
        except Exception:  # a broken check is a failed check, with its traceback
            detail, ok = traceback.format_exc(), False
        if not ok:
            v.stream = None  # a broken check may leave a stream running: later checks start clean
        result = {"item": item, "name": name, "ok": ok, "seconds": round(time.monotonic() - started, 2),
                  "mavlink": ARGS.mavlink, "detail": detail}
        all_ok &= ok
        print(json.dumps(result, default=str), flush=True)
        if not ok:
            print(f"FAILED {name} (item {item}): {detail}", file=sys.stderr, flush=True)
    return 0 if all_ok else 1


if __name__ == "__main__":
    sys.exit(main())
