#!/usr/bin/env python3
"""A MAVProxy session scripted through its stdin, as a user types it, against one running
`vehicle`; what MAVProxy prints is what is checked.

    python mavproxy_session.py --gcs 127.0.0.1:18570 --sysid 1 --speed 2

MAVProxy (`mavproxy.py` of this venv) connects with `--master=udpout:GCS`, has no `--out`
(so it forwards to nobody), no terrain or ADS-B module, and keeps its logs, state and home
folder in a temporary directory that is removed afterwards. Prints one JSON line per check,
`{"name": s, "ok": bool, "detail": ...}`, then `{"mavproxy": version}`; exits 0 only if every
check passed. `--speed` must be the vehicle's `--speed` (its timeouts are sim time).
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
# MAVProxy announces a mode change ("Mode X") at most once every 2 wall seconds (link
# module), whenever the HEARTBEAT showed it.
MODE_ANNOUNCE = 4.0


def parse_args():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--gcs", required=True, help="the vehicle's GCS link, HOST:PORT (loopback)")
    parser.add_argument("--sysid", type=int, required=True)
    parser.add_argument("--speed", type=float, default=1.0, help="the vehicle's --speed")
    return parser.parse_args()


ARGS = parse_args()


class CheckFailed(Exception):
    pass


class Session:
    """mavproxy.py with a pipe for stdin and every stdout line kept, with its wall time."""

    def __init__(self, workdir):
        host = ARGS.gcs.rsplit(":", 1)[0]
        if host not in ("127.0.0.1", "localhost"):
            raise SystemExit(f"refusing a non-loopback vehicle address {ARGS.gcs}")
        mavproxy = os.path.join(os.path.dirname(sys.executable), "mavproxy.py")
        env = dict(os.environ, HOME=workdir, PYTHONUNBUFFERED="1")
        env.pop("DISPLAY", None)
        self.proc = subprocess.Popen(
            [sys.executable, mavproxy, f"--master=udpout:{ARGS.gcs}", f"--state-basedir={workdir}",
             f"--target-system={ARGS.sysid}", f"--default-modules={MODULES}"],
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
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        next_tick = 0.0
        while True:
            with self.lock:
                for _, line in self.lines[since:]:
                    m = regex.search(line)
                    if m:
                        return m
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


def run(s, checks):
    def check(name, fn):
        started = time.monotonic()
        try:
            detail, ok = fn(), True
        except CheckFailed as err:
            detail, ok = str(err), False
        checks.append({"name": name, "ok": ok, "seconds": round(time.monotonic() - started, 2), "detail": detail})
        print(json.dumps(checks[-1], default=str), flush=True)
        if not ok:
            raise CheckFailed(f"{name}: {detail}")

    def connects():
        s.wait(rf"Detected vehicle {ARGS.sysid}:1 on link", 10.0)
        s.wait(r"^Mode POSCTL", MODE_ANNOUNCE)
        return "Detected vehicle, Mode POSCTL"

    def parameters():
        # Our vehicle offers no MAVFTP (MAVLINK.md item 19): MAVProxy's ftp request goes
        # unanswered, it times out and falls back to PARAM_REQUEST_LIST by itself.
        m = s.wait(r"Received (\d+) parameters( \(ftp\))?", 30.0)
        count, ftp = int(m.group(1)), bool(m.group(2))
        saved = s.wait(r"Saved (\d+) parameters to (\S+)", 5.0)
        names = [line.split()[0] for line in open(saved.group(2)) if line.strip() and not line.startswith("#")]
        missing = {"MIS_TAKEOFF_ALT", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MAV_SYS_ID", "SYS_AUTOSTART"} - set(names)
        if ftp or count < 10 or int(saved.group(1)) != count or len(names) != count or missing:
            raise CheckFailed(f"received {count} (ftp {ftp}), saved {saved.group(0)}, {len(names)} in the file, "
                              f"missing {missing}")
        fell_back = any("FTP" in line for _, line in s.lines)
        shown = s.command("param show MIS_TAKEOFF_ALT", r"MIS_TAKEOFF_ALT\s+([-\d.]+)")
        return {"received": count, "ftp_fallback_seen": fell_back, "MIS_TAKEOFF_ALT": float(shown.group(1))}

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

    check("connects_and_reports_posctl", connects)
    check("receives_every_parameter", parameters)
    check("param_set_and_show", param_set)
    check("offboard_refused_without_setpoints", offboard_refused_without_setpoints)
    check("arm_throttle", arm)
    check("do_set_mode_takeoff_then_loiter_at_mis_takeoff_alt", takeoff)
    check("offboard_by_do_set_mode_with_velocity_stream", offboard)
    check("nav_land_lands_and_disarms", lands_and_disarms)


def main():
    checks = []
    version = "?"
    try:
        from importlib.metadata import version as dist_version
        version = dist_version("MAVProxy")
    except Exception:
        pass
    with tempfile.TemporaryDirectory(prefix="mavproxy-") as workdir:
        s = Session(workdir)
        try:
            run(s, checks)
        except CheckFailed as err:
            print(f"FAILED {err}", file=sys.stderr, flush=True)
        finally:
            s.close()
            transcript = "\n".join(line for _, line in s.lines)
            print("--- MAVProxy transcript ---\n" + transcript, file=sys.stderr, flush=True)
    print(json.dumps({"mavproxy": version, "lines": len(s.lines)}), flush=True)
    return 0 if checks and all(c["ok"] for c in checks) and len(checks) == 8 else 1


if __name__ == "__main__":
    sys.exit(main())
