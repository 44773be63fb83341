#!/usr/bin/env python3
"""QGroundControl's connect sequence and Fly-view actions, replayed with pymavlink against one
running `vehicle`, each answer checked against what PX4 sends.

    python qgc_replay.py --gcs 127.0.0.1:18570 --sysid 1 --speed 3

The messages, their order, fields, targets and retry rules are QGroundControl's, read from its
sources of the 4.4 to 5.x line (the connect states as 4.4 introduced them with standard modes;
`Vehicle` and `PX4FirmwarePlugin` as in 5.x): `InitialConnectStateMachine` (the connect states),
`Vehicle` (`requestMessage`, `_sendMavCommandWorker`, `setFlightMode`), `ParameterManager`,
`PlanManager`, `FirmwarePlugin::_setFlightModeAndValidate` and `PX4FirmwarePlugin` (what
Takeoff, Pause, Go to, Change altitude, RTL and Land send to a PX4 vehicle). Each check's
`detail` names the function it replays.

Prints the plan, then one JSON line per check, `{"name": s, "ok": bool, "detail": ...}` (the
detail names the QGroundControl function replayed),
`"xfail": reason` on a known deviation from PX4 (reported, not failed), and exits 0 only if
every other check passed. Later checks build on earlier ones: the first failure ends the run.
`--speed` must be the vehicle's `--speed`; waits are in sim seconds, scaled to wall time.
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
    parser.add_argument("--sysid", type=int, required=True, help="the vehicle's system id")
    parser.add_argument("--speed", type=float, default=1.0, help="the vehicle's --speed")
    return parser.parse_args(argv)


ARGS = parse_args()
# QGroundControl speaks MAVLink 2 to a vehicle whose frames arrive in MAVLink 2 (PX4's do).
os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil  # noqa: E402  (after MAVLINK20 is set)

mavlink = mavutil.mavlink

# QGroundControl's own address: MAVLinkProtocol's default system id 255, component
# MAV_COMP_ID_MISSIONPLANNER (190).
QGC_SYSID, QGC_COMPID = 255, mavlink.MAV_COMP_ID_MISSIONPLANNER
AUTOPILOT1 = mavlink.MAV_COMP_ID_AUTOPILOT1
ACCEPTED, UNSUPPORTED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_UNSUPPORTED
# Vehicle.h: a command is sent at most 3 times, 3 s apart while no COMMAND_ACK comes.
MAV_CMD_MAX_TRIES, MAV_CMD_ACK_TIMEOUT_S = 3, 3.0
# FirmwarePlugin::_setFlightModeAndValidate: 3 tries, each waiting 13 x 100 ms for a HEARTBEAT
# with the new mode.
MODE_TRIES, MODE_WAIT_S = 3, 1.3
# PlanManager.h: 1.5 s for the vehicle's answer, 5 retries.
PLAN_ACK_TIMEOUT_S, PLAN_MAX_RETRIES = 1.5, 5

# Message ids pymavlink 2.4.50's common dialect may lack.
PROTOCOL_VERSION_ID, AVAILABLE_MODES_ID = 300, 435
COMPONENT_INFORMATION_ID, COMPONENT_METADATA_ID = 395, 397


def px4_mode(main, sub=0):
    """PX4's custom mode: main << 16 | sub << 24 (px4_custom_mode.h)."""
    return main << 16 | sub << 24


AUTO_TAKEOFF = px4_mode(4, 2)
AUTO_LOITER = px4_mode(4, 3)
AUTO_RTL = px4_mode(4, 5)
AUTO_LAND = px4_mode(4, 6)
ON_GROUND = mavlink.MAV_LANDED_STATE_ON_GROUND
# [m] RTL_RETURN_ALT as the user sets it before Return: above the 5.5 m flown, so the climb shows.
RTL_RETURN_ALT_M = 7.0
# [m] PX4's Earth radius (CONSTANTS_RADIUS_OF_EARTH), for offsets of a few metres.
EARTH_RADIUS_M = 6371000.0


class CheckFailed(Exception):
    pass


def expect(condition, message):
    if not condition:
        raise CheckFailed(message)


class Qgc:
    """One pymavlink connection speaking as QGroundControl does, and what it has heard."""

    def __init__(self, address, sysid, speed):
        self.sysid = sysid
        self.speed = speed
        self.conn = mavutil.mavlink_connection(
            "udpout:" + address, source_system=QGC_SYSID, source_component=QGC_COMPID
        )
        self.conn.target_system = sysid
        self.conn.target_component = AUTOPILOT1
        self.last_heartbeat_sent = 0.0
        self.latest = {}
        self.heartbeat_sent()

    def wall(self, sim_seconds):
        return sim_seconds / self.speed

    def heartbeat_sent(self):
        """MultiVehicleManager::_sendGCSHeartbeat: 1 Hz, a GCS, MAV_MODE_MANUAL_ARMED, active."""
        self.conn.mav.heartbeat_send(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, mavlink.MAV_MODE_MANUAL_ARMED, 0,
            mavlink.MAV_STATE_ACTIVE,
        )
        self.last_heartbeat_sent = time.monotonic()

    def run(self, seconds, until=None):
        """Listens for `seconds` wall seconds, sending our HEARTBEAT at 1 Hz; the first message
        (from the vehicle) for which `until` is true, or None."""
        deadline = time.monotonic() + seconds
        while True:
            now = time.monotonic()
            if now - self.last_heartbeat_sent >= 1.0:
                self.heartbeat_sent()
            if now >= deadline:
                return None
            m = self.conn.recv_match(blocking=True, timeout=min(0.1, max(0.002, deadline - now)))
            if m is None or m.get_type() == "BAD_DATA" or source_system(m) != self.sysid:
                continue
            self.latest[m.get_type()] = m
            if until is not None and until(m):
                return m

    def wait(self, seconds, type_, pred=lambda m: True):
        return self.run(seconds, lambda m: m.get_type() == type_ and pred(m))

    def heartbeat(self):
        return self.wait(self.wall(1.5) + 0.5, "HEARTBEAT")

    # -- Vehicle::_sendMavCommandWorker ---------------------------------------------------------
    def command(self, command, params, kind="long", frame=mavlink.MAV_FRAME_GLOBAL, tries=MAV_CMD_MAX_TRIES,
                also=None):
        """Sends a command as QGC does: to component 1, resent with `confirmation` + 1 after
        3 s without a COMMAND_ACK, at most 3 times (COMMAND_INT is never resent with a higher
        confirmation: it has none). Returns (the ACK or None, tries used, messages `also` kept)."""
        kept = []
        for attempt in range(tries):
            p = list(params) + [0.0] * (7 - len(params))
            if kind == "long":
                self.conn.mav.command_long_send(self.sysid, AUTOPILOT1, command, attempt, *p)
            else:
                # sendMavCommandInt scales param5/6 [deg] by 1e7 into x and y.
                self.conn.mav.command_int_send(
                    self.sysid, AUTOPILOT1, frame, command, 0, 0, p[0], p[1], p[2], p[3],
                    int(round(p[4] * 1e7)), int(round(p[5] * 1e7)), p[6],
                )

            def done(m):
                if also is not None and also(m):
                    kept.append(m)
                return m.get_type() == "COMMAND_ACK" and m.command == command

            ack = self.run(MAV_CMD_ACK_TIMEOUT_S, done)
            if ack is not None:
                return ack, attempt + 1, kept
        return None, tries, kept

    def request_message(self, message_id, type_names, param2=0.0, wait_s=1.0):
        """Vehicle::requestMessage: REQUEST_MESSAGE (512) with param1 = the id, to component 1;
        on ACCEPTED the message itself (it may arrive before the ACK). Returns (ack, tries,
        the message or None, wall seconds)."""
        started = time.monotonic()

        def wanted(m):
            return m.get_type() in type_names

        ack, tries, kept = self.command(mavlink.MAV_CMD_REQUEST_MESSAGE, (message_id, param2), also=wanted)
        message = kept[0] if kept else None
        if ack is not None and ack.result == ACCEPTED and message is None:
            message = self.run(wait_s, wanted)
        return ack, tries, message, time.monotonic() - started

    # -- Vehicle::setFlightMode, FirmwarePlugin::_setFlightModeAndValidate ------------------------
    def set_flight_mode(self, custom_mode):
        """PX4's plugin keeps MAV_CMD_DO_SET_MODE_is_supported() false, so QGC sends SET_MODE:
        the last HEARTBEAT's base_mode with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, and the PX4
        custom mode; 3 tries, each waiting 1.3 s for the HEARTBEAT to show it. Returns the
        number of tries it took (None: never shown) and the COMMAND_ACKs heard meanwhile (QGC
        ignores them; PX4 acknowledges SET_MODE as the DO_SET_MODE it makes of it)."""
        acks = []

        def shown(m):
            if m.get_type() == "COMMAND_ACK":
                acks.append((m.command, m.result))
            return m.get_type() == "HEARTBEAT" and m.custom_mode == custom_mode

        for attempt in range(MODE_TRIES):
            hb = self.latest.get("HEARTBEAT") or self.heartbeat()
            base = (hb.base_mode & ~mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            self.conn.mav.set_mode_send(self.sysid, base, custom_mode)
            if self.run(MODE_WAIT_S, shown) is not None:
                return attempt + 1, acks
        return None, acks

    # -- what the Fly view reads ---------------------------------------------------------------------
    def position(self):
        g = self.wait(1.0, "GLOBAL_POSITION_INT")
        expect(g is not None, "no GLOBAL_POSITION_INT")
        return g

    def armed(self):
        hb = self.heartbeat()
        expect(hb is not None, "no HEARTBEAT")
        return bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def source_system(m):
    """The sender's system id; for an UNKNOWN_n frame read from its MAVLink 2 header."""
    if m.get_type().startswith("UNKNOWN_"):
        return bytes(m.get_msgbuf())[5]
    return m.get_srcSystem()


def unknown_payload(m, length):
    """The payload of a message pymavlink's dialect lacks (MAVLink 2: after the 10-byte
    header, trailing zeros cut), padded back to `length`."""
    frame = bytes(m.get_msgbuf())
    return frame[10:10 + frame[1]].ljust(length, b"\0")


def offset_deg(lat_deg, north_m, east_m):
    """(dlat, dlon) [deg] of a small north/east offset on a sphere: a flat approximation,
    independent of the vehicle's projection, good to millimetres over 30 m."""
    dlat = math.degrees(north_m / EARTH_RADIUS_M)
    dlon = math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat_deg))))
    return dlat, dlon


def local_distance_m(a, b):
    """[m] horizontal distance between two GLOBAL_POSITION_INT, by the same flat approximation."""
    north = math.radians((b.lat - a.lat) * 1e-7) * EARTH_RADIUS_M
    east = math.radians((b.lon - a.lon) * 1e-7) * EARTH_RADIUS_M * math.cos(math.radians(a.lat * 1e-7))
    return math.hypot(north, east)


CHECKS = []


def check(name, replays):
    def register(fn):
        CHECKS.append((name, replays, fn))
        return fn

    return register


class KnownDeviation(Exception):
    """PX4 answers otherwise, and the vehicle's answer is recorded instead (docs/interop.md)."""

    def __init__(self, reason, detail):
        super().__init__(reason)
        self.reason, self.detail = reason, detail


STATE = {}


# -- Initial connect ----------------------------------------------------------------------------


@check("vehicle_created_from_heartbeat", "MultiVehicleManager::_vehicleHeartbeatInfo")
def vehicle_created(q):
    """The first HEARTBEAT from component 1 creates the Vehicle; autopilot PX4 picks the PX4
    firmware plugin, a quadrotor the multirotor vehicle class."""
    hb = q.wait(5.0, "HEARTBEAT", lambda m: m.get_srcComponent() == AUTOPILOT1)
    expect(hb is not None, "no HEARTBEAT from component 1")
    expect(hb.autopilot == mavlink.MAV_AUTOPILOT_PX4, f"autopilot {hb.autopilot}")
    expect(hb.type == mavlink.MAV_TYPE_QUADROTOR, f"type {hb.type}")
    expect(bytes(hb.get_msgbuf())[0] == 0xFD, "HEARTBEAT not in MAVLink 2")
    return {"autopilot": hb.autopilot, "type": hb.type, "custom_mode": hb.custom_mode}


@check("autopilot_version", "InitialConnectStateMachine::_stateRequestAutopilotVersion")
def autopilot_version(q):
    """REQUEST_MESSAGE 148: ACCEPTED and AUTOPILOT_VERSION at the first try, with the
    capability bits QGC reads (_setCapabilities): MAVLink 2, MISSION_INT, COMMAND_INT (Go to
    by COMMAND_INT), MISSION_FENCE and MISSION_RALLY (fence and rally downloads), all set by
    PX4; a version at least PX4 1.4.1 (PX4FirmwarePlugin::_handleAutopilotVersion warns below)."""
    ack, tries, av, took = q.request_message(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, ("AUTOPILOT_VERSION",))
    expect(ack is not None and ack.result == ACCEPTED and tries == 1, f"ACK {ack} after {tries} tries")
    expect(av is not None, "no AUTOPILOT_VERSION")
    caps = {
        "MAVLINK2": mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
        "MISSION_INT": mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        "COMMAND_INT": mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        "MISSION_FENCE": mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE,
        "MISSION_RALLY": mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY,
    }
    lacking = [n for n, bit in caps.items() if not av.capabilities & bit]
    expect(not lacking, f"capabilities {av.capabilities:#x} lack {lacking}")
    major, minor, patch = (av.flight_sw_version >> 24) & 0xFF, (av.flight_sw_version >> 16) & 0xFF, (av.flight_sw_version >> 8) & 0xFF
    expect((major, minor, patch) >= (1, 4, 1), f"flight_sw_version {major}.{minor}.{patch}")
    expect(av.uid != 0, "uid 0")
    STATE["capabilities"] = av.capabilities
    return {"capabilities": hex(av.capabilities), "version": f"{major}.{minor}.{patch}", "answered_s": round(took, 3)}


@check("protocol_version", "InitialConnectStateMachine::_stateRequestProtocolVersion")
def protocol_version(q):
    """REQUEST_MESSAGE 300 (QGC asks by REQUEST_MESSAGE, not the older 519): ACCEPTED and
    PROTOCOL_VERSION with max_version 200, so QGC keeps MAVLink 2 (below it falls back to 1)."""
    ack, tries, m, took = q.request_message(PROTOCOL_VERSION_ID, ("PROTOCOL_VERSION", "UNKNOWN_300"))
    expect(ack is not None and ack.result == ACCEPTED and tries == 1, f"ACK {ack} after {tries} tries")
    expect(m is not None, "no PROTOCOL_VERSION")
    if m.get_type() == "PROTOCOL_VERSION":
        version, low, high = m.version, m.min_version, m.max_version
    else:
        version, low, high = struct.unpack("<HHH", unknown_payload(m, 22)[:6])
    expect(high == 200 and low <= 100 and version == 200, f"version {version}, min {low}, max {high}")
    return {"version_min_max": [version, low, high], "answered_s": round(took, 3)}


@check("standard_modes", "InitialConnectStateMachine::_stateRequestStandardModes (StandardModes::request)")
def standard_modes(q):
    """REQUEST_MESSAGE 435 (AVAILABLE_MODES, param2 0: every mode). PX4 v1.14 has no
    AVAILABLE_MODES and answers UNSUPPORTED at once; QGC then keeps PX4's built-in mode list.
    One ACK at the first try, well inside QGC's 3 s: the connect does not stall."""
    ack, tries, m, took = q.request_message(AVAILABLE_MODES_ID, ("AVAILABLE_MODES", "UNKNOWN_435"))
    expect(ack is not None and tries == 1, f"ACK {ack} after {tries} tries")
    detail = {"result": ack.result, "answered_s": round(took, 3)}
    expect(ack.result == UNSUPPORTED and m is None and took < 1.0, f"{detail}, message {m}")
    return detail


@check("component_metadata", "InitialConnectStateMachine::_stateRequestCompInfo (RequestMetaDataTypeStateMachine)")
def component_metadata(q):
    """REQUEST_MESSAGE 397 (COMPONENT_METADATA), then on failure 395 (COMPONENT_INFORMATION).
    PX4 answers 397 with the general metadata's mftp:// URI, which QGC fetches by MAVFTP. The
    vehicle has no MAVFTP (item 19), so it answers both UNSUPPORTED at once and QGC uses its
    bundled PX4 parameter metadata: a known deviation, recorded with what was answered."""
    results = {}
    for msgid, names in ((COMPONENT_METADATA_ID, ("COMPONENT_METADATA", "UNKNOWN_397")),
                         (COMPONENT_INFORMATION_ID, ("COMPONENT_INFORMATION", "UNKNOWN_395"))):
        ack, tries, m, took = q.request_message(msgid, names)
        expect(ack is not None and tries == 1 and took < 1.0, f"{msgid}: ACK {ack} after {tries} tries, {took:.2f} s")
        results[msgid] = {"result": ack.result, "message": m is not None}
        if ack.result == ACCEPTED:
            expect(m is not None, f"{msgid} ACCEPTED without the message")
            break
        expect(ack.result == UNSUPPORTED, f"{msgid}: {ack}")
    if not any(r["message"] for r in results.values()):
        raise KnownDeviation("no COMPONENT_METADATA (PX4 sends its mftp:// URI; the vehicle has no MAVFTP): "
                             "both requests UNSUPPORTED at once, QGC falls back to its bundled metadata", results)
    return results


@check("parameter_download", "InitialConnectStateMachine::_stateRequestParameters (ParameterManager::refreshAllParameters)")
def parameter_download(q):
    """PARAM_REQUEST_LIST to component MAV_COMP_ID_ALL: every PARAM_VALUE of component 1
    with the same param_count and each index 0..count-1 once; QGC re-reads missing indices by
    PARAM_REQUEST_READ, so any missing one is read back that way here. MIS_TAKEOFF_ALT and
    RTL_RETURN_ALT, which the Fly view and the RTL step use, among them."""
    q.conn.mav.param_request_list_send(q.sysid, mavlink.MAV_COMP_ID_ALL)
    values, counts, hash_check = {}, set(), None
    last = time.monotonic()
    while time.monotonic() - last < 1.0:
        m = q.run(0.2, lambda m: m.get_type() == "PARAM_VALUE")
        if m is None:
            if counts and len(values) >= max(counts):
                break
            continue
        last = time.monotonic()
        expect(m.get_srcComponent() == AUTOPILOT1, f"PARAM_VALUE from component {m.get_srcComponent()}")
        if m.param_id == "_HASH_CHECK":
            hash_check = m
            continue
        counts.add(m.param_count)
        values.setdefault(m.param_index, (m.param_id, m.param_value, m.param_type))
    expect(len(counts) == 1, f"param_count {counts}")
    count = counts.pop()
    missing = [i for i in range(count) if i not in values]
    reread = []
    for i in missing:  # ParameterManager::_waitingParamTimeout: PARAM_REQUEST_READ by index
        q.conn.mav.param_request_read_send(q.sysid, AUTOPILOT1, b"", i)
        m = q.wait(1.0, "PARAM_VALUE", lambda m, i=i: m.param_index == i)
        expect(m is not None, f"index {i} never read")
        values[i] = (m.param_id, m.param_value, m.param_type)
        reread.append(i)
    expect(sorted(values) == list(range(count)), f"indices {sorted(values)} of {count}")
    names = {name: (value, ptype) for name, value, ptype in values.values()}
    expect(len(names) == count, "a name sent twice")
    for needed in ("MIS_TAKEOFF_ALT", "RTL_RETURN_ALT", "MPC_XY_VEL_MAX"):
        expect(needed in names, f"no {needed}")
    STATE["params"] = names
    detail = {"count": count, "reread": reread, "MIS_TAKEOFF_ALT": names["MIS_TAKEOFF_ALT"][0]}
    if hash_check is None:
        # PX4 sends _HASH_CHECK (index -1) with the list; QGC compares it to its cache.
        raise KnownDeviation("no _HASH_CHECK: QGC cannot use its parameter cache and downloads the whole list "
                             "at every connect", detail)
    return detail


def download_plan(q, mission_type):
    """PlanManager::loadFromVehicle: MISSION_REQUEST_LIST for the type, retried 5 times 1.5 s
    apart; MISSION_COUNT 0 ends the read (_readTransactionComplete), answered with a
    MISSION_ACK ACCEPTED of the type. The vehicle sends nothing more."""
    for attempt in range(PLAN_MAX_RETRIES + 1):
        q.conn.mav.mission_request_list_send(q.sysid, AUTOPILOT1, mission_type)
        m = q.wait(PLAN_ACK_TIMEOUT_S, "MISSION_COUNT", lambda m: m.mission_type == mission_type)
        if m is not None:
            break
    expect(m is not None, f"type {mission_type}: no MISSION_COUNT")
    expect(attempt == 0, f"type {mission_type}: answered after {attempt} retries")
    expect(m.count == 0, f"type {mission_type}: {m.count} items on a fresh vehicle")
    expect(m.target_system == QGC_SYSID and m.target_component == QGC_COMPID,
           f"MISSION_COUNT addressed to {m.target_system}/{m.target_component}")
    q.conn.mav.mission_ack_send(q.sysid, AUTOPILOT1, mavlink.MAV_MISSION_ACCEPTED, mission_type)
    after = q.run(q.wall(0.5), lambda m: m.get_type() in ("MISSION_ACK", "MISSION_REQUEST_INT", "MISSION_REQUEST",
                                                          "MISSION_COUNT"))
    expect(after is None, f"after our MISSION_ACK: {after}")
    return {"count": m.count, "retries": attempt}


@check("mission_download", "InitialConnectStateMachine::_stateRequestMission (PlanManager::loadFromVehicle)")
def mission_download(q):
    return download_plan(q, mavlink.MAV_MISSION_TYPE_MISSION)


@check("geofence_download", "InitialConnectStateMachine::_stateRequestGeoFence (GeoFenceManager::supported: MISSION_FENCE)")
def geofence_download(q):
    expect(STATE["capabilities"] & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE, "QGC would skip it")
    return download_plan(q, mavlink.MAV_MISSION_TYPE_FENCE)


@check("rally_download", "InitialConnectStateMachine::_stateRequestRallyPoints (RallyPointManager::supported: MISSION_RALLY)")
def rally_download(q):
    expect(STATE["capabilities"] & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY, "QGC would skip it")
    return download_plan(q, mavlink.MAV_MISSION_TYPE_RALLY)


@check("home_position_streamed", "Vehicle::_handleHomePosition (needed by guidedModeChangeAltitude)")
def home_position(q):
    """QGC takes home from HOME_POSITION, which PX4 streams on its GCS link: without it the
    Fly view refuses Change altitude ("home position unknown"). It arrives unasked, at the
    vehicle's position at boot."""
    home = q.wait(q.wall(2.5) + 0.5, "HOME_POSITION")
    expect(home is not None, "no HOME_POSITION streamed")
    g = q.position()
    expect(abs(home.latitude - g.lat) < 20 and abs(home.longitude - g.lon) < 20, f"home {home} vs {g}")
    expect(abs(home.altitude - g.alt) < 200, f"home altitude {home.altitude} mm vs {g.alt} mm")
    STATE["home"] = home
    return {"lat_lon_alt": [home.latitude, home.longitude, home.altitude]}


# -- Fly view ------------------------------------------------------------------------------------


def takeoff(q):
    """PX4FirmwarePlugin::guidedModeTakeoff with the Fly view's default height (MIS_TAKEOFF_ALT,
    minimumTakeoffAltitude): NAV_TAKEOFF (-1, 0, 0, NaN, NaN, NaN, AMSL now + height) by
    COMMAND_LONG; on ACCEPTED, _mavCommandResult arms once (ARM_DISARM 1, not retried on a
    refusal). PX4 selects AUTO.TAKEOFF while disarmed, climbs once armed and holds in
    AUTO.LOITER at that altitude."""
    nan = float("nan")
    height = q_param("MIS_TAKEOFF_ALT")
    start = q.position()
    target_amsl = start.alt / 1000.0 + height
    ack, tries, _ = q.command(mavlink.MAV_CMD_NAV_TAKEOFF, (-1, 0, 0, nan, nan, nan, target_amsl))
    expect(ack is not None and ack.result == ACCEPTED and tries == 1, f"NAV_TAKEOFF: {ack} after {tries} tries")
    expect(q.wait(q.wall(1.5) + 0.5, "HEARTBEAT", lambda m: m.custom_mode == AUTO_TAKEOFF) is not None,
           "never AUTO.TAKEOFF after NAV_TAKEOFF")
    ack, _, _ = q.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,), tries=1)
    expect(ack is not None and ack.result == ACCEPTED, f"arm: {ack}")
    hold = q.wait(q.wall(20.0), "HEARTBEAT", lambda m: m.custom_mode == AUTO_LOITER)
    expect(hold is not None, "never AUTO.LOITER after the climb")
    q.run(q.wall(1.0))
    g = q.position()
    expect(abs(g.alt / 1000.0 - target_amsl) < 0.2, f"holding at {g.alt / 1000.0:.2f} m AMSL, asked {target_amsl:.2f}")
    expect(local_distance_m(start, g) < 0.3, f"{local_distance_m(start, g):.2f} m from where it took off")
    return {"asked_amsl_m": round(target_amsl, 2), "holding_amsl_m": round(g.alt / 1000.0, 2),
            "relative_alt_m": round(g.relative_alt / 1000.0, 2)}


def q_param(name):
    """A parameter's value as the download read it."""
    return STATE["params"][name][0]


def q_param_now(q, name):
    """A parameter's value now (PARAM_REQUEST_READ by name, as ParameterManager refreshes one)."""
    q.conn.mav.param_request_read_send(q.sysid, AUTOPILOT1, name.encode(), -1)
    m = q.wait(1.0, "PARAM_VALUE", lambda m: m.param_id == name)
    expect(m is not None, f"no {name}")
    return m.param_value


@check("takeoff", "PX4FirmwarePlugin::guidedModeTakeoff, _mavCommandResult")
def takeoff_first(q):
    STATE["takeoff_from"] = q.position()
    return takeoff(q)


def goto_location(q, lat, lon, amsl):
    """PX4FirmwarePlugin::guidedModeGotoLocation with COMMAND_INT claimed: DO_REPOSITION by
    COMMAND_INT in MAV_FRAME_GLOBAL, (-1, CHANGE_MODE, 0, NaN), x/y the point [1e-7 deg], z the
    current AMSL altitude."""
    ack, tries, _ = q.command(mavlink.MAV_CMD_DO_REPOSITION,
                              (-1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, float("nan"), lat, lon, amsl),
                              kind="int", frame=mavlink.MAV_FRAME_GLOBAL)
    expect(ack is not None and ack.result == ACCEPTED and tries == 1, f"DO_REPOSITION: {ack} after {tries} tries")


@check("pause", "PX4FirmwarePlugin::pauseVehicle")
def pause(q):
    """Pause while flying to a point 8 m west: DO_REPOSITION (-1,
    MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, NaN, NaN, NaN, NaN) by COMMAND_LONG. PX4 ACCEPTS
    it, brakes and holds short of the point in AUTO.LOITER."""
    nan = float("nan")
    start = q.position()
    dlat, dlon = offset_deg(start.lat * 1e-7, 0.0, -8.0)
    goto_location(q, start.lat * 1e-7 + dlat, start.lon * 1e-7 + dlon, start.alt / 1000.0)
    q.run(q.wall(1.5))
    ack, tries, _ = q.command(mavlink.MAV_CMD_DO_REPOSITION, (-1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, nan,
                                                             nan, nan, nan))
    expect(ack is not None and ack.result == ACCEPTED and tries == 1, f"{ack} after {tries} tries")
    q.run(q.wall(3.0))  # braking from at most 3 m/s at MPC_ACC_HOR takes about 1 s
    held = q.position()
    q.run(q.wall(1.0))
    hb, after = q.heartbeat(), q.position()
    expect(hb.custom_mode == AUTO_LOITER, f"mode {hb.custom_mode:#x}")
    drift = local_distance_m(held, after)
    flown = local_distance_m(start, after)
    expect(drift < 0.05, f"still moving: {drift:.3f} m in 1 s")
    expect(0.5 < flown < 7.0, f"paused {flown:.2f} m along an 8 m move")
    expect(abs(after.alt - start.alt) < 200, f"altitude changed by {after.alt - start.alt} mm")
    return {"paused_after_m": round(flown, 2), "drift_in_1s_m": round(drift, 3)}


@check("go_to_location", "PX4FirmwarePlugin::guidedModeGotoLocation")
def go_to(q):
    """A point 8 m north and 6 m east (10 m), as the map's "Go to location" sends it: PX4
    flies there in AUTO.LOITER and holds it."""
    start = q.position()
    lat, lon = start.lat * 1e-7, start.lon * 1e-7
    dlat, dlon = offset_deg(lat, 8.0, 6.0)
    amsl = start.alt / 1000.0
    sent = time.monotonic()
    goto_location(q, lat + dlat, lon + dlon, amsl)
    target = type("Point", (), {"lat": round((lat + dlat) * 1e7), "lon": round((lon + dlon) * 1e7)})

    def there(m):
        return m.get_type() == "GLOBAL_POSITION_INT" and local_distance_m(target, m) < 0.3

    arrived = q.run(q.wall(20.0), there)
    expect(arrived is not None, f"never within 0.3 m of the point; at {local_distance_m(target, q.position()):.2f} m")
    took = (time.monotonic() - sent) * q.speed
    q.run(q.wall(1.0))
    hb, g = q.heartbeat(), q.position()
    expect(hb.custom_mode == AUTO_LOITER, f"mode {hb.custom_mode:#x}")
    expect(local_distance_m(target, g) < 0.3 and abs(g.alt / 1000.0 - amsl) < 0.3,
           f"holding {local_distance_m(target, g):.2f} m off, {g.alt / 1000.0 - amsl:+.2f} m")
    return {"flown_m": round(local_distance_m(start, g), 2), "off_m": round(local_distance_m(target, g), 3),
            "sim_s": round(took, 1)}


@check("change_altitude", "PX4FirmwarePlugin::guidedModeChangeAltitude (pauseVehicle true), _changeAltAfterPause")
def change_altitude(q):
    """+3 m: first the pause (DO_REPOSITION, every position NaN); on its ACCEPTED, DO_REPOSITION
    (-1, CHANGE_MODE, 0, NaN, NaN, NaN, home AMSL + current relative altitude + 3) by
    COMMAND_LONG. PX4 climbs 3 m in place and holds."""
    nan = float("nan")
    home = STATE["home"]
    before = q.position()
    ack, _, _ = q.command(mavlink.MAV_CMD_DO_REPOSITION, (-1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, nan, nan,
                                                          nan, nan))
    expect(ack is not None and ack.result == ACCEPTED, f"pause: {ack}")
    new_amsl = home.altitude / 1000.0 + before.relative_alt / 1000.0 + 3.0
    ack, tries, _ = q.command(mavlink.MAV_CMD_DO_REPOSITION, (-1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, nan,
                                                              nan, nan, new_amsl))
    expect(ack is not None and ack.result == ACCEPTED and tries == 1, f"{ack} after {tries} tries")
    up = q.run(q.wall(15.0), lambda m: m.get_type() == "GLOBAL_POSITION_INT" and abs(m.alt / 1000.0 - new_amsl) < 0.2)
    expect(up is not None, f"never at {new_amsl:.2f} m AMSL; at {q.position().alt / 1000.0:.2f}")
    q.run(q.wall(1.0))
    g = q.position()
    expect(abs(g.alt / 1000.0 - new_amsl) < 0.2 and local_distance_m(before, g) < 0.3,
           f"{g.alt / 1000.0:.2f} m AMSL, {local_distance_m(before, g):.2f} m off")
    return {"relative_alt_m": [round(before.relative_alt / 1000.0, 2), round(g.relative_alt / 1000.0, 2)]}


@check("rtl_return_alt_by_param_set", "ParameterManager::_sendParamSetToVehicle (the user edits RTL_RETURN_ALT)")
def set_rtl_alt(q):
    """PARAM_SET RTL_RETURN_ALT 7 m (REAL32; PX4's default 60 m would make a long climb): the echo
    PARAM_VALUE with the new value, which QGC waits for."""
    q.conn.mav.param_set_send(q.sysid, AUTOPILOT1, b"RTL_RETURN_ALT", RTL_RETURN_ALT_M, mavlink.MAV_PARAM_TYPE_REAL32)
    echo = q.wait(1.0, "PARAM_VALUE", lambda m: m.param_id == "RTL_RETURN_ALT")
    expect(echo is not None and abs(echo.param_value - RTL_RETURN_ALT_M) < 1e-6, f"echo {echo}")
    expect(echo.param_type == mavlink.MAV_PARAM_TYPE_REAL32, f"type {echo.param_type}")
    return {"RTL_RETURN_ALT": echo.param_value}


def land_and_disarm(q, what, seconds):
    """Waits until disarmed by itself; the landed states on the way and the last position."""
    states, top = [], 0.0

    def disarmed(m):
        nonlocal top
        if m.get_type() == "GLOBAL_POSITION_INT":
            top = max(top, m.relative_alt / 1000.0)
        if m.get_type() == "EXTENDED_SYS_STATE" and (not states or states[-1] != m.landed_state):
            states.append(m.landed_state)
        return m.get_type() == "HEARTBEAT" and not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED

    expect(q.run(q.wall(seconds), disarmed) is not None, f"{what}: never disarmed; landed states {states}")
    q.run(q.wall(0.5))
    return states, q.position(), top


@check("rtl", "PX4FirmwarePlugin::guidedModeRTL (FirmwarePlugin::_setFlightModeAndValidate, Vehicle::setFlightMode)")
def rtl(q):
    """SET_MODE AUTO.RTL (QGC's mode change for PX4), acknowledged as DO_SET_MODE by PX4, seen
    in the HEARTBEAT at the first try; from 5.5 m PX4 climbs to RTL_RETURN_ALT (7 m), returns,
    lands at home and disarms by itself."""
    return_alt = q_param_now(q, "RTL_RETURN_ALT")
    tries, acks = q.set_flight_mode(AUTO_RTL)
    expect(tries == 1, f"AUTO.RTL seen after {tries} tries")
    expect(acks == [(mavlink.MAV_CMD_DO_SET_MODE, ACCEPTED)], f"COMMAND_ACKs {acks}")
    states, g, top = land_and_disarm(q, "AUTO.RTL", 60.0)
    home = STATE["takeoff_from"]
    off = local_distance_m(home, g)
    expect(off < 0.5, f"landed {off:.2f} m from home")
    expect(states and states[-1] == ON_GROUND, f"landed states {states}")
    expect(abs(g.relative_alt) < 200, f"relative altitude {g.relative_alt} mm on the ground")
    expect(abs(top - return_alt) < 0.3, f"returned at {top:.2f} m, RTL_RETURN_ALT {return_alt} m")
    return {"landed_from_home_m": round(off, 2), "landed_states": states, "top_m": round(top, 2), "tries": tries}


@check("second_takeoff", "PX4FirmwarePlugin::guidedModeTakeoff, _mavCommandResult")
def takeoff_second(q):
    """The same Takeoff again, from the ground in AUTO.RTL after the return."""
    return takeoff(q)


@check("land", "PX4FirmwarePlugin::guidedModeLand (FirmwarePlugin::_setFlightModeAndValidate)")
def land(q):
    """SET_MODE AUTO.LAND: seen at the first try; PX4 lands where it is and disarms by itself."""
    before = q.position()
    tries, acks = q.set_flight_mode(AUTO_LAND)
    expect(tries == 1, f"AUTO.LAND seen after {tries} tries")
    expect(acks == [(mavlink.MAV_CMD_DO_SET_MODE, ACCEPTED)], f"COMMAND_ACKs {acks}")
    states, g, _ = land_and_disarm(q, "AUTO.LAND", 30.0)
    expect(states and states[-1] == ON_GROUND, f"landed states {states}")
    expect(local_distance_m(before, g) < 0.3, f"landed {local_distance_m(before, g):.2f} m from where it was")
    return {"landed_states": states, "drift_m": round(local_distance_m(before, g), 3)}


def main():
    q = Qgc(ARGS.gcs, ARGS.sysid, ARGS.speed)
    print(json.dumps({"plan": [name for name, _, _ in CHECKS]}), flush=True)
    all_ok = True
    for name, replays, fn in CHECKS:
        started = time.monotonic()
        result = {"name": name}
        try:
            result.update(ok=True, detail=fn(q))
        except KnownDeviation as known:
            result.update(ok=False, xfail=known.reason, detail=known.detail)
        except CheckFailed as failure:
            result.update(ok=False, detail=str(failure))
        except Exception:  # a broken check is a failed check, with its traceback
            result.update(ok=False, detail=traceback.format_exc())
        detail = result["detail"]
        result["detail"] = {"replays": replays, **detail} if isinstance(detail, dict) else f"{replays}: {detail}"
        result["seconds"] = round(time.monotonic() - started, 2)
        print(json.dumps(result, default=str), flush=True)
        if not result["ok"]:
            print(f"{'XFAIL' if 'xfail' in result else 'FAILED'} {name}: {result['detail']}", file=sys.stderr,
                  flush=True)
            if "xfail" not in result:
                all_ok = False
                break  # later steps build on this one
    return 0 if all_ok else 1


if __name__ == "__main__":
    sys.exit(main())
