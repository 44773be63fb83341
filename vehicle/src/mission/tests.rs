//! The mission protocol's paths, message by message, with the clock passed in.

use super::*;
use mavlink::dialects::common::{
    MISSION_CLEAR_ALL_DATA, MISSION_REQUEST_LIST_DATA, MavCmd, MavFrame, MavMissionResult::*,
    MavMissionType::*,
};

const GCS: Partner = (255, 190);
const OTHER: Partner = (254, 1);

fn at_ms(ms: u64) -> SimTime {
    SimTime::ZERO + SimDuration::from_millis(ms)
}

fn waypoint(seq: u16, lat_deg: f64, lon_deg: f64, alt_m: f32) -> MISSION_ITEM_INT_DATA {
    MISSION_ITEM_INT_DATA {
        param1: 0.0,
        param2: 1.0,
        param3: 0.0,
        param4: f32::NAN,
        x: (lat_deg * 1e7).round() as i32,
        y: (lon_deg * 1e7).round() as i32,
        z: alt_m,
        seq,
        command: MavCmd::MAV_CMD_NAV_WAYPOINT,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        current: 0,
        autocontinue: 1,
        mission_type: MAV_MISSION_TYPE_MISSION,
    }
}

fn mission(n: u16) -> Vec<MISSION_ITEM_INT_DATA> {
    (0..n).map(|i| waypoint(i, 47.3977 + f64::from(i) * 1e-4, 8.5456, 10.0 + f32::from(i))).collect()
}

fn fence_vertex(seq: u16, command: MavCmd, param1: f32, lat_deg: f64, lon_deg: f64) -> MISSION_ITEM_INT_DATA {
    MISSION_ITEM_INT_DATA {
        param1,
        param2: 0.0,
        param4: 0.0,
        command,
        mission_type: MAV_MISSION_TYPE_FENCE,
        ..waypoint(seq, lat_deg, lon_deg, 0.0)
    }
}

fn count(mission_type: MavMissionType, n: u16) -> MavMessage {
    MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: n,
        target_system: 1,
        target_component: 1,
        mission_type,
        opaque_id: 0,
    })
}

fn request_list(mission_type: MavMissionType) -> MavMessage {
    MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
        mission_type,
    })
}

fn request_int(mission_type: MavMissionType, seq: u16) -> MavMessage {
    MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
        seq,
        target_system: 1,
        target_component: 1,
        mission_type,
    })
}

fn client_ack(mission_type: MavMissionType, result: MavMissionResult) -> MavMessage {
    MavMessage::MISSION_ACK(MISSION_ACK_DATA {
        target_system: 1,
        target_component: 1,
        mavtype: result,
        mission_type,
        opaque_id: 0,
    })
}

fn clear(mission_type: MavMissionType) -> MavMessage {
    MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
        target_system: 1,
        target_component: 1,
        mission_type,
    })
}

/// The one reply, which must be a MISSION_ACK: (result, type, target, opaque_id).
fn the_ack(out: &MissionOutput) -> (MavMissionResult, MavMissionType, Partner, u32) {
    match out.replies.as_slice() {
        [MavMessage::MISSION_ACK(a)] => {
            (a.mavtype, a.mission_type, (a.target_system, a.target_component), a.opaque_id)
        }
        other => panic!("want one MISSION_ACK, got {other:?}"),
    }
}

/// The one reply, which must be a MISSION_REQUEST_INT: (seq, type, target).
fn the_request_int(out: &MissionOutput) -> (u16, MavMissionType, Partner) {
    match out.replies.as_slice() {
        [MavMessage::MISSION_REQUEST_INT(r)] => {
            (r.seq, r.mission_type, (r.target_system, r.target_component))
        }
        other => panic!("want one MISSION_REQUEST_INT, got {other:?}"),
    }
}

/// Uploads `items` the way a well-behaved client does, returning the final output.
fn upload(
    p: &mut MissionProtocol,
    from: Partner,
    mission_type: MavMissionType,
    items: &[MISSION_ITEM_INT_DATA],
) -> MissionOutput {
    let mut out = p.handle(at_ms(0), from, &count(mission_type, items.len() as u16));
    for (i, item) in items.iter().enumerate() {
        assert_eq!(the_request_int(&out), (i as u16, mission_type, from));
        out = p.handle(at_ms(10 * i as u64), from, &MavMessage::MISSION_ITEM_INT(item.clone()));
    }
    out
}

#[test]
fn an_upload_is_requested_item_by_item_and_accepted() {
    let mut p = MissionProtocol::new();
    let items = mission(4);
    let out = upload(&mut p, GCS, MAV_MISSION_TYPE_MISSION, &items);
    let (result, t, to, opaque_id) = the_ack(&out);
    assert_eq!((result, t, to), (MAV_MISSION_ACCEPTED, MAV_MISSION_TYPE_MISSION, GCS));
    assert_ne!(opaque_id, 0, "a checksum of the plan, as PX4 sends");
    let stored = p.items(MAV_MISSION_TYPE_MISSION);
    assert_eq!(stored.len(), 4);
    for (s, sent) in stored.iter().zip(&items) {
        assert_eq!(
            (s.seq, s.x, s.y, s.z, s.command, s.frame),
            (sent.seq, sent.x, sent.y, sent.z, sent.command, sent.frame)
        );
    }
    assert_eq!(p.generation(MAV_MISSION_TYPE_MISSION), 1);
    assert_eq!(p.generation(MAV_MISSION_TYPE_FENCE), 0);
    assert!(!p.busy());
}

#[test]
fn the_same_plan_again_is_no_change_and_keeps_its_opaque_id() {
    let mut p = MissionProtocol::new();
    let first = the_ack(&upload(&mut p, GCS, MAV_MISSION_TYPE_MISSION, &mission(3))).3;
    let again = the_ack(&upload(&mut p, GCS, MAV_MISSION_TYPE_MISSION, &mission(3))).3;
    assert_eq!(first, again);
    assert_eq!(p.generation(MAV_MISSION_TYPE_MISSION), 1);
    let other = the_ack(&upload(&mut p, GCS, MAV_MISSION_TYPE_MISSION, &mission(2))).3;
    assert_ne!(other, first);
    assert_eq!(p.generation(MAV_MISSION_TYPE_MISSION), 2);
}

#[test]
fn a_lost_request_is_sent_again_every_retry_timeout_then_the_transfer_is_abandoned() {
    let mut p = MissionProtocol::new();
    p.handle(at_ms(0), GCS, &count(MAV_MISSION_TYPE_MISSION, 2));
    assert!(p.poll(at_ms(500)).replies.is_empty(), "not before the timeout");
    let retry = p.poll(at_ms(501));
    assert_eq!(the_request_int(&retry), (0, MAV_MISSION_TYPE_MISSION, GCS));
    assert!(p.poll(at_ms(900)).replies.is_empty(), "the timer restarts at each request");
    assert_eq!(the_request_int(&p.poll(at_ms(1002))).0, 0);
    // Item 0 arrives: now item 1 is the one retried.
    p.handle(at_ms(1100), GCS, &MavMessage::MISSION_ITEM_INT(mission(2)[0].clone()));
    assert_eq!(the_request_int(&p.poll(at_ms(1601))).0, 1);
    // Silence for PROTOCOL_TIMEOUT after the last item heard: given up, with a notice.
    let mut retries = 0;
    let mut t = 1601;
    while p.busy() {
        t += 10;
        let out = p.poll(at_ms(t));
        retries += out.replies.len();
        if !p.busy() {
            assert!(out.replies.is_empty());
            assert_eq!(out.notices.len(), 1, "{out:?}");
        }
    }
    assert_eq!(t, 1100 + 5_000 + 1, "the first 10 ms step more than 5 s after the last message heard");
    // Every 510 ms at this 10 ms step (the timeout is strict): 2.11, 2.62, ... 5.68 s.
    assert_eq!(retries, 8);
    assert!(p.items(MAV_MISSION_TYPE_MISSION).is_empty(), "nothing stored");
}

#[test]
fn a_repeated_count_before_the_first_item_is_answered_with_the_request_again() {
    let mut p = MissionProtocol::new();
    p.handle(at_ms(0), GCS, &count(MAV_MISSION_TYPE_MISSION, 2));
    let again = p.handle(at_ms(300), GCS, &count(MAV_MISSION_TYPE_MISSION, 2));
    assert_eq!(the_request_int(&again).0, 0);
    p.handle(at_ms(400), GCS, &MavMessage::MISSION_ITEM_INT(mission(2)[0].clone()));
    let busy = p.handle(at_ms(500), GCS, &count(MAV_MISSION_TYPE_MISSION, 2));
    assert_eq!(the_ack(&busy).0, MAV_MISSION_ERROR, "mid-upload, as PX4");
}

#[test]
fn a_second_client_is_refused_while_a_transfer_runs() {
    let mut p = MissionProtocol::new();
    p.handle(at_ms(0), GCS, &count(MAV_MISSION_TYPE_MISSION, 2));
    let out = p.handle(at_ms(10), OTHER, &count(MAV_MISSION_TYPE_FENCE, 1));
    assert_eq!(the_ack(&out), (MAV_MISSION_ERROR, MAV_MISSION_TYPE_FENCE, OTHER, 0));
    assert_eq!(out.notices.len(), 1);
    let out = p.handle(at_ms(20), OTHER, &MavMessage::MISSION_ITEM_INT(mission(1)[0].clone()));
    assert_eq!(the_ack(&out).0, MAV_MISSION_ERROR);
    let out = p.handle(at_ms(30), OTHER, &request_list(MAV_MISSION_TYPE_MISSION));
    assert!(out.replies.is_empty(), "a download request is ignored, as PX4 does");
    assert_eq!(out.notices.len(), 1);
    let out = p.handle(at_ms(40), OTHER, &clear(MAV_MISSION_TYPE_ALL));
    assert!(out.replies.is_empty());
    // The first client's upload is unharmed.
    let items = mission(2);
    p.handle(at_ms(50), GCS, &MavMessage::MISSION_ITEM_INT(items[0].clone()));
    let done = p.handle(at_ms(60), GCS, &MavMessage::MISSION_ITEM_INT(items[1].clone()));
    assert_eq!(the_ack(&done).0, MAV_MISSION_ACCEPTED);
    // And during a download, an upload from anyone is refused.
    p.handle(at_ms(70), GCS, &request_list(MAV_MISSION_TYPE_MISSION));
    assert_eq!(
        the_ack(&p.handle(at_ms(80), OTHER, &count(MAV_MISSION_TYPE_MISSION, 1))).0,
        MAV_MISSION_ERROR
    );
}

#[test]
fn above_capacity_is_no_space_and_zero_clears() {
    let mut p = MissionProtocol::new();
    for (t, cap) in
        [(MAV_MISSION_TYPE_MISSION, 500), (MAV_MISSION_TYPE_FENCE, 64), (MAV_MISSION_TYPE_RALLY, 32)]
    {
        let out = p.handle(at_ms(0), GCS, &count(t, cap + 1));
        assert_eq!(the_ack(&out).0, MAV_MISSION_NO_SPACE, "{t:?}");
        assert!(!p.busy());
    }
    assert_eq!(
        the_ack(&p.handle(at_ms(0), GCS, &count(MAV_MISSION_TYPE_MISSION, u16::MAX))).0,
        MAV_MISSION_NO_SPACE
    );
    assert_eq!(the_ack(&p.handle(at_ms(0), GCS, &count(MAV_MISSION_TYPE_ALL, 3))).0, MAV_MISSION_INVALID);
    upload(&mut p, GCS, MAV_MISSION_TYPE_MISSION, &mission(2));
    let out = p.handle(at_ms(0), GCS, &count(MAV_MISSION_TYPE_MISSION, 0));
    assert_eq!(the_ack(&out).0, MAV_MISSION_ACCEPTED);
    assert!(p.items(MAV_MISSION_TYPE_MISSION).is_empty());
    assert_eq!(p.generation(MAV_MISSION_TYPE_MISSION), 2);
}

#[test]
fn an_out_of_order_item_is_invalid_sequence_and_the_transfer_goes_on() {
    let mut p = MissionProtocol::new();
    let items = mission(3);
    p.handle(at_ms(0), GCS, &count(MAV_MISSION_TYPE_MISSION, 3));
    let out = p.handle(at_ms(10), GCS, &MavMessage::MISSION_ITEM_INT(items[2].clone()));
    match out.replies.as_slice() {
        [MavMessage::MISSION_ACK(a), MavMessage::MISSION_REQUEST_INT(r)] => {
            assert_eq!((a.mavtype, r.seq), (MAV_MISSION_INVALID_SEQUENCE, 0));
        }
        other => panic!("{other:?}"),
    }
    p.handle(at_ms(20), GCS, &MavMessage::MISSION_ITEM_INT(items[0].clone()));
    // A duplicate of the item just taken: only the request for the next one again.
    let dup = p.handle(at_ms(30), GCS, &MavMessage::MISSION_ITEM_INT(items[0].clone()));
    assert_eq!(the_request_int(&dup).0, 1);
    // seq 65535 is simply out of order.
    let wild = MISSION_ITEM_INT_DATA { seq: u16::MAX, ..items[1].clone() };
    assert_eq!(p.handle(at_ms(40), GCS, &MavMessage::MISSION_ITEM_INT(wild)).replies.len(), 2);
    p.handle(at_ms(50), GCS, &MavMessage::MISSION_ITEM_INT(items[1].clone()));
    let done = p.handle(at_ms(60), GCS, &MavMessage::MISSION_ITEM_INT(items[2].clone()));
    assert_eq!(the_ack(&done).0, MAV_MISSION_ACCEPTED);
    assert_eq!(p.items(MAV_MISSION_TYPE_MISSION).len(), 3);
}

/// Uploads a good plan, then one whose item `bad_at` is `bad`: the answer, and the store
/// must still be the good plan.
fn refused(bad_at: usize, bad: MISSION_ITEM_INT_DATA) -> MavMissionResult {
    let mut p = MissionProtocol::new();
    let good = mission(3);
    upload(&mut p, GCS, MAV_MISSION_TYPE_MISSION, &good);
    let mut plan = mission(3);
    plan[bad_at] = bad;
    let out = upload(&mut p, GCS, MAV_MISSION_TYPE_MISSION, &plan[..=bad_at]);
    assert!(!p.busy(), "a refused item ends the transfer");
    assert_eq!(out.notices.len(), 1, "{out:?}");
    assert_eq!(p.items(MAV_MISSION_TYPE_MISSION).len(), 3, "the previous plan is kept");
    assert_eq!(p.items(MAV_MISSION_TYPE_MISSION)[1].x, good[1].x);
    assert_eq!(p.generation(MAV_MISSION_TYPE_MISSION), 1);
    the_ack(&out).0
}

#[test]
fn bad_items_get_their_result_and_leave_the_store_untouched() {
    let wp = |seq| mission(3)[seq as usize].clone();
    assert_eq!(
        refused(1, MISSION_ITEM_INT_DATA { frame: MavFrame::MAV_FRAME_LOCAL_NED, ..wp(1) }),
        MAV_MISSION_UNSUPPORTED_FRAME
    );
    assert_eq!(
        refused(1, MISSION_ITEM_INT_DATA { command: MavCmd::MAV_CMD_DO_SET_SERVO, ..wp(1) }),
        MAV_MISSION_UNSUPPORTED
    );
    // A positional command in MAV_FRAME_MISSION: PX4 does not take it there either.
    assert_eq!(
        refused(1, MISSION_ITEM_INT_DATA { frame: MavFrame::MAV_FRAME_MISSION, ..wp(1) }),
        MAV_MISSION_UNSUPPORTED
    );
    assert_eq!(
        refused(2, MISSION_ITEM_INT_DATA { command: MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, ..wp(2) }),
        MAV_MISSION_ERROR
    );
    assert_eq!(refused(0, MISSION_ITEM_INT_DATA { x: 900_000_001, ..wp(0) }), MAV_MISSION_INVALID_PARAM5_X);
    assert_eq!(refused(1, MISSION_ITEM_INT_DATA { y: i32::MIN, ..wp(1) }), MAV_MISSION_INVALID_PARAM6_Y);
    assert_eq!(refused(1, MISSION_ITEM_INT_DATA { z: f32::NAN, ..wp(1) }), MAV_MISSION_INVALID_PARAM7);
    assert_eq!(refused(1, MISSION_ITEM_INT_DATA { z: f32::INFINITY, ..wp(1) }), MAV_MISSION_INVALID_PARAM7);
    let jump = |target: f32, repeat: f32| MISSION_ITEM_INT_DATA {
        command: MavCmd::MAV_CMD_DO_JUMP,
        frame: MavFrame::MAV_FRAME_MISSION,
        param1: target,
        param2: repeat,
        x: 0,
        y: 0,
        ..wp(2)
    };
    assert_eq!(refused(2, jump(3.0, 1.0)), MAV_MISSION_INVALID_PARAM1, "jump past the end");
    assert_eq!(refused(2, jump(f32::NAN, 1.0)), MAV_MISSION_INVALID_PARAM1);
    assert_eq!(refused(2, jump(0.0, -2.0)), MAV_MISSION_INVALID_PARAM2);
}

#[test]
fn an_item_of_another_type_is_an_error_and_the_upload_goes_on() {
    let mut p = MissionProtocol::new();
    p.handle(at_ms(0), GCS, &count(MAV_MISSION_TYPE_MISSION, 1));
    let wrong = MISSION_ITEM_INT_DATA { mission_type: MAV_MISSION_TYPE_RALLY, ..mission(1)[0].clone() };
    let out = p.handle(at_ms(10), GCS, &MavMessage::MISSION_ITEM_INT(wrong));
    assert_eq!(the_ack(&out).0, MAV_MISSION_ERROR);
    assert!(p.busy());
    assert_eq!(
        the_ack(&p.handle(at_ms(20), GCS, &MavMessage::MISSION_ITEM_INT(mission(1)[0].clone()))).0,
        MAV_MISSION_ACCEPTED
    );
}

#[test]
fn a_download_sends_count_then_each_item_asked_for_in_the_form_asked() {
    let mut p = MissionProtocol::new();
    let items = mission(2);
    let opaque_id = the_ack(&upload(&mut p, GCS, MAV_MISSION_TYPE_MISSION, &items)).3;
    let out = p.handle(at_ms(0), OTHER, &request_list(MAV_MISSION_TYPE_MISSION));
    let [MavMessage::MISSION_COUNT(c)] = out.replies.as_slice() else { panic!("{out:?}") };
    assert_eq!(
        (c.count, c.mission_type, c.target_system, c.opaque_id),
        (2, MAV_MISSION_TYPE_MISSION, OTHER.0, opaque_id)
    );
    let out = p.handle(at_ms(10), OTHER, &request_int(MAV_MISSION_TYPE_MISSION, 0));
    let [MavMessage::MISSION_ITEM_INT(i)] = out.replies.as_slice() else { panic!("{out:?}") };
    assert_eq!(
        (i.seq, i.x, i.y, i.z, i.target_system, i.target_component),
        (0, items[0].x, items[0].y, items[0].z, OTHER.0, OTHER.1)
    );
    // The float form for item 1: degrees, and the frame without _INT.
    let out = p.handle(
        at_ms(20),
        OTHER,
        &MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
            seq: 1,
            target_system: 1,
            target_component: 1,
            mission_type: MAV_MISSION_TYPE_MISSION,
        }),
    );
    let [MavMessage::MISSION_ITEM(f)] = out.replies.as_slice() else { panic!("{out:?}") };
    assert_eq!(f.frame, MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT);
    assert!((f64::from(f.x) - 47.3978).abs() < 1e-5, "{}", f.x);
    assert!((f64::from(f.y) - 8.5456).abs() < 1e-5, "{}", f.y);
    // The partner's ACK ends it; a new upload is welcome.
    assert!(p.busy());
    p.handle(at_ms(30), OTHER, &client_ack(MAV_MISSION_TYPE_MISSION, MAV_MISSION_ACCEPTED));
    assert!(!p.busy());
}

#[test]
fn a_download_repeats_the_last_item_and_aborts_on_a_wild_request() {
    let mut p = MissionProtocol::new();
    upload(&mut p, GCS, MAV_MISSION_TYPE_MISSION, &mission(3));
    p.handle(at_ms(0), GCS, &request_list(MAV_MISSION_TYPE_MISSION));
    p.handle(at_ms(10), GCS, &request_int(MAV_MISSION_TYPE_MISSION, 0));
    let again = p.handle(at_ms(20), GCS, &request_int(MAV_MISSION_TYPE_MISSION, 0));
    assert!(matches!(again.replies.as_slice(), [MavMessage::MISSION_ITEM_INT(i)] if i.seq == 0));
    let wild = p.handle(at_ms(30), GCS, &request_int(MAV_MISSION_TYPE_MISSION, u16::MAX));
    assert_eq!(the_ack(&wild).0, MAV_MISSION_ERROR, "PX4's answer to an unexpected request");
    assert!(!p.busy());
    // Requests outside a download are ignored, as PX4 does.
    assert!(p.handle(at_ms(40), GCS, &request_int(MAV_MISSION_TYPE_MISSION, 0)).replies.is_empty());
}

#[test]
fn an_abandoned_download_times_out_and_a_finished_one_may_start_over() {
    let mut p = MissionProtocol::new();
    upload(&mut p, GCS, MAV_MISSION_TYPE_MISSION, &mission(1));
    p.handle(at_ms(0), GCS, &request_list(MAV_MISSION_TYPE_MISSION));
    p.handle(at_ms(10), GCS, &request_int(MAV_MISSION_TYPE_MISSION, 0));
    // Our item reached the client, its ACK did not: a new list request starts over.
    let out = p.handle(at_ms(20), OTHER, &request_list(MAV_MISSION_TYPE_MISSION));
    assert!(matches!(out.replies.as_slice(), [MavMessage::MISSION_COUNT(c)] if c.count == 1));
    assert!(p.poll(at_ms(5_020)).notices.is_empty());
    assert!(p.busy());
    assert_eq!(p.poll(at_ms(5_021)).notices.len(), 1);
    assert!(!p.busy());
}

#[test]
fn an_unacknowledged_download_of_every_item_does_not_block_the_next_upload_or_clear() {
    let mut p = MissionProtocol::new();
    upload(&mut p, GCS, MAV_MISSION_TYPE_MISSION, &mission(2));
    // As MAVProxy downloads: every item asked for, no MISSION_ACK.
    p.handle(at_ms(0), GCS, &request_list(MAV_MISSION_TYPE_MISSION));
    p.handle(at_ms(10), GCS, &request_int(MAV_MISSION_TYPE_MISSION, 0));
    p.handle(at_ms(20), GCS, &request_int(MAV_MISSION_TYPE_MISSION, 1));
    let out = p.handle(at_ms(30), GCS, &count(MAV_MISSION_TYPE_FENCE, 3));
    assert_eq!(the_request_int(&out), (0, MAV_MISSION_TYPE_FENCE, GCS));
    // A download cut short still blocks (until its timeout).
    let mut p = MissionProtocol::new();
    upload(&mut p, GCS, MAV_MISSION_TYPE_MISSION, &mission(2));
    p.handle(at_ms(0), GCS, &request_list(MAV_MISSION_TYPE_MISSION));
    p.handle(at_ms(10), GCS, &request_int(MAV_MISSION_TYPE_MISSION, 0));
    assert_eq!(the_ack(&p.handle(at_ms(20), GCS, &count(MAV_MISSION_TYPE_FENCE, 3))).0, MAV_MISSION_ERROR);
    assert!(p.handle(at_ms(30), GCS, &clear(MAV_MISSION_TYPE_ALL)).replies.is_empty());
    p.handle(at_ms(40), GCS, &request_int(MAV_MISSION_TYPE_MISSION, 1));
    assert_eq!(the_ack(&p.handle(at_ms(50), GCS, &clear(MAV_MISSION_TYPE_ALL))).0, MAV_MISSION_ACCEPTED);
}

#[test]
fn an_empty_store_downloads_as_count_zero_without_a_transfer() {
    let mut p = MissionProtocol::new();
    for t in [MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY, MAV_MISSION_TYPE_ALL]
    {
        let out = p.handle(at_ms(0), GCS, &request_list(t));
        assert!(
            matches!(out.replies.as_slice(), [MavMessage::MISSION_COUNT(c)] if c.count == 0 && c.mission_type == t && c.opaque_id == 0)
        );
        assert!(!p.busy());
    }
}

#[test]
fn clear_all_empties_one_store_or_every_store() {
    let mut p = MissionProtocol::new();
    let square = [(47.0, 8.0), (47.0, 8.001), (47.001, 8.001), (47.001, 8.0)];
    let fence: Vec<_> = square
        .iter()
        .enumerate()
        .map(|(i, &(lat, lon))| {
            fence_vertex(i as u16, MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 4.0, lat, lon)
        })
        .collect();
    let rally = MISSION_ITEM_INT_DATA {
        command: MavCmd::MAV_CMD_NAV_RALLY_POINT,
        mission_type: MAV_MISSION_TYPE_RALLY,
        ..waypoint(0, 47.0, 8.0, 20.0)
    };
    upload(&mut p, GCS, MAV_MISSION_TYPE_MISSION, &mission(2));
    assert_eq!(the_ack(&upload(&mut p, GCS, MAV_MISSION_TYPE_FENCE, &fence)).0, MAV_MISSION_ACCEPTED);
    assert_eq!(the_ack(&upload(&mut p, GCS, MAV_MISSION_TYPE_RALLY, &[rally])).0, MAV_MISSION_ACCEPTED);
    assert_eq!(
        the_ack(&p.handle(at_ms(0), GCS, &clear(MAV_MISSION_TYPE_FENCE))),
        (MAV_MISSION_ACCEPTED, MAV_MISSION_TYPE_FENCE, GCS, 0)
    );
    assert_eq!(
        (
            p.items(MAV_MISSION_TYPE_MISSION).len(),
            p.items(MAV_MISSION_TYPE_FENCE).len(),
            p.items(MAV_MISSION_TYPE_RALLY).len()
        ),
        (2, 0, 1)
    );
    assert_eq!(the_ack(&p.handle(at_ms(0), GCS, &clear(MAV_MISSION_TYPE_ALL))).1, MAV_MISSION_TYPE_ALL);
    assert!(p.items(MAV_MISSION_TYPE_MISSION).is_empty() && p.items(MAV_MISSION_TYPE_RALLY).is_empty());
    assert_eq!(
        [MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY].map(|t| p.generation(t)),
        [2, 2, 2]
    );
    // Clearing what is empty changes nothing.
    p.handle(at_ms(0), GCS, &clear(MAV_MISSION_TYPE_ALL));
    assert_eq!(p.generation(MAV_MISSION_TYPE_FENCE), 2);
}

#[test]
fn fence_vertex_counts_must_add_up() {
    let v = |seq, param1| {
        fence_vertex(
            seq,
            MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
            param1,
            47.0 + f64::from(seq) * 1e-4,
            8.0,
        )
    };
    let mut p = MissionProtocol::new();
    // Declares 4, gives 3.
    let out = upload(&mut p, GCS, MAV_MISSION_TYPE_FENCE, &[v(0, 4.0), v(1, 4.0), v(2, 4.0)]);
    assert_eq!(the_ack(&out).0, MAV_MISSION_INVALID_PARAM1);
    // Changes its count mid-polygon.
    let out = upload(&mut p, GCS, MAV_MISSION_TYPE_FENCE, &[v(0, 3.0), v(1, 3.0), v(2, 4.0), v(3, 4.0)]);
    assert_eq!(the_ack(&out).0, MAV_MISSION_INVALID_PARAM1);
    // Fewer than three (PX4's own check), or not a whole number.
    assert_eq!(
        the_ack(&upload(&mut p, GCS, MAV_MISSION_TYPE_FENCE, &[v(0, 2.0)])).0,
        MAV_MISSION_INVALID_PARAM1
    );
    assert_eq!(
        the_ack(&upload(&mut p, GCS, MAV_MISSION_TYPE_FENCE, &[v(0, 3.5)])).0,
        MAV_MISSION_INVALID_PARAM1
    );
    assert!(p.items(MAV_MISSION_TYPE_FENCE).is_empty());
    // Two triangles back to back, then a circle: accepted.
    let circle = MISSION_ITEM_INT_DATA {
        command: MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
        param1: 50.0,
        ..v(6, 0.0)
    };
    let plan = [v(0, 3.0), v(1, 3.0), v(2, 3.0), v(3, 3.0), v(4, 3.0), v(5, 3.0), circle.clone()];
    assert_eq!(the_ack(&upload(&mut p, GCS, MAV_MISSION_TYPE_FENCE, &plan)).0, MAV_MISSION_ACCEPTED);
    let bad_circle = MISSION_ITEM_INT_DATA { param1: -1.0, seq: 0, ..circle };
    assert_eq!(
        the_ack(&upload(&mut p, GCS, MAV_MISSION_TYPE_FENCE, &[bad_circle])).0,
        MAV_MISSION_INVALID_PARAM1
    );
    // A waypoint in a fence upload, a fence vertex in a rally upload.
    assert_eq!(
        the_ack(&upload(
            &mut p,
            GCS,
            MAV_MISSION_TYPE_FENCE,
            &[MISSION_ITEM_INT_DATA { mission_type: MAV_MISSION_TYPE_FENCE, ..waypoint(0, 47.0, 8.0, 5.0) }]
        ))
        .0,
        MAV_MISSION_UNSUPPORTED
    );
    assert_eq!(
        the_ack(&upload(
            &mut p,
            GCS,
            MAV_MISSION_TYPE_RALLY,
            &[MISSION_ITEM_INT_DATA { mission_type: MAV_MISSION_TYPE_RALLY, ..v(0, 3.0) }]
        ))
        .0,
        MAV_MISSION_UNSUPPORTED
    );
    assert_eq!(p.items(MAV_MISSION_TYPE_FENCE).len(), 7);
}

#[test]
fn the_float_form_is_stored_as_int_requested_as_float_and_checked() {
    let mut p = MissionProtocol::new();
    p.handle(at_ms(0), GCS, &count(MAV_MISSION_TYPE_MISSION, 2));
    let float = |seq: u16, frame, x: f32, y: f32, z: f32| {
        MavMessage::MISSION_ITEM(MISSION_ITEM_DATA { seq, frame, x, y, z, ..store::to_float(&mission(2)[0]) })
    };
    let out =
        p.handle(at_ms(10), GCS, &float(0, MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT, 47.5, -122.25, 15.0));
    // Asked for in the float form from now on.
    let [MavMessage::MISSION_REQUEST(r)] = out.replies.as_slice() else { panic!("{out:?}") };
    assert_eq!(r.seq, 1);
    let out = p.handle(at_ms(20), GCS, &float(1, MavFrame::MAV_FRAME_GLOBAL, 47.25, 8.5, 500.0));
    assert_eq!(the_ack(&out).0, MAV_MISSION_ACCEPTED);
    let stored = p.items(MAV_MISSION_TYPE_MISSION);
    // 47.5 and -122.25 are exact in f32, so the 1e-7° integers are exact too.
    assert_eq!(
        (stored[0].x, stored[0].y, stored[0].frame),
        (475_000_000, -1_222_500_000, MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
    );
    assert_eq!((stored[1].x, stored[1].frame), (472_500_000, MavFrame::MAV_FRAME_GLOBAL_INT));

    // NaN and out-of-range degrees, and an _INT frame in the float form.
    for (frame, x, y, want) in [
        (MavFrame::MAV_FRAME_GLOBAL, f32::NAN, 8.0, MAV_MISSION_INVALID_PARAM5_X),
        (MavFrame::MAV_FRAME_GLOBAL, 91.0, 8.0, MAV_MISSION_INVALID_PARAM5_X),
        (MavFrame::MAV_FRAME_GLOBAL, 47.0, -180.5, MAV_MISSION_INVALID_PARAM6_Y),
        (MavFrame::MAV_FRAME_GLOBAL_INT, 47.0, 8.0, MAV_MISSION_UNSUPPORTED_FRAME),
    ] {
        p.handle(at_ms(30), GCS, &count(MAV_MISSION_TYPE_MISSION, 1));
        assert_eq!(
            the_ack(&p.handle(at_ms(40), GCS, &float(0, frame, x, y, 5.0))).0,
            want,
            "{frame:?} {x} {y}"
        );
        assert_eq!(p.items(MAV_MISSION_TYPE_MISSION).len(), 2);
    }
}

#[test]
fn a_resent_last_item_after_the_upload_is_acknowledged_again() {
    let mut p = MissionProtocol::new();
    let items = mission(2);
    let opaque_id = the_ack(&upload(&mut p, GCS, MAV_MISSION_TYPE_MISSION, &items)).3;
    let again = p.handle(at_ms(100), GCS, &MavMessage::MISSION_ITEM_INT(items[1].clone()));
    assert_eq!(the_ack(&again), (MAV_MISSION_ACCEPTED, MAV_MISSION_TYPE_MISSION, GCS, opaque_id));
    let stray = p.handle(at_ms(100), GCS, &MavMessage::MISSION_ITEM_INT(items[0].clone()));
    assert_eq!(the_ack(&stray).0, MAV_MISSION_ERROR, "no transfer");
}

#[test]
fn the_client_may_cancel_or_ask_for_the_other_form() {
    let mut p = MissionProtocol::new();
    p.handle(at_ms(0), GCS, &count(MAV_MISSION_TYPE_MISSION, 1));
    let out = p.handle(at_ms(10), GCS, &client_ack(MAV_MISSION_TYPE_MISSION, MAV_MISSION_UNSUPPORTED));
    assert!(matches!(out.replies.as_slice(), [MavMessage::MISSION_REQUEST(r)] if r.seq == 0));
    p.handle(at_ms(20), GCS, &client_ack(MAV_MISSION_TYPE_MISSION, MAV_MISSION_OPERATION_CANCELLED));
    assert!(!p.busy());
    assert!(p.items(MAV_MISSION_TYPE_MISSION).is_empty());
}

#[test]
fn an_undecodable_item_fails_the_upload_with_its_result() {
    let mut p = MissionProtocol::new();
    upload(&mut p, GCS, MAV_MISSION_TYPE_MISSION, &mission(1));
    p.handle(at_ms(0), GCS, &count(MAV_MISSION_TYPE_MISSION, 2));
    assert!(
        p.handle_undecodable_item(OTHER, 0, MAV_MISSION_UNSUPPORTED, "command 31000 unsupported")
            .replies
            .is_empty()
    );
    assert!(
        p.handle_undecodable_item(GCS, 1, MAV_MISSION_UNSUPPORTED, "x").replies.is_empty(),
        "not the expected seq"
    );
    let out = p.handle_undecodable_item(GCS, 0, MAV_MISSION_UNSUPPORTED, "command 31000 unsupported");
    assert_eq!(the_ack(&out).0, MAV_MISSION_UNSUPPORTED);
    assert!(out.notices[0].text.contains("command 31000"), "{:?}", out.notices);
    assert!(!p.busy());
    assert_eq!(p.items(MAV_MISSION_TYPE_MISSION).len(), 1);
}

#[test]
fn the_opaque_id_is_the_zlib_crc32_of_the_item_fields() {
    // One MISSION-frame item, all zero but frame 2, command 20 (RTL) and autocontinue 1:
    // bytes 02 14 00 01, then 28 zero bytes. Its CRC-32 computed by Python's zlib.crc32.
    let rtl = MISSION_ITEM_INT_DATA {
        param1: 0.0,
        param2: 0.0,
        param4: 0.0,
        x: 0,
        y: 0,
        z: 0.0,
        command: MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
        frame: MavFrame::MAV_FRAME_MISSION,
        ..waypoint(0, 0.0, 0.0, 0.0)
    };
    assert_eq!(store::opaque_id(&[rtl]), OPAQUE_ID_OF_RTL);
    assert_eq!(store::opaque_id(&[]), 0);
}

/// `zlib.crc32(bytes([2, 20, 0, 1]) + bytes(28))`.
const OPAQUE_ID_OF_RTL: u32 = 0x9729_AFC8;

/// The store keeps exactly the MISSION commands the AUTO.MISSION executor flies: an item it
/// would skip is refused at upload instead (UNSUPPORTED), and none it flies is refused. The
/// list holds every command the executor knows and the ones QGroundControl, MAVSDK and
/// MAVProxy plans commonly carry besides.
#[test]
fn the_mission_store_takes_exactly_the_commands_the_executor_flies() {
    use crate::autopilot::mission_exec::{MissionPlan, Step};
    use crate::telemetry::GeoOrigin;
    use MavCmd::*;
    let commands = [
        MAV_CMD_NAV_WAYPOINT,
        MAV_CMD_NAV_LOITER_UNLIM,
        MAV_CMD_NAV_LOITER_TURNS,
        MAV_CMD_NAV_LOITER_TIME,
        MAV_CMD_NAV_RETURN_TO_LAUNCH,
        MAV_CMD_NAV_LAND,
        MAV_CMD_NAV_TAKEOFF,
        MAV_CMD_NAV_LOITER_TO_ALT,
        MAV_CMD_NAV_SPLINE_WAYPOINT,
        MAV_CMD_NAV_VTOL_TAKEOFF,
        MAV_CMD_NAV_VTOL_LAND,
        MAV_CMD_NAV_DELAY,
        MAV_CMD_CONDITION_DELAY,
        MAV_CMD_DO_JUMP,
        MAV_CMD_DO_CHANGE_SPEED,
        MAV_CMD_DO_SET_HOME,
        MAV_CMD_DO_SET_SERVO,
        MAV_CMD_DO_LAND_START,
        MAV_CMD_DO_SET_ROI_LOCATION,
        MAV_CMD_DO_DIGICAM_CONTROL,
        MAV_CMD_DO_MOUNT_CONTROL,
        MAV_CMD_DO_SET_CAM_TRIGG_DIST,
        MAV_CMD_DO_VTOL_TRANSITION,
        MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
        MAV_CMD_IMAGE_START_CAPTURE,
        MAV_CMD_VIDEO_START_CAPTURE,
        MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
        MAV_CMD_NAV_RALLY_POINT,
    ];
    for command in commands {
        for frame in [MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MavFrame::MAV_FRAME_MISSION] {
            let item = MISSION_ITEM_INT_DATA {
                command,
                frame,
                param1: 1.0,
                param2: 1.0,
                ..waypoint(0, 47.3977, 8.5456, 10.0)
            };
            let stored = store::check_item(&item, MAV_MISSION_TYPE_MISSION, 2).is_ok();
            let plan = MissionPlan::from_items(&[item], &GeoOrigin::default(), 0.0);
            let flown = !matches!(plan.steps[0], Step::Unsupported(_));
            // Positions come in a global frame, the rest in MAV_FRAME_MISSION: an item in the
            // other frame is refused for its frame, whatever the executor would do with it.
            let position_command = matches!(
                command,
                MAV_CMD_NAV_WAYPOINT
                    | MAV_CMD_NAV_LOITER_UNLIM
                    | MAV_CMD_NAV_LOITER_TIME
                    | MAV_CMD_NAV_LAND
                    | MAV_CMD_NAV_TAKEOFF
            );
            let right_frame = position_command == (frame == MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT);
            if right_frame {
                assert_eq!(stored, flown, "{command:?} in {frame:?}: stored {stored}, flown {flown}");
            } else {
                assert!(!stored || !flown, "{command:?} in {frame:?} stored");
            }
        }
    }
}
