//! Missions, geofences and rally points as the MAVLink mission protocol moves them
//! (docs/interop.md item 23): [`protocol`] is the transfer state machine, [`store`] what an
//! item must be to be kept and the three stores (MAV_MISSION_TYPE_MISSION, _FENCE, _RALLY)
//! of MISSION_ITEM_INT. Pure and clock-free; the sim routes MISSION_* messages here.

pub mod protocol;
pub mod raw;
pub mod store;

pub use protocol::{MissionNotice, MissionOutput, MissionProtocol, PROTOCOL_TIMEOUT, Partner, RETRY_TIMEOUT};
pub use store::{FENCE_CAPACITY, ItemError, MISSION_CAPACITY, RALLY_CAPACITY};
