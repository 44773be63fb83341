//! The trajectory planner (TP).
