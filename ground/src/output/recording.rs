//! The Rerun recording of a flight: the 3D scene (`world/...`) and the time series
//! (`plots/...`) that reproduce the paper's Figures 4 to 6, on the timeline `sim_time` (mission
//! time, a duration timeline, so negative times before the mission start are allowed).
//!
//! Layout (docs/architecture.md, "Rerun layout"), `{v}` being the vehicle id:
//! - `world` (ENU: right-handed, z up), `world/waypoints/{v}` (points), `world/plan/{v}`
//!   (planned path), `world/track/{v}` (flown path), `world/vehicle/{v}` (pose and a body box
//!   with its axes), `world/target` (every vehicle's final waypoint).
//! - `plots/{v}/position/{x,y,z}/{planned,flown}`, `plots/{v}/velocity/{x,y,z}/{planned,flown}`,
//!   `plots/{v}/tracking_error` (|flown − planned position|), `plots/coordination/theta_i` (θ_i of
//!   every vehicle, one series each), `plots/coordination/theta_star` (θ*, only with
//!   coordination) and, in flight, `plots/coordination/eta/{v}` (the ETA its coordination
//!   manager estimates, [`Recorder::log_progress`]).
//!
//! Nothing here reads a clock: every call takes the mission time (the wall-clock `log_time`
//! timeline is switched off). A [`Recorder`] writes to a file, streams to a viewer, or both
//! (one stream with two sinks). Call [`Recorder::finish`] on every exit path: a file whose
//! stream was never finalised has no footer and fails `rerun rrd verify`; dropping an unfinished
//! recorder finishes it too, with a bounded wait for a live viewer.
//!
//! Cost: series are sent as column chunks rather than row by row. [`Recorder::log_flight`]
//! sends each series of a finished log as one chunk (about 10 µs per sample in a debug build);
//! [`Recorder::log_sample`] with a viewer logs the pose at once (a smooth live 3D view) and
//! holds the 13 scalar series until they span [`LIVE_BATCH_S`] of mission time (about 40 µs
//! per sample; live plots lag by up to that much, and each held chunk adds about 1 kB of
//! file); to a file alone it holds the pose too and sends all 14 as columns, so that a swarm
//! of 100 vehicles at 50 Hz costs little more than a finished log. Logging all 14
//! entities row by row would cost about 130 µs per sample. The flown path is a line strip,
//! shown whole at each time, so it is re-logged rather than appended: every [`TRACK_PERIOD_S`]
//! and at the last sample, decimated to one point every [`TRACK_POINT_SPACING_S`].
//!
//! The flush calls block: from async code, call [`Recorder::finish`] in `spawn_blocking`.

use crate::mission::flight_log::{FlightLog, TrackSample};
use crate::planning::plan::{FlatState, Trajectory};
use crate::planning::progress::ProgressEstimate;
use crate::planning::team::TeamPlan;
use nalgebra::{UnitQuaternion, Vector3};
use rerun::external::re_uri::ProxyUri;
use rerun::sink::{FileSink, GrpcSink, LogSink};
use rerun::{EntityPath, RecordingStream, TimeCell, TimeColumn};
use std::collections::BTreeMap;
use std::ffi::{OsStr, OsString};
use std::path::{Path, PathBuf};
use std::str::FromStr as _;
use std::time::{Duration, Instant};

/// The timeline every temporal entry is on: mission time.
pub const TIMELINE: &str = "sim_time";
/// The recordings' application id (the viewer groups recordings by it).
pub const APPLICATION_ID: &str = "rendezvous";
/// Where a locally running viewer listens (`rerun` with no arguments).
pub const DEFAULT_VIEWER_URL: &str = rerun::DEFAULT_CONNECT_URL;
/// The flown path is re-logged whole at most this often (and at the last sample). [s]
pub const TRACK_PERIOD_S: f64 = 0.5;
/// The flown path keeps one sample this far apart (plus the latest one). [s]
pub const TRACK_POINT_SPACING_S: f64 = 0.1;
/// The planned path is drawn from samples this far apart. [s]
pub const PLAN_DRAW_STEP_S: f64 = 0.05;
/// Live samples are held until they span this much mission time, then sent together. [s]
pub const LIVE_BATCH_S: f64 = 1.0;
/// ... or until there are this many of one vehicle.
pub const LIVE_BATCH_MAX_SAMPLES: usize = 256;
/// The longest [`Recorder::finish`] (and drop) waits for a live viewer to take the data.
pub const FLUSH_TIMEOUT: Duration = Duration::from_secs(10);

/// What went wrong while recording.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    #[error("cannot create the folder {path} for the Rerun recording: {source}")]
    CreateDir { path: PathBuf, source: std::io::Error },
    #[error("cannot write the Rerun recording {path}: {source}")]
    File { path: PathBuf, source: rerun::sink::FileSinkError },
    #[error("invalid Rerun viewer address {url:?} (expected e.g. {DEFAULT_VIEWER_URL:?}): {message}")]
    Url { url: String, message: String },
    #[error(
        "cannot spawn a Rerun viewer: no executable `rerun` on PATH ({search_path}); install one \
         (`pip install rerun-sdk=={sdk_version}`), connect to a running viewer, or record to a file"
    )]
    ViewerNotFound { search_path: String, sdk_version: String },
    #[error(
        "cannot spawn a Rerun viewer ({executable}): no display (DISPLAY and WAYLAND_DISPLAY are \
         unset); record to a file, or connect to a viewer running elsewhere"
    )]
    NoDisplay { executable: PathBuf },
    #[error("cannot spawn the Rerun viewer {executable}: {message}")]
    Spawn { executable: PathBuf, message: String },
    #[error("the Rerun viewer {executable} did not listen on port {port} within {waited:?}")]
    ViewerDidNotStart { executable: PathBuf, port: u16, waited: Duration },
    #[error("a Rerun recorder needs a file or a viewer to write to")]
    NoSink,
    #[error("cannot start the Rerun recording stream to {sinks}: {message}")]
    Stream { sinks: String, message: String },
    #[error("cannot log {entity} to the Rerun recording: {message}")]
    Log { entity: String, message: String },
    #[error("cannot flush the Rerun recording to {sinks}: {message}")]
    Flush { sinks: String, message: String },
}

/// A live viewer to stream to, besides or instead of a file.
#[derive(Debug, Clone, PartialEq)]
pub enum LiveViewer {
    /// A viewer already running at this gRPC address, e.g. [`DEFAULT_VIEWER_URL`].
    Connect(String),
    /// Start one (see [`ViewerSpawn`]).
    Spawn(ViewerSpawn),
}

/// How to start a viewer: which PATH to search for `rerun`, whether there is a display.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewerSpawn {
    /// Searched for an executable named `rerun`; `None` means none.
    pub search_path: Option<OsString>,
    /// Whether a window can open; without one a viewer would not start, so spawning fails
    /// at once instead of waiting for it.
    pub has_display: bool,
    /// The viewer's gRPC port.
    pub port: u16,
    /// How long to wait for the viewer to listen.
    pub bind_timeout: Duration,
}

impl ViewerSpawn {
    /// This process's PATH and display, the default port, a 10 s wait.
    pub fn from_env() -> Self {
        let has_display = !cfg!(target_os = "linux")
            || ["DISPLAY", "WAYLAND_DISPLAY"]
                .iter()
                .any(|v| std::env::var_os(v).is_some_and(|s| !s.is_empty()));
        ViewerSpawn {
            search_path: std::env::var_os("PATH"),
            has_display,
            port: rerun::DEFAULT_SERVER_PORT,
            bind_timeout: Duration::from_secs(10),
        }
    }

    /// Finds `rerun`, starts it, waits until it listens, and returns its gRPC address.
    fn start(&self) -> Result<String, VizError> {
        let executable = find_executable("rerun", self.search_path.as_deref()).ok_or_else(|| {
            VizError::ViewerNotFound {
                search_path: self
                    .search_path
                    .as_deref()
                    .map_or("unset".to_owned(), |p| format!("PATH={}", p.to_string_lossy())),
                sdk_version: rerun::build_info().version.to_string(),
            }
        })?;
        let addr = std::net::SocketAddr::from(([127, 0, 0, 1], self.port));
        let listening = || std::net::TcpStream::connect_timeout(&addr, Duration::from_millis(200)).is_ok();
        // A viewer (or anything) already on the port: rerun's own spawn reuses it too.
        if !listening() {
            if !self.has_display {
                return Err(VizError::NoDisplay { executable });
            }
            let options = rerun::SpawnOptions {
                port: self.port,
                executable_path: Some(executable.to_string_lossy().into_owned()),
                // Waiting here instead: rerun's wait asserts in debug builds when it times out.
                wait_for_bind: false,
                ..Default::default()
            };
            rerun::spawn(&options).map_err(|err| VizError::Spawn {
                executable: executable.clone(),
                message: err.to_string(),
            })?;
            let start = Instant::now();
            while !listening() {
                if start.elapsed() >= self.bind_timeout {
                    return Err(VizError::ViewerDidNotStart {
                        executable,
                        port: self.port,
                        waited: self.bind_timeout,
                    });
                }
                std::thread::sleep(Duration::from_millis(100));
            }
        }
        Ok(format!("rerun+http://{addr}/proxy"))
    }
}

/// The first executable file `name` in the directories of `search_path` (PATH syntax).
fn find_executable(name: &str, search_path: Option<&OsStr>) -> Option<PathBuf> {
    std::env::split_paths(search_path?).map(|dir| dir.join(name)).find(|candidate| is_executable(candidate))
}

fn is_executable(path: &Path) -> bool {
    let Ok(meta) = std::fs::metadata(path) else { return false };
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt as _;
        meta.is_file() && meta.permissions().mode() & 0o111 != 0
    }
    #[cfg(not(unix))]
    {
        meta.is_file()
    }
}

/// One vehicle's static part of the scene.
#[derive(Debug, Clone, Copy)]
pub struct PlannedVehicle<'a> {
    pub vehicle_id: u8,
    /// θ_i. [s]
    pub theta_s: f64,
    /// ENU. [m]
    pub waypoints_m: &'a [Vector3<f64>],
    /// The plan it flies, on the mission clock.
    pub plan: &'a Trajectory,
}

/// Something with planned vehicles to draw: a [`TeamPlan`] before a flight, a [`FlightLog`]
/// after one.
pub trait PlannedScene {
    fn planned_vehicles(&self) -> Vec<PlannedVehicle<'_>>;
    /// θ*, absent without coordination. [s]
    fn theta_star_s(&self) -> Option<f64>;
}

impl PlannedScene for TeamPlan {
    fn planned_vehicles(&self) -> Vec<PlannedVehicle<'_>> {
        self.vehicles
            .iter()
            .map(|v| PlannedVehicle {
                vehicle_id: v.vehicle_id,
                theta_s: v.report.theta_s,
                waypoints_m: v.coordinated.waypoints_m(),
                plan: &v.coordinated,
            })
            .collect()
    }

    fn theta_star_s(&self) -> Option<f64> {
        self.theta_star_s
    }
}

impl PlannedScene for FlightLog {
    fn planned_vehicles(&self) -> Vec<PlannedVehicle<'_>> {
        self.vehicles
            .iter()
            .map(|v| PlannedVehicle {
                vehicle_id: v.vehicle_id,
                theta_s: v.theta_s,
                waypoints_m: &v.waypoints_m,
                plan: &v.plan,
            })
            .collect()
    }

    fn theta_star_s(&self) -> Option<f64> {
        self.theta_star_s
    }
}

/// Every entity path of the layout, for checks and tests.
pub fn entity_paths(vehicle_ids: &[u8], coordinated: bool) -> Vec<String> {
    let mut paths =
        vec!["world".to_owned(), "world/target".to_owned(), "plots/coordination/theta_i".to_owned()];
    if coordinated {
        paths.push("plots/coordination/theta_star".to_owned());
    }
    for id in vehicle_ids {
        paths.extend(
            VehicleEntities::new(*id)
                .all()
                .into_iter()
                .map(|p| p.to_string().trim_start_matches('/').to_owned()),
        );
    }
    paths
}

/// A vehicle's entity paths, made once.
#[derive(Debug, Clone)]
struct VehicleEntities {
    waypoints: EntityPath,
    plan: EntityPath,
    track: EntityPath,
    vehicle: EntityPath,
    /// [axis][planned = 0, flown = 1]
    position: [[EntityPath; 2]; 3],
    velocity: [[EntityPath; 2]; 3],
    tracking_error: EntityPath,
}

impl VehicleEntities {
    fn new(id: u8) -> Self {
        let series = |quantity: &str| {
            ["x", "y", "z"].map(|axis| {
                ["planned", "flown"]
                    .map(|kind| EntityPath::from(format!("plots/{id}/{quantity}/{axis}/{kind}")))
            })
        };
        VehicleEntities {
            waypoints: format!("world/waypoints/{id}").into(),
            plan: format!("world/plan/{id}").into(),
            track: format!("world/track/{id}").into(),
            vehicle: format!("world/vehicle/{id}").into(),
            position: series("position"),
            velocity: series("velocity"),
            tracking_error: format!("plots/{id}/tracking_error").into(),
        }
    }

    fn all(&self) -> Vec<&EntityPath> {
        let mut all = vec![&self.waypoints, &self.plan, &self.track, &self.vehicle, &self.tracking_error];
        all.extend(self.position.iter().chain(&self.velocity).flatten());
        all
    }
}

/// The flown path kept for drawing: decimated points, the latest sample, when it was last
/// logged. Live and after-the-fact logging both go through it, so they draw the same.
#[derive(Debug, Clone, Default)]
struct TrackStrip {
    kept: Vec<[f32; 3]>,
    last_kept_s: f64,
    tip: Option<(f64, [f32; 3])>,
    last_logged_s: Option<f64>,
    /// The tip changed since the strip was last logged.
    dirty: bool,
}

impl TrackStrip {
    /// Adds a sample; returns the strip to log now, if it is due.
    fn push(&mut self, t_s: f64, p: [f32; 3]) -> Option<Vec<[f32; 3]>> {
        if self.kept.is_empty() || t_s - self.last_kept_s >= TRACK_POINT_SPACING_S - 1e-9 {
            self.kept.push(p);
            self.last_kept_s = t_s;
        }
        self.tip = Some((t_s, p));
        self.dirty = true;
        let due = self.last_logged_s.is_none_or(|last| t_s - last >= TRACK_PERIOD_S - 1e-9);
        due.then(|| self.take_strip(t_s))
    }

    /// The strip with the tip, if not logged since the last sample; and its time.
    fn pending(&mut self) -> Option<(f64, Vec<[f32; 3]>)> {
        let (t_s, _) = self.tip?;
        self.dirty.then(|| (t_s, self.take_strip(t_s)))
    }

    fn take_strip(&mut self, t_s: f64) -> Vec<[f32; 3]> {
        self.last_logged_s = Some(t_s);
        self.dirty = false;
        let mut strip = self.kept.clone();
        if let Some((_, tip)) = self.tip
            && strip.last() != Some(&tip)
        {
            strip.push(tip);
        }
        strip
    }
}

/// Whether [`Recorder::send_samples`] sends the poses and the flown path too.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Motion {
    Included,
    AlreadyLogged,
}

/// Per-vehicle state of a live recording.
#[derive(Debug, Clone)]
struct VehicleState {
    entities: VehicleEntities,
    track: TrackStrip,
    attitude: Option<UnitQuaternion<f64>>,
    /// Live samples whose series are not sent yet, with the plan at their times.
    pending: Vec<(TrackSample, FlatState)>,
    /// Its ETA series has its name and colour.
    eta_styled: bool,
}

/// A Rerun recording of one flight (see the module docs for the layout).
pub struct Recorder {
    /// `None` once finished.
    stream: Option<RecordingStream>,
    /// For errors: "file X", "viewer at Y", or both.
    sinks: String,
    /// A viewer watches: poses go out one sample at a time. Without one they are held with
    /// the series and sent as columns, which costs far less with many vehicles.
    live: bool,
    vehicles: BTreeMap<u8, VehicleState>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("sinks", &self.sinks)
            .field("finished", &self.stream.is_none())
            .finish()
    }
}

impl Recorder {
    /// Records to an `.rrd` file, creating its folder.
    pub fn to_file(path: impl AsRef<Path>) -> Result<Recorder, VizError> {
        Recorder::open(Some(path.as_ref()), None)
    }

    /// Streams to a running viewer at a gRPC address such as [`DEFAULT_VIEWER_URL`]. The
    /// connection is made in the background; data waits for it (up to [`FLUSH_TIMEOUT`] at
    /// the end).
    pub fn connect(url: &str) -> Result<Recorder, VizError> {
        Recorder::open(None, Some(&LiveViewer::Connect(url.to_owned())))
    }

    /// Starts a viewer (`rerun` on PATH) and streams to it. Fails at once without one, or
    /// without a display, and after 10 s if it does not start listening.
    pub fn spawn() -> Result<Recorder, VizError> {
        Recorder::open(None, Some(&LiveViewer::Spawn(ViewerSpawn::from_env())))
    }

    /// Records to a file, a live viewer, or both at once (one stream, two sinks).
    pub fn open(file: Option<&Path>, live: Option<&LiveViewer>) -> Result<Recorder, VizError> {
        let mut sinks: Vec<Box<dyn LogSink>> = Vec::new();
        let mut names: Vec<String> = Vec::new();
        // The viewer first, so that a bad address or a failed spawn leaves no file behind.
        let live_url = match live {
            Some(LiveViewer::Connect(url)) => Some(url.clone()),
            Some(LiveViewer::Spawn(spawn)) => Some(spawn.start()?),
            None => None,
        };
        let live_uri = match live_url {
            Some(url) => match ProxyUri::from_str(&url) {
                Ok(uri) => Some((url, uri)),
                Err(err) => return Err(VizError::Url { message: err.to_string(), url }),
            },
            None => None,
        };
        if let Some(path) = file {
            if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)
                    .map_err(|source| VizError::CreateDir { path: dir.to_owned(), source })?;
            }
            let sink =
                FileSink::new(path).map_err(|source| VizError::File { path: path.to_owned(), source })?;
            sinks.push(Box::new(sink));
            names.push(format!("file {}", path.display()));
        }
        let live = live_uri.is_some();
        if let Some((url, uri)) = live_uri {
            sinks.push(Box::new(GrpcSink::new(uri)));
            names.push(format!("viewer at {url}"));
        }
        if sinks.is_empty() {
            return Err(VizError::NoSink);
        }
        let names = names.join(" and ");
        let stream = rerun::RecordingStreamBuilder::new(APPLICATION_ID)
            .set_sinks(sinks)
            .map_err(|err| VizError::Stream { sinks: names.clone(), message: err.to_string() })?;
        // No wall clock in the recording: everything is on `sim_time`.
        stream.set_log_time_enabled(false);
        stream.set_log_tick_enabled(false);
        let recorder = Recorder { stream: Some(stream), sinks: names, live, vehicles: BTreeMap::new() };
        recorder.log_static("world", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
        Ok(recorder)
    }

    /// What this records to, e.g. `file out/flight.rrd and viewer at rerun+http://…`.
    pub fn sinks(&self) -> &str {
        &self.sinks
    }

    /// The static scene (waypoints, planned paths, target, vehicle bodies, series styles) and
    /// the coordination variables (θ_i and θ*, as flat series from mission time 0 to the end of
    /// the longest plan).
    pub fn log_scenario(&mut self, scene: &impl PlannedScene) -> Result<(), VizError> {
        let vehicles = scene.planned_vehicles();
        let mut targets: Vec<[f32; 3]> = Vec::new();
        for v in &vehicles {
            let entities = self.state(v.vehicle_id).entities.clone();
            let color = vehicle_color(v.vehicle_id);
            self.log_static(
                entities.waypoints.clone(),
                &rerun::Points3D::new(v.waypoints_m.iter().map(f32x3))
                    .with_radii([0.04])
                    .with_colors([color]),
            )?;
            let planned: Vec<[f32; 3]> =
                v.plan.sample(PLAN_DRAW_STEP_S).iter().map(|(_, s)| f32x3(&s.position_m)).collect();
            self.log_static(
                entities.plan.clone(),
                &rerun::LineStrips3D::new([planned]).with_radii([0.008]).with_colors([color]),
            )?;
            self.log_static(
                entities.track.clone(),
                &rerun::LineStrips3D::update_fields().with_radii([0.015]).with_colors([color]),
            )?;
            self.log_static(
                entities.vehicle.clone(),
                &rerun::Boxes3D::from_half_sizes([(0.12, 0.12, 0.03)])
                    .with_colors([color])
                    .with_labels([format!("vehicle {}", v.vehicle_id)]),
            )?;
            self.log_static(entities.vehicle.clone(), &rerun::TransformAxes3D::new(0.2))?;
            let planned_color = rerun::Color::from_rgb(150, 150, 150);
            for (quantity, unit) in [(&entities.position, "m"), (&entities.velocity, "m/s")] {
                for (axis, pair) in ["x", "y", "z"].iter().zip(quantity) {
                    self.log_static(
                        pair[0].clone(),
                        &rerun::SeriesLines::new()
                            .with_names([format!("{axis} planned [{unit}]")])
                            .with_colors([planned_color]),
                    )?;
                    self.log_static(
                        pair[1].clone(),
                        &rerun::SeriesLines::new()
                            .with_names([format!("{axis} flown [{unit}]")])
                            .with_colors([color]),
                    )?;
                }
            }
            self.log_static(
                entities.tracking_error.clone(),
                &rerun::SeriesLines::new().with_names(["tracking error [m]"]).with_colors([color]),
            )?;
            if let Some(first) = v.waypoints_m.first() {
                // Where it starts, until the first sample comes.
                self.log_at(
                    0.0,
                    entities.vehicle.clone(),
                    &rerun::Transform3D::new().with_translation(f32x3(first)).with_quaternion(quat(None)),
                )?;
            }
            if let Some(last) = v.waypoints_m.last() {
                let last = f32x3(last);
                if !targets.iter().any(|t| distance(t, &last) < 1e-3) {
                    targets.push(last);
                }
            }
        }
        self.log_static(
            "world/target",
            &rerun::Points3D::new(targets.clone())
                .with_radii([0.08])
                .with_colors([rerun::Color::from_rgb(230, 60, 60)])
                .with_labels(targets.iter().map(|_| "target")),
        )?;

        // Coordination: θ_i of every vehicle and θ*, flat over the mission.
        let end_s = vehicles.iter().map(|v| v.plan.total_time_s()).fold(0.0, f64::max);
        self.log_static(
            "plots/coordination/theta_i",
            &rerun::SeriesLines::new()
                .with_names(vehicles.iter().map(|v| format!("θ_{} [s]", v.vehicle_id)))
                .with_colors(vehicles.iter().map(|v| vehicle_color(v.vehicle_id))),
        )?;
        let theta_i = rerun::Scalars::new(vehicles.iter().map(|v| v.theta_s));
        let theta_star = scene.theta_star_s();
        if theta_star.is_some() {
            self.log_static(
                "plots/coordination/theta_star",
                &rerun::SeriesLines::new()
                    .with_names(["θ* [s]"])
                    .with_colors([rerun::Color::from_rgb(230, 60, 60)]),
            )?;
        }
        for t_s in [0.0, end_s] {
            self.log_at(t_s, "plots/coordination/theta_i", &theta_i)?;
            if let Some(theta_star) = theta_star {
                self.log_at(t_s, "plots/coordination/theta_star", &rerun::Scalars::single(theta_star))?;
            }
        }
        Ok(())
    }

    /// One flown sample of a vehicle and its plan at the same mission time: the pose (now),
    /// the flown path (every [`TRACK_PERIOD_S`]), the position and velocity series and the
    /// tracking error (held, sent as columns once they span [`LIVE_BATCH_S`], and at
    /// [`Recorder::finish`]). Without an attitude the last known one is kept (level before any).
    pub fn log_sample(
        &mut self,
        vehicle_id: u8,
        sample: &TrackSample,
        planned: &FlatState,
    ) -> Result<(), VizError> {
        let t_s = sample.mission_time_s;
        let live = self.live;
        let state = self.state(vehicle_id);
        if !live {
            state.pending.push((*sample, *planned));
            let span_s = t_s - state.pending[0].0.mission_time_s;
            if span_s >= LIVE_BATCH_S - 1e-9 || state.pending.len() >= LIVE_BATCH_MAX_SAMPLES {
                self.send_pending(vehicle_id)?;
            }
            return Ok(());
        }
        if sample.attitude.is_some() {
            state.attitude = sample.attitude;
        }
        let attitude = state.attitude;
        let strip = state.track.push(t_s, f32x3(&sample.position_m));
        state.pending.push((*sample, *planned));
        let span_s = t_s - state.pending[0].0.mission_time_s;
        let due = span_s >= LIVE_BATCH_S - 1e-9 || state.pending.len() >= LIVE_BATCH_MAX_SAMPLES;
        let entities = state.entities.clone();
        // The motion one sample at a time, for a smooth live 3D view (the batcher still packs
        // these rows into large chunks).
        self.log_at(
            t_s,
            entities.vehicle,
            &rerun::Transform3D::new()
                .with_translation(f32x3(&sample.position_m))
                .with_quaternion(quat(attitude.as_ref())),
        )?;
        if let Some(strip) = strip {
            self.log_at(t_s, entities.track, &rerun::LineStrips3D::new([strip]))?;
        }
        if due {
            self.send_pending(vehicle_id)?;
        }
        Ok(())
    }

    /// θ* from mission time `t_s` on, after a re-coordination in flight. [s]
    pub fn log_theta_star(&mut self, t_s: f64, theta_star_s: f64) -> Result<(), VizError> {
        self.log_at(t_s, "plots/coordination/theta_star", &rerun::Scalars::single(theta_star_s))
    }

    /// What the ground said in flight (a hold starting or ending, a vehicle lost, a
    /// re-coordination), as a text log at mission time `t_s`.
    pub fn log_event(&mut self, t_s: f64, text: &str) -> Result<(), VizError> {
        self.log_at(t_s, "events", &rerun::TextLog::new(text))
    }

    /// One progress estimate of a vehicle's CM: its ETA as a series, at the estimate's
    /// mission time.
    pub fn log_progress(&mut self, vehicle_id: u8, estimate: &ProgressEstimate) -> Result<(), VizError> {
        let entity = format!("plots/coordination/eta/{vehicle_id}");
        if !self.state(vehicle_id).eta_styled {
            self.log_static(
                entity.clone(),
                &rerun::SeriesLines::new()
                    .with_names([format!("ETA {vehicle_id} [s]")])
                    .with_colors([vehicle_color(vehicle_id)]),
            )?;
            self.state(vehicle_id).eta_styled = true;
        }
        self.log_at(estimate.mission_time_s, entity, &rerun::Scalars::single(estimate.eta_s))
    }

    /// A whole finished flight: [`Recorder::log_scenario`], then every sample of every vehicle,
    /// each series sent as one column chunk, and its CM's estimates. Draws the same as logging the samples one by one.
    pub fn log_flight(&mut self, flight: &FlightLog) -> Result<(), VizError> {
        self.log_scenario(flight)?;
        for vehicle in &flight.vehicles {
            let samples: Vec<(TrackSample, FlatState)> =
                vehicle.samples.iter().map(|s| (*s, vehicle.planned(s.mission_time_s))).collect();
            self.send_samples(vehicle.vehicle_id, &samples, Motion::Included)?;
            self.send_track_tip(vehicle.vehicle_id)?;
            for estimate in &vehicle.progress {
                self.log_progress(vehicle.vehicle_id, estimate)?;
            }
        }
        Ok(())
    }

    /// Sends the samples held so far and starts the stream's flush without waiting for it:
    /// called every half second in flight, so that a ground killed mid-flight leaves a file
    /// (without a footer) that holds everything up to the last call. Does not block.
    pub fn send_held(&mut self) -> Result<(), VizError> {
        let ids: Vec<u8> = self.vehicles.keys().copied().collect();
        for id in ids {
            self.send_pending(id)?;
        }
        self.stream()?
            .flush_async()
            .map_err(|err| VizError::Flush { sinks: self.sinks.clone(), message: err.to_string() })
    }

    /// Sends the held samples and the flown paths' last points, finalises the file (its
    /// footer) and waits up to [`FLUSH_TIMEOUT`] for a live viewer to take everything. Errors
    /// name the sinks.
    pub fn finish(mut self) -> Result<(), VizError> {
        self.finish_inner()
    }

    fn finish_inner(&mut self) -> Result<(), VizError> {
        let ids: Vec<u8> = self.vehicles.keys().copied().collect();
        let mut result = Ok(());
        for id in ids {
            result = result.and(self.send_pending(id)).and(self.send_track_tip(id));
        }
        let Some(stream) = self.stream.take() else { return result };
        // The file first: dropping its sink writes the footer, whatever a viewer does.
        stream.finalize_deferred_sinks();
        let flushed = stream.flush_with_timeout(FLUSH_TIMEOUT).map_err(|err| VizError::Flush {
            sinks: self.sinks.clone(),
            message: match err {
                rerun::sink::SinkFlushError::Timeout => format!("no answer within {FLUSH_TIMEOUT:?}"),
                err => err.to_string(),
            },
        });
        drop(stream);
        result.and(flushed)
    }

    fn send_pending(&mut self, vehicle_id: u8) -> Result<(), VizError> {
        let pending = std::mem::take(&mut self.state(vehicle_id).pending);
        let motion = if self.live { Motion::AlreadyLogged } else { Motion::Included };
        self.send_samples(vehicle_id, &pending, motion)
    }

    /// The flown path with its latest point, if that was not logged yet.
    fn send_track_tip(&mut self, vehicle_id: u8) -> Result<(), VizError> {
        let state = self.state(vehicle_id);
        let entity = state.entities.track.clone();
        match state.track.pending() {
            Some((t_s, strip)) => self.log_at(t_s, entity, &rerun::LineStrips3D::new([strip])),
            None => Ok(()),
        }
    }

    /// Samples (flown, planned) of one vehicle as one column chunk per entity; the pose and
    /// the flown path too unless already logged.
    fn send_samples(
        &mut self,
        vehicle_id: u8,
        samples: &[(TrackSample, FlatState)],
        motion: Motion,
    ) -> Result<(), VizError> {
        if samples.is_empty() {
            return Ok(());
        }
        let times =
            TimeColumn::new_duration_nanos(TIMELINE, samples.iter().map(|(s, _)| nanos(s.mission_time_s)));
        let entities = self.state(vehicle_id).entities.clone();
        if motion == Motion::Included {
            self.send_motion(vehicle_id, samples, &times)?;
        }
        for axis in 0..3 {
            let columns: [(&EntityPath, Vec<f64>); 4] = [
                (&entities.position[axis][0], samples.iter().map(|(_, p)| p.position_m[axis]).collect()),
                (&entities.position[axis][1], samples.iter().map(|(s, _)| s.position_m[axis]).collect()),
                (&entities.velocity[axis][0], samples.iter().map(|(_, p)| p.velocity_mps[axis]).collect()),
                (&entities.velocity[axis][1], samples.iter().map(|(s, _)| s.velocity_mps[axis]).collect()),
            ];
            for (entity, values) in columns {
                self.send_columns(entity, &times, rerun::Scalars::new(values).columns_of_unit_batches())?;
            }
        }
        let errors: Vec<f64> = samples.iter().map(|(s, p)| (s.position_m - p.position_m).norm()).collect();
        self.send_columns(
            &entities.tracking_error,
            &times,
            rerun::Scalars::new(errors).columns_of_unit_batches(),
        )?;
        Ok(())
    }

    /// Poses and the flown path of samples as column chunks.
    fn send_motion(
        &mut self,
        vehicle_id: u8,
        samples: &[(TrackSample, FlatState)],
        times: &TimeColumn,
    ) -> Result<(), VizError> {
        let state = self.state(vehicle_id);
        let entities = state.entities.clone();
        let quaternions: Vec<rerun::Quaternion> = samples
            .iter()
            .map(|(s, _)| {
                state.attitude = s.attitude.or(state.attitude);
                quat(state.attitude.as_ref())
            })
            .collect();
        let mut track_times = Vec::new();
        let mut strips = Vec::new();
        for (s, _) in samples {
            if let Some(strip) = state.track.push(s.mission_time_s, f32x3(&s.position_m)) {
                track_times.push(nanos(s.mission_time_s));
                strips.push(strip);
            }
        }

        let pose = rerun::Transform3D::new()
            .with_many_translation(samples.iter().map(|(s, _)| f32x3(&s.position_m)))
            .with_many_quaternion(quaternions);
        self.send_columns(&entities.vehicle, times, pose.columns_of_unit_batches())?;
        if !strips.is_empty() {
            let track_times = TimeColumn::new_duration_nanos(TIMELINE, track_times);
            self.send_columns(
                &entities.track,
                &track_times,
                rerun::LineStrips3D::new(strips).columns_of_unit_batches(),
            )?;
        }
        Ok(())
    }

    fn stream(&self) -> Result<&RecordingStream, VizError> {
        self.stream.as_ref().ok_or_else(|| VizError::Log {
            entity: "anything".into(),
            message: format!("the recording to {} is finished", self.sinks),
        })
    }

    fn state(&mut self, vehicle_id: u8) -> &mut VehicleState {
        self.vehicles.entry(vehicle_id).or_insert_with(|| VehicleState {
            entities: VehicleEntities::new(vehicle_id),
            track: TrackStrip::default(),
            attitude: None,
            pending: Vec::new(),
            eta_styled: false,
        })
    }

    fn log_static(
        &self,
        entity: impl Into<EntityPath>,
        data: &impl rerun::AsComponents,
    ) -> Result<(), VizError> {
        let entity = entity.into();
        self.stream()?.log_static(entity.clone(), data).map_err(|err| log_error(&entity, err))
    }

    fn log_at(
        &self,
        t_s: f64,
        entity: impl Into<EntityPath>,
        data: &impl rerun::AsComponents,
    ) -> Result<(), VizError> {
        let entity = entity.into();
        let stream = self.stream()?;
        stream.set_time(TIMELINE, time_cell(t_s));
        stream.log(entity.clone(), data).map_err(|err| log_error(&entity, err))
    }

    fn send_columns<C>(
        &self,
        entity: &EntityPath,
        times: &TimeColumn,
        columns: rerun::SerializationResult<C>,
    ) -> Result<(), VizError>
    where
        C: IntoIterator<Item = rerun::SerializedComponentColumn>,
    {
        let columns = columns.map_err(|err| log_error(entity, err))?;
        self.stream()?
            .send_columns(entity.clone(), [times.clone()], columns)
            .map_err(|err| log_error(entity, err))
    }
}

impl Drop for Recorder {
    /// Finishes an unfinished recording (bounded by [`FLUSH_TIMEOUT`]), so that unwinding and
    /// early returns still leave a valid file.
    fn drop(&mut self) {
        if self.stream.is_some() {
            let _ = self.finish_inner();
        }
    }
}

fn log_error(entity: &EntityPath, err: impl std::fmt::Display) -> VizError {
    VizError::Log { entity: entity.to_string(), message: err.to_string() }
}

fn nanos(t_s: f64) -> i64 {
    // Saturating; NaN becomes 0.
    (t_s * 1e9).round() as i64
}

fn time_cell(t_s: f64) -> TimeCell {
    // i64::MIN is rerun's "no time": clamp one above it.
    TimeCell::from_duration_nanos(nanos(t_s).max(i64::MIN + 1))
}

fn f32x3(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

fn distance(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    a.iter().zip(b).map(|(a, b)| (a - b) * (a - b)).sum::<f32>().sqrt()
}

/// Body (FLU) to world (ENU); identity (level, facing east) when unknown.
fn quat(q: Option<&UnitQuaternion<f64>>) -> rerun::Quaternion {
    match q {
        Some(q) => rerun::Quaternion::from_xyzw([q.i as f32, q.j as f32, q.k as f32, q.w as f32]),
        None => rerun::Quaternion::IDENTITY,
    }
}

/// A fixed colour per vehicle id (Tableau 10).
fn vehicle_color(vehicle_id: u8) -> rerun::Color {
    const PALETTE: [(u8, u8, u8); 10] = [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (127, 127, 127),
        (188, 189, 34),
        (23, 190, 207),
    ];
    let (r, g, b) = PALETTE[usize::from(vehicle_id.wrapping_sub(1)) % PALETTE.len()];
    rerun::Color::from_rgb(r, g, b)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh folder, removed when the guard drops.
    struct TempDir(PathBuf);

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    impl std::ops::Deref for TempDir {
        type Target = PathBuf;
        fn deref(&self) -> &PathBuf {
            &self.0
        }
    }

    fn temp_dir(name: &str) -> TempDir {
        let dir = std::env::temp_dir().join(format!("rendezvous-viz-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }

    fn spawn_options(search_path: Option<OsString>, has_display: bool) -> ViewerSpawn {
        // A port nothing listens on.
        let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        ViewerSpawn { search_path, has_display, port, bind_timeout: Duration::from_secs(1) }
    }

    #[test]
    fn spawn_without_a_viewer_on_path_fails_fast_and_says_so() {
        let empty = temp_dir("empty-path");
        let start = Instant::now();
        let err =
            Recorder::open(None, Some(&LiveViewer::Spawn(spawn_options(Some(empty.clone().into()), true))))
                .unwrap_err();
        assert!(start.elapsed() < Duration::from_secs(2), "took {:?}", start.elapsed());
        let message = err.to_string();
        assert!(matches!(err, VizError::ViewerNotFound { .. }), "{message}");
        assert!(
            message.contains("no executable `rerun` on PATH") && message.contains(&*empty.to_string_lossy())
        );
        assert!(message.contains("pip install rerun-sdk==0.36"), "{message}");
        // No PATH at all.
        let err = Recorder::open(None, Some(&LiveViewer::Spawn(spawn_options(None, true)))).unwrap_err();
        assert!(err.to_string().contains("(unset)"), "{err}");
    }

    #[cfg(unix)]
    fn fake_rerun(dir: &Path) {
        use std::os::unix::fs::PermissionsExt as _;
        let exe = dir.join("rerun");
        std::fs::write(&exe, "#!/bin/sh\nexit 0\n").unwrap();
        std::fs::set_permissions(&exe, std::fs::Permissions::from_mode(0o755)).unwrap();
    }

    #[cfg(unix)]
    #[test]
    fn spawn_without_a_display_fails_before_starting_anything() {
        let dir = temp_dir("no-display");
        fake_rerun(&dir);
        let start = Instant::now();
        let err = Recorder::open(
            None,
            Some(&LiveViewer::Spawn(spawn_options(Some(dir.as_os_str().to_owned()), false))),
        )
        .unwrap_err();
        assert!(start.elapsed() < Duration::from_secs(2), "took {:?}", start.elapsed());
        assert!(matches!(err, VizError::NoDisplay { .. }), "{err}");
        assert!(err.to_string().contains("no display"), "{err}");
        // With a file too: no file is left behind.
        let file = dir.join("flight.rrd");
        let live = LiveViewer::Spawn(spawn_options(Some(dir.as_os_str().to_owned()), false));
        assert!(Recorder::open(Some(&file), Some(&live)).is_err());
        assert!(!file.exists());
    }

    #[cfg(unix)]
    #[test]
    fn a_viewer_that_never_listens_is_an_error_after_the_bind_timeout() {
        let dir = temp_dir("never-listens");
        fake_rerun(&dir);
        let start = Instant::now();
        let err = Recorder::open(
            None,
            Some(&LiveViewer::Spawn(spawn_options(Some(dir.as_os_str().to_owned()), true))),
        )
        .unwrap_err();
        assert!(start.elapsed() < Duration::from_secs(4), "took {:?}", start.elapsed());
        assert!(matches!(err, VizError::ViewerDidNotStart { .. }), "{err}");
    }

    #[test]
    fn bad_viewer_url_and_no_sink_are_errors() {
        let err = Recorder::connect("http://nowhere").unwrap_err();
        assert!(matches!(err, VizError::Url { .. }), "{err}");
        assert!(matches!(Recorder::open(None, None).unwrap_err(), VizError::NoSink));
    }

    #[test]
    fn unwritable_file_error_names_the_path() {
        let dir = temp_dir("unwritable");
        let blocker = dir.join("file");
        std::fs::write(&blocker, "x").unwrap();
        // A folder cannot be made where a file is.
        let path = blocker.join("sub").join("flight.rrd");
        let err = Recorder::to_file(&path).unwrap_err();
        assert!(err.to_string().contains(&*blocker.to_string_lossy()), "{err}");
    }

    #[test]
    fn track_strip_is_decimated_logged_at_a_low_rate_and_ends_at_the_last_sample() {
        let mut track = TrackStrip::default();
        let mut logged = Vec::new();
        // 50 Hz for 1.01 s.
        for k in 0..=50 {
            let t = k as f64 * 0.02;
            if let Some(strip) = track.push(t, [t as f32, 0.0, 0.0]) {
                logged.push((t, strip));
            }
        }
        let times: Vec<f64> = logged.iter().map(|(t, _)| *t).collect();
        assert_eq!(times.len(), 3, "{times:?}");
        assert!((times[1] - 0.5).abs() < 1e-9 && (times[2] - 1.0).abs() < 1e-9, "{times:?}");
        // At 1.0 s: points every 0.1 s from 0 to 1.0.
        assert_eq!(logged[2].1.len(), 11);
        assert!(track.pending().is_none(), "just logged");
        let _ = track.push(1.02, [1.02, 0.0, 0.0]);
        let (t, strip) = track.pending().unwrap();
        assert_eq!(t, 1.02);
        assert_eq!(strip.last(), Some(&[1.02f32, 0.0, 0.0]));
        assert!(track.pending().is_none());
    }

    #[test]
    fn entity_paths_follow_the_design() {
        let paths = entity_paths(&[1], true);
        for expected in [
            "world/waypoints/1",
            "world/plan/1",
            "world/track/1",
            "world/vehicle/1",
            "world/target",
            "plots/1/position/x/planned",
            "plots/1/velocity/z/flown",
            "plots/1/tracking_error",
            "plots/coordination/theta_i",
            "plots/coordination/theta_star",
        ] {
            assert!(paths.iter().any(|p| p == expected), "{expected} missing from {paths:?}");
        }
        assert_eq!(paths.len(), 4 + 5 + 12);
    }
}
