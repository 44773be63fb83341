//! The async shells, the only code here that owns sockets, processes and clocks: [`fly`]
//! around the flight executor, [`land`] around the lander, the [`vehicles`] they talk to
//! (processes started or attached), and the [`progress`] line.

pub mod fly;
pub mod land;
pub mod progress;
pub mod vehicles;
