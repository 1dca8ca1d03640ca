//! Integration tests of the `swarm` binary, one module per area, sharing `util`.

mod util;

mod bench;
mod experiments;
mod fis;
mod hosts;
mod maps;
mod processes;
mod run_flags;
mod secured;
mod simulate;
mod threads;
mod traces;
mod tune;
