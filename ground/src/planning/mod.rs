//! The paper's pipeline, pure: [`plan`] is each vehicle's trajectory planner (TP),
//! [`coordination`] its coordination manager (CM) and the coordination unit (CU), [`team`]
//! the whole of Figure 3 (plan, coordinate, replan, check); [`progress`] is how a CM follows
//! its vehicle along its plan in flight (progress, lag, ETA), and [`recoordination`] what the
//! CU and the TPs do when those ETAs spread (a new θ*, each vehicle's rest replanned to it and
//! spliced onto what it flies). [`limits`] are a vehicle's controller limits as planned to,
//! with where each came from.

pub mod coordination;
pub mod limits;
pub mod plan;
pub mod progress;
pub mod recoordination;
pub mod team;
