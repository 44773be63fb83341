//! The async shells, the only code here that owns sockets, processes and clocks: [`fly`]
//! around the flight executor, [`land`] around the lander, [`stop`] for the processes a
//! killed ground left, the [`vehicles`] they talk to (processes started or attached), and
//! the [`progress`] line.

pub mod fly;
pub mod land;
pub mod progress;
pub mod stop;
pub mod vehicles;
