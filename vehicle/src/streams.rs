//! Messages PX4 streams beyond the core set of [`crate::telemetry`], and PROTOCOL_VERSION
//! (docs/interop.md items 28 and 29).

#[allow(deprecated)]
use mavlink::dialects::common::{MavMessage, PROTOCOL_VERSION_DATA};

/// Message ids of this module's messages.
pub mod ids {
    pub const SYSTEM_TIME: u32 = 2;
    pub const HIGHRES_IMU: u32 = 105;
    pub const ALTITUDE: u32 = 141;
    pub const ESTIMATOR_STATUS: u32 = 230;
    pub const VIBRATION: u32 = 241;
    pub const PROTOCOL_VERSION: u32 = 300;
    pub const ODOMETRY: u32 = 331;
}

/// PROTOCOL_VERSION as PX4 fills it: MAVLink 2 active (version 200), 1 to 2 supported.
/// PX4 leaves `spec_version_hash` zero and puts its C library's git hash in
/// `library_version_hash`; our MAVLink library carries no git hash, so both are zero.
#[allow(deprecated)] // deprecated upstream in 2025; PX4 v1.14/1.15 still answers it
pub fn protocol_version() -> MavMessage {
    MavMessage::PROTOCOL_VERSION(PROTOCOL_VERSION_DATA {
        version: 200,
        min_version: 100,
        max_version: 200,
        spec_version_hash: [0; 8],
        library_version_hash: [0; 8],
    })
}
