//! The paper's pipeline, pure: [`plan`] is each vehicle's trajectory planner (TP),
//! [`coordination`] its coordination manager (CM) and the coordination unit (CU), [`team`]
//! the whole of Figure 3 (plan, coordinate, replan, check).

pub mod coordination;
pub mod plan;
pub mod team;
