//! Encode/decode throughput of the two largest hot-path messages.
use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use lcm::Message;
use lcmtypes::telestudy::{GraspPlanT, HandPoseT};

fn hand() -> HandPoseT {
    HandPoseT {
        utime: 1_700_000_000_000_000,
        seq: 12345,
        tracking: true,
        confidence: 0.9,
        position: vec![0.05, 0.4, 0.12],
        orientation: vec![0.9, 0.1, 0.3, 0.2],
        fingers: vec![0.1, 0.2, 0.3, 0.4, 0.5],
        lost: HandPoseT::LOST_NONE,
    }
}

fn plan() -> GraspPlanT {
    GraspPlanT {
        utime: 1_700_000_000_000_000,
        seq: 7,
        hand_seq: 12345,
        hand_utime: 1_700_000_000_000_000,
        controller: GraspPlanT::CONTROLLER_KNITRO,
        num_tasks: 3,
        p_task: vec![0.8, 0.3, 0.78],
        num_combinations: 8,
        p_human: vec![0.125; 8],
        p_robot: vec![0.125; 8],
        num_human_features: 9,
        human_features: vec![0.1; 9],
        num_robot_features: 9,
        robot_features: vec![0.2; 9],
        num_weights: 9,
        weights: vec![0.5; 9],
        gamma: 1.5,
        objective: 0.25,
        iterations: 12,
        solve_us: 250,
        status: GraspPlanT::STATUS_OK,
        status_text: "converged".into(),
    }
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("codec");
    let h = hand();
    let hb = h.encode().unwrap();
    g.throughput(Throughput::Bytes(hb.len() as u64));
    g.bench_function("hand_pose_t/encode", |b| {
        b.iter(|| black_box(&h).encode().unwrap())
    });
    g.bench_function("hand_pose_t/decode", |b| {
        b.iter(|| HandPoseT::decode(black_box(&hb)).unwrap())
    });
    let p = plan();
    let pb = p.encode().unwrap();
    g.throughput(Throughput::Bytes(pb.len() as u64));
    g.bench_function("grasp_plan_t/encode", |b| {
        b.iter(|| black_box(&p).encode().unwrap())
    });
    g.bench_function("grasp_plan_t/decode", |b| {
        b.iter(|| GraspPlanT::decode(black_box(&pb)).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
