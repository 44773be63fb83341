//! What a run leaves behind: the [`report`] (JSON and table), the paper's figures as PNG
//! ([`plots`]) and the Rerun [`recording`].

pub mod plots;
pub mod recording;
pub mod report;
