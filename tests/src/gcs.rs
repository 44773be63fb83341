//! A minimal ground control station for tests, on our own MAVLink link: it sends to vehicle
//! addresses and waits for what they send back, as QGroundControl would on one port.

use mavlink::dialects::common::MavMessage;
use rendezvous_common::link::{LinkConfig, MavLink};
use rendezvous_common::proto::build::gcs_heartbeat;
use rendezvous_common::proto::command::{CommandAck, CommandLong};
use rendezvous_common::proto::encode::{Outgoing, RawMessage};
use rendezvous_common::proto::wire::Frame;
use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::Mutex;
use std::time::Duration;
use tokio::time::Instant;

/// The system id QGroundControl uses for itself.
pub const GCS_SYSTEM_ID: u8 = 255;
pub const GCS_COMPONENT_ID: u8 = 190;

pub struct TestGcs {
    link: MavLink,
    /// Frames received but not yet looked at: a datagram may hold several, and a wait that
    /// finds what it wants in one leaves the frames after it for the next wait, as a
    /// stream parser (pymavlink, QGroundControl) does.
    pending: Mutex<VecDeque<(SocketAddr, Frame)>>,
}

impl TestGcs {
    /// Binds a free loopback port.
    pub async fn bind() -> TestGcs {
        let bind: SocketAddr = "127.0.0.1:0".parse().unwrap();
        let link = MavLink::bind(LinkConfig::new(bind, GCS_SYSTEM_ID, GCS_COMPONENT_ID)).await.expect("bind");
        TestGcs { link, pending: Mutex::new(VecDeque::new()) }
    }

    fn pending(&self) -> std::sync::MutexGuard<'_, VecDeque<(SocketAddr, Frame)>> {
        self.pending.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// The next frame with its sender, from what is pending or else the next datagram.
    async fn next_frame(&self, deadline: Instant) -> Option<(SocketAddr, Frame)> {
        loop {
            if let Some(next) = self.pending().pop_front() {
                return Some(next);
            }
            let received = tokio::time::timeout_at(deadline, self.link.recv()).await.ok()?.ok()?;
            self.pending().extend(received.frames.into_iter().map(|frame| (received.from, frame)));
        }
    }

    pub fn local_addr(&self) -> SocketAddr {
        self.link.local_addr()
    }

    /// The link's counters (datagrams received among them).
    pub fn stats(&self) -> rendezvous_common::link::LinkStats {
        self.link.stats()
    }

    pub async fn send(&self, to: SocketAddr, message: &impl Outgoing) {
        self.link.send_to(to, message).await.expect("send on loopback");
    }

    /// Says hello as a GCS does, so the vehicle adds us to its peers.
    pub async fn hello(&self, to: SocketAddr) {
        self.send(to, &gcs_heartbeat()).await;
    }

    /// The first (sender, frame) for which `pick` returns something, within `timeout`; the
    /// frames before it are passed over, those after it stay for the next wait.
    pub async fn wait_for<T>(
        &self,
        timeout: Duration,
        mut pick: impl FnMut(SocketAddr, &Frame) -> Option<T>,
    ) -> Option<T> {
        let deadline = Instant::now() + timeout;
        loop {
            let (from, frame) = self.next_frame(deadline).await?;
            if let Some(found) = pick(from, &frame) {
                return Some(found);
            }
        }
    }

    /// Every frame received during `duration` (and any still pending), with its sender.
    pub async fn collect(&self, duration: Duration) -> Vec<(SocketAddr, Frame)> {
        let mut frames: Vec<_> = self.pending().drain(..).collect();
        let deadline = Instant::now() + duration;
        while let Ok(Ok(received)) = tokio::time::timeout_at(deadline, self.link.recv()).await {
            frames.extend(received.frames.into_iter().map(|frame| (received.from, frame)));
        }
        frames
    }

    /// The next decoded message from `from` matching `pick`.
    pub async fn wait_message<T>(
        &self,
        from: SocketAddr,
        timeout: Duration,
        mut pick: impl FnMut(&MavMessage) -> Option<T>,
    ) -> Option<T> {
        self.wait_for(
            timeout,
            |sender, frame| {
                if sender == from { frame.message.as_ref().and_then(&mut pick) } else { None }
            },
        )
        .await
    }

    /// Sends COMMAND_LONG `command` for system `target` to `to` and waits for its ACK.
    pub async fn command(
        &self,
        to: SocketAddr,
        target: u8,
        command: u16,
        params: [f32; 7],
    ) -> Option<CommandAck> {
        self.send(to, &command_long(target, command, params)).await;
        self.wait_for(Duration::from_secs(2), |sender, frame| {
            CommandAck::from_frame(frame).filter(|ack| sender == to && ack.command == command)
        })
        .await
    }
}

/// COMMAND_LONG as raw bytes, so that commands the dialect lacks can be sent too.
pub fn command_long(target: u8, command: u16, params: [f32; 7]) -> RawMessage {
    let message =
        CommandLong { target_system: target, target_component: 1, command, confirmation: 0, params };
    message.to_raw()
}
