//! Per-frame cost of the planner as the node runs it: seeded camera streams of a hand
//! approaching the cup (30 Hz, tremor, closing fingers), planned frame by frame with the
//! shipped models, once with the multistart spread over frames (`plan_tracked`, what the node
//! does) and once with the whole multistart every frame (`plan`). Prints latency percentiles
//! and how often the tracked objective matches the full one. Numbers only, nothing asserted:
//! `cargo bench -p telestudy-tests --bench frames [-- STREAMS]`.
use std::time::Instant;

use planner::schema::rotvec_to_quaternion;
use planner::{Controller, Gain, Hand, HandSample, Memory, PlanRequest, Probability};
use rig::random::{normal, uniform, SplitMix64};
use telestudy_tests::bench::{pct, plan_frame, REPEATS};

struct Gauss(SplitMix64);

impl Gauss {
    fn uniform(&mut self) -> f64 {
        uniform(&mut self.0)
    }
    fn normal(&mut self, mean: f64, sd: f64) -> f64 {
        mean + sd * normal(&mut self.0)
    }
}

fn median(v: &mut [f64]) -> f64 {
    pct(v, 50.0)
}

fn main() {
    let streams: usize = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(40);
    let planner = orchestrator::planning::models::load_planner(Hand::Mico3, None, None)
        .expect("shipped models");
    let frames = 90;
    let (mut t_tracked, mut t_full) = (Vec::new(), Vec::new());
    let (mut same, mut better, mut worse, mut worst) = (0usize, 0usize, 0usize, 0.0f64);
    for s in 0..streams {
        let mut g = Gauss(SplitMix64::new(1000 + s as u64));
        let rest = [
            g.normal(-0.25, 0.05),
            g.normal(0.25, 0.05),
            g.normal(0.30, 0.05),
        ];
        let goal = [
            g.normal(-0.06, 0.03),
            g.normal(0.45, 0.03),
            g.normal(0.08, 0.03),
        ];
        let rot = [g.normal(0.1, 0.2), g.normal(1.3, 0.3), g.normal(0.0, 0.2)];
        let close: Vec<f64> = (0..5)
            .map(|_| g.normal(0.75, 0.15).clamp(0.0, 1.0))
            .collect();
        let intent = (s % 3 == 0)
            .then(|| [0.0; 3].map(|_| Probability::new(g.uniform()).expect("in [0, 1]")));
        let mut memory = Memory::default();
        let mut warm: Option<Vec<f64>> = None;
        for i in 0..frames {
            let t = (i as f64 / (frames - 1) as f64).min(1.0);
            let ease = t * t * (3.0 - 2.0 * t);
            let pos: [f64; 3] = std::array::from_fn(|k| {
                rest[k] + ease * (goal[k] - rest[k]) + g.normal(0.0, 0.002)
            });
            let r: [f64; 3] =
                std::array::from_fn(|k| rot[k] * (0.3 + 0.7 * ease) + g.normal(0.0, 0.01));
            let fingers: [f64; 5] = std::array::from_fn(|k| {
                (0.1 + ease * (close[k] - 0.1) + g.normal(0.0, 0.01)).clamp(0.0, 1.0)
            });
            let Ok(sample) = HandSample::new(pos, rotvec_to_quaternion(r), fingers) else {
                continue;
            };
            let req = PlanRequest {
                controller: Controller::Knitro,
                sample,
                intent,
                gain: Gain::ONE,
            };
            let (a, t) = plan_frame(&planner, &req, &mut memory);
            t_tracked.push(t);
            let mut times = [0.0; REPEATS];
            let mut b = None;
            for t in &mut times {
                let t0 = Instant::now();
                b = Some(planner.plan(&req, warm.as_deref()));
                *t = t0.elapsed().as_secs_f64() * 1e6;
            }
            let b = b.expect("timed at least once");
            t_full.push(median(&mut times));
            warm = Some(b.robot.clone());
            let gap = a.objective - b.objective;
            if gap.abs() <= 1e-6 {
                same += 1;
            } else if gap < 0.0 {
                better += 1;
            } else {
                worse += 1;
                worst = worst.max(gap);
            }
        }
    }
    let n = t_tracked.len();
    println!(
        "{streams} streams x {frames} frames (knitro, mico3, shipped models): {n} frames, each timed as the median of {REPEATS}"
    );
    for (name, v) in [
        ("tracked (node)", &mut t_tracked),
        ("full every frame", &mut t_full),
    ] {
        println!(
            "  {name:17} p50 {:6.0} us  p99 {:6.0} us  max {:6.0} us  mean {:6.0} us",
            pct(v, 50.0),
            pct(v, 99.0),
            pct(v, 100.0),
            v.iter().sum::<f64>() / n as f64
        );
    }
    println!(
        "  tracked objective vs full: within 1e-6 on {:.1}%, lower on {:.1}%, higher on {:.1}% (worst {:.2e})",
        100.0 * same as f64 / n as f64,
        100.0 * better as f64 / n as f64,
        100.0 * worse as f64 / n as f64,
        worst
    );
}
