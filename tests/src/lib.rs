//! Test support for telestudy's end-to-end tests (and for later issues' tests):
//!
//! - [`harness`]: run a test body, or child processes, in a private network namespace with
//!   multicast routed to `lo`, each test with its own LCM URL; every child is killed at the end.
//! - [`reference`]: the installed reference implementation (lcm-gen, Python, C compiler,
//!   lcm-logger, lcm-logplayer) driven from tests.
//! - [`torture`]: Rust types generated from `tests/lcm/*.lcm`, the generator's torture set.
#![forbid(unsafe_code)]

pub mod harness;
pub mod reference;

#[allow(clippy::all, unused_parens, non_snake_case)]
pub mod torture_types {
    include!(concat!(env!("OUT_DIR"), "/torture.rs"));
}
