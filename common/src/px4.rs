//! PX4 SITL's port layout, which the vehicle binds and the ground listens on: instance i
//! (0-based, system id i + 1) binds its GCS link to 18570 + i and pushes it to 14550
//! (QGroundControl), and binds its API link to 14580 + i and pushes it to 14540 + i (MAVSDK,
//! or the ground).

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
    fn instance_ports_add_the_instance_until_the_last_port() {
        assert_eq!(port_of(API_TARGET_BASE_PORT, 0), Some(14540));
        assert_eq!(port_of(API_TARGET_BASE_PORT, 3), Some(14543));
        assert_eq!(port_of(API_BIND_BASE_PORT, 65535 - 14580), Some(65535));
        assert_eq!(port_of(API_BIND_BASE_PORT, 65536 - 14580), None);
    }
}
