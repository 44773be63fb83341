//! Whether a message is for us (docs/interop.md item 6): MAVSDK and QGC send every command to
//! every vehicle on a port, so a vehicle must drop what names another system or component.
//! 0 is the broadcast address in both fields.

use mavlink::Message;
use mavlink::dialects::common::MavMessage;

use super::command::Command;

/// Our MAVLink address.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Address {
    pub system_id: u8,
    pub component_id: u8,
}

impl Address {
    pub const fn new(system_id: u8, component_id: u8) -> Self {
        Address { system_id, component_id }
    }

    /// Should system S component C handle a message sent to (target_system, target_component)?
    pub const fn accepts(self, target_system: u8, target_component: u8) -> bool {
        (target_system == 0 || target_system == self.system_id)
            && (target_component == 0 || target_component == self.component_id)
    }

    /// For decoded messages; ones without target fields (telemetry, HEARTBEAT) are for
    /// everyone.
    pub fn accepts_message(self, message: &MavMessage) -> bool {
        self.accepts(message.target_system_id().unwrap_or(0), message.target_component_id().unwrap_or(0))
    }

    pub fn accepts_command(self, command: &Command) -> bool {
        self.accepts(command.target_system(), command.target_component())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{HEARTBEAT_DATA, PARAM_REQUEST_LIST_DATA};

    #[test]
    fn target_table() {
        let us = Address::new(2, 1);
        // (target_system, target_component, handled?)
        let table = [
            (0, 0, true),
            (2, 0, true),
            (0, 1, true),
            (2, 1, true),
            (1, 0, false),
            (3, 1, false),
            (2, 190, false),
            (0, 190, false),
            (255, 1, false),
            (1, 190, false),
        ];
        for (ts, tc, want) in table {
            assert_eq!(us.accepts(ts, tc), want, "target ({ts}, {tc})");
        }
    }

    #[test]
    fn messages_and_commands() {
        let us = Address::new(2, 1);
        let req = |target_system| {
            MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA { target_system, target_component: 1 })
        };
        assert!(us.accepts_message(&req(2)));
        assert!(!us.accepts_message(&req(1)));
        assert!(us.accepts_message(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())));
        let cmd = |target_system, target_component| {
            Command::Long(super::super::command::CommandLong {
                target_system,
                target_component,
                command: 400,
                confirmation: 0,
                params: [0.0; 7],
            })
        };
        assert!(us.accepts_command(&cmd(0, 0)));
        assert!(!us.accepts_command(&cmd(1, 1)));
    }
}
