//! SET_MODE (11), the message older tools send instead of MAV_CMD_DO_SET_MODE
//! (docs/interop.md item 29).
//!
//! PX4 turns it into a DO_SET_MODE: param1 = base_mode, param2 = the custom mode's main
//! mode, param3 its sub mode (PX4 custom_mode = main << 16 | sub << 24), and answers with
//! the COMMAND_ACK of that DO_SET_MODE. So a base_mode without CUSTOM_MODE_ENABLED is
//! refused as it is for the command, and SAFETY_ARMED is ignored (arming is
//! MAV_CMD_COMPONENT_ARM_DISARM).

#[allow(deprecated)]
use mavlink::dialects::common::SET_MODE_DATA;

/// DO_SET_MODE's (param1, param2, param3) for a SET_MODE.
// SET_MODE is deprecated upstream in favour of DO_SET_MODE, yet tools still send it.
#[allow(deprecated)]
pub fn as_do_set_mode(m: &SET_MODE_DATA) -> (f32, f32, f32) {
    let main = (m.custom_mode >> 16) & 0xFF;
    let sub = m.custom_mode >> 24;
    (f32::from(m.base_mode.bits()), main as f32, sub as f32)
}

#[cfg(test)]
#[allow(deprecated)]
mod tests {
    use super::*;
    use mavlink::dialects::common::MavModeFlag;

    #[test]
    fn custom_mode_splits_into_main_and_sub() {
        // AUTO.LOITER: main 4, sub 3 → 4·2^16 + 3·2^24 = 50593792 (docs/interop.md item 11).
        let loiter = SET_MODE_DATA {
            custom_mode: 50_593_792,
            target_system: 1,
            base_mode: MavModeFlag::from_bits_retain(129),
        };
        assert_eq!(as_do_set_mode(&loiter), (129.0, 4.0, 3.0));
        // OFFBOARD: main 6, no sub; the reserved low 16 bits do not leak into either.
        let offboard = SET_MODE_DATA {
            custom_mode: 393_216 | 0xFFFF,
            target_system: 1,
            base_mode: MavModeFlag::empty(),
        };
        assert_eq!(as_do_set_mode(&offboard), (0.0, 6.0, 0.0));
    }
}
