//! How the planner's target reaches the MICO's trajectory FIFO, measured on the stand-in SDK
//! through the real driver (`rig::kinova_arm::KinovaArm`) at its 100 Hz control rate, targets
//! at the planner's 30 Hz: a ramp at 0.1 m/s for 2 s (lag behind it, overshoot when it stops),
//! then a 10 cm step (time to within 2 mm, overshoot). Wall-clock time, as the arm runs.
//!
//! `cargo bench -p telestudy-tests --bench arm_feed` (after `cargo build --workspace`).

use std::time::{Duration, Instant};

use kinova::frames::BaseFrame;
use rig::kinova_arm::{Feed, KinovaArm, KinovaConfig};
use rig::mico::{ArmTarget, Driver, MicoConfig, HOME};
use rig::topology::Arm;
use telestudy_tests::kinova::standin_sdk;

const RAMP_SPEED: f64 = 0.1;
const RAMP_S: f64 = 2.0;
const HOLD_S: f64 = 1.5;
const STEP_M: f64 = 0.1;
const END_S: f64 = RAMP_S + 2.0 * HOLD_S;

fn target_at(t: f64) -> [f64; 3] {
    let x = RAMP_SPEED * t.min(RAMP_S);
    let y = if t >= RAMP_S + HOLD_S { STEP_M } else { 0.0 };
    [HOME[0] + x, HOME[1] + y, HOME[2]]
}

struct Run {
    lag_ms_mean: f64,
    lag_ms_max: f64,
    ramp_overshoot_mm: f64,
    settle_ms: f64,
    step_overshoot_mm: f64,
}

fn run(sdk: &std::path::Path, feed: Feed) -> Run {
    let caps = MicoConfig::default();
    let mut arm = KinovaArm::open(&KinovaConfig {
        sdk: sdk.to_owned(),
        frame: BaseFrame {
            origin: [0.0; 3],
            yaw: Arm::DEFAULT_BASE_YAW_DEG.to_radians(),
        },
        feed,
    })
    .expect("the stand-in opens");
    let start = Instant::now();
    let period = Duration::from_millis(10);
    let mut next_tick = start;
    let mut next_command = 0.0;
    let mut samples = Vec::new();
    loop {
        let t = start.elapsed().as_secs_f64();
        if t > END_S {
            break;
        }
        let now = (t * 1e6) as i64;
        if t >= next_command {
            let target = ArmTarget {
                position: target_at(t),
                orientation: [1.0, 0.0, 0.0, 0.0],
                finger_turns: [0.0; 3],
                max_linear_speed: caps.max_linear_speed,
                max_angular_speed: caps.max_angular_speed,
            };
            arm.set_target(&target, now).unwrap();
            next_command += 1.0 / 30.0;
        }
        arm.step(now).unwrap();
        samples.push((t, arm.state().position));
        next_tick += period;
        std::thread::sleep(next_tick.saturating_duration_since(Instant::now()));
    }
    arm.halt(0).unwrap();
    arm.close().unwrap();

    let lags: Vec<f64> = samples
        .iter()
        .filter(|(t, _)| (0.5..RAMP_S).contains(t))
        .map(|(t, p)| (target_at(*t)[0] - p[0]) / RAMP_SPEED * 1e3)
        .collect();
    let end_x = HOME[0] + RAMP_SPEED * RAMP_S;
    let ramp_overshoot = samples
        .iter()
        .filter(|(t, _)| (RAMP_S..RAMP_S + HOLD_S).contains(t))
        .map(|(_, p)| p[0] - end_x)
        .fold(0.0f64, f64::max);
    let step_at = RAMP_S + HOLD_S;
    let goal = HOME[1] + STEP_M;
    let after: Vec<&(f64, [f64; 3])> = samples.iter().filter(|(t, _)| *t >= step_at).collect();
    let settled = after
        .iter()
        .position(|(_, p)| (p[1] - goal).abs() < 2e-3)
        .map_or(f64::NAN, |i| (after[i].0 - step_at) * 1e3);
    let step_overshoot = after
        .iter()
        .map(|(_, p)| p[1] - goal)
        .fold(0.0f64, f64::max);
    Run {
        lag_ms_mean: lags.iter().sum::<f64>() / lags.len() as f64,
        lag_ms_max: lags.iter().copied().fold(f64::MIN, f64::max),
        ramp_overshoot_mm: ramp_overshoot * 1e3,
        settle_ms: settled,
        step_overshoot_mm: step_overshoot * 1e3,
    }
}

fn main() {
    // The stand-in, like the real command layer, loads its comm layer by bare name: its folder
    // must be on the search path from the start, so the bench lays it out once and runs again
    // with it (the folder named in SDK_ENV, removed by the first run when the second ends).
    const SDK_ENV: &str = "ARM_FEED_SDK";
    if std::env::var_os(SDK_ENV).is_none() {
        let dir = tempfile::tempdir().unwrap();
        let sdk = standin_sdk(dir.path());
        let status = std::process::Command::new(std::env::current_exe().unwrap())
            .args(std::env::args_os().skip(1))
            .env("LD_LIBRARY_PATH", &sdk)
            .env(SDK_ENV, &sdk)
            .status()
            .expect("run the bench with the stand-in on the search path");
        drop(dir);
        std::process::exit(status.code().unwrap_or(1));
    }
    let sdk = std::path::PathBuf::from(std::env::var_os(SDK_ENV).unwrap());
    println!("feed      ramp lag mean  max     ramp overshoot  step: to 2 mm  overshoot");
    for feed in [Feed::Replace, Feed::Velocity] {
        let r = run(&sdk, feed);
        println!(
            "{:<9} {:>8.1} ms {:>6.1} ms {:>9.2} mm {:>12.0} ms {:>8.2} mm",
            feed.name(),
            r.lag_ms_mean,
            r.lag_ms_max,
            r.ramp_overshoot_mm,
            r.settle_ms,
            r.step_overshoot_mm
        );
    }
}
