//! Solve time of each controller, cold and warm, and of one Clarabel subproblem. The models
//! are fitted from synthetic demonstrations made here (the planner crate has no IO and never
//! sees the rig's ground truth); `bench/compare.py` measures the shipped models end to end.
use criterion::{black_box, criterion_group, criterion_main, Criterion};
use planner::bench::{synthetic_demos, BoxQp};
use planner::gmm::{Covariance, FitOptions};
use planner::{
    Controller, Demos, Gain, GraspModel, Hand, HandSample, Memory, PlanRequest, Planner,
    Probability, Scene,
};

fn demos(hand: Hand, seed: u64) -> Demos {
    synthetic_demos(hand, seed, 60)
}

fn bench(c: &mut Criterion) {
    let scene = Scene::default();
    let opts = FitOptions {
        covariance: Covariance::Diagonal,
        ..Default::default()
    };
    let robot = GraspModel::fit(&demos(Hand::Mico3, 1), &scene, &opts).unwrap();
    let human = GraspModel::fit(&demos(Hand::Human, 2), &scene, &opts).unwrap();
    let p = Planner::new(robot, &human).unwrap();
    let sample =
        HandSample::new([-0.05, 0.45, 0.08], [0.8253, 0.0, 0.5646, 0.0], [0.7; 5]).unwrap();
    let intent = Some([0.8, 0.3, 0.78].map(|v| Probability::new(v).unwrap()));
    for ctl in [Controller::Mimic, Controller::Intent, Controller::Knitro] {
        let req = PlanRequest {
            controller: ctl,
            sample,
            intent,
            gain: Gain::ONE,
        };
        c.bench_function(&format!("{}/cold", ctl.name()), |b| {
            b.iter(|| p.plan(black_box(&req), None))
        });
        let warm = p.plan(&req, None).robot;
        c.bench_function(&format!("{}/warm", ctl.name()), |b| {
            b.iter(|| p.plan(black_box(&req), Some(&warm)))
        });
    }
    // A camera stream: the hand approaches the cup over 90 frames (3 s at 30 Hz), planned as
    // the node plans (the multistart spread over frames); the time is per frame.
    let frames: Vec<HandSample> = (0..90)
        .map(|i| {
            let t = i as f64 / 89.0;
            HandSample::new(
                [-0.25 + 0.19 * t, 0.30 + 0.15 * t, 0.25 - 0.19 * t],
                [0.8253, 0.0, 0.5646, 0.0],
                [0.2 + 0.6 * t; 5],
            )
            .unwrap()
        })
        .collect();
    c.bench_function("knitro/stream_per_frame", |b| {
        b.iter_custom(|iters| {
            let start = std::time::Instant::now();
            for _ in 0..iters {
                let mut memory = Memory::default();
                for f in &frames {
                    let req = PlanRequest {
                        controller: Controller::Knitro,
                        sample: *f,
                        intent: None,
                        gain: Gain::ONE,
                    };
                    black_box(p.plan_tracked(&req, &mut memory));
                }
            }
            start.elapsed() / frames.len() as u32
        })
    });
    let mut qp = BoxQp::new(9).unwrap();
    let h: Vec<f64> = (0..81)
        .map(|i| if i % 10 == 0 { 2.0 } else { 0.1 })
        .collect();
    let g = vec![0.3; 9];
    let (lo, hi) = (vec![-0.5; 9], vec![0.5; 9]);
    c.bench_function("clarabel_box_qp_9", |b| {
        b.iter(|| qp.solve(black_box(&h), &g, &lo, &hi, None))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
