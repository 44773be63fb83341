//! The end-to-end tests, one test binary (`e2e`) so that the ground and Rerun are linked
//! once; a module per area:
//!
//! - [`coordination_in_flight`]: disturbed scenarios flown with re-coordination off and on.
//! - [`faults`]: the paper's flight with both vehicles behind fault proxies (loss, delay,
//!   a blackholed vehicle), and duplicated, reordered setpoints.
//! - [`flood`]: one vehicle under a flood of 50 000 datagrams a second keeps its rates,
//!   clock and memory and answers commands.
//! - [`ground_fly`]: `ground fly` with the vehicles it starts, or attached to running ones;
//!   bad scenarios, a vehicle killed mid-flight, Ctrl-C.
//! - [`holds_and_losses`]: a vehicle held in flight, with re-coordination off and on; a
//!   vehicle killed mid-flight with `on_vehicle_loss` `continue` and `abort`.
//! - [`hosts`]: vehicles on their own loopback addresses with the same ports, flown by
//!   address.
//! - [`interop_mavproxy`]: MAVProxy driven through its stdin, one vehicle and three.
//! - [`interop_mavsdk`]: MAVSDK's native and gRPC bindings fly vehicles.
//! - [`interop_pymavlink`]: every observable docs/interop.md item checked with pymavlink, and a
//!   user's own pymavlink ground.
//! - [`killed_ground`]: `ground fly` SIGKILLed before arming, in flight and while landing:
//!   what its report and recording keep, `ground land --run` and `ground stop --run`.
//! - [`overload`]: an overloaded ground (setpoints it cannot stream) holds and lands
//!   everyone and names the measure; five vehicles at real time report none.
//! - [`process_faults`]: the ground killed mid-flight (failsafes, `ground land`), a vehicle
//!   that does not answer, a vehicle restarted.
//! - [`recording`]: the Rerun recording of the paper's flight read back by the Rerun CLI.
//! - [`signing`]: MAVLink 2 signing against pymavlink's attacks, SETUP_SIGNING, MAVProxy's
//!   passphrase, the signed ground.
//! - [`swarm`]: ten vehicles at real time, every stream at its rate.
//! - [`tracking`]: the paper's plans flown by the vehicle's controller in one process.
//! - [`vehicle_process`]: the `vehicle` binary over loopback UDP: rates, commands,
//!   parameters, peers, process life.
//!
//! One area alone: `cargo test -p rendezvous-tests --test e2e vehicle_process::` (a module
//! path, or any part of a test's name).
//!
//! The tests of all areas run side by side, two at a time on two cores; the ones that
//! measure rates and timing run alone (`rendezvous_tests::load`).

mod coordination_in_flight;
mod faults;
mod flood;
mod ground_fly;
mod holds_and_losses;
mod hosts;
mod interop_mavproxy;
mod interop_mavsdk;
mod interop_pymavlink;
mod killed_ground;
mod overload;
mod process_faults;
mod recording;
mod signing;
mod swarm;
mod tracking;
mod vehicle_process;
