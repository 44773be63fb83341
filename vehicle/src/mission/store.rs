//! What an uploaded item must be to be stored, per mission type, and the stores themselves.
//!
//! Items are kept as MISSION_ITEM_INT (latitude and longitude in 1e-7 degrees), the form
//! the AUTO.MISSION executor and the geofence read; an item that came as a float
//! MISSION_ITEM is converted on arrival and back on a float download, as PX4 does.

// The float MISSION_ITEM / MISSION_REQUEST and the `_INT` frames are deprecated upstream,
// yet MAVProxy, old clients and PX4 itself still use them.
#![allow(deprecated)]

use mavlink::dialects::common::{
    MISSION_ITEM_DATA, MISSION_ITEM_INT_DATA, MavCmd, MavFrame, MavMissionResult, MavMissionType,
};
use thiserror::Error;

/// Items each store holds at most. Fence and rally are PX4's dataman sizes
/// (DM_KEY_FENCE_POINTS_MAX, DM_KEY_SAFE_POINTS_MAX); 500 mission items is far beyond what
/// any plan here needs and bounds what a hostile MISSION_COUNT can make the vehicle hold.
pub const MISSION_CAPACITY: u16 = 500;
pub const FENCE_CAPACITY: u16 = 64;
pub const RALLY_CAPACITY: u16 = 32;

/// The store a mission type names, or `None` for MAV_MISSION_TYPE_ALL.
pub fn store_index(mission_type: MavMissionType) -> Option<usize> {
    match mission_type {
        MavMissionType::MAV_MISSION_TYPE_MISSION => Some(0),
        MavMissionType::MAV_MISSION_TYPE_FENCE => Some(1),
        MavMissionType::MAV_MISSION_TYPE_RALLY => Some(2),
        MavMissionType::MAV_MISSION_TYPE_ALL => None,
    }
}

/// How many items a store of `mission_type` takes (0 for ALL, which is no store).
pub fn capacity(mission_type: MavMissionType) -> u16 {
    match mission_type {
        MavMissionType::MAV_MISSION_TYPE_MISSION => MISSION_CAPACITY,
        MavMissionType::MAV_MISSION_TYPE_FENCE => FENCE_CAPACITY,
        MavMissionType::MAV_MISSION_TYPE_RALLY => RALLY_CAPACITY,
        MavMissionType::MAV_MISSION_TYPE_ALL => 0,
    }
}

/// Why an uploaded item (or a whole upload) is refused; [`ItemError::result`] is the
/// MAV_MISSION_RESULT the MISSION_ACK carries, the message (with [`ItemError::seq`]) goes
/// out as a STATUSTEXT, so it is kept short (50 bytes in all).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ItemError {
    #[error("frame {frame} unsupported")]
    Frame { seq: u16, frame: u8 },
    #[error("command {command} unsupported")]
    Command { seq: u16, command: u16 },
    #[error("fence or rally command {command}")]
    WrongStore { seq: u16, command: u16 },
    #[error("latitude {value} out of range")]
    Latitude { seq: u16, value: f64 },
    #[error("longitude {value} out of range")]
    Longitude { seq: u16, value: f64 },
    #[error("altitude {value} not finite")]
    Altitude { seq: u16, value: f32 },
    #[error("x/y {value} not a 32-bit integer")]
    LocalCoordinate { seq: u16, value: f32 },
    #[error("{what} {value} invalid (param1)")]
    Param1 { seq: u16, what: &'static str, value: f32 },
    #[error("{what} {value} invalid (param2)")]
    Param2 { seq: u16, what: &'static str, value: f32 },
    /// `seq` is the polygon's first vertex.
    #[error("{declared} vertices declared, {found} given")]
    VertexCount { seq: u16, declared: f32, found: u16 },
}

impl ItemError {
    /// The item refused.
    pub fn seq(&self) -> u16 {
        match *self {
            ItemError::Frame { seq, .. }
            | ItemError::Command { seq, .. }
            | ItemError::WrongStore { seq, .. }
            | ItemError::Latitude { seq, .. }
            | ItemError::Longitude { seq, .. }
            | ItemError::Altitude { seq, .. }
            | ItemError::LocalCoordinate { seq, .. }
            | ItemError::Param1 { seq, .. }
            | ItemError::Param2 { seq, .. }
            | ItemError::VertexCount { seq, .. } => seq,
        }
    }

    pub fn result(&self) -> MavMissionResult {
        use MavMissionResult::*;
        match self {
            ItemError::Frame { .. } => MAV_MISSION_UNSUPPORTED_FRAME,
            ItemError::Command { .. } => MAV_MISSION_UNSUPPORTED,
            // PX4's answer to a fence or rally item in a mission.
            ItemError::WrongStore { .. } => MAV_MISSION_ERROR,
            ItemError::Latitude { .. } => MAV_MISSION_INVALID_PARAM5_X,
            ItemError::Longitude { .. } => MAV_MISSION_INVALID_PARAM6_Y,
            ItemError::LocalCoordinate { .. } => MAV_MISSION_INVALID_PARAM5_X,
            ItemError::Altitude { .. } => MAV_MISSION_INVALID_PARAM7,
            ItemError::Param1 { .. } | ItemError::VertexCount { .. } => MAV_MISSION_INVALID_PARAM1,
            ItemError::Param2 { .. } => MAV_MISSION_INVALID_PARAM2,
        }
    }
}

fn is_global(frame: MavFrame) -> bool {
    matches!(
        frame,
        MavFrame::MAV_FRAME_GLOBAL
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MavFrame::MAV_FRAME_GLOBAL_INT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    )
}

fn is_relative(frame: MavFrame) -> bool {
    matches!(frame, MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
}

fn is_fence_command(command: MavCmd) -> bool {
    use MavCmd::*;
    matches!(
        command,
        MAV_CMD_NAV_FENCE_RETURN_POINT
            | MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
            | MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
            | MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
            | MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
    )
}

fn is_polygon_vertex(command: MavCmd) -> bool {
    matches!(
        command,
        MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
            | MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
    )
}

/// Whether `command` in `frame` is one this vehicle stores for `mission_type`. Mission
/// items are the ones the AUTO.MISSION executor flies (docs/interop.md item 24), in the
/// frames PX4 takes them in: positions in a global frame, the rest in MAV_FRAME_MISSION.
fn command_allowed(mission_type: MavMissionType, command: MavCmd, frame: MavFrame) -> bool {
    use MavCmd::*;
    let global = is_global(frame);
    match mission_type {
        MavMissionType::MAV_MISSION_TYPE_MISSION => {
            if global {
                matches!(
                    command,
                    MAV_CMD_NAV_WAYPOINT
                        | MAV_CMD_NAV_LOITER_UNLIM
                        | MAV_CMD_NAV_LOITER_TIME
                        | MAV_CMD_NAV_LAND
                        | MAV_CMD_NAV_TAKEOFF
                )
            } else {
                matches!(command, MAV_CMD_NAV_RETURN_TO_LAUNCH | MAV_CMD_DO_JUMP | MAV_CMD_DO_CHANGE_SPEED)
            }
        }
        MavMissionType::MAV_MISSION_TYPE_FENCE => global && is_fence_command(command),
        MavMissionType::MAV_MISSION_TYPE_RALLY => global && command == MAV_CMD_NAV_RALLY_POINT,
        MavMissionType::MAV_MISSION_TYPE_ALL => false,
    }
}

/// "Mission", "Fence", "Rally": how a STATUSTEXT names a store.
pub fn store_label(mission_type: MavMissionType) -> &'static str {
    match mission_type {
        MavMissionType::MAV_MISSION_TYPE_MISSION => "Mission",
        MavMissionType::MAV_MISSION_TYPE_FENCE => "Fence",
        MavMissionType::MAV_MISSION_TYPE_RALLY => "Rally",
        MavMissionType::MAV_MISSION_TYPE_ALL => "Mission",
    }
}

/// Checks one MISSION_ITEM_INT of an upload of `count` items and returns it as stored:
/// global frames as their `_INT` forms, targets and `current` cleared.
pub fn check_item(
    item: &MISSION_ITEM_INT_DATA,
    mission_type: MavMissionType,
    count: u16,
) -> Result<MISSION_ITEM_INT_DATA, ItemError> {
    let seq = item.seq;
    let global = is_global(item.frame);
    if !global && item.frame != MavFrame::MAV_FRAME_MISSION {
        return Err(ItemError::Frame { seq, frame: item.frame as u8 });
    }
    if mission_type == MavMissionType::MAV_MISSION_TYPE_MISSION
        && (is_fence_command(item.command) || item.command == MavCmd::MAV_CMD_NAV_RALLY_POINT)
    {
        return Err(ItemError::WrongStore { seq, command: item.command as u16 });
    }
    if !command_allowed(mission_type, item.command, item.frame) {
        return Err(ItemError::Command { seq, command: item.command as u16 });
    }
    if global {
        let latitude_deg = f64::from(item.x) * 1e-7;
        let longitude_deg = f64::from(item.y) * 1e-7;
        if latitude_deg.abs() > 90.0 {
            return Err(ItemError::Latitude { seq, value: latitude_deg });
        }
        if longitude_deg.abs() > 180.0 {
            return Err(ItemError::Longitude { seq, value: longitude_deg });
        }
        if !item.z.is_finite() {
            return Err(ItemError::Altitude { seq, value: item.z });
        }
    }
    check_params(item, count)?;
    let frame = match item.frame {
        MavFrame::MAV_FRAME_MISSION => MavFrame::MAV_FRAME_MISSION,
        f if is_relative(f) => MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        _ => MavFrame::MAV_FRAME_GLOBAL_INT,
    };
    Ok(MISSION_ITEM_INT_DATA {
        frame,
        target_system: 0,
        target_component: 0,
        current: 0,
        mission_type,
        ..item.clone()
    })
}

/// The parameters whose values the vehicle acts on. NaN elsewhere means "keep the
/// current value" in MAVLink and is let through.
fn check_params(item: &MISSION_ITEM_INT_DATA, count: u16) -> Result<(), ItemError> {
    use MavCmd::*;
    let seq = item.seq;
    let whole = |v: f32| v.is_finite() && v.fract() == 0.0;
    match item.command {
        MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION | MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
            if !(whole(item.param1) && item.param1 >= 3.0) =>
        {
            Err(ItemError::Param1 { seq, what: "vertex count", value: item.param1 })
        }
        MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION | MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
            if !(item.param1.is_finite() && item.param1 > 0.0) =>
        {
            Err(ItemError::Param1 { seq, what: "circle radius", value: item.param1 })
        }
        MAV_CMD_DO_JUMP if !(whole(item.param1) && item.param1 >= 0.0 && item.param1 < f32::from(count)) => {
            Err(ItemError::Param1 { seq, what: "jump target", value: item.param1 })
        }
        MAV_CMD_DO_JUMP if !(whole(item.param2) && item.param2 >= -1.0) => {
            Err(ItemError::Param2 { seq, what: "repeat count", value: item.param2 })
        }
        _ => Ok(()),
    }
}

/// Checks a complete fence upload: consecutive vertices of one kind form a polygon of
/// exactly the vertex count each of them declares (param1).
pub fn check_fence(items: &[MISSION_ITEM_INT_DATA]) -> Result<(), ItemError> {
    let mut i = 0;
    while i < items.len() {
        let first = &items[i];
        if !is_polygon_vertex(first.command) {
            i += 1;
            continue;
        }
        let declared = first.param1;
        let run =
            items[i..].iter().take_while(|v| v.command == first.command && v.param1 == declared).count();
        // `check_item` made `declared` a whole number of at least 3.
        let want = declared as usize;
        if run < want {
            return Err(ItemError::VertexCount { seq: first.seq, declared, found: run as u16 });
        }
        i += want;
    }
    Ok(())
}

/// MISSION_ITEM (float latitude and longitude in degrees) as a MISSION_ITEM_INT. Global
/// `_INT` frames have no meaning in the float form: PX4 refuses them there.
pub fn from_float(item: &MISSION_ITEM_DATA) -> Result<MISSION_ITEM_INT_DATA, ItemError> {
    let seq = item.seq;
    let (x, y) = match item.frame {
        MavFrame::MAV_FRAME_GLOBAL | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT => {
            let (lat, lon) = (f64::from(item.x), f64::from(item.y));
            if !(lat.is_finite() && lat.abs() <= 90.0) {
                return Err(ItemError::Latitude { seq, value: lat });
            }
            if !(lon.is_finite() && lon.abs() <= 180.0) {
                return Err(ItemError::Longitude { seq, value: lon });
            }
            ((lat * 1e7).round() as i32, (lon * 1e7).round() as i32)
        }
        MavFrame::MAV_FRAME_MISSION => {
            let int = |v: f32| {
                let r = v.round();
                (v.is_finite() && r.abs() < 2_147_483_520.0)
                    .then_some(r as i32)
                    .ok_or(ItemError::LocalCoordinate { seq, value: v })
            };
            (int(item.x)?, int(item.y)?)
        }
        f => return Err(ItemError::Frame { seq, frame: f as u8 }),
    };
    Ok(MISSION_ITEM_INT_DATA {
        param1: item.param1,
        param2: item.param2,
        param3: item.param3,
        param4: item.param4,
        x,
        y,
        z: item.z,
        seq,
        command: item.command,
        target_system: item.target_system,
        target_component: item.target_component,
        frame: item.frame,
        current: item.current,
        autocontinue: item.autocontinue,
        mission_type: item.mission_type,
    })
}

/// A stored item in the float form: degrees, and the global frames without `_INT`.
pub fn to_float(item: &MISSION_ITEM_INT_DATA) -> MISSION_ITEM_DATA {
    let (x, y, frame) = match item.frame {
        MavFrame::MAV_FRAME_MISSION => (item.x as f32, item.y as f32, MavFrame::MAV_FRAME_MISSION),
        f => {
            let frame = if is_relative(f) {
                MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
            } else {
                MavFrame::MAV_FRAME_GLOBAL
            };
            ((f64::from(item.x) * 1e-7) as f32, (f64::from(item.y) * 1e-7) as f32, frame)
        }
    };
    MISSION_ITEM_DATA {
        param1: item.param1,
        param2: item.param2,
        param3: item.param3,
        param4: item.param4,
        x,
        y,
        z: item.z,
        seq: item.seq,
        command: item.command,
        target_system: item.target_system,
        target_component: item.target_component,
        frame,
        current: item.current,
        autocontinue: item.autocontinue,
        mission_type: item.mission_type,
    }
}

/// CRC-32 (IEEE 802.3, reflected, as zlib computes it) of the fields that say what the
/// items do: the opaque_id of MISSION_ACK and MISSION_COUNT, as PX4 sends it, so a client
/// can tell whether the vehicle already holds a plan. 0 for an empty store.
pub fn opaque_id(items: &[MISSION_ITEM_INT_DATA]) -> u32 {
    if items.is_empty() {
        return 0;
    }
    let mut crc = !0u32;
    let mut feed = |bytes: &[u8]| {
        for &b in bytes {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 != 0 { (crc >> 1) ^ 0xEDB8_8320 } else { crc >> 1 };
            }
        }
    };
    for item in items {
        feed(&[item.frame as u8]);
        feed(&(item.command as u16).to_le_bytes());
        feed(&[item.autocontinue]);
        for p in [item.param1, item.param2, item.param3, item.param4] {
            feed(&p.to_le_bytes());
        }
        feed(&item.x.to_le_bytes());
        feed(&item.y.to_le_bytes());
        feed(&item.z.to_le_bytes());
    }
    !crc
}

/// Every field of an item, floats as their bits.
fn item_bits(i: &MISSION_ITEM_INT_DATA) -> ([u32; 5], [i32; 2], [u16; 2], [u8; 5], MavMissionType) {
    (
        [i.param1.to_bits(), i.param2.to_bits(), i.param3.to_bits(), i.param4.to_bits(), i.z.to_bits()],
        [i.x, i.y],
        [i.seq, i.command as u16],
        [i.frame as u8, i.current, i.autocontinue, i.target_system, i.target_component],
        i.mission_type,
    )
}

/// One store per mission type, each with a generation that rises on every change.
#[derive(Debug, Clone, Default)]
pub struct Stores {
    items: [Vec<MISSION_ITEM_INT_DATA>; 3],
    generations: [u64; 3],
}

impl Stores {
    /// The items of `mission_type` (none for ALL).
    pub fn items(&self, mission_type: MavMissionType) -> &[MISSION_ITEM_INT_DATA] {
        store_index(mission_type).map_or(&[], |i| &self.items[i])
    }

    /// Rises by one whenever the items of `mission_type` change (0 before any change).
    pub fn generation(&self, mission_type: MavMissionType) -> u64 {
        store_index(mission_type).map_or(0, |i| self.generations[i])
    }

    /// Replaces a store; an identical plan (bit for bit: NaN parameters are common) is no
    /// change.
    pub fn replace(&mut self, mission_type: MavMissionType, items: Vec<MISSION_ITEM_INT_DATA>) {
        let Some(i) = store_index(mission_type) else { return };
        let same = self.items[i].len() == items.len()
            && self.items[i].iter().zip(&items).all(|(a, b)| item_bits(a) == item_bits(b));
        if !same {
            self.items[i] = items;
            self.generations[i] += 1;
        }
    }

    /// Empties one store, or all three for MAV_MISSION_TYPE_ALL.
    pub fn clear(&mut self, mission_type: MavMissionType) {
        match store_index(mission_type) {
            Some(_) => self.replace(mission_type, Vec::new()),
            None => {
                for t in [
                    MavMissionType::MAV_MISSION_TYPE_MISSION,
                    MavMissionType::MAV_MISSION_TYPE_FENCE,
                    MavMissionType::MAV_MISSION_TYPE_RALLY,
                ] {
                    self.replace(t, Vec::new());
                }
            }
        }
    }
}
