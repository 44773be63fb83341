//! Hostile datagrams and ticks into one vehicle: see `rendezvous_vehicle::fuzzing`.
//! The first byte picks the starting state (on the ground, or hovering in AUTO.LOITER).

#![no_main]

use libfuzzer_sys::fuzz_target;
use rendezvous_vehicle::Sim;
use rendezvous_vehicle::fuzzing::{fresh_vehicle, loitering_vehicle, run_program};
use std::sync::OnceLock;

fn start(selector: u8) -> Sim {
    static GROUND: OnceLock<Sim> = OnceLock::new();
    static LOITER: OnceLock<Sim> = OnceLock::new();
    if selector & 1 == 0 {
        GROUND.get_or_init(fresh_vehicle).clone()
    } else {
        LOITER.get_or_init(loitering_vehicle).clone()
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&selector, program)) = data.split_first() else { return };
    let mut sim = start(selector);
    run_program(&mut sim, program);
});
