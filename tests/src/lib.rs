//! Test support for telestudy's end-to-end tests (and for later issues' tests):
//!
//! - [`harness`]: run a test body, or child processes, in a private network namespace with
//!   multicast routed to `lo`, each test with its own LCM URL; every child is killed at the end.
//! - [`bus`]: a tap on the bus and `rig up` as a child, for the rig's tests.
//! - [`reference`](mod@reference): the installed reference implementation (lcm-gen, Python, C compiler,
//!   lcm-logger, lcm-logplayer) driven from tests.
//! - [`torture_types`]: Rust types generated from `tests/lcm/*.lcm`, the generator's torture
//!   set; [`lcm15_types`]: from `tests/lcm15/*.lcm`, the LCM 1.5 constructs.
//! - [`lan`]: a lab LAN of network namespaces, joined by an impairing userspace switch
//!   (`lan-relay`), for the rig's tests across hosts.
//! - [`kinova`](mod@kinova): the stand-in Kinova SDK laid out for `--kinova-sdk`, its call log.
//! - [`bench`](mod@bench): what the benchmarks share.
//! - [`fixtures`]: what the study's end-to-end tests share (`tests/tests/e2e/session.rs`,
//!   `resume.rs`, `console.rs`, `report.rs`, `replay.rs`, `log.rs`, `cli.rs`): the binary run
//!   with a clean environment, a small study, its sessions, a tmux terminal.
#![forbid(unsafe_code)]

pub mod bus;
pub mod camera;
pub mod fixtures;
pub mod harness;
pub mod kinova;
pub mod lan;
pub mod reference;

/// What the benchmarks share.
pub mod bench {
    /// The `p`-th percentile (0 … 100) of `v` by nearest rank on the sorted values (sorts `v`);
    /// NaN for no values.
    pub fn pct(v: &mut [f64], p: f64) -> f64 {
        if v.is_empty() {
            return f64::NAN;
        }
        v.sort_by(f64::total_cmp);
        v[((p / 100.0) * (v.len() - 1) as f64).round() as usize]
    }

    /// Timings per frame: the median of this many from the same state (this machine's speed
    /// drifts by tens of percent within a run).
    pub const REPEATS: usize = 3;

    /// One frame of a stream as the planner node plans it, timed [`REPEATS`] times from the
    /// same `memory` (the median kept, in µs); `memory` then moves on by that frame.
    pub fn plan_frame(
        planner: &planner::Planner,
        req: &planner::PlanRequest,
        memory: &mut planner::Memory,
    ) -> (planner::Plan, f64) {
        let mut times = [0.0; REPEATS];
        let mut last = None;
        for t in &mut times {
            let mut m = memory.clone();
            let t0 = std::time::Instant::now();
            let plan = planner.plan_tracked(req, &mut m);
            *t = t0.elapsed().as_secs_f64() * 1e6;
            last = Some((plan, m));
        }
        let (plan, m) = last.expect("timed at least once");
        *memory = m;
        (plan, pct(&mut times, 50.0))
    }
}

#[allow(clippy::all, unused_parens, non_snake_case)]
pub mod torture_types {
    include!(concat!(env!("OUT_DIR"), "/torture.rs"));
}

/// Rust types generated from `tests/lcm15/*.lcm`: arrays sized by constants (LCM 1.5).
#[allow(clippy::all, unused_parens, non_snake_case)]
pub mod lcm15_types {
    include!(concat!(env!("OUT_DIR"), "/lcm15.rs"));
}
