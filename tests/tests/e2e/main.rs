//! The end-to-end tests: one test binary, one module per subject. One binary links once (where
//! 23 linked each their own copy of the workspace) and lets libtest run tests of different
//! subjects side by side; each test still owns its processes, files and network namespace.

mod calibration;
mod camera;
mod cli;
mod conformance;
mod console;
mod export;
mod faults;
mod interop;
mod kinova;
mod lan;
mod log;
mod planner_cli;
mod planner_node;
mod power;
mod replay;
mod report;
mod resume;
mod rig;
mod rig_check;
mod roundtrip;
mod session;
mod smoke;
mod transport;
