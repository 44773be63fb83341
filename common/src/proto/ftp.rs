//! MAVFTP, the file protocol carried in FILE_TRANSFER_PROTOCOL (110), as far as a vehicle
//! without files speaks it: every request is answered at once with a NAK that says why,
//! so a ground station that tries MAVFTP first (MAVProxy fetches its parameters from
//! `@PARAM/param.pck`) falls back to the plain protocols without waiting for its retries
//! to time out (docs/interop.md item 19).
//!
//! The 251-byte payload starts with a 12-byte header, little-endian: seq u16 @0, session @2,
//! opcode @3, size @4, req_opcode @5, burst_complete @6, padding @7, offset u32 @8, then up
//! to 239 data bytes. A reply carries seq + 1, the request's session, opcode ACK (128) or
//! NAK (129) and the request's opcode in req_opcode; a NAK's one data byte is the error
//! code. Parsing is total: MAVLink 2 trims trailing zeros, so a short payload is
//! zero-extended, and a `size` beyond the data area is answered with InvalidDataSize.

/// FILE_TRANSFER_PROTOCOL's message id.
pub const FILE_TRANSFER_PROTOCOL_ID: u32 = 110;
/// [bytes] FILE_TRANSFER_PROTOCOL.payload.
pub const PAYLOAD_LEN: usize = 251;
/// [bytes] The MAVFTP header at the start of the payload.
pub const HEADER_LEN: usize = 12;
/// [bytes] The data area after the header.
pub const MAX_DATA_LEN: usize = PAYLOAD_LEN - HEADER_LEN;

/// MAVFTP opcodes (requests 0..=16, replies 128 and 129).
pub mod opcode {
    pub const NONE: u8 = 0;
    pub const TERMINATE_SESSION: u8 = 1;
    pub const RESET_SESSIONS: u8 = 2;
    pub const LIST_DIRECTORY: u8 = 3;
    pub const OPEN_FILE_RO: u8 = 4;
    pub const READ_FILE: u8 = 5;
    pub const CREATE_FILE: u8 = 6;
    pub const WRITE_FILE: u8 = 7;
    pub const REMOVE_FILE: u8 = 8;
    pub const CREATE_DIRECTORY: u8 = 9;
    pub const REMOVE_DIRECTORY: u8 = 10;
    pub const OPEN_FILE_WO: u8 = 11;
    pub const TRUNCATE_FILE: u8 = 12;
    pub const RENAME: u8 = 13;
    pub const CALC_FILE_CRC32: u8 = 14;
    pub const BURST_READ_FILE: u8 = 15;
    pub const ACK: u8 = 128;
    pub const NAK: u8 = 129;
}

/// MAVFTP error codes, the one data byte of a NAK.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum FtpError {
    Fail = 1,
    FailErrno = 2,
    InvalidDataSize = 3,
    InvalidSession = 4,
    NoSessionsAvailable = 5,
    EndOfFile = 6,
    UnknownCommand = 7,
    FileExists = 8,
    FileProtected = 9,
    FileNotFound = 10,
}

/// The MAVFTP header and data of one FILE_TRANSFER_PROTOCOL payload.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FtpPacket {
    pub seq: u16,
    pub session: u8,
    pub opcode: u8,
    /// [bytes] How much of the data area is used, as the sender says.
    pub size: u8,
    pub req_opcode: u8,
    pub burst_complete: u8,
    /// [bytes] File or directory-entry offset.
    pub offset: u32,
    /// The data area, as many bytes as `size` says and the payload holds.
    pub data: Vec<u8>,
}

impl FtpPacket {
    /// Reads any payload: a short one is zero-extended, bytes past 251 are ignored.
    pub fn parse(payload: &[u8]) -> Self {
        let mut b = [0u8; PAYLOAD_LEN];
        let n = payload.len().min(PAYLOAD_LEN);
        b[..n].copy_from_slice(&payload[..n]);
        let size = b[4];
        let data_len = usize::from(size).min(MAX_DATA_LEN);
        FtpPacket {
            seq: u16::from_le_bytes([b[0], b[1]]),
            session: b[2],
            opcode: b[3],
            size,
            req_opcode: b[5],
            burst_complete: b[6],
            offset: u32::from_le_bytes([b[8], b[9], b[10], b[11]]),
            data: b[HEADER_LEN..HEADER_LEN + data_len].to_vec(),
        }
    }

    /// The 251-byte payload; data beyond the data area is cut off.
    pub fn to_payload(&self) -> [u8; PAYLOAD_LEN] {
        let mut b = [0u8; PAYLOAD_LEN];
        b[0..2].copy_from_slice(&self.seq.to_le_bytes());
        b[2] = self.session;
        b[3] = self.opcode;
        b[4] = self.size;
        b[5] = self.req_opcode;
        b[6] = self.burst_complete;
        b[8..12].copy_from_slice(&self.offset.to_le_bytes());
        let n = self.data.len().min(MAX_DATA_LEN);
        b[HEADER_LEN..HEADER_LEN + n].copy_from_slice(&self.data[..n]);
        b
    }

    /// Whether this is a reply (ACK or NAK) rather than a request.
    pub fn is_reply(&self) -> bool {
        matches!(self.opcode, opcode::ACK | opcode::NAK)
    }

    /// A NAK for this request with `error`: seq + 1, the session echoed, size 1.
    pub fn nak(&self, error: FtpError) -> FtpPacket {
        FtpPacket {
            seq: self.seq.wrapping_add(1),
            session: self.session,
            opcode: opcode::NAK,
            size: 1,
            req_opcode: self.opcode,
            burst_complete: 0,
            offset: 0,
            data: vec![error as u8],
        }
    }
}

/// What a vehicle with no files and no sessions answers to `request`; None for a reply
/// (answering replies could make two vehicles talk to each other forever).
pub fn answer_without_files(request: &FtpPacket) -> Option<FtpPacket> {
    use opcode::*;
    if request.is_reply() {
        return None;
    }
    let error = if usize::from(request.size) > MAX_DATA_LEN {
        FtpError::InvalidDataSize
    } else {
        match request.opcode {
            // Requests that name a path: nothing exists.
            OPEN_FILE_RO | OPEN_FILE_WO | LIST_DIRECTORY | REMOVE_FILE | REMOVE_DIRECTORY | TRUNCATE_FILE
            | RENAME | CALC_FILE_CRC32 => FtpError::FileNotFound,
            // Requests on an open session: none can be open.
            TERMINATE_SESSION | READ_FILE | BURST_READ_FILE | WRITE_FILE => FtpError::InvalidSession,
            // Creating is not offered, and neither is anything newer or unknown.
            _ => FtpError::UnknownCommand,
        }
    };
    Some(request.nak(error))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// MAVProxy's first request: OpenFileRO of "@PARAM/param.pck?withdefaults=1", laid out
    /// by hand from the header description above.
    fn open_param_file(seq: u16, session: u8) -> Vec<u8> {
        let name = b"@PARAM/param.pck?withdefaults=1";
        let mut p = vec![0u8; 12];
        p[0] = (seq & 0xFF) as u8;
        p[1] = (seq >> 8) as u8;
        p[2] = session;
        p[3] = 4;
        p[4] = name.len() as u8;
        p.extend_from_slice(name);
        p
    }

    #[test]
    fn parses_a_hand_made_open_request() {
        let request = FtpPacket::parse(&open_param_file(0x0102, 77));
        assert_eq!(request.seq, 258);
        assert_eq!(request.session, 77);
        assert_eq!(request.opcode, opcode::OPEN_FILE_RO);
        assert_eq!(request.size, 31);
        assert_eq!(request.offset, 0);
        assert_eq!(request.data, b"@PARAM/param.pck?withdefaults=1");
        assert!(!request.is_reply());
    }

    #[test]
    fn an_open_request_gets_file_not_found_with_seq_plus_one_and_its_session() {
        let reply = answer_without_files(&FtpPacket::parse(&open_param_file(41, 9))).unwrap();
        let bytes = reply.to_payload();
        // seq 42, session 9, NAK, size 1, req_opcode OpenFileRO, error FileNotFound (10).
        assert_eq!(&bytes[..6], &[42, 0, 9, 129, 1, 4]);
        assert_eq!(bytes[12], 10);
        assert!(bytes[13..].iter().all(|&b| b == 0));
        assert_eq!(bytes.len(), 251);
    }

    #[test]
    fn the_sequence_wraps() {
        let reply = answer_without_files(&FtpPacket::parse(&open_param_file(u16::MAX, 0))).unwrap();
        assert_eq!(reply.seq, 0);
    }

    #[test]
    fn every_request_opcode_gets_a_nak_with_a_reason() {
        // (opcode, error code) for every request opcode and a few unknown ones.
        let table: [(u8, u8); 20] = [
            (0, 7),
            (1, 4),
            (2, 7),
            (3, 10),
            (4, 10),
            (5, 4),
            (6, 7),
            (7, 4),
            (8, 10),
            (9, 7),
            (10, 10),
            (11, 10),
            (12, 10),
            (13, 10),
            (14, 10),
            (15, 4),
            (16, 7),
            (17, 7),
            (127, 7),
            (255, 7),
        ];
        for (op, error) in table {
            let mut payload = [0u8; 12];
            payload[3] = op;
            let reply = answer_without_files(&FtpPacket::parse(&payload))
                .unwrap_or_else(|| panic!("opcode {op} unanswered"));
            assert_eq!((reply.opcode, reply.req_opcode, reply.size), (129, op, 1), "opcode {op}");
            assert_eq!(reply.data, vec![error], "opcode {op}");
        }
    }

    #[test]
    fn replies_are_not_answered() {
        for op in [128u8, 129] {
            let mut payload = [0u8; 12];
            payload[3] = op;
            assert_eq!(answer_without_files(&FtpPacket::parse(&payload)), None, "opcode {op}");
        }
    }

    #[test]
    fn a_size_beyond_the_data_area_is_invalid_data_size() {
        let mut payload = open_param_file(1, 1);
        payload[4] = 240;
        let request = FtpPacket::parse(&payload);
        assert_eq!(request.data.len(), 239, "data clipped to the data area");
        assert_eq!(answer_without_files(&request).unwrap().data, vec![3]);
    }

    #[test]
    fn empty_and_overlong_payloads_parse() {
        let empty = FtpPacket::parse(&[]);
        assert_eq!((empty.seq, empty.opcode, empty.size), (0, 0, 0));
        assert!(empty.data.is_empty());
        let long = FtpPacket::parse(&[0xAB; 400]);
        assert_eq!(long.data.len(), 0xAB);
        assert_eq!(long.to_payload().len(), 251);
    }

    proptest! {
        #[test]
        fn any_payload_parses_and_round_trips(payload in proptest::collection::vec(any::<u8>(), 0..300)) {
            let packet = FtpPacket::parse(&payload);
            prop_assert!(packet.data.len() <= MAX_DATA_LEN);
            let again = FtpPacket::parse(&packet.to_payload());
            prop_assert_eq!(&again, &packet);
            if let Some(reply) = answer_without_files(&packet) {
                prop_assert_eq!(reply.opcode, opcode::NAK);
                prop_assert_eq!(reply.req_opcode, packet.opcode);
                prop_assert_eq!(reply.session, packet.session);
                prop_assert_eq!(reply.seq, packet.seq.wrapping_add(1));
            } else {
                prop_assert!(packet.is_reply());
            }
        }
    }
}
