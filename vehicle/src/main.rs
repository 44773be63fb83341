//! `vehicle`: one simulated quadrotor speaking MAVLink 2 over UDP like a PX4 SITL multicopter.

use anyhow::Context as _;
use clap::Parser;
use nalgebra::Vector3;
use rendezvous_common::process::{init_tracing, interrupted};
use rendezvous_common::px4::{
    API_BIND_BASE_PORT, API_TARGET_BASE_PORT, GCS_BIND_BASE_PORT, GCS_TARGET_PORT, VEHICLE_SYSTEM_IDS,
    port_of,
};
use rendezvous_common::signing::SigningKey;
use rendezvous_vehicle::VehicleModel;
use rendezvous_vehicle::local_origin::LocalOriginMode;
use rendezvous_vehicle::params::read_overrides_file;
use rendezvous_vehicle::shell::{BoundLinks, LinkSpec, Stopped};
use rendezvous_vehicle::sim::{Sim, SimConfig};
use rendezvous_vehicle::telemetry::GeoOrigin;
use rendezvous_vehicle::wind::WindModel;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::PathBuf;

#[derive(Debug, Parser)]
#[command(
    name = "vehicle",
    version,
    about = "A simulated quadrotor that speaks MAVLink 2 over UDP like a PX4 SITL multicopter",
    after_help = "Ports follow PX4 SITL: instance i binds UDP 18570+i (GCS link, pushing to 14550) and \
                  14580+i (API link, pushing to 14540+i), with MAVLink system id i+1."
)]
struct Args {
    /// Instance number i: system id i+1 and PX4's ports for instance i.
    #[arg(long, default_value_t = 0)]
    instance: u16,
    /// MAVLink system id (default: instance + 1).
    #[arg(long)]
    sysid: Option<u8>,
    /// Address both links bind to.
    #[arg(long, default_value_t = IpAddr::V4(Ipv4Addr::UNSPECIFIED))]
    bind_ip: IpAddr,
    /// GCS link port (default 18570 + instance; 0 lets the system choose).
    #[arg(long)]
    gcs_port: Option<u16>,
    /// API link port (default 14580 + instance; 0 lets the system choose).
    #[arg(long)]
    api_port: Option<u16>,
    /// Where the GCS link pushes telemetry before anybody speaks to it (default
    /// 127.0.0.1:14550, QGroundControl's), or `none`.
    #[arg(long)]
    gcs_target: Option<String>,
    /// Where the API link pushes telemetry (default 127.0.0.1:14540 + instance), or `none`.
    #[arg(long)]
    api_target: Option<String>,
    /// Spawn point, ENU metres in the shared world frame: X,Y,Z.
    #[arg(long, value_parser = parse_vector, default_value = "0,0,0", allow_hyphen_values = true)]
    spawn: Vector3<f64>,
    /// Heading at spawn, ENU degrees (from east, counter-clockwise).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    yaw: f64,
    /// World origin shared by every vehicle of a run: LAT,LON,ALT (degrees, degrees, metres AMSL).
    #[arg(long, value_parser = parse_origin, allow_hyphen_values = true)]
    origin: Option<GeoOrigin>,
    /// Origin of the local frame LOCAL_POSITION_NED and local setpoints are in: `boot`, the
    /// vehicle's boot point, as PX4's EKF (GPS_GLOBAL_ORIGIN tells where it is), or `world`,
    /// the shared world origin.
    #[arg(long, default_value = "boot")]
    local_origin: LocalOriginMode,
    /// Vehicle model: a built-in name (crazyflie, quad500) or a model file.
    #[arg(long, default_value = "crazyflie")]
    model: String,
    /// Parameter overrides: JSON {"NAME": value} or a QGroundControl .params file.
    #[arg(long)]
    params: Option<PathBuf>,
    /// Sim seconds per wall second (PX4_SIM_SPEED_FACTOR).
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
    /// Physics rate. [Hz]
    #[arg(long, default_value_t = 1000.0)]
    rate_hz: f64,
    /// Constant wind, ENU m/s: X,Y,Z.
    #[arg(long, value_parser = parse_vector, allow_hyphen_values = true)]
    wind: Option<Vector3<f64>>,
    /// Standard deviation of the wind gusts along each axis. [m/s]
    #[arg(long, default_value_t = 0.0)]
    gust_std: f64,
    /// Seed of every random source (the gusts).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// MAVLink 2 signing key: a file holding 64 hex digits (32 bytes). Every frame sent is
    /// signed; unsigned, wrongly signed and replayed frames are refused and counted.
    #[arg(long, value_name = "FILE")]
    signing_key: Option<PathBuf>,
}

fn parse_numbers<const N: usize>(text: &str) -> Result<[f64; N], String> {
    let numbers: Vec<f64> = text
        .split(',')
        .map(|part| part.trim().parse::<f64>().map_err(|err| format!("{part:?}: {err}")))
        .collect::<Result<_, _>>()?;
    let numbers: [f64; N] = numbers
        .try_into()
        .map_err(|numbers: Vec<f64>| format!("{} numbers given, {N} expected", numbers.len()))?;
    if numbers.iter().all(|n| n.is_finite()) { Ok(numbers) } else { Err("numbers must be finite".into()) }
}

fn parse_vector(text: &str) -> Result<Vector3<f64>, String> {
    parse_numbers::<3>(text).map(Vector3::from)
}

fn parse_origin(text: &str) -> Result<GeoOrigin, String> {
    let [latitude_deg, longitude_deg, altitude_m] = parse_numbers::<3>(text)?;
    if !(-90.0..=90.0).contains(&latitude_deg) || !(-180.0..=180.0).contains(&longitude_deg) {
        return Err(format!("latitude {latitude_deg}° or longitude {longitude_deg}° out of range"));
    }
    Ok(GeoOrigin { latitude_deg, longitude_deg, altitude_m })
}

fn parse_target(text: &str, flag: &str) -> anyhow::Result<Option<SocketAddr>> {
    if text == "none" {
        return Ok(None);
    }
    text.parse()
        .map(Some)
        .with_context(|| format!("--{flag} {text:?} is not an address like 127.0.0.1:14550"))
}

fn port(instance: u16, base: u16, flag: &str) -> anyhow::Result<u16> {
    port_of(base, usize::from(instance))
        .with_context(|| format!("--instance {instance} takes {flag} past 65535"))
}

/// Where PX4's default API target (14540 + i) lands on another port of the layout: for
/// instance 10 on QGroundControl's 14550 (where every GCS link pushes), from instance 40 on
/// the API link of instance i − 40. PX4 SITL does the same; the warning says how to avoid it.
fn default_api_target_clash(instance: u16) -> Option<String> {
    let target = u32::from(API_TARGET_BASE_PORT) + u32::from(instance);
    if target == u32::from(GCS_TARGET_PORT) {
        Some(format!("its default API target port {target} is QGroundControl's"))
    } else if target >= u32::from(API_BIND_BASE_PORT) {
        Some(format!(
            "its default API target port {target} is the API port of instance {}",
            target - u32::from(API_BIND_BASE_PORT)
        ))
    } else {
        None
    }
}

fn main() -> std::process::ExitCode {
    init_tracing();
    match run(Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> anyhow::Result<()> {
    let system_id = match args.sysid {
        Some(id) => id,
        None => u8::try_from(u32::from(args.instance) + 1)
            .ok()
            .filter(|id| VEHICLE_SYSTEM_IDS.contains(id))
            .with_context(|| {
                format!(
                    "--instance {} gives no system id in {VEHICLE_SYSTEM_IDS:?} (MAV_SYS_ID): pass --sysid",
                    args.instance
                )
            })?,
    };
    let signing_key =
        args.signing_key.as_deref().map(SigningKey::read_file).transpose().context("--signing-key")?;
    let model = VehicleModel::load(&args.model).with_context(|| format!("--model {}", args.model))?;
    let mut config = SimConfig::new(system_id);
    config.signing = signing_key.is_some();
    config.model = model;
    config.spawn_position_m = args.spawn;
    config.spawn_yaw_rad = args.yaw.to_radians();
    if let Some(origin) = args.origin {
        config.origin = origin;
    }
    config.local_origin = args.local_origin;
    config.physics_rate_hz = args.rate_hz;
    config.seed = args.seed;
    if let Some(path) = &args.params {
        config.param_overrides = read_overrides_file(path)?;
    }
    if args.wind.is_some() || args.gust_std > 0.0 {
        config.wind = WindModel {
            mean_mps: args.wind.unwrap_or_else(Vector3::zeros).into(),
            gust_std_mps: [args.gust_std; 3],
            ..WindModel::calm()
        };
    }
    let sim = Sim::new(config).context("vehicle configuration")?;

    if args.api_target.is_none()
        && let Some(clash) = default_api_target_clash(args.instance)
    {
        tracing::warn!(
            "instance {}: {clash} (PX4's port layout); pass --api-target to push elsewhere",
            args.instance
        );
    }
    let api_target = match &args.api_target {
        Some(text) => parse_target(text, "api-target")?,
        None => Some(SocketAddr::new(
            IpAddr::V4(Ipv4Addr::LOCALHOST),
            port(args.instance, API_TARGET_BASE_PORT, "the API target port")?,
        )),
    };
    let links = vec![
        LinkSpec {
            name: "gcs",
            bind: SocketAddr::new(
                args.bind_ip,
                args.gcs_port.map_or_else(|| port(args.instance, GCS_BIND_BASE_PORT, "the GCS port"), Ok)?,
            ),
            push_target: match &args.gcs_target {
                Some(text) => parse_target(text, "gcs-target")?,
                None => Some(SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), GCS_TARGET_PORT)),
            },
        },
        LinkSpec {
            name: "api",
            bind: SocketAddr::new(
                args.bind_ip,
                args.api_port.map_or_else(|| port(args.instance, API_BIND_BASE_PORT, "the API port"), Ok)?,
            ),
            push_target: api_target,
        },
    ];

    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    runtime.block_on(async move {
        let bound = BoundLinks::bind(&links, &sim).await?;
        if let Some(key) = signing_key {
            bound.signing().set_key(Some(key), 0);
        }
        let addresses = bound.local_addresses();
        // One line on stdout that scripts and tests can wait for, with the ports really bound.
        let ready = serde_json::json!({
            "event": "ready",
            "system_id": sim.address().system_id,
            "links": addresses.iter().map(|(name, addr)| ((*name).to_owned(), addr.to_string().into()))
                .collect::<serde_json::Map<String, serde_json::Value>>(),
        });
        println!("{ready}");
        tracing::info!(
            system_id = sim.address().system_id,
            ?addresses,
            speed = args.speed,
            signing = bound.signing().is_on(),
            "vehicle running"
        );
        let stopped = bound.run(sim, args.speed, interrupted()).await?;
        tracing::info!(sim_time = %stopped.sim.now(), "vehicle stopped");
        println!("{}", stopped_line(&stopped));
        anyhow::Ok(())
    })
}

/// The last line on stdout, for scripts and tests: what each link refused and why.
/// `{"event":"stopped","system_id":1,"sim_time_s":f,"signing":bool,"param_lists_refused":n,
///   "links":{"gcs":{"datagrams_received":n,"datagrams_sent":n,"frames_sent":n,
///   "refused":{"unsigned":n,"bad_signature":n,"replayed":n,"stale_new_stream":n},
///   "accepted_signed":n},...}}`
fn stopped_line(stopped: &Stopped) -> serde_json::Value {
    let links: serde_json::Map<String, serde_json::Value> = stopped
        .link_stats
        .iter()
        .map(|(name, stats)| {
            let s = &stats.signing;
            let link = serde_json::json!({
                "datagrams_received": stats.datagrams_received,
                "datagrams_sent": stats.datagrams_sent,
                "frames_sent": stats.frames_sent,
                "accepted_signed": s.accepted,
                "refused": {
                    "unsigned": s.unsigned,
                    "bad_signature": s.bad_signature,
                    "replayed": s.replayed,
                    "stale_new_stream": s.stale_new_stream,
                },
            });
            ((*name).to_owned(), link)
        })
        .collect();
    serde_json::json!({
        "event": "stopped",
        "system_id": stopped.sim.address().system_id,
        "sim_time_s": stopped.sim.now().as_secs_f64(),
        "signing": stopped.sim.signing(),
        "param_lists_refused": stopped.sim.param_lists_refused(),
        "links": links,
    })
}

#[cfg(test)]
mod tests {
    use super::default_api_target_clash;

    #[test]
    fn px4s_port_layout_clashes_from_instance_10_and_40() {
        assert_eq!(default_api_target_clash(0), None);
        assert_eq!(default_api_target_clash(9), None);
        assert!(default_api_target_clash(10).unwrap().contains("14550"));
        assert_eq!(default_api_target_clash(11), None);
        assert_eq!(default_api_target_clash(39), None);
        assert!(default_api_target_clash(40).unwrap().contains("instance 0"));
        assert!(default_api_target_clash(99).unwrap().contains("instance 59"));
    }
}
