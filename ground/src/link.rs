//! The ground's MAVLink, sans-IO: a vehicle's frames read into [`VehicleMessage`]s (in the
//! scenario's ENU frame, converted here at the boundary), and the frames the ground sends
//! built from ENU values. No sockets, no clocks: `ground fly`, `ground land` and the tests
//! share it.

use mavlink::dialects::common::{
    MavFrame, MavLandedState, MavMessage, MavModeFlag, MavParamType, PARAM_REQUEST_READ_DATA, PARAM_SET_DATA,
    PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA, TIMESYNC_DATA,
};
use mavlink::types::CharArray;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rendezvous_common::frames::{self, GeoOrigin};
use rendezvous_common::proto::command::{CommandAck, CommandLong};
use rendezvous_common::proto::encode::RawMessage;
use rendezvous_common::proto::mask::masks;
use rendezvous_common::proto::wire::Frame;

pub use rendezvous_common::proto::build::gcs_heartbeat;

use crate::mission::flight::SetpointEnu;

/// The ground's MAVLink identity (QGroundControl's and MAVSDK's).
pub const GROUND_SYSTEM_ID: u8 = 255;
pub const GROUND_COMPONENT_ID: u8 = 190;
/// The component id of a vehicle's autopilot, the only component the ground talks to.
pub const AUTOPILOT_COMPONENT_ID: u8 = 1;

/// What one frame from a vehicle's autopilot says, as far as the ground cares.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VehicleMessage {
    /// COMMAND_ACK. `result` is MAV_RESULT as a number.
    Ack { command: u16, result: u8 },
    /// HEARTBEAT: PX4's custom mode and the armed flag.
    Heartbeat { custom_mode: u32, armed: bool },
    /// LOCAL_POSITION_NED in ENU, in the vehicle's own local frame (see
    /// [`VehicleMessage::Origin`]), stamped with the vehicle's `time_boot_ms`. [s], [m], [m/s]
    Position { vehicle_time_s: f64, position_m: Vector3<f64>, velocity_mps: Vector3<f64> },
    /// ATTITUDE_QUATERNION as the body's (FLU) attitude in ENU; finite only.
    Attitude(UnitQuaternion<f64>),
    /// The vehicle's reply to one of the ground's TIMESYNC requests: the request's ground
    /// time (`ts1`) and the vehicle's time when it answered (`tc1`). [s]
    TimesyncReply { sent_s: f64, vehicle_s: f64 },
    /// EXTENDED_SYS_STATE: whether the land detector has it on the ground.
    LandedState { on_ground: bool },
    /// PARAM_VALUE of a REAL32 or an INT32 parameter (PX4's encoding: INT32 bytewise), its
    /// value as a number; `integer` tells which. Other types are not read.
    ParamValue { name: CharArray<16>, value: f64, integer: bool },
    /// GPS_GLOBAL_ORIGIN: where the vehicle's local frame starts; plausible points only.
    Origin(GeoOrigin),
}

impl VehicleMessage {
    /// A [`VehicleMessage::ParamValue`]'s name, if it is valid UTF-8.
    pub fn param_name(name: &CharArray<16>) -> Option<&str> {
        name.to_str().ok().filter(|n| !n.is_empty())
    }
}

/// Whether `frame` comes from the autopilot of vehicle `system_id`: a link may also hear
/// other systems (PX4's instance 10 pushes its API link to 14550, where GCS links push).
pub fn from_autopilot(frame: &Frame, system_id: u8) -> bool {
    frame.system_id == system_id && frame.component_id == AUTOPILOT_COMPONENT_ID
}

/// Reads one frame; `None` for the messages the ground does not use, and for TIMESYNC
/// requests and replies meant for someone else.
pub fn read(frame: &Frame) -> Option<VehicleMessage> {
    if let Some(ack) = CommandAck::from_frame(frame) {
        return Some(VehicleMessage::Ack { command: ack.command, result: ack.result });
    }
    match frame.message.as_ref()? {
        MavMessage::HEARTBEAT(h) => Some(VehicleMessage::Heartbeat {
            custom_mode: h.custom_mode,
            armed: h.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
        }),
        MavMessage::LOCAL_POSITION_NED(p) => Some(VehicleMessage::Position {
            vehicle_time_s: f64::from(p.time_boot_ms) / 1000.0,
            position_m: frames::ned_to_enu(&Vector3::new(p.x, p.y, p.z).cast::<f64>()),
            velocity_mps: frames::ned_to_enu(&Vector3::new(p.vx, p.vy, p.vz).cast::<f64>()),
        }),
        MavMessage::ATTITUDE_QUATERNION(q) => {
            let q_ned_frd =
                UnitQuaternion::from_quaternion(Quaternion::new(q.q1, q.q2, q.q3, q.q4).cast::<f64>());
            q_ned_frd
                .coords
                .iter()
                .all(|c| c.is_finite())
                .then(|| VehicleMessage::Attitude(frames::attitude_ned_frd_to_enu_flu(&q_ned_frd)))
        }
        // A reply (tc1 ≠ 0) addressed to us or, from older PX4, to all.
        MavMessage::TIMESYNC(t)
            if t.tc1 != 0
                && matches!(
                    (t.target_system, t.target_component),
                    (0, 0) | (GROUND_SYSTEM_ID, GROUND_COMPONENT_ID)
                ) =>
        {
            Some(VehicleMessage::TimesyncReply {
                sent_s: t.ts1 as f64 * 1e-9,
                vehicle_s: t.tc1 as f64 * 1e-9,
            })
        }
        MavMessage::EXTENDED_SYS_STATE(s) => Some(VehicleMessage::LandedState {
            on_ground: s.landed_state == MavLandedState::MAV_LANDED_STATE_ON_GROUND,
        }),
        MavMessage::GPS_GLOBAL_ORIGIN(o) => {
            let origin = GeoOrigin::from_wire(o.latitude, o.longitude, o.altitude);
            origin.is_plausible().then_some(VehicleMessage::Origin(origin))
        }
        MavMessage::PARAM_VALUE(p) => {
            let (value, integer) = match p.param_type {
                MavParamType::MAV_PARAM_TYPE_REAL32 => (f64::from(p.param_value), false),
                MavParamType::MAV_PARAM_TYPE_INT32 => (f64::from(p.param_value.to_bits() as i32), true),
                _ => return None,
            };
            value.is_finite().then_some(VehicleMessage::ParamValue { name: p.param_id, value, integer })
        }
        _ => None,
    }
}

/// A TIMESYNC request (tc1 = 0) stamped with the ground clock, as MAVSDK sends one, but
/// addressed to one vehicle. [ns]
pub fn timesync_request(target: u8, sent_ns: i64) -> MavMessage {
    MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: 0,
        ts1: sent_ns,
        target_system: target,
        target_component: AUTOPILOT_COMPONENT_ID,
    })
}

/// PARAM_REQUEST_READ of one parameter by name (`param_index` −1).
pub fn param_request_read(target: u8, name: &str) -> MavMessage {
    MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: target,
        target_component: AUTOPILOT_COMPONENT_ID,
        param_id: name.into(),
    })
}

/// PARAM_SET of one parameter: an INT32 bytewise (PX4's encoding), a REAL32 as a float32.
pub fn param_set(target: u8, name: &str, value: f64, integer: bool) -> MavMessage {
    let (param_value, param_type) = if integer {
        (f32::from_bits(value as i32 as u32), MavParamType::MAV_PARAM_TYPE_INT32)
    } else {
        (value as f32, MavParamType::MAV_PARAM_TYPE_REAL32)
    };
    MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value,
        target_system: target,
        target_component: AUTOPILOT_COMPONENT_ID,
        param_id: name.into(),
        param_type,
    })
}

/// COMMAND_LONG to a vehicle's autopilot, as raw bytes: the command is a plain number, so
/// commands the mavlink crate's enum lacks go out too.
pub fn command(target: u8, command: u16, confirmation: u8, params: [f32; 7]) -> RawMessage {
    CommandLong {
        target_system: target,
        target_component: AUTOPILOT_COMPONENT_ID,
        command,
        confirmation,
        params,
    }
    .to_raw()
}

/// MAV_CMD_REQUEST_MESSAGE.
pub const CMD_REQUEST_MESSAGE: u16 = 512;
/// GPS_GLOBAL_ORIGIN's message id.
pub const GPS_GLOBAL_ORIGIN_ID: u32 = 49;

/// MAV_CMD_SET_MESSAGE_INTERVAL.
pub const CMD_SET_MESSAGE_INTERVAL: u16 = 511;

/// Streams PX4 sends an API ("onboard") link that the ground never reads: SYSTEM_TIME,
/// HIGHRES_IMU, ALTITUDE, ESTIMATOR_STATUS, VIBRATION and ODOMETRY, about 90 messages/s per
/// vehicle to receive, decode and drop. Rates are per link, so stopping them on the ground's
/// link leaves every other client's.
pub const UNREAD_STREAMS: [u32; 6] = [2, 105, 141, 230, 241, 331];

/// SET_MESSAGE_INTERVAL −1 (off) for one message id.
pub fn stop_stream(target: u8, message_id: u32) -> RawMessage {
    command(target, CMD_SET_MESSAGE_INTERVAL, 0, [message_id as f32, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
}

/// REQUEST_MESSAGE of GPS_GLOBAL_ORIGIN, the vehicle's local origin.
pub fn request_origin(target: u8) -> RawMessage {
    command(target, CMD_REQUEST_MESSAGE, 0, [GPS_GLOBAL_ORIGIN_ID as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
}

/// SET_POSITION_TARGET_LOCAL_NED with position, velocity, acceleration and yaw (yaw rate
/// ignored), converted from ENU. The position must already be in the vehicle's local frame.
pub fn setpoint(target: u8, time_boot_ms: u32, setpoint: &SetpointEnu) -> MavMessage {
    let p = frames::enu_to_ned(&setpoint.position_m).cast::<f32>();
    let v = frames::enu_to_ned(&setpoint.velocity_mps).cast::<f32>();
    let a = frames::enu_to_ned(&setpoint.acceleration_mps2).cast::<f32>();
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        x: p.x,
        y: p.y,
        z: p.z,
        vx: v.x,
        vy: v.y,
        vz: v.z,
        afx: a.x,
        afy: a.y,
        afz: a.z,
        yaw: frames::yaw_enu_to_ned(setpoint.yaw_rad) as f32,
        yaw_rate: 0.0,
        type_mask: PositionTargetTypemask::from_bits_retain(masks::POS_VEL_ACC_YAW),
        target_system: target,
        target_component: AUTOPILOT_COMPONENT_ID,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{
        ATTITUDE_QUATERNION_DATA, EXTENDED_SYS_STATE_DATA, LOCAL_POSITION_NED_DATA, MavVtolState,
    };
    use rendezvous_common::proto::encode::Encoder;
    use rendezvous_common::proto::wire::decode_datagram;

    /// The message as a vehicle would send it, decoded as the ground's link decodes it.
    fn heard(message: &impl rendezvous_common::proto::encode::Outgoing, system_id: u8) -> Frame {
        let bytes = Encoder::new(system_id, AUTOPILOT_COMPONENT_ID).encode(0, message).unwrap();
        let mut frames = decode_datagram(&bytes).frames;
        assert_eq!(frames.len(), 1);
        frames.remove(0)
    }

    #[test]
    fn a_position_is_read_in_enu_on_the_vehicles_clock() {
        let frame = heard(
            &MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: 12_345,
                x: 1.0,
                y: 2.0,
                z: -3.0,
                vx: 0.1,
                vy: 0.2,
                vz: -0.3,
            }),
            7,
        );
        assert!(from_autopilot(&frame, 7) && !from_autopilot(&frame, 8));
        // NED (north 1, east 2, down −3) is ENU (east 2, north 1, up 3).
        assert_eq!(
            read(&frame),
            Some(VehicleMessage::Position {
                vehicle_time_s: 12.345,
                position_m: Vector3::new(2.0, 1.0, 3.0),
                velocity_mps: Vector3::new(0.2, 0.1, 0.3).map(|c: f64| (c as f32) as f64),
            })
        );
    }

    #[test]
    fn acks_heartbeats_and_landed_states_are_read() {
        let ack =
            CommandAck::to_sender(21, mavlink::dialects::common::MavResult::MAV_RESULT_DENIED, 255, 190);
        assert_eq!(read(&heard(&ack.to_raw(), 1)), Some(VehicleMessage::Ack { command: 21, result: 2 }));
        let heartbeat = rendezvous_common::proto::build::vehicle_heartbeat(
            rendezvous_common::proto::Px4Mode::Offboard,
            true,
        );
        assert_eq!(
            read(&heard(&heartbeat, 1)),
            Some(VehicleMessage::Heartbeat {
                custom_mode: rendezvous_common::proto::Px4Mode::Offboard.custom_mode(),
                armed: true
            })
        );
        let landed = MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
            vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
            landed_state: MavLandedState::MAV_LANDED_STATE_ON_GROUND,
        });
        assert_eq!(read(&heard(&landed, 1)), Some(VehicleMessage::LandedState { on_ground: true }));
    }

    #[test]
    fn only_timesync_replies_meant_for_the_ground_are_read() {
        let reply = |tc1, target_system, target_component| {
            MavMessage::TIMESYNC(TIMESYNC_DATA { tc1, ts1: 2_000_000_000, target_system, target_component })
        };
        let ours = VehicleMessage::TimesyncReply { sent_s: 2.0, vehicle_s: 1.5 };
        assert_eq!(read(&heard(&reply(1_500_000_000, 255, 190), 1)), Some(ours));
        assert_eq!(read(&heard(&reply(1_500_000_000, 0, 0), 1)), Some(ours), "older PX4 answers all");
        assert_eq!(read(&heard(&reply(1_500_000_000, 254, 190), 1)), None, "another GCS's");
        assert_eq!(read(&heard(&reply(0, 255, 190), 1)), None, "a request, not a reply");
    }

    #[test]
    fn param_values_are_read_by_type_and_requests_built_by_name() {
        use mavlink::dialects::common::PARAM_VALUE_DATA;
        let value = |name: &str, param_value: f32, param_type| {
            MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
                param_value,
                param_count: 27,
                param_index: 3,
                param_id: name.into(),
                param_type,
            })
        };
        let Some(VehicleMessage::ParamValue { name, value: v, integer }) =
            read(&heard(&value("MPC_Z_VEL_MAX_UP", 0.25, MavParamType::MAV_PARAM_TYPE_REAL32), 1))
        else {
            panic!("not read")
        };
        assert_eq!((VehicleMessage::param_name(&name), v, integer), (Some("MPC_Z_VEL_MAX_UP"), 0.25, false));
        // INT32 bytewise: 4 is the bit pattern 0x00000004, not 4.0.
        let int = value("COM_OBL_RC_ACT", f32::from_bits(4), MavParamType::MAV_PARAM_TYPE_INT32);
        assert!(matches!(
            read(&heard(&int, 1)),
            Some(VehicleMessage::ParamValue { value: 4.0, integer: true, .. })
        ));
        let nan = value("MPC_ACC_HOR", f32::NAN, MavParamType::MAV_PARAM_TYPE_REAL32);
        assert_eq!(read(&heard(&nan, 1)), None, "a non-finite value is dropped");
        let other = value("X", 1.0, MavParamType::MAV_PARAM_TYPE_UINT8);
        assert_eq!(read(&heard(&other, 1)), None);

        let MavMessage::PARAM_REQUEST_READ(r) = param_request_read(2, "MPC_ACC_HOR") else { unreachable!() };
        assert_eq!((r.param_index, r.target_system, r.target_component), (-1, 2, 1));
        assert_eq!(r.param_id.to_str(), Ok("MPC_ACC_HOR"));
        let MavMessage::PARAM_SET(set) = param_set(2, "COM_OBL_RC_ACT", 4.0, true) else { unreachable!() };
        assert_eq!((set.param_value.to_bits(), set.param_type), (4, MavParamType::MAV_PARAM_TYPE_INT32));
        let MavMessage::PARAM_SET(set) = param_set(2, "MPC_Z_VEL_MAX_UP", 0.25, false) else {
            unreachable!()
        };
        assert_eq!((set.param_value, set.param_type), (0.25, MavParamType::MAV_PARAM_TYPE_REAL32));
    }

    #[test]
    fn a_gps_global_origin_is_read_at_its_resolution_and_requested_by_id() {
        let origin = |latitude, altitude| {
            MavMessage::GPS_GLOBAL_ORIGIN(mavlink::dialects::common::GPS_GLOBAL_ORIGIN_DATA {
                latitude,
                longitude: 85_455_940,
                altitude,
                time_usec: 0,
            })
        };
        // 1e-7 deg and mm on the wire.
        let want = GeoOrigin { latitude_deg: 47.397_742_1, longitude_deg: 8.545_594, altitude_m: 488.5 };
        let Some(VehicleMessage::Origin(o)) = read(&heard(&origin(473_977_421, 488_500), 1)) else {
            panic!()
        };
        assert!(
            (o.latitude_deg - want.latitude_deg).abs() < 1e-12
                && (o.longitude_deg - want.longitude_deg).abs() < 1e-12
        );
        assert_eq!(o.altitude_m, want.altitude_m);
        assert_eq!(read(&heard(&origin(910_000_000, 0), 1)), None, "91° is no place");
        let frame = heard(&request_origin(3), GROUND_SYSTEM_ID);
        let parsed = rendezvous_common::proto::Command::from_frame(&frame).unwrap();
        assert_eq!((parsed.command(), parsed.target_system(), parsed.params_1_to_4()[0]), (512, 3, 49.0));
    }

    #[test]
    fn a_non_finite_attitude_is_dropped() {
        let q = |q1| {
            MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                q1,
                q2: 0.0,
                q3: 0.0,
                q4: 0.0,
                ..Default::default()
            })
        };
        assert!(matches!(read(&heard(&q(1.0), 1)), Some(VehicleMessage::Attitude(_))));
        assert_eq!(read(&heard(&q(f32::NAN), 1)), None);
    }

    #[test]
    fn a_setpoint_goes_out_in_ned_with_the_full_mask() {
        let sp = SetpointEnu {
            position_m: Vector3::new(1.0, 2.0, 3.0),
            velocity_mps: Vector3::new(0.5, 0.0, -0.5),
            acceleration_mps2: Vector3::new(0.0, 0.25, 0.0),
            yaw_rad: std::f64::consts::FRAC_PI_2,
        };
        let MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) = setpoint(3, 1_000, &sp) else { unreachable!() };
        assert_eq!((m.x, m.y, m.z), (2.0, 1.0, -3.0));
        assert_eq!((m.vx, m.vy, m.vz), (0.0, 0.5, 0.5));
        assert_eq!((m.afx, m.afy, m.afz), (0.25, 0.0, 0.0));
        // Facing north in ENU (π/2) is yaw 0 in NED.
        assert!(m.yaw.abs() < 1e-7);
        assert_eq!(m.type_mask.bits(), masks::POS_VEL_ACC_YAW);
        assert_eq!(
            (m.target_system, m.target_component, m.coordinate_frame),
            (3, 1, MavFrame::MAV_FRAME_LOCAL_NED)
        );
        // The vehicle's own reading of the mask agrees: every group used.
        let use_ = rendezvous_common::proto::classify_mask(m.type_mask.bits()).unwrap();
        assert_eq!(use_.type_mask(), masks::POS_VEL_ACC_YAW);
    }

    #[test]
    fn a_command_is_a_command_long_to_the_autopilot() {
        let raw = command(4, 400, 2, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let frame = heard(&raw, GROUND_SYSTEM_ID);
        let parsed = rendezvous_common::proto::Command::from_frame(&frame).unwrap();
        assert_eq!(
            (parsed.command(), parsed.target_system(), parsed.target_component(), parsed.confirmation()),
            (400, 4, 1, 2)
        );
        assert_eq!(parsed.params_1_to_4(), [1.0, 0.0, 0.0, 0.0]);
    }
}
