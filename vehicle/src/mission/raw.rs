//! MISSION_ITEM and MISSION_ITEM_INT frames the MAVLink crate refuses to decode: it drops a
//! message whose command, frame or mission type number its dialect lacks. The protocol
//! still owes the sender an answer (MAV_MISSION_UNSUPPORTED and the like), so the fields it
//! needs are read from the payload here.

use mavlink::dialects::common::{MISSION_ITEM_INT_DATA, MavMissionResult};
use mavlink::{MavlinkVersion, MessageData};

/// MISSION_ITEM.
pub const MISSION_ITEM_ID: u32 = 39;
/// MISSION_ITEM_INT.
pub const MISSION_ITEM_INT_ID: u32 = 73;

/// What an undecodable item frame says, and the answer it gets.
#[derive(Debug, Clone, PartialEq)]
pub struct UndecodableItem {
    pub seq: u16,
    pub target_system: u8,
    pub target_component: u8,
    pub result: MavMissionResult,
    pub reason: String,
}

// Byte offsets, the same in both messages (x and y are f32 in one, i32 in the other).
const SEQ: usize = 28;
const COMMAND: usize = 30;
const TARGET_SYSTEM: usize = 32;
const TARGET_COMPONENT: usize = 33;
const FRAME: usize = 34;
const MISSION_TYPE: usize = 37;
const LEN: usize = 38;

/// The answer to an item frame (`message_id` 39 or 73) the crate could not decode; `None`
/// for other messages. `payload` may be trimmed (MAVLink 2): it is zero-extended.
pub fn undecodable_item(message_id: u32, payload: &[u8]) -> Option<UndecodableItem> {
    if message_id != MISSION_ITEM_ID && message_id != MISSION_ITEM_INT_ID {
        return None;
    }
    let mut p = [0u8; LEN];
    let n = payload.len().min(LEN);
    p[..n].copy_from_slice(&payload[..n]);
    let u16_at = |i: usize| u16::from_le_bytes([p[i], p[i + 1]]);
    // Which field is unknown: decode with the other two set to values the dialect has
    // (MAV_CMD_NAV_WAYPOINT 16, MAV_FRAME_GLOBAL 0, MAV_MISSION_TYPE_MISSION 0).
    let decodes = |command: Option<u16>, frame: Option<u8>, mission_type: Option<u8>| {
        let mut q = p;
        if let Some(c) = command {
            q[COMMAND..COMMAND + 2].copy_from_slice(&c.to_le_bytes());
        }
        if let Some(f) = frame {
            q[FRAME] = f;
        }
        if let Some(t) = mission_type {
            q[MISSION_TYPE] = t;
        }
        MISSION_ITEM_INT_DATA::deser(MavlinkVersion::V2, &q).is_ok()
    };
    let (result, reason) = if !decodes(Some(16), None, Some(0)) {
        (MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME, format!("frame {} unsupported", p[FRAME]))
    } else if !decodes(None, Some(0), Some(0)) {
        (MavMissionResult::MAV_MISSION_UNSUPPORTED, format!("command {} unsupported", u16_at(COMMAND)))
    } else {
        (MavMissionResult::MAV_MISSION_ERROR, format!("mission type {} unknown", p[MISSION_TYPE]))
    };
    Some(UndecodableItem {
        seq: u16_at(SEQ),
        target_system: p[TARGET_SYSTEM],
        target_component: p[TARGET_COMPONENT],
        result,
        reason,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn payload(command: u16, frame: u8, mission_type: u8) -> Vec<u8> {
        let mut p = vec![0u8; LEN];
        p[SEQ..SEQ + 2].copy_from_slice(&7u16.to_le_bytes());
        p[COMMAND..COMMAND + 2].copy_from_slice(&command.to_le_bytes());
        p[TARGET_SYSTEM] = 1;
        p[TARGET_COMPONENT] = 1;
        p[FRAME] = frame;
        p[MISSION_TYPE] = mission_type;
        p
    }

    #[test]
    fn the_unknown_field_names_the_result() {
        // Command 12345 is not in the common dialect, nor frame 200, nor mission type 9.
        let u = undecodable_item(MISSION_ITEM_INT_ID, &payload(12_345, 0, 0)).unwrap();
        assert_eq!((u.seq, u.target_system, u.result), (7, 1, MavMissionResult::MAV_MISSION_UNSUPPORTED));
        assert_eq!(u.reason, "command 12345 unsupported");
        let u = undecodable_item(MISSION_ITEM_ID, &payload(16, 200, 0)).unwrap();
        assert_eq!(u.result, MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME);
        let u = undecodable_item(MISSION_ITEM_INT_ID, &payload(16, 0, 9)).unwrap();
        assert_eq!(u.result, MavMissionResult::MAV_MISSION_ERROR);
        assert_eq!(undecodable_item(44, &payload(16, 0, 9)), None);
    }

    #[test]
    fn short_and_empty_payloads_are_zero_extended() {
        assert_eq!(undecodable_item(MISSION_ITEM_INT_ID, &[]).unwrap().seq, 0);
        assert!(undecodable_item(MISSION_ITEM_INT_ID, &[0xFF; 100]).is_some());
    }
}
