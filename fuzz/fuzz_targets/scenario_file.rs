//! Arbitrary bytes as a scenario file: parsed strictly, planned when valid, never a panic.
//! See `rendezvous_ground::scenario::fuzzing`.

#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    rendezvous_ground::scenario::fuzzing::scenario_bytes(data);
});
