//! The MAVLink mission protocol's state machine, as PX4's mission manager runs it: one
//! transfer at a time (upload or download) with one partner, for one mission type.
//! Pure and clock-free: every call takes the sim time; [`MissionProtocol::poll`] does the
//! retries and timeouts.
//!
//! Upload: MISSION_COUNT → MISSION_REQUEST_INT (or MISSION_REQUEST once the partner has
//! sent a float MISSION_ITEM) for each seq → MISSION_ITEM_INT / MISSION_ITEM → MISSION_ACK.
//! The items go to a new list; only a complete, valid upload replaces the store.
//! Download: MISSION_REQUEST_LIST → MISSION_COUNT → MISSION_REQUEST_INT / MISSION_REQUEST →
//! MISSION_ITEM_INT / MISSION_ITEM (the form asked) → the partner's MISSION_ACK.

// The float MISSION_ITEM / MISSION_REQUEST and the `_INT` frames are deprecated upstream,
// yet MAVProxy, old clients and PX4 itself still use them.
#![allow(deprecated)]

use mavlink::dialects::common::{
    MISSION_ACK_DATA, MISSION_COUNT_DATA, MISSION_ITEM_DATA, MISSION_ITEM_INT_DATA, MISSION_REQUEST_DATA,
    MISSION_REQUEST_INT_DATA, MavMessage, MavMissionResult, MavMissionType, MavSeverity,
};
use rendezvous_common::time::{SimDuration, SimTime};

use super::store::{self, ItemError, Stores};

/// A request not answered this long is sent again (PX4's
/// MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT).
pub const RETRY_TIMEOUT: SimDuration = SimDuration::from_millis(500);
/// A transfer whose partner is silent this long is abandoned (PX4's
/// MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT): about ten retries of a request.
pub const PROTOCOL_TIMEOUT: SimDuration = SimDuration::from_millis(5_000);

/// A MAVLink (system id, component id).
pub type Partner = (u8, u8);

/// A STATUSTEXT to send to everyone.
#[derive(Debug, Clone, PartialEq)]
pub struct MissionNotice {
    pub severity: MavSeverity,
    pub text: String,
}

/// What one call produced: `replies` go to the sender of the message handled (or, from
/// [`MissionProtocol::poll`], to the transfer partner), `notices` to everyone.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MissionOutput {
    pub replies: Vec<MavMessage>,
    pub notices: Vec<MissionNotice>,
}

impl MissionOutput {
    fn notice(&mut self, severity: MavSeverity, text: impl Into<String>) {
        self.notices.push(MissionNotice { severity, text: text.into() });
    }
}

#[derive(Debug, Clone, PartialEq)]
enum State {
    Idle,
    /// Upload: the partner sends, we request.
    Receiving {
        partner: Partner,
        mission_type: MavMissionType,
        count: u16,
        items: Vec<MISSION_ITEM_INT_DATA>,
        /// The partner sends MISSION_ITEM_INT (else MISSION_ITEM): asked for in that form.
        int_form: bool,
        requested_at: SimTime,
        heard_at: SimTime,
    },
    /// Download: the partner requests, we send.
    Sending {
        partner: Partner,
        mission_type: MavMissionType,
        count: u16,
        /// The seq the partner should ask for next.
        next: u16,
        heard_at: SimTime,
    },
}

/// The last upload accepted, so that a resend of its last item (our ACK was lost) is
/// acknowledged again, as PX4 does.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Accepted {
    partner: Partner,
    mission_type: MavMissionType,
    last_seq: u16,
    opaque_id: u32,
}

/// The three stores and the one transfer in progress.
#[derive(Debug, Clone)]
pub struct MissionProtocol {
    stores: Stores,
    state: State,
    accepted: Option<Accepted>,
}

impl Default for MissionProtocol {
    fn default() -> Self {
        Self::new()
    }
}

fn ack(to: Partner, mission_type: MavMissionType, result: MavMissionResult, opaque_id: u32) -> MavMessage {
    MavMessage::MISSION_ACK(MISSION_ACK_DATA {
        target_system: to.0,
        target_component: to.1,
        mavtype: result,
        mission_type,
        opaque_id,
    })
}

fn request(to: Partner, mission_type: MavMissionType, seq: u16, int_form: bool) -> MavMessage {
    if int_form {
        MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq,
            target_system: to.0,
            target_component: to.1,
            mission_type,
        })
    } else {
        #[allow(deprecated)]
        MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
            seq,
            target_system: to.0,
            target_component: to.1,
            mission_type,
        })
    }
}

impl MissionProtocol {
    pub fn new() -> Self {
        MissionProtocol { stores: Stores::default(), state: State::Idle, accepted: None }
    }

    pub fn items(&self, mission_type: MavMissionType) -> &[MISSION_ITEM_INT_DATA] {
        self.stores.items(mission_type)
    }

    /// Rises by one on every accepted change of the items of `mission_type`.
    pub fn generation(&self, mission_type: MavMissionType) -> u64 {
        self.stores.generation(mission_type)
    }

    /// Whether a transfer is under way.
    pub fn busy(&self) -> bool {
        self.state != State::Idle
    }

    /// Handles a mission message from `from`, already checked to be addressed to us;
    /// other messages are ignored.
    pub fn handle(&mut self, now: SimTime, from: Partner, message: &MavMessage) -> MissionOutput {
        let mut out = MissionOutput::default();
        match message {
            MavMessage::MISSION_COUNT(c) => self.on_count(now, from, c.mission_type, c.count, &mut out),
            MavMessage::MISSION_ITEM_INT(item) => self.on_item(now, from, Ok(item.clone()), true, &mut out),
            #[allow(deprecated)]
            MavMessage::MISSION_ITEM(item) => {
                let converted = store::from_float(item);
                let seq_and_type = (item.seq, item.mission_type);
                self.on_item_float(now, from, converted, seq_and_type, &mut out)
            }
            MavMessage::MISSION_REQUEST_LIST(r) => self.on_request_list(now, from, r.mission_type, &mut out),
            MavMessage::MISSION_REQUEST_INT(r) => {
                self.on_request(now, from, r.mission_type, r.seq, true, &mut out)
            }
            #[allow(deprecated)]
            MavMessage::MISSION_REQUEST(r) => {
                self.on_request(now, from, r.mission_type, r.seq, false, &mut out)
            }
            MavMessage::MISSION_ACK(a) => self.on_ack(now, from, a, &mut out),
            MavMessage::MISSION_CLEAR_ALL(c) => self.on_clear(from, c.mission_type, &mut out),
            _ => {}
        }
        out
    }

    /// A MISSION_ITEM(_INT) the MAVLink crate could not decode (a command, frame or mission
    /// type number the dialect lacks): refused as an item of `seq` failing with `result`.
    pub fn handle_undecodable_item(
        &mut self,
        from: Partner,
        seq: u16,
        result: MavMissionResult,
        reason: &str,
    ) -> MissionOutput {
        let mut out = MissionOutput::default();
        if let State::Receiving { partner, mission_type, items, .. } = &self.state
            && *partner == from
            && usize::from(seq) == items.len()
        {
            let mission_type = *mission_type;
            out.notice(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                format!("{} item {seq}: {reason}", store::store_label(mission_type)),
            );
            out.replies.push(ack(from, mission_type, result, 0));
            self.state = State::Idle;
        }
        out
    }

    /// Retries and timeouts at `now`; the replies go to the transfer partner.
    pub fn poll(&mut self, now: SimTime) -> MissionOutput {
        let mut out = MissionOutput::default();
        match &mut self.state {
            State::Idle => {}
            State::Receiving { heard_at, .. } | State::Sending { heard_at, .. }
                if now.saturating_since(*heard_at) > PROTOCOL_TIMEOUT =>
            {
                out.notice(MavSeverity::MAV_SEVERITY_CRITICAL, "Mission transfer timeout");
                self.state = State::Idle;
            }
            State::Receiving { partner, mission_type, items, int_form, requested_at, .. }
                if now.saturating_since(*requested_at) > RETRY_TIMEOUT =>
            {
                *requested_at = now;
                out.replies.push(request(*partner, *mission_type, items.len() as u16, *int_form));
            }
            _ => {}
        }
        out
    }

    /// A download whose last item went out counts as finished once something else starts:
    /// MAVProxy never acknowledges a download, and PX4 too lets a new list request through
    /// then.
    fn end_sent_download(&mut self) {
        if let State::Sending { count, next, .. } = self.state
            && next == count
        {
            self.state = State::Idle;
        }
    }

    fn on_count(
        &mut self,
        now: SimTime,
        from: Partner,
        mission_type: MavMissionType,
        count: u16,
        out: &mut MissionOutput,
    ) {
        use MavMissionResult::*;
        self.end_sent_download();
        match &mut self.state {
            State::Idle => {}
            State::Receiving { partner, items, int_form, requested_at, heard_at, .. }
                if *partner == from && items.is_empty() =>
            {
                // Our first request was lost: ask again.
                *heard_at = now;
                *requested_at = now;
                out.replies.push(request(from, mission_type, 0, *int_form));
                return;
            }
            State::Receiving { partner, .. } | State::Sending { partner, .. } => {
                let text = if *partner == from {
                    "Mission upload busy"
                } else {
                    "Mission transfer busy with another client"
                };
                out.notice(MavSeverity::MAV_SEVERITY_CRITICAL, text);
                out.replies.push(ack(from, mission_type, MAV_MISSION_ERROR, 0));
                return;
            }
        }
        if store::store_index(mission_type).is_none() {
            // MAV_MISSION_TYPE_ALL names no store to upload to.
            out.replies.push(ack(from, mission_type, MAV_MISSION_INVALID, 0));
            return;
        }
        let capacity = store::capacity(mission_type);
        if count > capacity {
            out.notice(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                format!("{} upload: {count} items, room for {capacity}", store::store_label(mission_type)),
            );
            out.replies.push(ack(from, mission_type, MAV_MISSION_NO_SPACE, 0));
            return;
        }
        if count == 0 {
            self.stores.clear(mission_type);
            self.accepted = None;
            out.replies.push(ack(from, mission_type, MAV_MISSION_ACCEPTED, 0));
            return;
        }
        self.accepted = None;
        self.state = State::Receiving {
            partner: from,
            mission_type,
            count,
            items: Vec::with_capacity(usize::from(count)),
            int_form: true,
            requested_at: now,
            heard_at: now,
        };
        out.replies.push(request(from, mission_type, 0, true));
    }

    fn on_item_float(
        &mut self,
        now: SimTime,
        from: Partner,
        converted: Result<MISSION_ITEM_INT_DATA, ItemError>,
        (seq, item_type): (u16, MavMissionType),
        out: &mut MissionOutput,
    ) {
        match converted {
            Ok(item) => self.on_item(now, from, Ok(item), false, out),
            Err(e) => self.on_item(now, from, Err((seq, item_type, e)), false, out),
        }
    }

    /// An item, or one that failed conversion from the float form (its seq, type, error).
    fn on_item(
        &mut self,
        now: SimTime,
        from: Partner,
        item: Result<MISSION_ITEM_INT_DATA, (u16, MavMissionType, ItemError)>,
        int_form_now: bool,
        out: &mut MissionOutput,
    ) {
        use MavMissionResult::*;
        let (seq, item_type) = match &item {
            Ok(i) => (i.seq, i.mission_type),
            Err((seq, t, _)) => (*seq, *t),
        };
        let (partner, mission_type, count, items, int_form, requested_at, heard_at) = match &mut self.state {
            State::Receiving { partner, mission_type, count, items, int_form, requested_at, heard_at }
                if *partner == from =>
            {
                (*partner, *mission_type, *count, items, int_form, requested_at, heard_at)
            }
            State::Receiving { .. } | State::Sending { .. } => {
                out.notice(MavSeverity::MAV_SEVERITY_CRITICAL, "Mission item ignored: transfer busy");
                out.replies.push(ack(from, item_type, MAV_MISSION_ERROR, 0));
                return;
            }
            State::Idle => {
                match self.accepted {
                    // The last item again: our ACCEPTED was lost.
                    Some(a) if a.partner == from && a.mission_type == item_type && a.last_seq == seq => {
                        out.replies.push(ack(from, item_type, MAV_MISSION_ACCEPTED, a.opaque_id));
                    }
                    _ => {
                        out.notice(MavSeverity::MAV_SEVERITY_CRITICAL, "Mission item ignored: no transfer");
                        out.replies.push(ack(from, item_type, MAV_MISSION_ERROR, 0));
                    }
                }
                return;
            }
        };
        *heard_at = now;
        if item_type != mission_type {
            out.replies.push(ack(from, item_type, MAV_MISSION_ERROR, 0));
            return;
        }
        let expected = items.len() as u16;
        if seq != expected {
            if seq.wrapping_add(1) != expected {
                // Out of order: say so; the transfer goes on with a request for the
                // expected item.
                out.replies.push(ack(from, mission_type, MAV_MISSION_INVALID_SEQUENCE, 0));
            }
            *requested_at = now;
            out.replies.push(request(partner, mission_type, expected, *int_form));
            return;
        }
        *int_form = int_form_now;
        let checked = item.map_err(|(_, _, e)| e).and_then(|i| store::check_item(&i, mission_type, count));
        let checked = match checked {
            Ok(i) => i,
            Err(e) => {
                out.notice(
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    format!("{} item {}: {e}", store::store_label(mission_type), e.seq()),
                );
                out.replies.push(ack(from, mission_type, e.result(), 0));
                self.state = State::Idle;
                return;
            }
        };
        items.push(checked);
        if items.len() < usize::from(count) {
            *requested_at = now;
            out.replies.push(request(partner, mission_type, expected + 1, *int_form));
            return;
        }
        let items = std::mem::take(items);
        self.state = State::Idle;
        if mission_type == MavMissionType::MAV_MISSION_TYPE_FENCE
            && let Err(e) = store::check_fence(&items)
        {
            out.notice(MavSeverity::MAV_SEVERITY_CRITICAL, format!("Fence item {}: {e}", e.seq()));
            out.replies.push(ack(from, mission_type, e.result(), 0));
            return;
        }
        let opaque_id = store::opaque_id(&items);
        self.stores.replace(mission_type, items);
        self.accepted = Some(Accepted { partner, mission_type, last_seq: seq, opaque_id });
        out.replies.push(ack(from, mission_type, MAV_MISSION_ACCEPTED, opaque_id));
    }

    fn on_request_list(
        &mut self,
        now: SimTime,
        from: Partner,
        mission_type: MavMissionType,
        out: &mut MissionOutput,
    ) {
        match self.state {
            State::Idle => {}
            // Everything sent but the partner's ACK lost: a new list request may start over.
            State::Sending { count, next, .. } if next == count => {}
            State::Sending { partner, mission_type: t, .. } if partner == from && t == mission_type => {}
            _ => {
                out.notice(
                    MavSeverity::MAV_SEVERITY_INFO,
                    "Mission download request ignored, already active",
                );
                return;
            }
        }
        let items = self.stores.items(mission_type);
        let count = items.len() as u16;
        out.replies.push(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count,
            target_system: from.0,
            target_component: from.1,
            mission_type,
            opaque_id: store::opaque_id(items),
        }));
        // Nothing to ask for: no transfer to wait on.
        self.state = if count == 0 {
            State::Idle
        } else {
            State::Sending { partner: from, mission_type, count, next: 0, heard_at: now }
        };
    }

    fn on_request(
        &mut self,
        now: SimTime,
        from: Partner,
        mission_type: MavMissionType,
        seq: u16,
        int_form: bool,
        out: &mut MissionOutput,
    ) {
        let State::Sending { partner, mission_type: t, count, next, heard_at } = &mut self.state else {
            // Outside a download (PX4 stays silent: some OSDs ask anyway); during an upload
            // only a notice.
            if matches!(self.state, State::Receiving { .. }) {
                out.notice(MavSeverity::MAV_SEVERITY_CRITICAL, "Mission request ignored: upload in progress");
            }
            return;
        };
        if *partner != from {
            out.notice(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                "Mission request ignored: other client's transfer",
            );
            return;
        }
        if *t != mission_type {
            return;
        }
        *heard_at = now;
        if seq == *next && seq < *count {
            *next += 1;
        } else if seq.wrapping_add(1) != *next {
            out.notice(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                format!("Mission request for item {seq} unexpected"),
            );
            out.replies.push(ack(from, mission_type, MavMissionResult::MAV_MISSION_ERROR, 0));
            self.state = State::Idle;
            return;
        }
        let Some(item) = self.stores.items(mission_type).get(usize::from(seq)) else {
            self.state = State::Idle;
            return;
        };
        let item = MISSION_ITEM_INT_DATA { target_system: from.0, target_component: from.1, ..item.clone() };
        out.replies.push(if int_form {
            MavMessage::MISSION_ITEM_INT(item)
        } else {
            let float: MISSION_ITEM_DATA = store::to_float(&item);
            #[allow(deprecated)]
            MavMessage::MISSION_ITEM(float)
        });
    }

    fn on_ack(&mut self, now: SimTime, from: Partner, a: &MISSION_ACK_DATA, out: &mut MissionOutput) {
        use MavMissionResult::*;
        match &mut self.state {
            State::Sending { partner, mission_type, .. }
                if *partner == from && *mission_type == a.mission_type =>
            {
                self.state = State::Idle;
            }
            State::Receiving { partner, mission_type, items, int_form, requested_at, heard_at, .. }
                if *partner == from =>
            {
                *heard_at = now;
                match a.mavtype {
                    // The partner cannot send the form we asked for: ask in the other.
                    MAV_MISSION_UNSUPPORTED => {
                        *int_form = !*int_form;
                        *requested_at = now;
                        out.replies.push(request(from, *mission_type, items.len() as u16, *int_form));
                    }
                    MAV_MISSION_OPERATION_CANCELLED => self.state = State::Idle,
                    _ => {}
                }
            }
            _ => {}
        }
    }

    fn on_clear(&mut self, from: Partner, mission_type: MavMissionType, out: &mut MissionOutput) {
        self.end_sent_download();
        if self.busy() {
            out.notice(MavSeverity::MAV_SEVERITY_CRITICAL, "Mission clear ignored: transfer in progress");
            return;
        }
        self.stores.clear(mission_type);
        self.accepted = None;
        out.replies.push(ack(from, mission_type, MavMissionResult::MAV_MISSION_ACCEPTED, 0));
    }
}

#[cfg(test)]
#[path = "tests.rs"]
mod tests;
