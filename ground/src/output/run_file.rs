//! The run file, `<report>.run.json`: which vehicles a `ground fly` flies, which processes
//! it started for them and where their links are. It is written before the first arm and
//! again whenever the ground learns an address, so that after that ground is gone another
//! command can find its vehicles: `ground land --run FILE` lands them, `ground stop --run
//! FILE` lands them and ends the processes. It names the signing key's file, never the key.

use serde::{Deserialize, Serialize};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

/// The layout version this code writes and reads.
pub const RUN_FILE_FORMAT: u32 = 1;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunFile {
    /// [`RUN_FILE_FORMAT`] when written.
    pub format: u32,
    pub scenario: String,
    /// The scenario file, when one was named (the paper's scenario is built in).
    pub scenario_file: Option<PathBuf>,
    /// The `ground fly` process that wrote this file.
    pub ground: ProcessId,
    pub report: PathBuf,
    pub recording: PathBuf,
    pub signing: SigningState,
    /// In scenario order.
    pub vehicles: Vec<RunVehicle>,
}

/// A process, told apart from a later one that reuses its pid by when it started.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessId {
    pub pid: u32,
    /// Its start time in clock ticks since boot (Linux /proc/PID/stat field 22); null where
    /// the system cannot tell, and then the pid alone identifies it.
    pub start_ticks: Option<u64>,
}

/// Whether the links sign (MAVLink 2 signing) and with which key file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SigningState {
    pub enabled: bool,
    pub key_file: Option<PathBuf>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunVehicle {
    pub system_id: u8,
    /// Its PX4 instance (port offset), when the ground started it.
    pub instance: Option<usize>,
    /// Its process, when the ground started it.
    pub process: Option<ProcessId>,
    /// The offboard (API) link the ground flies it on.
    pub api_link: ApiLink,
    /// Its GCS link, where QGroundControl, MAVProxy or MAVSDK can reach it.
    pub gcs_link: GcsLink,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ApiLink {
    /// The vehicle's end, once heard (null if the ground never heard it).
    pub vehicle: Option<SocketAddr>,
    /// The ground's socket, where the vehicle pushes its telemetry.
    pub ground: SocketAddr,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GcsLink {
    /// The vehicle's end, where the system tells (the sockets of its process).
    pub vehicle: Option<SocketAddr>,
    /// Where it pushes telemetry unasked (`--gcs-target`), when the ground started it.
    pub pushes_to: Option<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum RunFileError {
    #[error("reading run file {}: {source}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("run file {}: {field}: {message}", path.display())]
    Parse { path: PathBuf, field: String, message: String },
    #[error("run file {}: format {found}, but this ground reads format {RUN_FILE_FORMAT}", path.display())]
    Format { path: PathBuf, found: u32 },
    #[error("writing run file {}: {source}", path.display())]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

impl RunFile {
    /// The run file beside a report: `runs/x.json` → `runs/x.run.json`.
    pub fn beside(report: &Path) -> PathBuf {
        report.with_extension("run.json")
    }

    /// Reads a run file; errors name the file and the field.
    pub fn read(path: &Path) -> Result<RunFile, RunFileError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| RunFileError::Read { path: path.to_owned(), source })?;
        let mut json = serde_json::Deserializer::from_str(&text);
        let run: RunFile =
            serde_path_to_error::deserialize(&mut json).map_err(|err| RunFileError::Parse {
                path: path.to_owned(),
                field: match err.path().to_string() {
                    field if field == "." => "(top level)".to_owned(),
                    field => field,
                },
                message: err.inner().to_string(),
            })?;
        if run.format != RUN_FILE_FORMAT {
            return Err(RunFileError::Format { path: path.to_owned(), found: run.format });
        }
        Ok(run)
    }

    /// Writes it atomically: a reader sees the old file or the new one, never part of one.
    pub fn write(&self, path: &Path) -> Result<(), RunFileError> {
        let text = serde_json::to_string_pretty(self).expect("a run file serialises") + "\n";
        super::write_atomically(path, text.as_bytes())
            .map_err(|source| RunFileError::Write { path: path.to_owned(), source })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> RunFile {
        RunFile {
            format: RUN_FILE_FORMAT,
            scenario: "paper-two-uav".into(),
            scenario_file: None,
            ground: ProcessId { pid: 100, start_ticks: Some(5) },
            report: "runs/x.json".into(),
            recording: "runs/x.rrd".into(),
            signing: SigningState { enabled: true, key_file: Some("k.key".into()) },
            vehicles: vec![RunVehicle {
                system_id: 1,
                instance: Some(0),
                process: Some(ProcessId { pid: 101, start_ticks: None }),
                api_link: ApiLink {
                    vehicle: Some("127.0.0.1:14580".parse().unwrap()),
                    ground: "127.0.0.1:40000".parse().unwrap(),
                },
                gcs_link: GcsLink { vehicle: None, pushes_to: Some("none".into()) },
            }],
        }
    }

    #[test]
    fn a_run_file_reads_back_as_written() {
        let dir = tempfile::tempdir().unwrap();
        let path = RunFile::beside(&dir.path().join("flight.json"));
        assert_eq!(path.file_name().unwrap(), "flight.run.json");
        sample().write(&path).unwrap();
        assert_eq!(RunFile::read(&path).unwrap(), sample());
    }

    #[test]
    fn a_bad_run_file_is_named_with_its_field() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.run.json");
        let mut json = serde_json::to_value(sample()).unwrap();
        json["vehicles"][0]["api_link"]["vehicle"] = "nowhere".into();
        std::fs::write(&path, json.to_string()).unwrap();
        let err = RunFile::read(&path).unwrap_err().to_string();
        assert!(err.contains("bad.run.json") && err.contains("vehicles[0].api_link.vehicle"), "{err}");

        json["vehicles"][0]["api_link"]["vehicle"] = serde_json::Value::Null;
        json["format"] = 7.into();
        std::fs::write(&path, json.to_string()).unwrap();
        let err = RunFile::read(&path).unwrap_err().to_string();
        assert!(err.contains("format 7"), "{err}");

        let err = RunFile::read(&dir.path().join("missing.json")).unwrap_err().to_string();
        assert!(err.contains("missing.json"), "{err}");
    }
}
