//! Builders for messages both sides send, so their fixed fields are right in one place.

use mavlink::dialects::common::{
    HEARTBEAT_DATA, MavAutopilot, MavMessage, MavModeFlag, MavSeverity, MavState, MavType, STATUSTEXT_DATA,
};

use super::mode::{MODE_FLAG_CUSTOM_MODE_ENABLED, MODE_FLAG_SAFETY_ARMED, Px4Mode};

/// `HEARTBEAT.mavlink_version` for MAVLink 2 senders.
pub const MAVLINK_VERSION: u8 = 3;
/// STATUSTEXT carries at most this many bytes of text.
pub const STATUSTEXT_MAX_LEN: usize = 50;

/// The vehicle's HEARTBEAT as PX4 sends it (docs/interop.md item 2): quadrotor, PX4 autopilot,
/// custom mode = the PX4 mode, SAFETY_ARMED while armed, STANDBY or ACTIVE.
pub fn vehicle_heartbeat(mode: Px4Mode, armed: bool) -> MavMessage {
    let mut base_mode = MODE_FLAG_CUSTOM_MODE_ENABLED;
    if armed {
        base_mode |= MODE_FLAG_SAFETY_ARMED;
    }
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: mode.custom_mode(),
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::from_bits_retain(base_mode),
        system_status: if armed { MavState::MAV_STATE_ACTIVE } else { MavState::MAV_STATE_STANDBY },
        mavlink_version: MAVLINK_VERSION,
    })
}

/// A ground station's HEARTBEAT (what QGC and MAVSDK send: type GCS, no autopilot).
pub fn gcs_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: MAVLINK_VERSION,
    })
}

/// A STATUSTEXT; text longer than 50 bytes is cut at a character boundary (the crate would
/// cut inside a UTF-8 sequence), since a single STATUSTEXT is all most tools show.
pub fn statustext(severity: MavSeverity, text: &str) -> MavMessage {
    let mut end = text.len().min(STATUSTEXT_MAX_LEN);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    MavMessage::STATUSTEXT(STATUSTEXT_DATA { severity, text: text[..end].into(), id: 0, chunk_seq: 0 })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vehicle_heartbeat_fields() {
        let MavMessage::HEARTBEAT(h) = vehicle_heartbeat(Px4Mode::Offboard, true) else { panic!() };
        assert_eq!(h.custom_mode, 393_216);
        assert_eq!((h.mavtype as u8, h.autopilot as u8, h.base_mode.bits()), (2, 12, 129));
        assert_eq!((h.system_status as u8, h.mavlink_version), (4, 3));
        let MavMessage::HEARTBEAT(h) = vehicle_heartbeat(Px4Mode::Posctl, false) else { panic!() };
        assert_eq!((h.custom_mode, h.base_mode.bits(), h.system_status as u8), (196_608, 1, 3));
        let MavMessage::HEARTBEAT(g) = gcs_heartbeat() else { panic!() };
        assert_eq!((g.mavtype as u8, g.autopilot as u8), (6, 8));
    }

    #[test]
    fn statustext_is_cut_on_a_char_boundary() {
        let MavMessage::STATUSTEXT(s) =
            statustext(MavSeverity::MAV_SEVERITY_WARNING, "Arming denied: no setpoints")
        else {
            panic!()
        };
        assert_eq!(s.text.to_str().unwrap(), "Arming denied: no setpoints");
        let long = format!("{}é", "x".repeat(49)); // 'é' straddles byte 50
        let MavMessage::STATUSTEXT(s) = statustext(MavSeverity::MAV_SEVERITY_INFO, &long) else { panic!() };
        assert_eq!(s.text.to_str().unwrap(), "x".repeat(49));
    }
}
