//! PX4 SITL's port layout, which the vehicle binds and the ground listens on: instance i
//! (0-based, system id i + 1) binds its GCS link to 18570 + i and pushes it to 14550
//! (QGroundControl), and binds its API link to 14580 + i and pushes it to 14540 + i (MAVSDK,
//! or the ground). PX4's MAV_SYS_ID range bounds the system ids a vehicle takes, and so the
//! vehicles a scenario holds.

use std::ops::RangeInclusive;

/// The lowest system id a vehicle takes (MAV_SYS_ID's minimum).
pub const MIN_VEHICLE_SYSTEM_ID: u8 = 1;
/// The highest system id a vehicle takes (MAV_SYS_ID's maximum in PX4).
pub const MAX_VEHICLE_SYSTEM_ID: u8 = 250;
/// The system ids a vehicle takes: PX4's MAV_SYS_ID range, `1..=250`. The scenario
/// validator, the generator and the vehicle all check against it.
pub const VEHICLE_SYSTEM_IDS: RangeInclusive<u8> = MIN_VEHICLE_SYSTEM_ID..=MAX_VEHICLE_SYSTEM_ID;
/// The most vehicles one scenario or flight holds: one per system id.
pub const MAX_VEHICLES: usize = MAX_VEHICLE_SYSTEM_ID as usize - MIN_VEHICLE_SYSTEM_ID as usize + 1;

/// GCS link of instance 0 binds here; instance i adds i.
pub const GCS_BIND_BASE_PORT: u16 = 18570;
/// Every instance's GCS link pushes here: QGroundControl's port.
pub const GCS_TARGET_PORT: u16 = 14550;
/// API link of instance 0 binds here; instance i adds i. A vehicle alone on its host
/// listens here.
pub const API_BIND_BASE_PORT: u16 = 14580;
/// API link of instance 0 pushes here (MAVSDK's base port); instance i adds i.
pub const API_TARGET_BASE_PORT: u16 = 14540;

/// `base + instance`, or `None` past the last port.
pub fn port_of(base: u16, instance: usize) -> Option<u16> {
    u16::try_from(usize::from(base) + instance).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vehicle_ids_are_px4s_mav_sys_id_range_and_fit_the_port_layout() {
        // PX4's parameter metadata: MAV_SYS_ID min 1, max 250.
        assert_eq!(format!("{VEHICLE_SYSTEM_IDS:?}"), "1..=250");
        assert_eq!(MAX_VEHICLES, VEHICLE_SYSTEM_IDS.count());
        assert!(!VEHICLE_SYSTEM_IDS.contains(&0) && !VEHICLE_SYSTEM_IDS.contains(&251));
        // The last vehicle's ports still exist (instance = id − 1).
        let last_instance = MAX_VEHICLES - 1;
        assert!(port_of(GCS_BIND_BASE_PORT, last_instance).is_some());
        assert!(port_of(API_BIND_BASE_PORT, last_instance).is_some());
    }

    #[test]
    fn instance_ports_add_the_instance_until_the_last_port() {
        assert_eq!(port_of(API_TARGET_BASE_PORT, 0), Some(14540));
        assert_eq!(port_of(API_TARGET_BASE_PORT, 3), Some(14543));
        assert_eq!(port_of(API_BIND_BASE_PORT, 65535 - 14580), Some(65535));
        assert_eq!(port_of(API_BIND_BASE_PORT, 65536 - 14580), None);
    }
}
