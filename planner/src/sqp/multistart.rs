//! The multistart: every start in turn with basin abandonment, then samples ([`solve`]); or
//! spread over camera frames with a [`Memory`] ([`solve_tracked`]).

use super::halton::region_samples;
use super::qp::PooledQp;
use super::{near, next_edge, solve_from, Objective, SolveResult, SolveStatus, SqpOptions};
use crate::gmm::MAX_COMPONENTS;

/// What the multistart carries from one camera frame to the next, when it is spread over the
/// frames of a stream (`Planner::plan_tracked`): a new `Memory` starts a new stream.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Memory {
    /// The distinct local minima of the last frame: the chosen one first, then the others,
    /// lowest objective first.
    minima: Vec<Vec<f64>>,
    /// Which exploration start the next frame runs.
    probe: usize,
}

impl Memory {
    /// The last frame's local minima: the one it chose first, then lowest objective first.
    pub fn minima(&self) -> &[Vec<f64>] {
        &self.minima
    }
}

/// Local minima kept in [`Memory`] from frame to frame: room for a frame's two new runs (the
/// human input's and the exploration start's) beside four older minima, so a run that has not
/// finished carries on in the next frame. With 4, a slow run from the human input fell behind
/// four lower minima, was dropped and restarted every frame, and never finished.
const REMEMBERED: usize = 6;

/// A multistart in progress: the minima found so far, against which later runs are judged.
struct Search<'a, 'b> {
    obj: &'a Objective<'b>,
    opts: &'a SqpOptions,
    qp: PooledQp,
    minima: Vec<SolveResult>,
    /// P^R at each minimum, where runs are judged by it too (see [`Known`]).
    posteriors: Vec<[f64; MAX_COMPONENTS]>,
    iterations: u32,
}

/// The minima a run is judged against: a point above one of them is descending into its basin
/// when it is within `abandon_radius` of it or, under eq. 4, when its P^R is within
/// `abandon_posterior` of the minimum's in every component. Eq. 4 depends on R only through
/// P^R, and its minima are flat sets in R (9 features, 7 free posteriors: a set of
/// dimension 2 where P^R is the minimum's), so a run heading for a known one arrives far from
/// the point found first, by R, and was abandoned late or not at all (`bench/`, seed 1: on the
/// 147 Intent Only problems with a minimum above 0, the runs after the hand's took 23 540 of
/// the 26 734 iterations; with this, 15 401 of 18 595).
struct Known<'s> {
    minima: &'s [SolveResult],
    posteriors: &'s [[f64; MAX_COMPONENTS]],
}

impl Known<'_> {
    /// Whether `x`, at objective `f` (at or above a minimum if `or_equal`, else above),
    /// descends into a known minimum's basin. `posterior`: P^R at `x` where the caller has it
    /// (an iterate's, from its model), else it is evaluated if needed.
    fn descending(
        &self,
        obj: &Objective<'_>,
        opts: &SqpOptions,
        (x, f): (&[f64], f64),
        posterior: Option<&[f64]>,
        or_equal: bool,
    ) -> bool {
        let above = |m: &SolveResult| f > m.objective || (or_equal && f == m.objective);
        if self
            .minima
            .iter()
            .any(|m| above(m) && near(x, &m.x, obj.scale, opts.abandon_radius))
        {
            return true;
        }
        if self.posteriors.is_empty() {
            return false;
        }
        let k = obj.gmm.len();
        let mut own = [0.0; MAX_COMPONENTS];
        let p = match posterior {
            Some(p) => p,
            None => {
                obj.gmm.posterior_into(x, &mut own[..k]);
                &own[..k]
            }
        };
        self.minima
            .iter()
            .zip(self.posteriors)
            .any(|(m, q)| above(m) && (0..k).all(|i| (p[i] - q[i]).abs() < opts.abandon_posterior))
    }
}

impl<'a, 'b> Search<'a, 'b> {
    fn new(obj: &'a Objective<'b>, opts: &'a SqpOptions) -> Option<Self> {
        Some(Search {
            obj,
            opts,
            qp: PooledQp::new(obj.lower.len())?,
            minima: Vec::new(),
            posteriors: Vec::new(),
            iterations: 0,
        })
    }

    /// Runs the method from `start` unless it already descends into a known minimum's basin
    /// ([`Known`]). The run is abandoned as soon as that holds for an iterate: that basin has
    /// been paid for already.
    fn run(&mut self, start: &[f64]) {
        let (obj, opts) = (self.obj, self.opts);
        if self.optimal() {
            return;
        }
        let known = Known {
            minima: &self.minima,
            posteriors: &self.posteriors,
        };
        // With no minimum known yet nothing is descended into: the start's value is not needed.
        if !self.minima.is_empty()
            && known.descending(obj, opts, (start, obj.value(start)), None, true)
        {
            return;
        }
        let mut abandon =
            |x: &[f64], f: f64, p: &[f64]| known.descending(obj, opts, (x, f), Some(p), false);
        let r = solve_from(obj, self.qp.qp(), start, opts, &mut abandon);
        self.iterations += r.iterations;
        if matches!(
            r.status,
            SolveStatus::Converged | SolveStatus::MaxIterations
        ) {
            if opts.abandon_posterior > 0.0 && obj.posterior_only() {
                let k = obj.gmm.len();
                let mut p = [0.0; MAX_COMPONENTS];
                obj.gmm.posterior_into(&r.x, &mut p[..k]);
                self.posteriors.push(p);
            }
            self.minima.push(r);
        }
    }

    /// A minimum at (numerically) zero is found: the objective is a sum of squares, so nothing
    /// is lower, and the search is over. (Intent Only reaches it wherever the robot's posterior
    /// can match a saturated P^H; without this every frame paid for a flat set's many points.)
    fn optimal(&self) -> bool {
        self.minima
            .iter()
            .any(|m| m.objective <= self.opts.optimal_floor)
    }

    /// Under eq. 7, one run from beyond the next edge of the lowest minimum so far, where that
    /// minimum is on an edge ([`next_edge`]).
    fn next_edge(&mut self) {
        if self.optimal() {
            return;
        }
        let Some(best) = self
            .minima
            .iter()
            .min_by(|a, b| a.objective.total_cmp(&b.objective))
        else {
            return;
        };
        let (points, mix) = (self.opts.edge_points, self.opts.edge_mix);
        if let Some(start) = next_edge(self.obj, &best.x, best.objective, points, mix) {
            self.run(&start);
        }
    }

    /// The lowest minimum so far, if its run ran out of iterations, carries on from where it
    /// stopped, once more with the whole budget: it was still descending, and of the runs it is
    /// the one whose end decides the answer (`bench/`, seeds 1–5, Intent Only: the stricter
    /// reference met on 0.8–2.4 points more of the problems, at +3–5 % of their iterations;
    /// under a trial model, seed 4's #182 stopped at 100 iterations 0.006 above its minimum).
    fn resume(&mut self) {
        if self.optimal() {
            return;
        }
        let Some(i) = (0..self.minima.len()).min_by(|a, b| {
            self.minima[*a]
                .objective
                .total_cmp(&self.minima[*b].objective)
        }) else {
            return;
        };
        if self.minima[i].status != SolveStatus::MaxIterations {
            return;
        }
        let m = self.minima.swap_remove(i);
        let p = (!self.posteriors.is_empty()).then(|| self.posteriors.swap_remove(i));
        let before = self.minima.len();
        self.run(&m.x);
        // A run from the same point cannot end higher; if it failed, the minimum stands.
        if self.minima.len() == before {
            self.minima.push(m);
            self.posteriors.extend(p);
        }
    }

    /// The lowest of `samples` points in the region where any minimum better than the best so
    /// far must lie, at most `count` of them, none within `sample_separation` of a known
    /// minimum or of each other, lowest first.
    fn samples(&self, count: usize) -> Vec<Vec<f64>> {
        let (obj, opts) = (self.obj, self.opts);
        if self.optimal() {
            return Vec::new();
        }
        let Some(f_best) = self
            .minima
            .iter()
            .map(|m| m.objective)
            .min_by(f64::total_cmp)
        else {
            return Vec::new();
        };
        let mut ranked: Vec<(f64, Vec<f64>)> = region_samples(obj, f_best, opts.samples)
            .into_iter()
            .map(|x| (obj.value(&x), x))
            .filter(|(f, _)| f.is_finite())
            .collect();
        ranked.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut chosen: Vec<Vec<f64>> = Vec::new();
        for (_, x) in ranked {
            if chosen.len() >= count {
                break;
            }
            let taken = self
                .minima
                .iter()
                .map(|m| &m.x)
                .chain(&chosen)
                .any(|m| near(&x, m, obj.scale, opts.sample_separation));
            if !taken {
                chosen.push(x);
            }
        }
        chosen
    }

    /// Hysteresis: the minimum reached from the last frame's solution `prev`, if it is within
    /// the hysteresis of the lowest found.
    fn stay(&self, prev: &[f64]) -> Option<SolveResult> {
        let lowest = self
            .minima
            .iter()
            .map(|m| m.objective)
            .fold(f64::INFINITY, f64::min);
        self.minima
            .iter()
            .filter(|m| m.objective <= lowest + self.opts.hysteresis)
            .find(|m| near(&m.x, prev, self.obj.scale, self.opts.basin_radius))
            .cloned()
    }

    /// The lowest minimum (its `iterations` the whole search's), and the distinct minima,
    /// lowest first: of several within `basin_radius` of each other only the lowest is kept.
    fn finish(self, fallback: &[f64]) -> (SolveResult, Vec<Vec<f64>>) {
        let mut minima = self.minima;
        minima.sort_by(|a, b| a.objective.total_cmp(&b.objective));
        let mut distinct: Vec<Vec<f64>> = Vec::new();
        for m in &minima {
            if !distinct
                .iter()
                .any(|d| near(&m.x, d, self.obj.scale, self.opts.basin_radius))
            {
                distinct.push(m.x.clone());
            }
        }
        let best = match minima.into_iter().next() {
            Some(mut b) => {
                b.iterations = self.iterations;
                b
            }
            None => SolveResult {
                x: fallback.to_vec(),
                objective: f64::INFINITY,
                iterations: self.iterations,
                status: SolveStatus::Failed,
            },
        };
        (best, distinct)
    }
}

/// The options of one frame of a stream: each run at most `frame_iterations` (it carries on in
/// the next frame from where it stopped).
fn per_frame(opts: &SqpOptions) -> SqpOptions {
    SqpOptions {
        max_iterations: opts.frame_iterations.min(opts.max_iterations),
        ..*opts
    }
}

fn failed(starts: &[Vec<f64>]) -> SolveResult {
    SolveResult {
        x: starts.first().cloned().unwrap_or_default(),
        objective: f64::INFINITY,
        iterations: 0,
        status: SolveStatus::Failed,
    }
}

/// Multi-start for one problem on its own: runs the method from every start in turn, then
/// from the lowest of `samples` points in the region where any better minimum must lie, then
/// (eq. 7) from beyond the next edge of the lowest minimum, and keeps the lowest objective. A
/// run is abandoned as soon as it descends into the basin of a minimum already found
/// ([`Known`]), so starts that share a basin are paid for once. Deterministic for the same
/// input.
pub fn solve(obj: &Objective<'_>, starts: &[Vec<f64>], opts: &SqpOptions) -> SolveResult {
    let Some(mut search) = Search::new(obj, opts) else {
        return failed(starts);
    };
    for s in starts {
        search.run(s);
    }
    for x in search.samples(opts.sample_runs) {
        search.run(&x);
    }
    search.next_edge();
    search.resume();
    search.finish(starts.first().map_or(&[][..], |s| &s[..])).0
}

/// Multi-start spread over a stream of camera frames, for the planner node: each frame runs
/// the previous frame's local minima (the previous solution first), then the first start (the
/// clipped human input), then one exploration start in rotation — each later start
/// in turn, then each of the `sample_runs` best samples, then (eq. 7) the next edge. A basin
/// that [`solve`] finds in one frame is found within `starts.len() − 1 + sample_runs` frames
/// here (one more under eq. 7) and then tracked while the hand moves, at a fraction of the
/// cost per frame. Deterministic for the same input and memory.
pub fn solve_tracked(
    obj: &Objective<'_>,
    starts: &[Vec<f64>],
    memory: &mut Memory,
    opts: &SqpOptions,
) -> SolveResult {
    let frame = per_frame(opts);
    let opts = &frame;
    let Some(mut search) = Search::new(obj, opts) else {
        return failed(starts);
    };
    let Some((first, others)) = starts.split_first() else {
        return failed(starts);
    };
    // The last frame's minima first (the previous solution first): the hand moved little, so
    // one of them is usually still the answer, and one at the optimum ends the search there
    // (the plan does not hop between equally good points of a flat set).
    for m in &memory.minima {
        search.run(m);
    }
    search.run(first);
    // Under eq. 7 the next edge is one more probe, after the samples.
    let edge = usize::from(opts.edge_points > 0 && obj.mimic_metric());
    let probes = others.len() + opts.sample_runs + edge;
    if probes > 0 {
        let p = memory.probe % probes;
        if let Some(s) = others.get(p) {
            search.run(s);
        } else if p < others.len() + opts.sample_runs {
            if let Some(x) = search.samples(p - others.len() + 1).pop() {
                search.run(&x);
            }
        } else {
            search.next_edge();
        }
    }
    let stay = memory.minima.first().and_then(|prev| search.stay(prev));
    let (mut best, mut distinct) = search.finish(first);
    if let Some(mut s) = stay {
        s.iterations = best.iterations;
        // The kept minimum leads the memory, so the next frame starts from it.
        distinct.retain(|x| !near(x, &s.x, obj.scale, opts.basin_radius));
        distinct.insert(0, s.x.clone());
        best = s;
    }
    distinct.truncate(REMEMBERED);
    memory.minima = distinct;
    memory.probe = memory.probe.wrapping_add(1);
    best
}

/// A local solve in a stream of camera frames, for the local search: each frame runs from the
/// clipped human input `start` first, then from the last frame's plan, and keeps the minimum
/// reached from the last plan if it is within the hysteresis of the lowest (the plan follows
/// the hand, not a basin found long ago). `memory` holds only the last plan. Deterministic
/// for the same input and memory.
pub fn solve_local_tracked(
    obj: &Objective<'_>,
    start: &[f64],
    memory: &mut Memory,
    opts: &SqpOptions,
) -> SolveResult {
    let frame = per_frame(opts);
    let opts = &frame;
    let Some(mut search) = Search::new(obj, opts) else {
        return failed(&[start.to_vec()]);
    };
    search.run(start);
    let prev = memory.minima.first();
    if let Some(p) = prev {
        search.run(p);
    }
    let stay = prev.and_then(|prev| search.stay(prev));
    let (mut best, _) = search.finish(start);
    if let Some(mut s) = stay {
        s.iterations = best.iterations;
        best = s;
    }
    memory.minima = if best.status == SolveStatus::Failed {
        Vec::new()
    } else {
        vec![best.x.clone()]
    };
    best
}

#[cfg(test)]
mod tests {
    use super::super::three_components;
    use super::*;
    use crate::gmm::Gmm;
    use crate::sqp::BoxQp;

    #[test]
    fn a_non_finite_objective_fails_every_start_and_says_so() {
        let comp = crate::gmm::Component {
            mean: vec![0.0; 2],
            cov: vec![vec![1.0, 0.0], vec![0.0, 1.0]],
            prior: 1.0,
        };
        let gmm = Gmm::new(vec![comp]).unwrap();
        let obj = Objective {
            gmm: &gmm,
            p_human: &[1.0],
            human: &[f64::NAN, 0.0],
            c: &[1.0, 1.0],
            lower: &[-1.0; 2],
            upper: &[1.0; 2],
            scale: &[1.0; 2],
        };
        let starts = vec![vec![0.5, 0.5], vec![-0.5, 0.0]];
        for r in [
            solve(&obj, &starts, &SqpOptions::default()),
            solve_tracked(
                &obj,
                &starts,
                &mut Memory::default(),
                &SqpOptions::default(),
            ),
        ] {
            assert_eq!(r.status, SolveStatus::Failed);
            assert_eq!(
                r.x, starts[0],
                "the caller gets a point it can fall back from"
            );
            assert!(r.objective.is_infinite());
        }
    }

    /// Eq. 4 on three components along x that do not vary along y: its minima are lines
    /// y = anything. Two starts descend to the same minimum far apart in y; by R alone the
    /// second run is paid for in full, by P^R it is abandoned on its way, at the same answer.
    #[test]
    fn under_eq4_a_run_toward_a_known_minimum_s_posterior_is_abandoned() {
        let comp = |m: f64| crate::gmm::Component {
            mean: vec![m, 0.0],
            cov: vec![vec![0.25, 0.0], vec![0.0, 0.25]],
            prior: 1.0 / 3.0,
        };
        let gmm = Gmm::new(vec![comp(-1.0), comp(0.0), comp(1.0)]).unwrap();
        let obj = Objective {
            gmm: &gmm,
            p_human: &[0.5, 0.0, 0.5],
            human: &[0.0, 0.0],
            c: &[0.0, 0.0],
            lower: &[-3.0, -3.0],
            upper: &[3.0, 3.0],
            scale: &[1.0, 1.0],
        };
        let starts = [vec![-1.3, -2.0], vec![-0.9, 2.0]];
        let opts = SqpOptions {
            sample_runs: 0,
            ..SqpOptions::default()
        };
        let by_r = SqpOptions {
            abandon_posterior: 0.0,
            ..opts
        };
        let (a, b) = (solve(&obj, &starts, &opts), solve(&obj, &starts, &by_r));
        assert!(
            a.objective > 0.01 && (a.objective - b.objective).abs() < 1e-9,
            "{a:?} {b:?}"
        );
        assert!(a.x[0] < 0.0 && b.x[0] < 0.0, "{a:?} {b:?}");
        assert!(a.iterations < b.iterations, "{a:?} {b:?}");
    }

    /// A lowest run that ran out of iterations carries on once: with a budget of 1 iteration
    /// the run from far out stops on its way down; `solve` resumes it and ends lower.
    #[test]
    fn the_lowest_run_out_of_iterations_carries_on() {
        let gmm = three_components();
        let obj = Objective {
            gmm: &gmm,
            p_human: &[0.5, 0.0, 0.5],
            human: &[0.0],
            c: &[0.0],
            lower: &[-3.0],
            upper: &[3.0],
            scale: &[1.0],
        };
        let short = SqpOptions {
            max_iterations: 1,
            sample_runs: 0,
            extrapolation: 0,
            geodesic: false,
            ..SqpOptions::default()
        };
        let mut qp = BoxQp::new(1).unwrap();
        let alone = solve_from(&obj, &mut qp, &[-2.9], &short, &mut |_, _, _| false);
        assert_eq!(alone.status, SolveStatus::MaxIterations, "{alone:?}");
        let resumed = solve(&obj, &[vec![-2.9]], &short);
        assert!(
            resumed.objective < alone.objective - 1e-6,
            "{resumed:?} {alone:?}"
        );
        assert!(
            resumed.iterations > alone.iterations,
            "{resumed:?} {alone:?}"
        );
    }

    /// Two mirror-image minima (components at ±1, a third at 0 that the intent avoids, the
    /// mimic term pulling toward the hand at `h`): a hand a hair left of the middle makes the
    /// left minimum lower by less than the hysteresis, and a plan that was on the right stays
    /// there; a hand well to the left makes the plan switch.
    #[test]
    fn a_stream_stays_at_its_minimum_unless_another_is_clearly_lower() {
        let gmm = three_components();
        let opts = SqpOptions::default();
        let plan = |h: f64, memory: &mut Memory| {
            let human = [h];
            let obj = Objective {
                gmm: &gmm,
                p_human: &[0.5, 0.0, 0.5],
                human: &human,
                c: &[0.05],
                lower: &[-3.0],
                upper: &[3.0],
                scale: &[1.0],
            };
            let mut r = solve_tracked(&obj, &[vec![-1.0], vec![1.0]], memory, &opts);
            for _ in 0..20 {
                r = solve_tracked(&obj, &[vec![-1.0], vec![1.0]], memory, &opts);
            }
            r
        };
        // Settle on the right: a hand on the right.
        let mut memory = Memory::default();
        assert!(plan(0.5, &mut memory).x[0] > 0.0);
        // A hair left of the middle: the left minimum is lower, but not by enough.
        let r = plan(-0.01, &mut memory);
        assert!(r.x[0] > 0.0, "stayed on the right: {r:?}");
        // A fresh stream with the same hand takes the lower, left minimum.
        assert!(plan(-0.01, &mut Memory::default()).x[0] < 0.0);
        // Well to the left: the plan switches.
        assert!(plan(-1.0, &mut memory).x[0] < 0.0);
    }

    /// The local search stays in the hand's basin: on three components, a descriptor wanting
    /// the left one at 0.4 and the right one at 0.6 has a minimum of eq. 4 at each side (the
    /// left one higher), and a hand on the left ends on the left where the multistart finds
    /// the right; its memory is the last plan alone; and the plan keeps its minimum against
    /// one lower by less than the hysteresis, as the multistart's does.
    #[test]
    fn a_local_stream_follows_the_hand_and_keeps_its_plan_within_the_hysteresis() {
        let gmm = three_components();
        let opts = SqpOptions::default();
        let objective =
            |human: &'static [f64], p_human: &'static [f64], c: &'static [f64]| Objective {
                gmm: &gmm,
                p_human,
                human,
                c,
                lower: &[-3.0],
                upper: &[3.0],
                scale: &[1.0],
            };
        let obj = objective(&[-1.5], &[0.4, 0.0, 0.6], &[0.0]);
        let mut local = Memory::default();
        let mut global = Memory::default();
        let (mut l, mut g) = (None, None);
        for _ in 0..20 {
            l = Some(solve_local_tracked(&obj, &[-1.5], &mut local, &opts));
            g = Some(solve_tracked(
                &obj,
                &[vec![-1.5], vec![1.0]],
                &mut global,
                &opts,
            ));
        }
        let (l, g) = (l.unwrap(), g.unwrap());
        assert!(l.x[0] < 0.0 && g.x[0] > 0.0, "{l:?} {g:?}");
        assert!(l.objective > g.objective + 0.05, "{l:?} {g:?}");
        assert_eq!(local.minima(), &[l.x.clone()][..]);

        let plan = |h: &'static [f64], memory: &mut Memory| {
            let obj = objective(h, &[0.5, 0.0, 0.5], &[0.05]);
            let mut r = solve_local_tracked(&obj, h, memory, &opts);
            for _ in 0..20 {
                r = solve_local_tracked(&obj, h, memory, &opts);
            }
            r
        };
        let mut memory = Memory::default();
        assert!(plan(&[0.5], &mut memory).x[0] > 0.0);
        let r = plan(&[-0.01], &mut memory);
        assert!(r.x[0] > 0.0, "stayed on the right: {r:?}");
        assert!(plan(&[-0.01], &mut Memory::default()).x[0] < 0.0);
        assert!(plan(&[-1.0], &mut memory).x[0] < 0.0);
    }
}
