//! A minimal ground control station for tests, on our own MAVLink link: it sends to vehicle
//! addresses and waits for what they send back, as QGroundControl would on one port.

use mavlink::dialects::common::MavMessage;
use rendezvous_common::link::{LinkConfig, MavLink};
use rendezvous_common::proto::Px4Mode;
use rendezvous_common::proto::command::CommandAck;
use rendezvous_common::proto::encode::Outgoing;
use rendezvous_common::proto::mode::MODE_FLAG_CUSTOM_MODE_ENABLED;
use rendezvous_common::proto::wire::Frame;
use rendezvous_ground::link::{self, GROUND_COMPONENT_ID, GROUND_SYSTEM_ID};
use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::Mutex;
use std::time::Duration;
use tokio::time::Instant;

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
        let link =
            MavLink::bind(LinkConfig::new(bind, GROUND_SYSTEM_ID, GROUND_COMPONENT_ID)).await.expect("bind");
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
        self.send(to, &link::gcs_heartbeat()).await;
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

    /// Sends COMMAND_LONG `command` for system `target`'s autopilot to `to` (as the ground
    /// sends one, [`link::command`]) and waits for its ACK.
    pub async fn command(
        &self,
        to: SocketAddr,
        target: u8,
        command: u16,
        params: [f32; 7],
    ) -> Option<CommandAck> {
        self.send(to, &link::command(target, command, 0, params)).await;
        self.wait_for(Duration::from_secs(2), |sender, frame| {
            CommandAck::from_frame(frame).filter(|ack| sender == to && ack.command == command)
        })
        .await
    }
}

/// MAV_CMD_DO_SET_MODE's params for a PX4 mode: custom mode enabled, its main and sub mode.
pub fn set_mode_params(mode: Px4Mode) -> [f32; 7] {
    let (flags, main, sub) = (MODE_FLAG_CUSTOM_MODE_ENABLED, mode.main_mode(), mode.sub_mode());
    [f32::from(flags), f32::from(main), f32::from(sub), 0.0, 0.0, 0.0, 0.0]
}

/// A current-thread runtime, for a plain test that talks through a [`TestGcs`] in between
/// blocking on processes.
pub fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread().enable_all().build().expect("a tokio runtime")
}
