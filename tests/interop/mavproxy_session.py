#!/usr/bin/env python3
"""A MAVProxy session scripted through its stdin, as a user types it, against running
`vehicle`s; what MAVProxy prints is what is checked.

    python mavproxy_session.py --gcs 127.0.0.1:18570 --sysid 1 --speed 2
    python mavproxy_session.py --listen 14550 --observe 127.0.0.1:14580:1 --observe ... --speed 2

With `--gcs`, one vehicle: MAVProxy connects with `--master=udpout:GCS` and flies it. With
`--listen PORT`, several: every vehicle pushes its GCS link to MAVProxy's
`--master=udpin:127.0.0.1:PORT`; MAVProxy must detect each under its own system id, switch
between them with `vehicle N`, and arm and take off vehicle 2 alone, while a pymavlink
observer on each vehicle's API link (`--observe HOST:PORT:SYSID`) records what every vehicle
really does.

MAVProxy (`mavproxy.py` of this venv) has no `--out` (so it forwards to nobody), no terrain
or ADS-B module, and keeps its logs, state and home folder in a temporary directory that is
removed afterwards. Prints one JSON line per check, `{"name": s, "ok": bool, "detail": ...}`,
then `{"mavproxy": version}`; exits 0 only if every check passed. `--speed` must be the
vehicles' `--speed` (their timeouts are sim time).
"""

import argparse
import json
import math
import os
import queue
import re
import subprocess
import sys
import tempfile
import threading
import time

# The default module list of MAVProxy 1.8.75 less terrain (it may fetch SRTM tiles), adsb and
# layout: nothing that reaches beyond the link.
MODULES = ("log,signing,wp,rally,fence,ftp,param,relay,tuneopt,arm,mode,calibration,rc,auxopt,"
           "misc,cmdlong,battery,output")
# [s] From MAVProxy detecting the vehicle to every parameter received (and, after
# `vehicle N`, to N's): about 2 s on an idle machine (its parameter module looks once a
# second, the MAVFTP NAK and the list take milliseconds), up to 5 s on a busy one; waiting
# out its MAVFTP retries instead takes 12 s or more.
PARAMS_WITHIN = 8.0
# MAVProxy announces a mode change ("Mode X") at most once every 2 wall seconds (link
# module), whenever the HEARTBEAT showed it.
MODE_ANNOUNCE = 4.0
# The mean Earth radius [m], for the flat north/east offsets of a small mission.
EARTH_RADIUS_M = 6371000.0


def parse_args():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--gcs", help="one vehicle's GCS link, HOST:PORT (loopback)")
    parser.add_argument("--sysid", type=int, help="that vehicle's system id")
    parser.add_argument("--listen", type=int, help="a loopback UDP port several vehicles push to")
    parser.add_argument("--observe", action="append", default=[],
                        help="HOST:PORT:SYSID of a vehicle's API link to watch (with --listen; repeatable)")
    parser.add_argument("--speed", type=float, default=1.0, help="the vehicles' --speed")
    args = parser.parse_args()
    if (args.gcs is None) == (args.listen is None) or (args.gcs is not None and args.sysid is None):
        parser.error("either --gcs with --sysid, or --listen with --observe")
    if args.listen is not None and len(args.observe) < 2:
        parser.error("--listen needs at least two --observe vehicles")
    return args


ARGS = parse_args()


class CheckFailed(Exception):
    pass


class Session:
    """mavproxy.py with a pipe for stdin and every stdout line kept, with its wall time."""

    def __init__(self, workdir, master, target_system):
        mavproxy = os.path.join(os.path.dirname(sys.executable), "mavproxy.py")
        env = dict(os.environ, HOME=workdir, PYTHONUNBUFFERED="1")
        env.pop("DISPLAY", None)
        self.workdir = workdir
        self.started = time.monotonic()
        self.proc = subprocess.Popen(
            [sys.executable, mavproxy, f"--master={master}", f"--state-basedir={workdir}",
             f"--target-system={target_system}", f"--default-modules={MODULES}"],
            cwd=workdir, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, bufsize=1)
        self.lines = []  # (wall time, line)
        self.lock = threading.Lock()
        self.fresh = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for raw in self.proc.stdout:
            # MAVProxy prefixes prompts ("POSCTL> ") to what it prints next.
            for line in raw.rstrip("\n").split("\r"):
                line = re.sub(r"^(\S+> )+", "", line.strip())
                if line:
                    with self.lock:
                        self.lines.append((time.monotonic(), line))

    def send(self, command):
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def mark(self):
        with self.lock:
            return len(self.lines)

    def wait(self, pattern, timeout, since=0, tick=None):
        """The first line matching `pattern` printed after line index `since`, within
        `timeout` wall seconds; `tick` is called every 0.2 s while waiting (a setpoint
        stream)."""
        return self.wait_timed(pattern, timeout, since, tick)[0]

    def wait_timed(self, pattern, timeout, since=0, tick=None):
        """As `wait`, with the wall time the line was printed."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        next_tick = 0.0
        while True:
            with self.lock:
                for t, line in self.lines[since:]:
                    m = regex.search(line)
                    if m:
                        return m, t
            now = time.monotonic()
            if now >= deadline:
                break
            if tick and now >= next_tick:
                tick()
                next_tick = now + 0.2
            time.sleep(0.02)
        with self.lock:
            tail = [l for _, l in self.lines[since:]][-15:]
        raise CheckFailed(f"no line matching {pattern!r} within {timeout:.1f} s; last lines: {tail}")

    def command(self, command, pattern, timeout=3.0, tick=None):
        since = self.mark()
        self.send(command)
        return self.wait(pattern, timeout, since, tick)

    def local_position(self, tick=None):
        """x, y, z of the latest LOCAL_POSITION_NED, by `status LOCAL_POSITION_NED`."""
        m = self.command("status LOCAL_POSITION_NED",
                         r"LOCAL_POSITION_NED \{.*?x : ([-\d.e]+), y : ([-\d.e]+), z : ([-\d.e]+)", tick=tick)
        return tuple(round(float(v), 3) for v in m.groups())

    def close(self):
        # End of input ends MAVProxy's input loop, and MAVProxy with it.
        try:
            self.proc.stdin.close()
        except (BrokenPipeError, OSError):
            pass
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def wall(sim_seconds):
    return sim_seconds / ARGS.speed


def ack(command, result="ACCEPTED"):
    return rf"Got COMMAND_ACK: {command}: {result}"


def run_check(checks, name, fn):
    """Runs one check, prints its result line; a failure ends the session (later checks
    build on earlier ones)."""
    started = time.monotonic()
    try:
        detail, ok = fn(), True
    except CheckFailed as err:
        detail, ok = str(err), False
    checks.append({"name": name, "ok": ok, "seconds": round(time.monotonic() - started, 2), "detail": detail})
    print(json.dumps(checks[-1], default=str), flush=True)
    if not ok:
        raise CheckFailed(f"{name}: {detail}")


def run(s, checks):
    def check(name, fn):
        run_check(checks, name, fn)

    def connects():
        s.wait(rf"Detected vehicle {ARGS.sysid}:1 on link", 10.0)
        s.wait(r"^Mode POSCTL", MODE_ANNOUNCE)
        return "Detected vehicle, Mode POSCTL"

    def parameters():
        # MAVProxy asks for @PARAM/param.pck over MAVFTP first; our vehicle has no files and
        # answers with a NAK at once (docs/interop.md item 19), so MAVProxy falls back to
        # PARAM_REQUEST_LIST within a second instead of after its ~11 s of retries.
        m, at = s.wait_timed(r"Received (\d+) parameters( \(ftp\))?", 30.0)
        _, detected = s.wait_timed(rf"Detected vehicle {ARGS.sysid}:1 on link", 1.0)
        seconds = at - detected
        count, ftp = int(m.group(1)), bool(m.group(2))
        saved = s.wait(r"Saved (\d+) parameters to (\S+)", 5.0)
        names = [line.split()[0] for line in open(saved.group(2)) if line.strip() and not line.startswith("#")]
        missing = {"MIS_TAKEOFF_ALT", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MAV_SYS_ID", "SYS_AUTOSTART"} - set(names)
        # The count is checked against the vehicle's table by the Rust test that runs this.
        if ftp or int(saved.group(1)) != count or len(names) != count or missing:
            raise CheckFailed(f"received {count} (ftp {ftp}), saved {saved.group(0)}, {len(names)} in the file, "
                              f"missing {missing}")
        if seconds > PARAMS_WITHIN:
            raise CheckFailed(f"{count} parameters only {seconds:.1f} s after the vehicle was detected: no MAVFTP NAK?")
        shown = s.command("param show MIS_TAKEOFF_ALT", r"MIS_TAKEOFF_ALT\s+([-\d.]+)")
        return {"received": count, "seconds_from_start": round(at - s.started, 2),
                "seconds_from_detection": round(seconds, 2), "MIS_TAKEOFF_ALT": float(shown.group(1))}

    def param_set():
        # `param set` prints nothing; MAVProxy stores the vehicle's PARAM_VALUE echo, which
        # `param show` then reports.
        s.send("param set MIS_TAKEOFF_ALT 3.0")
        deadline = time.monotonic() + 3.0
        while True:
            shown = s.command("param show MIS_TAKEOFF_ALT", r"MIS_TAKEOFF_ALT\s+([-\d.]+)")
            if abs(float(shown.group(1)) - 3.0) < 1e-4:
                return shown.group(0)
            if time.monotonic() > deadline:
                raise CheckFailed(f"param show after set: {shown.group(0)}")
            time.sleep(0.2)

    def home_lat_lon():
        m = s.command("status GLOBAL_POSITION_INT", r"GLOBAL_POSITION_INT \{.*?lat : (-?\d+), lon : (-?\d+)")
        return int(m.group(1)) * 1e-7, int(m.group(2)) * 1e-7

    def write_wpl(name, rows):
        """A QGC WPL 110 file: seq current frame command p1 p2 p3 p4 x y z autocontinue."""
        path = os.path.join(s.workdir, name)
        with open(path, "w") as f:
            f.write("QGC WPL 110\n")
            for seq, (frame, command, params, x, y, z) in enumerate(rows):
                f.write("\t".join(str(v) for v in [seq, 0, frame, command, *params, f"{x:.7f}", f"{y:.7f}", z, 1]) + "\n")
        return path

    def load_then_list(module, mission_type, rows, filename):
        """`MODULE load FILE` until the vehicle's MISSION_ACK, then `MODULE list`: the items
        listed must be the file's (x, y to the 1e-7 degree of the integer form; a global
        frame may come back as its _INT twin, 3 as 6 and 0 as 5, as PX4 reports them)."""
        path = write_wpl(filename, rows)
        since = s.mark()
        s.send(f"{module} load {path}")
        s.wait(rf"Loaded {len(rows)} ", 3.0, since)
        s.wait(rf"Got MISSION_ACK: TYPE_{mission_type}: ACCEPTED", 5.0, since)
        since = s.mark()
        s.send(f"{module} list")
        line = r"^(\d+) (\d+) (-?[\d.]+) (-?[\d.]+) (-?[\d.]+) p1=(-?[\d.]+) p2=(-?[\d.]+) p3=(-?[\d.]+) p4=(-?[\d.]+) cur=\d+ auto=\d+"
        s.wait(r"^Saved ", 5.0, since)
        with s.lock:
            listed = [re.match(line, l) for _, l in s.lines[since:]]
        listed = [m for m in listed if m]
        if len(listed) != len(rows):
            raise CheckFailed(f"{module} list showed {len(listed)} items for {len(rows)} loaded")
        int_twin = {0: 5, 3: 6}
        for m, (frame, command, params, x, y, z) in zip(listed, rows):
            got_command, got_frame = int(m.group(1)), int(m.group(2))
            gx, gy, gz = float(m.group(3)), float(m.group(4)), float(m.group(5))
            p1 = float(m.group(6))
            if (got_command != command or got_frame not in (frame, int_twin.get(frame))
                    or abs(gx - x) > 2e-7 or abs(gy - y) > 2e-7 or abs(gz - z) > 1e-3 or abs(p1 - params[0]) > 0.05):
                raise CheckFailed(f"listed {m.group(0)!r} for loaded {(frame, command, params, x, y, z)}")
        return [m.group(0) for m in listed]

    def wp_load_and_list():
        lat, lon = home_lat_lon()
        # Takeoff, two waypoints (hold 1 s, acceptance 2 m), return: frames 3 and 2 (MISSION).
        rows = [
            (3, 22, (0, 0, 0, 0), lat, lon, 5.0),
            (3, 16, (1, 2, 0, 0), lat + 1e-4, lon, 10.0),
            (3, 16, (0, 2, 0, 0), lat + 1e-4, lon + 1e-4, 12.5),
            (2, 20, (0, 0, 0, 0), 0.0, 0.0, 0.0),
        ]
        return load_then_list("wp", "MISSION", rows, "mission.txt")

    def fence_load_and_list():
        lat, lon = home_lat_lon()
        # A square inclusion polygon of about 220 m around home and an exclusion circle of
        # 5 m about 55 m north: nowhere near the flight that follows.
        d = 1e-3
        square = [(lat - d, lon - d), (lat - d, lon + d), (lat + d, lon + d), (lat + d, lon - d)]
        rows = [(3, 5001, (4, 0, 0, 0), a, b, 0.0) for a, b in square]
        rows.append((3, 5004, (5, 0, 0, 0), lat + 5e-4, lon, 0.0))
        return load_then_list("fence", "FENCE", rows, "fence.txt")

    def offboard_refused_without_setpoints():
        s.command("long DO_SET_MODE 1 6 0", ack("DO_SET_MODE", "TEMPORARILY_REJECTED"))
        return "TEMPORARILY_REJECTED"

    def arm():
        since = s.mark()
        s.send("arm throttle")
        s.wait(ack("COMPONENT_ARM_DISARM"), 3.0, since)
        s.wait(r"^ARMED", 3.0, since)
        return "ACCEPTED, ARMED"

    def takeoff():
        since = s.mark()
        s.send("long DO_SET_MODE 1 4 2")
        s.wait(ack("DO_SET_MODE"), 3.0, since)
        s.wait(r"^Mode TAKEOFF", MODE_ANNOUNCE, since)
        # NaN-free zeros, as `long` sends them: the altitude comes from MIS_TAKEOFF_ALT.
        s.command("long NAV_TAKEOFF 0 0 0 0 0 0 0", ack("NAV_TAKEOFF"))
        s.wait(r"^Mode LOITER", wall(30.0) + MODE_ANNOUNCE, since)
        x, y, z = s.local_position()
        if abs(-z - 3.0) > 0.3:
            raise CheckFailed(f"in LOITER at z {z}, MIS_TAKEOFF_ALT 3.0")
        return {"loiter_ned": [x, y, z]}

    def offboard():
        # MAVProxy's own setpoint command (cmdlong module): `velocity vx vy vz` sends one
        # SET_POSITION_TARGET_LOCAL_NED in BODY_NED, type mask 4039 (velocity only); typed
        # five times a second it is a stream, as a user's script piping into MAVProxy does.
        velocity = ["0 0 0"]

        def tick():
            s.send(f"velocity {velocity[0]}")

        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            tick()
            time.sleep(0.2)
        since = s.mark()
        s.send("long DO_SET_MODE 1 6 0")
        s.wait(ack("DO_SET_MODE"), 3.0, since, tick=tick)
        s.wait(r"^Mode OFFBOARD", MODE_ANNOUNCE, since, tick=tick)
        yaw = float(s.command("status ATTITUDE", r"ATTITUDE \{.*?yaw : ([-\d.e]+)", tick=tick).group(1))
        start = s.local_position(tick=tick)
        velocity[0] = "0.5 0 0"  # forward in BODY_NED: along the heading
        deadline = time.monotonic() + wall(3.0)
        while time.monotonic() < deadline:
            tick()
            time.sleep(0.2)
        velocity[0] = "0 0 0"
        for _ in range(int(wall(1.5) / 0.2) + 1):
            tick()
            time.sleep(0.2)
        end = s.local_position(tick=tick)
        dn, de = end[0] - start[0], end[1] - start[1]
        along = dn * math.cos(yaw) + de * math.sin(yaw)
        across = -dn * math.sin(yaw) + de * math.cos(yaw)
        if not 0.8 <= along <= 2.2 or abs(across) > 0.3 or abs(end[2] - start[2]) > 0.3:
            raise CheckFailed(f"0.5 m/s forward (yaw {yaw:.2f} rad) for 3 sim s moved {start} -> {end}")
        since = s.mark()
        s.send("long NAV_LAND 0 0 0 0 0 0 0")
        s.wait(ack("NAV_LAND"), 3.0, since, tick=tick)
        s.wait(r"^Mode LAND", MODE_ANNOUNCE, since)
        return {"start_ned": start, "end_ned": end, "yaw_rad": round(yaw, 3), "forward_m": round(along, 2)}

    def lands_and_disarms():
        s.wait(r"^DISARMED", wall(40.0), 0)
        x, y, z = s.local_position()
        if abs(z) > 0.15:
            raise CheckFailed(f"disarmed at z {z}")
        return {"landed_ned": [x, y, z]}

    def return_to_launch():
        # A low return altitude keeps the flight short; the offboard leg left the vehicle
        # about a metre and a half from home.
        s.send("param set RTL_RETURN_ALT 4.0")
        s.send("param set RTL_DESCEND_ALT 3.0")
        start = s.local_position()
        since = s.mark()
        s.send("arm throttle")
        s.wait(r"^ARMED", 3.0, since)
        s.command("long NAV_TAKEOFF 0 0 0 0 0 0 0", ack("NAV_TAKEOFF"))
        s.wait(r"^Mode LOITER", wall(30.0) + MODE_ANNOUNCE, since)
        # MAVProxy 1.8.75's `rtl` (like `mode RTL`) hands pymavlink's PX4 mode tuple to
        # DO_SET_MODE's float field and fails before sending; `long` sends the command itself.
        since = s.mark()
        s.command("long NAV_RETURN_TO_LAUNCH 0 0 0 0 0 0 0", ack("NAV_RETURN_TO_LAUNCH"))
        s.wait(r"^Mode RTL", MODE_ANNOUNCE, since)
        s.wait(r"^DISARMED", wall(60.0), since)
        x, y, z = s.local_position()
        if math.hypot(x, y) > 0.5 or abs(z) > 0.15:
            raise CheckFailed(f"RTL from {start} ended at {(x, y, z)}, not home")
        return {"from_ned": start, "landed_ned": [x, y, z]}

    def wp_load_auto_mission_then_return():
        # A takeoff to 4 m and three waypoints (acceptance 1 m) about 8 m apart, loaded from a
        # QGC WPL 110 file, flown in PX4's mission mode. MAVProxy 1.8.75's `mode MISSION`
        # fails as its `mode RTL` does (see below); `long DO_SET_MODE 1 4 4` is AUTO.MISSION.
        s.send("param set RTL_RETURN_ALT 5.0")
        s.send("param set RTL_DESCEND_ALT 3.0")
        lat, lon = home_lat_lon()
        home = s.local_position()
        offsets = [(0.0, 0.0), (8.0, 0.0), (8.0, 8.0), (0.0, 8.0)]
        rows = []
        for north, east in offsets:
            dlat = math.degrees(north / EARTH_RADIUS_M)
            dlon = math.degrees(east / (EARTH_RADIUS_M * math.cos(math.radians(lat))))
            rows.append((3, 16, (0, 1, 0, 0), lat + dlat, lon + dlon, 4.0))
        rows[0] = (3, 22, (0, 0, 0, 0), lat, lon, 4.0)
        path = write_wpl("flight.txt", rows)
        since = s.mark()
        s.send(f"wp load {path}")
        s.wait(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", 5.0, since)
        since = s.mark()
        s.send("arm throttle")
        s.wait(r"^ARMED", 3.0, since)
        s.command("long DO_SET_MODE 1 4 4", ack("DO_SET_MODE"))
        s.wait(r"^Mode MISSION", MODE_ANNOUNCE, since)
        # The end of the mission: AUTO.LOITER over the last waypoint.
        s.wait(r"^Mode LOITER", wall(60.0) + MODE_ANNOUNCE, since)
        with s.lock:
            announced = [int(m.group(1)) for m in (re.match(r"^waypoint (\d+)$", l) for _, l in s.lines[since:]) if m]
        if announced != [1, 2, 3]:
            raise CheckFailed(f"MISSION_CURRENT announced {announced}, not 1, 2, 3")
        reached = int(s.command("status MISSION_ITEM_REACHED", r"MISSION_ITEM_REACHED \{seq : (\d+)").group(1))
        if reached != 3:
            raise CheckFailed(f"last MISSION_ITEM_REACHED {reached}, not 3")
        x, y, z = s.local_position()
        north, east = offsets[-1]
        off = math.hypot(x - home[0] - north, y - home[1] - east)
        # Within the 1 m acceptance radius, holding at the item's point (0.3 m for the
        # status message's age at speed 2).
        if off > 1.3 or abs(-z - 4.0) > 0.5:
            raise CheckFailed(f"holding at {(x, y, z)}, {off:.2f} m from the last waypoint")
        since = s.mark()
        s.command("long NAV_RETURN_TO_LAUNCH 0 0 0 0 0 0 0", ack("NAV_RETURN_TO_LAUNCH"))
        s.wait(r"^Mode RTL", MODE_ANNOUNCE, since)
        s.wait(r"^DISARMED", wall(60.0), since)
        lx, ly, lz = s.local_position()
        if math.hypot(lx - home[0], ly - home[1]) > 0.5 or abs(lz) > 0.15:
            raise CheckFailed(f"returned to {(lx, ly, lz)}, not home {home}")
        return {"waypoints_announced": announced, "last_reached": reached, "holding_ned": [x, y, z],
                "off_last_waypoint_m": round(off, 2), "landed_ned": [lx, ly, lz]}

    check("connects_and_reports_posctl", connects)
    check("receives_every_parameter", parameters)
    check("param_set_and_show", param_set)
    check("wp_load_then_list_returns_the_items", wp_load_and_list)
    check("fence_load_then_list_returns_the_items", fence_load_and_list)
    check("offboard_refused_without_setpoints", offboard_refused_without_setpoints)
    check("arm_throttle", arm)
    check("do_set_mode_takeoff_then_loiter_at_mis_takeoff_alt", takeoff)
    check("offboard_by_do_set_mode_with_velocity_stream", offboard)
    check("nav_land_lands_and_disarms", lands_and_disarms)
    check("rtl_returns_home_lands_and_disarms", return_to_launch)
    check("wp_load_auto_mission_flies_and_returns", wp_load_auto_mission_then_return)


class Observer:
    """What every vehicle really does, from its own telemetry: a pymavlink connection to each
    vehicle's API link (which makes us its peer), read by a background thread."""

    def __init__(self, addresses):
        from pymavlink import mavutil
        self.mavutil = mavutil
        self.conns = {}
        for address in addresses:
            host, port, sysid = address.rsplit(":", 2)
            if host not in ("127.0.0.1", "localhost"):
                raise SystemExit(f"refusing a non-loopback vehicle address {address}")
            # Our own ids, not MAVProxy's (255): the vehicles must never mistake us for it.
            self.conns[int(sysid)] = mavutil.mavlink_connection(
                f"udpout:{host}:{port}", source_system=250, source_component=191)
        self.lock = threading.Lock()
        # sysid -> {"z": latest NED z [m], "max_height_m", "armed": latest, "ever_armed"}
        self.state = {sysid: {"z": None, "max_height_m": 0.0, "armed": None, "ever_armed": False}
                      for sysid in self.conns}
        self.running = True
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        mavlink = self.mavutil.mavlink
        last_hello = 0.0
        while self.running:
            now = time.monotonic()
            if now - last_hello >= 1.0:
                for conn in self.conns.values():
                    conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                last_hello = now
            quiet = True
            for sysid, conn in self.conns.items():
                m = conn.recv_match(blocking=False)
                while m is not None:
                    quiet = False
                    if m.get_srcSystem() == sysid:
                        self._note(sysid, m)
                    m = conn.recv_match(blocking=False)
            if quiet:
                time.sleep(0.01)

    def _note(self, sysid, m):
        mavlink = self.mavutil.mavlink
        with self.lock:
            st = self.state[sysid]
            if m.get_type() == "LOCAL_POSITION_NED":
                st["z"] = m.z
                st["max_height_m"] = max(st["max_height_m"], -m.z)
            elif m.get_type() == "HEARTBEAT":
                st["armed"] = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                st["ever_armed"] |= st["armed"]

    def snapshot(self):
        with self.lock:
            return {sysid: dict(st) for sysid, st in self.state.items()}

    def wait(self, what, predicate, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            snap = self.snapshot()
            if predicate(snap):
                return snap
            time.sleep(0.05)
        raise CheckFailed(f"{what} not within {timeout:.1f} s: {self.snapshot()}")

    def close(self):
        self.running = False
        self.thread.join(2.0)
        for conn in self.conns.values():
            conn.close()


def run_several(s, checks, observer):
    """One MAVProxy, every vehicle on one udpin port: each seen under its own system id,
    `vehicle N` switches between them, and an arm and takeoff of vehicle 2 moves only it."""
    sysids = sorted(observer.conns)
    chosen = 2 if 2 in sysids else sysids[1]

    def check(name, fn):
        run_check(checks, name, fn)

    def detects_every_vehicle():
        seen = {}
        for sysid in sysids:
            m = s.wait(rf"Detected vehicle {sysid}:1 on link (\d+)", 10.0)
            seen[sysid] = int(m.group(1))
        observer.wait("telemetry from every vehicle", lambda st: all(v["z"] is not None for v in st.values()), 5.0)
        return {"links": seen}

    def parameters_of_each_under_its_sysid():
        # `vehicle N` makes N the target; MAVProxy then fetches N's parameters (MAVFTP NAK,
        # then PARAM_REQUEST_LIST to N alone): `param status` counts N's, and `param show`
        # shows N's own MAV_SYS_ID.
        detail = {}
        for sysid in sysids:
            s.command(f"vehicle {sysid}", rf"Set vehicle {sysid} ")
            started = time.monotonic()
            deadline = started + PARAMS_WITHIN
            while True:
                have = s.command("param status", r"Have (\d+)/(\d+) params")
                got, count = int(have.group(1)), int(have.group(2))
                if got == count > 0:
                    break
                if time.monotonic() > deadline:
                    raise CheckFailed(f"vehicle {sysid}: {have.group(0)} after {PARAMS_WITHIN} s")
                time.sleep(0.2)
            shown = s.command("param show MAV_SYS_ID", r"MAV_SYS_ID\s+([-\d.]+)")
            if float(shown.group(1)) != sysid:
                raise CheckFailed(f"vehicle {sysid}: {shown.group(0)}")
            detail[sysid] = {"params": count, "after_switch_s": round(time.monotonic() - started, 2),
                             "MAV_SYS_ID": float(shown.group(1))}
        return detail

    def arm_and_take_off_one():
        s.command(f"vehicle {chosen}", rf"Set vehicle {chosen} ")
        s.command("arm throttle", ack("COMPONENT_ARM_DISARM"))
        s.command("long NAV_TAKEOFF 0 0 0 0 0 0 0", ack("NAV_TAKEOFF"))
        alt = float(s.command("param show MIS_TAKEOFF_ALT", r"MIS_TAKEOFF_ALT\s+([-\d.]+)").group(1))
        snap = observer.wait(f"vehicle {chosen} at MIS_TAKEOFF_ALT {alt} m",
                             lambda st: st[chosen]["z"] is not None and abs(-st[chosen]["z"] - alt) < 0.15,
                             wall(30.0))
        # The others never armed and never left the ground.
        others = {sysid: st for sysid, st in snap.items() if sysid != chosen}
        moved = {sysid: st for sysid, st in others.items() if st["ever_armed"] or st["max_height_m"] > 0.05}
        if moved:
            raise CheckFailed(f"a command for vehicle {chosen} moved others: {moved}")
        return {"flown": {chosen: round(-snap[chosen]["z"], 2)},
                "stayed": {sysid: round(st["max_height_m"], 3) for sysid, st in others.items()}}

    def land_the_one():
        s.command("long NAV_LAND 0 0 0 0 0 0 0", ack("NAV_LAND"))
        snap = observer.wait(f"vehicle {chosen} landed and disarmed",
                             lambda st: st[chosen]["armed"] is False and abs(st[chosen]["z"]) < 0.15, wall(40.0))
        others = {sysid: st for sysid, st in snap.items() if sysid != chosen}
        moved = {sysid: st for sysid, st in others.items() if st["ever_armed"] or st["max_height_m"] > 0.05}
        if moved:
            raise CheckFailed(f"others moved: {moved}")
        return {"landed_z_m": round(snap[chosen]["z"], 3)}

    check("detects_every_vehicle_under_its_sysid", detects_every_vehicle)
    check("vehicle_n_switches_target_and_parameters", parameters_of_each_under_its_sysid)
    check("arm_and_takeoff_of_one_moves_only_it", arm_and_take_off_one)
    check("nav_land_lands_and_disarms_only_it", land_the_one)


def main():
    checks = []
    version = "?"
    try:
        from importlib.metadata import version as dist_version
        version = dist_version("MAVProxy")
    except Exception:
        pass
    if ARGS.gcs is not None:
        host = ARGS.gcs.rsplit(":", 1)[0]
        if host not in ("127.0.0.1", "localhost"):
            raise SystemExit(f"refusing a non-loopback vehicle address {ARGS.gcs}")
        master, target, expected = f"udpout:{ARGS.gcs}", ARGS.sysid, 12
    else:
        master, target, expected = f"udpin:127.0.0.1:{ARGS.listen}", 1, 4
    observer = Observer(ARGS.observe) if ARGS.listen is not None else None
    with tempfile.TemporaryDirectory(prefix="mavproxy-") as workdir:
        s = Session(workdir, master, target)
        try:
            if observer is None:
                run(s, checks)
            else:
                run_several(s, checks, observer)
        except CheckFailed as err:
            print(f"FAILED {err}", file=sys.stderr, flush=True)
        finally:
            s.close()
            if observer is not None:
                observer.close()
            transcript = "\n".join(line for _, line in s.lines)
            print("--- MAVProxy transcript ---\n" + transcript, file=sys.stderr, flush=True)
    print(json.dumps({"mavproxy": version, "lines": len(s.lines)}), flush=True)
    return 0 if checks and all(c["ok"] for c in checks) and len(checks) == expected else 1


if __name__ == "__main__":
    sys.exit(main())
