//! Drawing one simulated study of a design from its effects: the operators' trials and answers,
//! the evaluators' rankings, as the report's [`Sample`] (the model is in `effects.rs`).

use rig::random::{uniform, SplitMix64};

use super::effects::{Design, Effects, Shares};
use crate::report::analysis::{Cell, Evaluator, Operator, Sample};
use store::Polarity;

/// Standard normals by Marsaglia and Tsang's ziggurat (128 layers): one 64-bit draw for
/// nearly every normal, without a logarithm or a sine (the simulation's hot loop).
pub struct Gauss {
    rng: SplitMix64,
}

/// The layers: `x[i]` the right edge of layer i (x[0] the base's virtual width, x[1] = R,
/// x[128] = 0) and `f[i] = exp(−x[i]²/2)`.
struct Layers {
    x: [f64; 129],
    f: [f64; 129],
}

const LAYERS: usize = 128;
/// The tail's start and every layer's area, for 128 layers.
const R: f64 = 3.442_619_855_899;
const V: f64 = 9.912_563_035_262_17e-3;

fn layers() -> &'static Layers {
    static L: std::sync::OnceLock<Layers> = std::sync::OnceLock::new();
    L.get_or_init(|| {
        let f = |x: f64| (-0.5 * x * x).exp();
        let mut x = [0.0; 129];
        x[0] = V / f(R);
        x[1] = R;
        for i in 1..LAYERS - 1 {
            let y = f(x[i]) + V / x[i];
            x[i + 1] = if y >= 1.0 {
                0.0
            } else {
                (-2.0 * y.ln()).sqrt()
            };
        }
        x[LAYERS] = 0.0;
        let mut fx = [0.0; 129];
        for (o, xi) in fx.iter_mut().zip(&x) {
            *o = f(*xi);
        }
        Layers { x, f: fx }
    })
}

impl Gauss {
    pub fn new(seed: u64) -> Gauss {
        Gauss {
            rng: SplitMix64::new(seed),
        }
    }

    pub fn draw(&mut self) -> f64 {
        let l = layers();
        loop {
            let bits = self.rng.next_u64();
            let i = (bits & 0x7f) as usize;
            // The top 53 bits as a uniform in [−1, 1).
            let u = (bits >> 11) as f64 / (1u64 << 52) as f64 - 1.0;
            let z = u * l.x[i];
            if z.abs() < l.x[i + 1] {
                return z;
            }
            if i == 0 {
                // The tail beyond R (Marsaglia's method).
                loop {
                    let a = -uniform(&mut self.rng).max(1e-300).ln() / R;
                    let b = -uniform(&mut self.rng).max(1e-300).ln();
                    if 2.0 * b > a * a {
                        return if u < 0.0 { -(R + a) } else { R + a };
                    }
                }
            }
            // The wedge between the layer's rectangle and the curve.
            let y = l.f[i] + uniform(&mut self.rng) * (l.f[i + 1] - l.f[i]);
            if y < (-0.5 * z * z).exp() {
                return z;
            }
        }
    }
}

/// One operator's latent effects for one measure: its own, and its own per controller, scaled
/// by the shares; and the scale of a trial's own part.
struct Latent {
    own: [f64; 3],
    trial: f64,
}

impl Latent {
    fn draw(g: &mut Gauss, s: Shares) -> Latent {
        let shared = s.operator.sqrt() * g.draw();
        let own = [0, 1, 2].map(|_| shared + s.operator_controller.sqrt() * g.draw());
        Latent {
            own,
            trial: (1.0 - s.operator - s.operator_controller).max(0.0).sqrt(),
        }
    }

    fn at(&self, g: &mut Gauss, c: usize, sign: f64) -> f64 {
        sign * self.own[c] + self.trial * g.draw()
    }
}

/// `n` operators, each running the design's analysed trials and answering every item after
/// each.
pub fn operators(e: &Effects, d: &Design, n: usize, g: &mut Gauss) -> Sample {
    let mut s = Sample::default();
    operators_into(e, d, n, g, &mut s);
    s
}

/// [`operators`] into `s`, its buffers reused (a replicate allocates nothing once warm).
pub fn operators_into(e: &Effects, d: &Design, n: usize, g: &mut Gauss, s: &mut Sample) {
    let cut: [[Option<f64>; 3]; 3] = e
        .success
        .map(|row| row.map(|p| p.map(stats::normal_quantile)));
    if s.items.len() != e.likert.len() {
        s.items = e
            .likert
            .iter()
            .map(|i| (i.key.clone(), i.polarity))
            .collect();
    }
    s.criteria.clear();
    s.evaluators.clear();
    s.operators.truncate(n);
    s.operators.resize_with(n, Operator::default);
    for o in &mut s.operators {
        let success = Latent::draw(g, e.success_shares);
        let time = Latent::draw(g, e.time_shares);
        let attitude = Latent::draw(g, e.likert_shares);
        o.answers.resize_with(e.likert.len(), Default::default);
        for c in 0..3 {
            for t in 0..3 {
                let cell: &mut Cell = &mut o.cells[c][t];
                cell.trials = 0;
                cell.successes = 0;
                cell.times.clear();
                if t == 0 {
                    for a in &mut o.answers {
                        a[c].clear();
                    }
                }
                let Some(cut) = cut[c][t].filter(|_| d.has(t)) else {
                    continue;
                };
                let (mu, sd) = e.log_time[c][t];
                let m = d.trials[c];
                for _ in 0..m {
                    cell.trials += 1;
                    if success.at(g, c, 1.0) < cut {
                        cell.successes += 1;
                        cell.times.push((mu + sd * time.at(g, c, 1.0)).exp());
                    }
                }
                // Every trial's questionnaire: each item's answers of the cell at once.
                for (j, item) in e.likert.iter().enumerate() {
                    let Some(th) = &item.thresholds[c] else {
                        continue;
                    };
                    let sign = match item.polarity {
                        Polarity::Positive => 1.0,
                        Polarity::Negative => -1.0,
                    };
                    let answers = &mut o.answers[j][c];
                    for _ in 0..m {
                        let z = attitude.at(g, c, sign);
                        let answer = 1 + th.iter().filter(|k| z > **k).count();
                        answers.push(answer as f64);
                    }
                }
            }
        }
    }
}

/// `n` evaluators, each ranking the design's sets of every task by every criterion.
pub fn evaluators(e: &Effects, d: &Design, n: usize, g: &mut Gauss) -> Sample {
    let mut s = Sample::default();
    evaluators_into(e, d, n, g, &mut s);
    s
}

/// [`evaluators`] into `s`, its buffers reused.
pub fn evaluators_into(e: &Effects, d: &Design, n: usize, g: &mut Gauss, s: &mut Sample) {
    if s.criteria.len() != e.ranks.len() {
        s.criteria = e.ranks.iter().map(|r| r.criterion.clone()).collect();
    }
    s.items.clear();
    s.operators.clear();
    s.evaluators.truncate(n);
    s.evaluators.resize_with(n, Evaluator::default);
    for ev in &mut s.evaluators {
        ev.rankings.resize_with(e.ranks.len(), Default::default);
        for (k, crit) in e.ranks.iter().enumerate() {
            let taste = [0, 1, 2].map(|_| crit.sigma_v * g.draw());
            for t in 0..3 {
                let out = &mut ev.rankings[k][t];
                out.clear();
                if !d.has(t) {
                    continue;
                }
                let mu = crit.utility[t];
                for _ in 0..d.sets_per_task {
                    let u = [0, 1, 2].map(|c| mu[c] + taste[c] + g.draw());
                    // Rank 1: the highest utility.
                    let rank =
                        [0, 1, 2].map(|c| 1.0 + u.iter().filter(|x| **x > u[c]).count() as f64);
                    out.push(rank);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::power::effects::Effects;

    #[test]
    fn the_ziggurat_draws_standard_normals() {
        let mut g = Gauss::new(5);
        let n = 400_000;
        let z: Vec<f64> = (0..n).map(|_| g.draw()).collect();
        let m = z.iter().sum::<f64>() / n as f64;
        let v = z.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n as f64;
        // Standard errors: 1/√n = 0.0016 for the mean, √(2/n) = 0.0022 for the variance.
        assert!(m.abs() < 0.008 && (v - 1.0).abs() < 0.011, "{m} {v}");
        // Φ at a few points, the tail beyond R included (standard error ≤ 0.0008).
        for x in [-3.6, -1.96, -0.5, 0.0, 1.0, 2.5, 3.6] {
            let share = z.iter().filter(|z| **z < x).count() as f64 / n as f64;
            assert!((share - stats::normal_cdf(x)).abs() < 0.004, "{x}: {share}");
        }
    }

    #[test]
    fn draws_keep_the_sources_rates_and_the_designs_counts() {
        let e = Effects::paper(0.2);
        let d = Design::of(&study::protocol::Protocol::paper());
        let mut g = Gauss::new(7);
        let s = operators(&e, &d, 400, &mut g);
        let (x, n) = s.operators.iter().fold((0, 0), |(x, n), o| {
            let c = &o.cells[1][planner::Task::Handover.index()];
            (x + c.successes, n + c.trials)
        });
        // 6 KNITRO handover trials each; the marginal rate is the paper's 24 of 30, give or
        // take 3 standard errors of 2,400 clustered trials.
        assert_eq!(n, 2_400);
        let rate = f64::from(x) / f64::from(n);
        assert!((rate - 0.8).abs() < 0.03, "{rate}");
        assert_eq!(s.operators[0].cells[0][0].trials, 12);
        let r = evaluators(&e, &d, 3, &mut g);
        assert_eq!(r.evaluators[0].rankings[0][0].len(), 18);
        for ranking in &r.evaluators[2].rankings[2][1] {
            let mut v = ranking.to_vec();
            v.sort_by(f64::total_cmp);
            assert_eq!(v, vec![1.0, 2.0, 3.0]);
        }
        // The same seed, the same study.
        assert_eq!(
            operators(&e, &d, 5, &mut Gauss::new(3)),
            operators(&e, &d, 5, &mut Gauss::new(3))
        );
    }
}
