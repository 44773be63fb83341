//! A flood at one `vehicle` process over loopback: about 50 000 datagrams per second for
//! several seconds (valid frames of many kinds, garbage, corrupted and truncated frames,
//! senders spoofing the client's and the vehicle's own ids, from several source ports),
//! while a normal client measures what it gets: telemetry rates, the physics clock against
//! the wall clock, answers to commands, and the process's memory.

use mavlink::dialects::common::{
    ATTITUDE_DATA, ATTITUDE_QUATERNION_DATA, BATTERY_STATUS_DATA, EXTENDED_SYS_STATE_DATA,
    GLOBAL_POSITION_INT_DATA, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA, MavCmd, MavMessage, MavParamType,
    MavResult, PARAM_REQUEST_LIST_DATA, PARAM_REQUEST_READ_DATA, PARAM_SET_DATA, SYS_STATUS_DATA,
};
use mavlink::{MavHeader, MessageData};
use rendezvous_common::proto::{CommandAck, Encoder, decode_datagram};
use rendezvous_ground::link::{self, GROUND_COMPONENT_ID, GROUND_SYSTEM_ID};
use rendezvous_tests::load;
use rendezvous_tests::process::VehicleProcess;
use rendezvous_vehicle::fuzzing;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// [datagrams/s] What the flood aims at.
const FLOOD_RATE_PER_S: u64 = 50_000;
/// [datagrams/s] The least the test's own flooder must reach for the run to be a flood at
/// all. Its one thread reached 44 263 a second on two cores beside other builds, 49 996 and
/// 49 999 without (measured); the vehicle's checks hold at whatever rate it reached, which
/// the output and every failure state.
const MIN_FLOOD_RATE_PER_S: f64 = 10_000.0;
const FLOOD: Duration = Duration::from_secs(6);
/// Source ports the flood comes from.
const FLOOD_SOCKETS: usize = 8;
/// The first part of the flood is left out of the measurements: the vehicle's socket
/// buffer fills and the receive path reaches its steady state.
const SETTLE: Duration = Duration::from_millis(500);
/// Commands the client sends during the flood, one every this long.
const COMMAND_PERIOD: Duration = Duration::from_millis(100);
/// A COMMAND_ACK must come within this (docs/interop.md item 8).
const ACK_DEADLINE: Duration = Duration::from_millis(100);
/// A command is sent at most this often (the first time and resends, one per period).
const MAX_SENDS: u8 = 5;
/// [s] How far the physics clock may lag the wall clock at worst while it catches up.
const MAX_CLOCK_SPREAD_S: f64 = 0.25;

/// Message ids and their configured rates [Hz] (the vehicle's defaults, docs/interop.md item 3).
const HIGH_RATE_STREAMS: [(u32, f64); 5] = [
    (ATTITUDE_DATA::ID, 50.0),
    (ATTITUDE_QUATERNION_DATA::ID, 50.0),
    (LOCAL_POSITION_NED_DATA::ID, 50.0),
    (GLOBAL_POSITION_INT_DATA::ID, 50.0),
    (EXTENDED_SYS_STATE_DATA::ID, 5.0),
];
const ONE_HZ_STREAMS: [u32; 3] = [HEARTBEAT_DATA::ID, SYS_STATUS_DATA::ID, BATTERY_STATUS_DATA::ID];
/// A command number MAVLink does not define.
const UNKNOWN_COMMAND: u16 = 31_999;

fn v2(sys: u8, comp: u8, message: &MavMessage) -> Vec<u8> {
    let mut out = Vec::new();
    let header = MavHeader { system_id: u32::from(sys), component_id: comp, sequence: 7 };
    mavlink::write_v2_msg(&mut out, header, message).expect("encodes");
    out
}

fn v1(sys: u8, comp: u8, message: &MavMessage) -> Vec<u8> {
    let mut out = Vec::new();
    let header = MavHeader { system_id: u32::from(sys), component_id: comp, sequence: 7 };
    mavlink::write_v1_msg(&mut out, header, message).expect("encodes");
    out
}

/// The flood's datagrams: every kind of frame a vehicle hears, addressed to it or not,
/// valid or broken, single and several to a datagram.
fn flood_datagrams() -> Vec<Vec<u8>> {
    // Commands and parameter sets would act (nothing checks who sends them, as in PX4 without
    // signing): the flood's commands are unknown ones and ones for another vehicle instead,
    // so that the client's measurements see the vehicle's normal rates and state.
    let templates: Vec<MavMessage> = fuzzing::templates()
        .into_iter()
        .filter(|t| {
            !matches!(t, MavMessage::COMMAND_LONG(_) | MavMessage::COMMAND_INT(_) | MavMessage::PARAM_SET(_))
        })
        .collect();
    let mut out = Vec::new();
    for (command, target) in [
        (UNKNOWN_COMMAND, 1u8),
        (MavCmd::MAV_CMD_COMPONENT_ARM_DISARM as u16, 2),
        (MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL as u16, 2),
        (MavCmd::MAV_CMD_DO_SET_MODE as u16, 2),
    ] {
        let raw = link::command(target, command, 0, [1.0; 7]);
        out.push(Encoder::new(254, GROUND_COMPONENT_ID).encode(0, &raw).expect("encodes"));
    }
    for (i, t) in templates.iter().enumerate() {
        // Senders: the client's own ids (spoofed), other ground stations, the vehicle itself.
        let sys = [GROUND_SYSTEM_ID, 254, 42, 1][i % 4];
        out.push(v2(sys, GROUND_COMPONENT_ID, t));
        out.push(v1(sys, 191, t));
        let mut corrupt = v2(sys, GROUND_COMPONENT_ID, t);
        let last = corrupt.len() - 1;
        corrupt[last] ^= 0x5A;
        out.push(corrupt);
        let mut truncated = v2(sys, GROUND_COMPONENT_ID, t);
        truncated.truncate(truncated.len() / 2);
        out.push(truncated);
        let mut signed = v2(sys, GROUND_COMPONENT_ID, t);
        fuzzing::sign_unchecked(&mut signed);
        out.push(signed);
    }
    // Parameter traffic, the most expensive to answer.
    let list =
        MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA { target_system: 1, target_component: 1 });
    let read = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: 3,
        target_system: 1,
        target_component: 1,
        param_id: "".into(),
    });
    let set = MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: f32::NAN,
        target_system: 1,
        target_component: 1,
        param_id: "MIS_TAKEOFF_ALT".into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    });
    for m in [&list, &read, &set] {
        out.push(v2(200, 1, m));
    }
    // Several frames in one datagram, garbage around them.
    let mut many = vec![0x00, 0xFD, 0x02];
    for t in templates.iter().take(6) {
        many.extend(v2(254, 190, t));
        many.extend([0xFE, 0x09]);
    }
    out.push(many);
    out.push(vec![0xFD; 300]);
    out.push((0..=255u8).collect());
    out.push(Vec::new());
    out
}

/// [s] CPU time process `pid` has used (user + system).
fn cpu_s(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).expect("/proc/PID/stat");
    // Fields after the parenthesised name: state is field 3, utime 14, stime 15.
    let after_name = &stat[stat.rfind(')').expect("a process name") + 2..];
    let fields: Vec<&str> = after_name.split_whitespace().collect();
    let ticks: f64 = fields[11].parse::<f64>().unwrap() + fields[12].parse::<f64>().unwrap();
    ticks / 100.0
}

/// Datagrams the kernel dropped at the UDP socket bound to `addr` (its receive buffer was
/// full): the last column of /proc/net/udp.
fn kernel_drops(addr: SocketAddr) -> u64 {
    let table = std::fs::read_to_string("/proc/net/udp").expect("/proc/net/udp");
    let local = format!("0100007F:{:04X}", addr.port());
    table
        .lines()
        .find(|l| l.split_whitespace().nth(1) == Some(local.as_str()))
        .and_then(|l| l.split_whitespace().last())
        .and_then(|d| d.parse().ok())
        .unwrap_or_else(|| panic!("{addr} in /proc/net/udp"))
}

/// One received frame, as the client saw it.
struct Heard {
    at: Instant,
    message_id: u32,
    /// ATTITUDE's sim clock [ms].
    time_boot_ms: Option<u32>,
    ack: Option<CommandAck>,
}

/// [kB] VmRSS and VmHWM of process `pid`.
fn memory_kb(pid: u32) -> (u64, u64) {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).expect("/proc/PID/status");
    let field = |name: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|rest| rest.split_whitespace().next())
            .and_then(|kb| kb.parse().ok())
            .unwrap_or_else(|| panic!("{name} in /proc/{pid}/status"))
    };
    (field("VmRSS:"), field("VmHWM:"))
}

/// Sends the flood from `FLOOD_SOCKETS` ports until `stop`, paced per millisecond; returns
/// (datagrams sent, how long it ran).
fn flood(to: SocketAddr, stop: Arc<AtomicBool>) -> (u64, Duration) {
    let datagrams = flood_datagrams();
    let sockets: Vec<UdpSocket> =
        (0..FLOOD_SOCKETS).map(|_| UdpSocket::bind("127.0.0.1:0").expect("bind a flood port")).collect();
    let per_ms = FLOOD_RATE_PER_S / 1000;
    let start = Instant::now();
    let mut sent = 0u64;
    let mut k = 0usize;
    let mut ms = 0u64;
    while !stop.load(Ordering::Relaxed) {
        for _ in 0..per_ms {
            let d = &datagrams[k % datagrams.len()];
            if sockets[k % FLOOD_SOCKETS].send_to(d, to).is_ok() {
                sent += 1;
            }
            k += 1;
        }
        ms += 1;
        let next = start + Duration::from_millis(ms);
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    (sent, start.elapsed())
}

#[test]
fn a_vehicle_under_a_50k_per_second_flood_keeps_its_rates_clock_memory_and_answers() {
    // Rates, CPU, kernel drops and ACK latency: alone.
    let _heavy = load::heavy();
    let vehicle = VehicleProcess::spawn(&["--speed", "1"]);
    let client = Arc::new(UdpSocket::bind("127.0.0.1:0").expect("bind the client"));
    client.set_read_timeout(Some(Duration::from_millis(20))).expect("timeout");
    let encoder = Encoder::new(GROUND_SYSTEM_ID, GROUND_COMPONENT_ID);
    let hello = encoder.encode(0, &link::gcs_heartbeat()).expect("encodes");
    client.send_to(&hello, vehicle.gcs).expect("send");

    let heard: Arc<Mutex<Vec<Heard>>> = Arc::default();
    let listening = Arc::new(AtomicBool::new(true));
    let listener = {
        let (client, heard, listening) = (client.clone(), heard.clone(), listening.clone());
        std::thread::spawn(move || {
            let mut buf = vec![0u8; 65_535];
            while listening.load(Ordering::Relaxed) {
                let Ok((n, _)) = client.recv_from(&mut buf) else { continue };
                let at = Instant::now();
                let mut heard = heard.lock().unwrap();
                for f in decode_datagram(&buf[..n]).frames {
                    let time_boot_ms = match &f.message {
                        Some(MavMessage::ATTITUDE(a)) => Some(a.time_boot_ms),
                        _ => None,
                    };
                    heard.push(Heard {
                        at,
                        message_id: f.message_id,
                        time_boot_ms,
                        ack: CommandAck::from_frame(&f),
                    });
                }
            }
        })
    };
    // Keep the client a peer (the vehicle forgets silent peers after 10 s).
    std::thread::sleep(Duration::from_millis(1500));
    let (rss_before_kb, _) = memory_kb(vehicle.pid());

    let stop = Arc::new(AtomicBool::new(false));
    let flooder = {
        let (to, stop) = (vehicle.gcs, stop.clone());
        std::thread::spawn(move || flood(to, stop))
    };
    let flood_start = Instant::now();
    let cpu_before_s = cpu_s(vehicle.pid());
    let drops_before = kernel_drops(vehicle.gcs);
    // (command, first sent, sends): unknown command numbers, one each, every one to be
    // answered UNSUPPORTED; resent (confirmation + 1) every period until answered, as a
    // ground station does on a lossy link.
    let mut commands: Vec<(u16, Instant, u8)> = Vec::new();
    let mut rss_peak_kb = rss_before_kb;
    let mut sequence = 0u8;
    let mut send_command = |command: u16, confirmation: u8| {
        let raw = link::command(1, command, confirmation, [0.0; 7]);
        sequence = sequence.wrapping_add(1);
        client.send_to(&encoder.encode(sequence, &raw).unwrap(), vehicle.gcs).expect("send");
    };
    let mut i = 0u16;
    while flood_start.elapsed() < FLOOD {
        let answered: Vec<u16> =
            heard.lock().unwrap().iter().filter_map(|h| h.ack.map(|a| a.command)).collect();
        for (command, _, sends) in commands.iter_mut().filter(|(c, ..)| !answered.contains(c)) {
            if *sends < MAX_SENDS {
                send_command(*command, *sends);
                *sends += 1;
            }
        }
        let command = 30_000 + i;
        send_command(command, 0);
        commands.push((command, Instant::now(), 1));
        if i.is_multiple_of(5) {
            client.send_to(&hello, vehicle.gcs).expect("send");
            rss_peak_kb = rss_peak_kb.max(memory_kb(vehicle.pid()).0);
        }
        i += 1;
        std::thread::sleep(COMMAND_PERIOD);
    }
    stop.store(true, Ordering::Relaxed);
    let cpu_share = (cpu_s(vehicle.pid()) - cpu_before_s) / flood_start.elapsed().as_secs_f64();
    let (flood_sent, flood_ran) = flooder.join().expect("the flood thread");
    let dropped = kernel_drops(vehicle.gcs) - drops_before;
    std::thread::sleep(Duration::from_millis(300));
    listening.store(false, Ordering::Relaxed);
    listener.join().expect("the listener");
    let (rss_after_kb, hwm_after_kb) = memory_kb(vehicle.pid());

    let heard = heard.lock().unwrap();
    let window = (flood_start + SETTLE, flood_start + FLOOD);
    let window_s = (window.1 - window.0).as_secs_f64();
    let in_window = |h: &&Heard| h.at >= window.0 && h.at < window.1;
    let achieved_rate = flood_sent as f64 / flood_ran.as_secs_f64();
    println!("vehicle CPU under flood: {:.0} % of one core", cpu_share * 100.0);
    println!(
        "flood: {flood_sent} datagrams in {:.2} s = {achieved_rate:.0}/s from {FLOOD_SOCKETS} ports",
        flood_ran.as_secs_f64()
    );

    // A flooder that falls short on a busy machine is the test's limit, not the vehicle's:
    // what follows is asserted of the flood it did send.
    assert!(
        achieved_rate >= MIN_FLOOD_RATE_PER_S,
        "the test's flooder reached only {achieved_rate:.0} datagrams/s (aim {FLOOD_RATE_PER_S}): no flood to measure"
    );
    let mut failures = Vec::new();
    for (id, hz) in HIGH_RATE_STREAMS {
        let n = heard.iter().filter(in_window).filter(|h| h.message_id == id).count();
        let rate = n as f64 / window_s;
        println!("message {id}: {rate:.1} Hz under flood (configured {hz} Hz)");
        if (rate - hz).abs() > 0.1 * hz {
            failures.push(format!("message {id} at {rate:.1} Hz, configured {hz} Hz"));
        }
    }
    for id in ONE_HZ_STREAMS {
        let times: Vec<Instant> = heard.iter().filter(|h| h.message_id == id).map(|h| h.at).collect();
        let gaps: Vec<f64> = times
            .windows(2)
            .filter(|w| w[1] >= window.0 && w[1] < window.1)
            .map(|w| (w[1] - w[0]).as_secs_f64())
            .collect();
        let worst = gaps.iter().fold(0.0f64, |m, g| m.max((g - 1.0).abs()));
        println!("message {id}: {} intervals under flood, worst {:.0} ms off 1 s", gaps.len(), worst * 1e3);
        if gaps.len() < 4 || worst > 0.1 {
            failures.push(format!("message {id}: intervals {gaps:?}"));
        }
    }
    // The physics clock against the wall clock: ATTITUDE's time_boot_ms keeps pace at speed 1.
    let clock: Vec<(f64, f64)> = heard
        .iter()
        .filter(in_window)
        .filter_map(|h| h.time_boot_ms.map(|ms| ((h.at - window.0).as_secs_f64(), f64::from(ms) / 1e3)))
        .collect();
    if clock.len() < 2 {
        failures.push("no ATTITUDE under flood".into());
    } else {
        let (first, last) = (clock[0], clock[clock.len() - 1]);
        let pace = (last.1 - first.1) / (last.0 - first.0);
        let offsets: Vec<f64> = clock.iter().map(|(wall, sim)| wall - sim).collect();
        let spread = offsets.iter().cloned().fold(f64::MIN, f64::max)
            - offsets.iter().cloned().fold(f64::MAX, f64::min);
        println!("physics: {pace:.4} sim s per wall s, wall-minus-sim offset spread {:.1} ms", spread * 1e3);
        if (pace - 1.0).abs() > 0.02 || spread > MAX_CLOCK_SPREAD_S {
            failures.push(format!("physics pace {pace:.4}, offset spread {:.1} ms", spread * 1e3));
        }
    }
    // Every command answered UNSUPPORTED, resends included. The kernel drops datagrams when
    // the vehicle's socket buffer is full (a loaded machine descheduling it for a few ms is
    // enough at this rate), the client's among them: the client's first tries may be lost
    // about as often as any datagram, not more (the vehicle itself drops nothing).
    let drop_fraction = dropped as f64 / flood_sent as f64;
    println!(
        "kernel drops at the vehicle's socket: {dropped} of {flood_sent} ({:.1} %)",
        100.0 * drop_fraction
    );
    let mut first_try = 0;
    let mut on_time = 0;
    let mut unanswered = Vec::new();
    let mut worst = Duration::ZERO;
    // The last few may still be in flight when the flood ends.
    let settled = commands.len().saturating_sub(usize::from(MAX_SENDS));
    for (command, sent_at, sends) in &commands[..settled] {
        match heard.iter().find(|h| h.ack.is_some_and(|a| a.command == *command)) {
            Some(h) => {
                assert_eq!(
                    h.ack.unwrap().result,
                    MavResult::MAV_RESULT_UNSUPPORTED as u8,
                    "command {command} is unknown: UNSUPPORTED"
                );
                let latency = h.at.saturating_duration_since(*sent_at);
                worst = worst.max(latency);
                if *sends == 1 {
                    first_try += 1;
                    if latency <= ACK_DEADLINE {
                        on_time += 1;
                    }
                }
            }
            None => unanswered.push(*command),
        }
    }
    println!(
        "commands: {settled} sent, {first_try} answered at the first try ({on_time} within {ACK_DEADLINE:?}), worst {worst:?} with resends, unanswered {unanswered:?}"
    );
    if !unanswered.is_empty() {
        failures.push(format!("commands unanswered after {MAX_SENDS} sends: {unanswered:?}"));
    }
    let first_try_lost = 1.0 - first_try as f64 / settled.max(1) as f64;
    if first_try_lost > drop_fraction + 0.15 {
        failures.push(format!(
            "{:.0} % of first tries lost, {:.0} % of all datagrams",
            first_try_lost * 100.0,
            drop_fraction * 100.0
        ));
    }
    // Memory: the flood must not grow the process (bounded queues and peer set).
    println!(
        "memory: VmRSS {rss_before_kb} kB before, peak {rss_peak_kb} kB during, {rss_after_kb} kB after; VmHWM {hwm_after_kb} kB"
    );
    if hwm_after_kb > rss_before_kb + 32 * 1024 || rss_after_kb > rss_before_kb + 16 * 1024 {
        failures
            .push(format!("memory grew: VmRSS {rss_before_kb} → {rss_after_kb} kB, VmHWM {hwm_after_kb} kB"));
    }
    assert!(failures.is_empty(), "under a flood of {achieved_rate:.0} datagrams/s: {failures:#?}");
    let status = vehicle.terminate();
    assert!(status.success(), "the vehicle ends cleanly after the flood: {status}");
}
