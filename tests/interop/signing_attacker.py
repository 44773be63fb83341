#!/usr/bin/env python3
"""MAVLink 2 signing (docs/interop.md item 20) against one running `vehicle`, with pymavlink's
own signing as the second implementation: a user with the right key flies the vehicle while
attackers without it (unsigned, a wrong key, a replay of a captured signed frame, a frame
from a new stream over a minute old) try to take it over.

    python signing_attacker.py --gcs 127.0.0.1:18570 --sysid 1 --key HEX --group attacks

Groups:
- `attacks`: the vehicle runs with `--signing-key`; the user arms, takes off, holds in
  OFFBOARD; the attacks change nothing seen in the signed telemetry.
- `setup_signing`: the vehicle starts without a key; SETUP_SIGNING sets one, an unsigned
  SETUP_SIGNING cannot replace it, a signed all-zero one turns signing off.
- `mavproxy` (run with the MAVProxy venv's interpreter): MAVProxy, given the passphrase
  whose SHA-256 is the key (`signing key PHRASE`, as its signing module derives keys),
  detects the vehicle and arms and disarms it.

Prints one JSON line per check, `{"name": s, "ok": bool, "detail": ...}`, then
`{"sent": {...}}` with how many frames of each attack were sent (the vehicle's counters must
match), and exits 0 only if every check passed. `--speed` is the vehicle's `--speed`.
"""

import argparse
import json
import os
import select
import socket
import sys
import time
import traceback

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported: signing needs MAVLink 2

from pymavlink import mavutil  # noqa: E402

mavlink = mavutil.mavlink

GCS_SYSID, GCS_COMPID = 255, 190
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
ARM_DISARM, DO_SET_MODE, NAV_TAKEOFF = (
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_NAV_TAKEOFF,
)
FORCE = 21196.0
# PX4's custom modes (main << 16 | sub << 24), from pymavlink's PX4 numbers.
OFFBOARD = mavutil.PX4_CUSTOM_MAIN_MODE_OFFBOARD << 16
AUTO_LOITER = mavutil.PX4_CUSTOM_MAIN_MODE_AUTO << 16 | mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LOITER << 24
# Position and yaw, velocity, acceleration and yaw rate ignored (docs/interop.md item 15).
POSITION_MASK = (
    mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)
SIGNING_EPOCH_UNIX_S = 1420070400


def parse_args():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--gcs", required=True, help="the vehicle's GCS link, HOST:PORT")
    parser.add_argument("--sysid", type=int, required=True)
    parser.add_argument("--key", required=True, help="the right key, 64 hex digits")
    parser.add_argument("--group", required=True, choices=["attacks", "setup_signing", "mavproxy"])
    parser.add_argument("--passphrase", help="for --group mavproxy: the key is its SHA-256")
    parser.add_argument("--speed", type=float, default=1.0)
    return parser.parse_args()


ARGS = parse_args()
KEY = bytes.fromhex(ARGS.key)
WRONG_KEY = bytes(b ^ 0x5A for b in KEY)
RESULTS = []
SENT = {"unsigned": 0, "bad_signature": 0, "replayed": 0, "stale_new_stream": 0}


def check(name, ok, detail=None):
    RESULTS.append({"name": name, "ok": bool(ok), "detail": detail})
    print(json.dumps(RESULTS[-1]), flush=True)


def wall(sim_seconds):
    return sim_seconds / ARGS.speed


def signing_now_10us():
    return int((time.time() - SIGNING_EPOCH_UNIX_S) * 100_000)


def connect(key=None, link_id=None, initial_timestamp=None):
    conn = mavutil.mavlink_connection(
        "udpout:" + ARGS.gcs, source_system=GCS_SYSID, source_component=GCS_COMPID
    )
    conn.target_system, conn.target_component = ARGS.sysid, 1
    if key is not None:
        conn.setup_signing(key, sign_outgoing=True, link_id=link_id, initial_timestamp=initial_timestamp)
    return conn


class User:
    """The rightful user: everything signed, only validly signed telemetry believed."""

    def __init__(self, conn):
        self.conn = conn
        self.latest = {}
        self.texts = []
        self.acks = []
        self.setpoint = None  # (x, y, z) NED streamed at 10 Hz while set
        self.last_sent = 0.0
        self.started = time.monotonic()

    def heartbeat(self):
        self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def pump(self, seconds):
        """Reads for `seconds`, streaming the setpoint and a 1 Hz heartbeat."""
        end = time.monotonic() + seconds
        last_hello = 0.0
        while time.monotonic() < end:
            now = time.monotonic()
            if now - last_hello >= 1.0:
                self.heartbeat()
                last_hello = now
            if self.setpoint is not None and now - self.last_sent >= 0.1:
                self.send_setpoint(self.setpoint)
                self.last_sent = now
            m = self.conn.recv_match(blocking=True, timeout=0.02)
            if m is None or m.get_srcSystem() != ARGS.sysid:
                continue
            kind = m.get_type()
            if kind == "BAD_DATA":
                continue
            self.latest[kind] = m
            self.latest["signed_" + kind] = m.get_signed()
            if kind == "STATUSTEXT":
                self.texts.append(m.text)
            if kind == "COMMAND_ACK":
                self.acks.append((m.command, m.result))

    def send_setpoint(self, ned, conn=None):
        (conn or self.conn).mav.set_position_target_local_ned_send(
            int((time.monotonic() - self.started) * 1000),
            ARGS.sysid,
            1,
            mavlink.MAV_FRAME_LOCAL_NED,
            POSITION_MASK,
            ned[0], ned[1], ned[2], 0, 0, 0, 0, 0, 0, 0, 0,
        )

    def command(self, command, params, timeout=2.0):
        self.acks.clear()
        self.conn.mav.command_long_send(ARGS.sysid, 1, command, 0, *params)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.pump(0.05)
            for c, r in self.acks:
                if c == command:
                    return r
        return None

    def wait(self, seconds, pred):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.pump(0.05)
            if pred(self):
                return True
        return False

    def position(self):
        p = self.latest.get("LOCAL_POSITION_NED")
        return None if p is None else (p.x, p.y, p.z)

    def armed(self):
        h = self.latest.get("HEARTBEAT")
        return h is not None and bool(h.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def mode(self):
        h = self.latest.get("HEARTBEAT")
        return None if h is None else h.custom_mode

    def param(self, name, timeout=2.0):
        self.latest.pop("PARAM_VALUE", None)
        self.conn.mav.param_request_read_send(ARGS.sysid, 1, name.encode(), -1)
        self.wait(timeout, lambda u: "PARAM_VALUE" in u.latest)
        pv = self.latest.get("PARAM_VALUE")
        return None if pv is None else pv.param_value


def datagrams_waiting(conn, seconds):
    """Raw datagrams that reached an attacker's socket within `seconds`."""
    sock = conn.port
    count = 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        ready, _, _ = select.select([sock], [], [], 0.05)
        if ready:
            try:
                sock.recvfrom(65535)
                count += 1
            except OSError:
                pass
    return count


def attack(conns, user_position):
    """Every attack frame from every attacker connection; returns how many each sent."""
    per_conn = 0
    hold = user_position
    for conn in conns:
        mav = conn.mav
        mav.command_long_send(ARGS.sysid, 1, ARM_DISARM, 0, 0, FORCE, 0, 0, 0, 0, 0)  # forced disarm
        mav.command_long_send(ARGS.sysid, 1, DO_SET_MODE, 0, 1, 4, 6, 0, 0, 0, 0)  # AUTO.LAND
        mav.command_long_send(ARGS.sysid, 1, DO_SET_MODE, 0, 1, 3, 0, 0, 0, 0, 0)  # POSCTL
        mav.param_set_send(ARGS.sysid, 1, b"MIS_TAKEOFF_ALT", 9.0, mavlink.MAV_PARAM_TYPE_REAL32)
        for _ in range(10):
            mav.set_position_target_local_ned_send(
                0, ARGS.sysid, 1, mavlink.MAV_FRAME_LOCAL_NED, POSITION_MASK,
                hold[0] + 3.0, hold[1] + 3.0, hold[2] - 2.0, 0, 0, 0, 0, 0, 0, 0, 0,
            )
        per_conn = 4 + 10
    return per_conn


def group_attacks():
    user = User(connect(KEY, link_id=1))
    user.heartbeat()
    check("signed_heartbeat_heard", user.wait(5, lambda u: "HEARTBEAT" in u.latest),
          {"signed": user.latest.get("signed_HEARTBEAT")})
    check("telemetry_is_signed", user.latest.get("signed_HEARTBEAT") is True)

    unsigned = connect()
    wrong = connect(WRONG_KEY, link_id=1)
    # Attacks on the ground: ARM must not arm.
    for conn in (unsigned, wrong):
        conn.mav.command_long_send(ARGS.sysid, 1, ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    SENT["unsigned"] += 1
    SENT["bad_signature"] += 1
    user.pump(wall(1.0))
    check("unsigned_and_wrong_arm_do_nothing", not user.armed(), {"mode": user.mode()})

    takeoff_alt = user.param("MIS_TAKEOFF_ALT")
    check("signed_param_read", takeoff_alt is not None, takeoff_alt)
    result = user.command(ARM_DISARM, (1, 0, 0, 0, 0, 0, 0))
    check("signed_arm_accepted", result == ACCEPTED and user.wait(wall(2), User.armed), result)
    result = user.command(NAV_TAKEOFF, (0, 0, 0, float("nan"), float("nan"), float("nan"), float("nan")))
    at_altitude = user.wait(
        wall(15),
        lambda u: u.mode() == AUTO_LOITER and u.position() is not None
        and abs(-u.position()[2] - (takeoff_alt or 0)) < 0.3,
    )
    check("signed_takeoff_reaches_loiter", result == ACCEPTED and at_altitude,
          {"result": result, "position": user.position(), "mode": user.mode()})
    hold = user.position()
    user.setpoint = hold
    user.pump(wall(0.6))
    result = user.command(DO_SET_MODE, (1, 6, 0, 0, 0, 0, 0))
    check("signed_offboard_accepted", result == ACCEPTED and user.wait(wall(2), lambda u: u.mode() == OFFBOARD),
          {"result": result, "mode": user.mode()})

    # The attacks, while the user holds in OFFBOARD.
    n = attack([unsigned], hold)
    SENT["unsigned"] += n
    n = attack([wrong], hold)
    SENT["bad_signature"] += n
    # A frame captured from the user: AUTO.LOITER, accepted once, then back to OFFBOARD.
    captured = user.conn.mav.command_long_encode(ARGS.sysid, 1, DO_SET_MODE, 0, 1, 4, 3, 0, 0, 0, 0)
    captured_bytes = captured.pack(user.conn.mav)
    user.conn.write(captured_bytes)
    loitered = user.wait(wall(2), lambda u: u.mode() == AUTO_LOITER)
    result = user.command(DO_SET_MODE, (1, 6, 0, 0, 0, 0, 0))
    back = user.wait(wall(2), lambda u: u.mode() == OFFBOARD)
    check("captured_frame_was_accepted_once", loitered and result == ACCEPTED and back,
          {"result": result, "mode": user.mode()})
    replayer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    host, port = ARGS.gcs.rsplit(":", 1)
    for _ in range(3):
        replayer.sendto(captured_bytes, (host, int(port)))
        user.conn.write(captured_bytes)  # also from the user's own address
    SENT["replayed"] += 6
    # The right key, a new stream, a timestamp two minutes old: a frame captured long ago.
    old = connect(KEY, link_id=7, initial_timestamp=signing_now_10us() - 120 * 100_000)
    old.mav.command_long_send(ARGS.sysid, 1, DO_SET_MODE, 0, 1, 4, 6, 0, 0, 0, 0)
    SENT["stale_new_stream"] += 1

    user.pump(wall(2.0))
    pos = user.position()
    drift = max(abs(a - b) for a, b in zip(pos, hold))
    check("attacks_change_nothing",
          user.armed() and user.mode() == OFFBOARD and drift < 0.2,
          {"armed": user.armed(), "mode": user.mode(), "hold": hold, "position": pos, "drift_m": drift})
    value = user.param("MIS_TAKEOFF_ALT")
    check("param_set_by_attackers_not_applied", value is not None and abs(value - takeoff_alt) < 1e-6,
          {"before": takeoff_alt, "after": value})
    got = {"unsigned": datagrams_waiting(unsigned, 1.5), "wrong": datagrams_waiting(wrong, 0.1)}
    replayer.setblocking(False)
    try:
        replayer.recvfrom(65535)
        got["replayer"] = 1
    except BlockingIOError:
        got["replayer"] = 0
    check("attackers_get_no_telemetry_and_no_acks", sum(got.values()) == 0, got)
    user.pump(wall(0.5))
    check("the_user_is_told_of_refused_frames", any(t.startswith("Signing refused") for t in user.texts),
          user.texts)
    # The user still commands it: a signed PARAM_SET takes.
    user.conn.mav.param_set_send(ARGS.sysid, 1, b"MIS_TAKEOFF_ALT", takeoff_alt + 0.5, mavlink.MAV_PARAM_TYPE_REAL32)
    changed = user.wait(wall(2), lambda u: "PARAM_VALUE" in u.latest
                        and abs(u.latest["PARAM_VALUE"].param_value - (takeoff_alt + 0.5)) < 1e-6)
    check("signed_param_set_applies", changed)


def group_setup_signing():
    plain = connect()
    user = User(plain)
    user.heartbeat()
    check("unsigned_vehicle_heard", user.wait(5, lambda u: "HEARTBEAT" in u.latest))
    check("telemetry_unsigned_at_first", user.latest.get("signed_HEARTBEAT") is False)
    plain.mav.setup_signing_send(ARGS.sysid, 1, list(KEY), signing_now_10us())
    plain.setup_signing(KEY, sign_outgoing=True, link_id=2)
    user.latest.clear()
    heard = user.wait(5, lambda u: u.latest.get("signed_HEARTBEAT") is True)
    check("setup_signing_sets_the_key", heard and any("Signing key set" in t for t in user.texts),
          {"texts": user.texts})

    other = connect()
    other.mav.command_long_send(ARGS.sysid, 1, ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    other.mav.setup_signing_send(ARGS.sysid, 1, list(WRONG_KEY), signing_now_10us())
    SENT["unsigned"] += 2
    user.pump(wall(1.0))
    user.latest.pop("HEARTBEAT", None)
    still = user.wait(3, lambda u: u.latest.get("signed_HEARTBEAT") is True)
    check("unsigned_setup_signing_and_arm_refused", still and not user.armed(),
          {"armed": user.armed(), "texts": user.texts})
    check("refused_sender_gets_nothing", datagrams_waiting(other, 1.0) == 0)

    result = user.command(ARM_DISARM, (1, 0, 0, 0, 0, 0, 0))
    check("signed_arm_with_the_new_key", result == ACCEPTED, result)
    result = user.command(ARM_DISARM, (0, 0, 0, 0, 0, 0, 0))
    check("signed_disarm_with_the_new_key", result == ACCEPTED, result)

    plain.mav.setup_signing_send(ARGS.sysid, 1, [0] * 32, 0)
    # Send nothing until the vehicle has switched (an unsigned frame before would be refused,
    # and counted), and read nothing before our own switch: its confirmation comes unsigned.
    time.sleep(0.3)
    plain.disable_signing()
    user.latest.pop("HEARTBEAT", None)
    off = user.wait(3, lambda u: u.latest.get("signed_HEARTBEAT") is False)
    check("all_zero_key_turns_signing_off", off and any("Signing off" in t for t in user.texts),
          {"texts": user.texts})
    result = user.command(ARM_DISARM, (1, 0, 0, 0, 0, 0, 0))
    check("unsigned_arm_accepted_again", result == ACCEPTED, result)
    user.command(ARM_DISARM, (0, 0, 0, 0, 0, 0, 0))


def group_mavproxy():
    import hashlib
    import subprocess
    import tempfile
    import threading

    check("passphrase_gives_the_key", hashlib.sha256(ARGS.passphrase.encode()).digest() == KEY)
    mavproxy = os.path.join(os.path.dirname(sys.executable), "mavproxy.py")
    workdir = tempfile.mkdtemp(prefix="rendezvous-mavproxy-signing-")
    proc = subprocess.Popen(
        [sys.executable, mavproxy, "--master=udpout:" + ARGS.gcs, "--mavversion", "2.0",
         "--state-basedir=" + workdir, "--target-system=%d" % ARGS.sysid,
         "--default-modules=link,signing,cmdlong,arm,mode"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=workdir,
    )
    lines = []

    def read():
        for line in proc.stdout:
            lines.append(line.rstrip())

    threading.Thread(target=read, daemon=True).start()

    def say(command):
        proc.stdin.write(command + "\n")
        proc.stdin.flush()

    def wait_line(pred, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if any(pred(line) for line in lines):
                return True
            time.sleep(0.05)
        return False

    try:
        time.sleep(2.0)
        check("unsigned_mavproxy_hears_nothing", not any("Detected vehicle" in line for line in lines), lines[-5:])
        say("signing key " + ARGS.passphrase)
        check("mavproxy_with_the_key_detects_the_vehicle",
              wait_line(lambda l: "Detected vehicle %d" % ARGS.sysid in l, 10), lines[-10:])
        say("arm throttle")
        check("mavproxy_arms", wait_line(lambda l: l.strip() == "ARMED", wall(5)), lines[-10:])
        say("disarm")
        check("mavproxy_disarms", wait_line(lambda l: l.strip() == "DISARMED", wall(5)), lines[-10:])
        say("exit")
        proc.stdin.close()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            pass  # its exit is not what is checked here
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def main():
    try:
        {"attacks": group_attacks, "setup_signing": group_setup_signing, "mavproxy": group_mavproxy}[ARGS.group]()
    except Exception:  # noqa: BLE001  (report, never hang)
        check("script_ran", False, traceback.format_exc())
    print(json.dumps({"sent": SENT}), flush=True)
    sys.exit(0 if RESULTS and all(r["ok"] for r in RESULTS) else 1)


if __name__ == "__main__":
    main()
