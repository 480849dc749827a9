//! The bounded trust-region SQP solver for eq. 4 and eq. 7.
//!
//! Both objectives are half a sum of squares, f(R) = ½‖r(R)‖², with residuals
//! r_k = P_k^R(R) − P_k^H for every combination k and, for eq. 7, r_{K+i} = √(2 c_i)(R_i − H_i)
//! where c_i is the effective mimic coefficient of feature i. Each iteration solves the convex
//! QP  min ½ δᵀ B δ + ∇fᵀ δ  subject to the bounds (eq. 5) intersected with the trust region
//! |δ_i / s_i| ≤ Δ (by an exact active-set method, Clarabel where that fails: see `qp`).
//! B is the exact Hessian where it is positive definite, else the same matrix with each
//! negative eigenvalue turned into a share of its magnitude (a tenth in the multistart, all of
//! it in the local search). In the multistart the step δ is bent along the residuals'
//! curvature by the geodesic acceleration a (Transtrum & Sethna), so the trial point
//! x + δ + ½a follows a curved valley, and a step that did much better than predicted is
//! extended. A step is accepted by the ratio of actual to predicted reduction unless it climbs
//! over a ridge; a rejected one is backtracked along before Δ shrinks. Several starts are raced
//! and the best point kept (the mixture makes f nonconvex); under eq. 7 two of them are
//! [`leads()`], toward minima on the edges of other components' regions near the hand, and
//! one more run starts beyond the [`next_edge()`] from the lowest minimum found.

// Index loops read like the formulas in these small dense kernels.
#![allow(clippy::needless_range_loop)]

mod edges;
mod eigen;
mod halton;
mod leads;
mod multistart;
mod objective;
mod qp;
mod trust_region;

pub use edges::next_edge;
pub use leads::leads;
pub use multistart::{solve, solve_local_tracked, solve_tracked, Memory};
pub use objective::Objective;
pub use qp::BoxQp;
pub use trust_region::solve_from;

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolveStatus {
    /// A stationary point of the bounded problem (projected gradient ~ 0, or no progress).
    Converged,
    /// The iteration budget ran out; the best point found is returned.
    MaxIterations,
    /// Every start failed (QP failure or non-finite values): the caller falls back to Mimic.
    Failed,
    /// Left early: the run was heading into the basin of a better minimum already found.
    Abandoned,
}

#[derive(Debug, Clone, PartialEq)]
pub struct SolveResult {
    pub x: Vec<f64>,
    pub objective: f64,
    pub iterations: u32,
    pub status: SolveStatus,
}

/// Solver settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SqpOptions {
    pub max_iterations: u32,
    /// Iterations per run in one frame of [`solve_tracked`]: a run that is not done carries
    /// on from where it stopped in the next frame (it is one of the remembered points), so a
    /// frame's cost stays bounded where a valley needs many iterations.
    pub frame_iterations: u32,
    /// Initial trust-region radius, in feature scales.
    pub initial_radius: f64,
    /// Stop when the scaled projected gradient is below this.
    pub gradient_tolerance: f64,
    /// Stop when the model predicts less reduction than this (relative to 1 + f).
    pub reduction_tolerance: f64,
    /// Points sampled, after the given starts, in the region where any better minimum must lie.
    /// Each costs an objective evaluation: 256 were 40 % of a KNITRO problem's time. 64 is the
    /// speed's choice, not quality's: over `bench/`'s seeds 1–3, before the leads, KNITRO
    /// problems worse than SciPy's nine starts by > 0.01 were 10 with 64, 7 with 128 and 4
    /// with 256, at about twice the time (with the leads: none with 64).
    pub samples: usize,
    /// Runs from the lowest of those samples.
    pub sample_runs: usize,
    /// Minima this close (in feature scales, every coordinate) are one: of two, the lower is
    /// kept, and a stream stays at the last frame's one if a minimum this close is found.
    pub basin_radius: f64,
    /// A run is abandoned once it is above a minimum already found and this close to it (in
    /// feature scales, every coordinate): it is descending into that minimum's basin. Smaller
    /// than `basin_radius`: under eq. 7 the mimic term packs distinct minima within a few
    /// centimetres of each other around the hand, and a run on its way to the lower one passed
    /// near the higher and was abandoned (`bench/`, seed 1: 0.4 lost 2 of 243 KNITRO problems
    /// by more than 0.01, 0.1 none; with the leads and both means, seeds 1–5: 0.1 lost one
    /// problem more than 0.05, by 0.049, at the same cost).
    pub abandon_radius: f64,
    /// Under eq. 4 a run is also abandoned once it is above a minimum already found and its
    /// P^R is within this of that minimum's in every component (0: never; see
    /// `multistart::Known`). `bench/`, seeds 1–5, Intent Only: 0.005 took the median
    /// iterations from 139 to 96–107 and lost one problem of ~1 230 (seed 3, by 2.2e-6);
    /// 0.01 lost three.
    pub abandon_posterior: f64,
    /// Points tried along each line of the [`leads()`] (eq. 7's starts toward the edges of
    /// other components' regions); 0: no leads. Along a line a point costs K products, not an
    /// evaluation (`gmm::Lines`). `bench/`, seeds 1–3: 4, 8 and 16 points missed 2, 2 and 3
    /// basins, 1, 0 and 1 of them by more than 0.01.
    pub lead_points: usize,
    /// Points tried along each ray of the [`next_edge()`] (eq. 7's start beyond a ridge from
    /// the lowest minimum, where that is an edge between components); 0: none. `bench/`,
    /// seeds 1–5: with 16 the two junctions SciPy's nine starts found on seed 4 (by 0.020 and
    /// 0.012) were found too, at +0–2 % of a KNITRO problem's median time (+6 % of a batch's).
    pub edge_points: usize,
    /// A minimum is on an edge when its second largest P^R is above this: only there is the
    /// next edge looked for (with 0.1 the run was paid for on more problems and found nothing
    /// more on seeds 1–5).
    pub edge_mix: f64,
    /// Samples closer than this (in feature scales) to a minimum or a chosen sample are not run.
    pub sample_separation: f64,
    /// An objective at or below this is a global minimum (the objective is a sum of squares):
    /// the search stops there.
    pub optimal_floor: f64,
    /// The share of a negative eigenvalue's magnitude the convex model keeps as curvature.
    /// 1 (|λ|, "saddle-free Newton") makes a direction of negative curvature the most
    /// expensive one to move along, where f falls fastest: in the valleys of eq. 4, whose floor
    /// curves down as a component's posterior grows from nothing, the multistart's steps shrank
    /// to 1 % of the region and its runs crawled for hundreds of iterations. 0.1 lets the trust
    /// region, not the model, bound those steps (`bench/`'s mix, 0.03, 0.1, 0.3 and 1: 0.1
    /// reached the best minima most often). The local search keeps 1: there the long steps
    /// carried the plan away from the hand's basin (see `Planner::options`).
    pub negative_curvature: f64,
    /// Bend each step along the residuals' curvature (geodesic acceleration).
    pub geodesic: bool,
    /// How many times a full step that did much better than its model predicted is doubled
    /// along the same curve while the objective keeps falling (0: never).
    pub extrapolation: u32,
    /// In a stream ([`solve_tracked`]), the plan stays at the last frame's minimum unless
    /// another is lower by more than this (objective units): a robot that jumps between two
    /// nearly equal grasps from one camera frame to the next never settles into either.
    pub hysteresis: f64,
}

impl Default for SqpOptions {
    fn default() -> Self {
        SqpOptions {
            max_iterations: 100,
            frame_iterations: 10,
            initial_radius: 1.0,
            gradient_tolerance: 1e-9,
            reduction_tolerance: 1e-12,
            samples: 64,
            sample_runs: 2,
            basin_radius: 0.4,
            abandon_radius: 0.05,
            abandon_posterior: 0.005,
            lead_points: 8,
            edge_points: 16,
            edge_mix: 0.2,
            sample_separation: 0.5,
            optimal_floor: 1e-12,
            hysteresis: 0.01,
            negative_curvature: 0.1,
            geodesic: true,
            extrapolation: 3,
        }
    }
}

/// Every coordinate of `a` within `radius` feature scales of `b`.
pub(crate) fn near(a: &[f64], b: &[f64], scale: &[f64], radius: f64) -> bool {
    a.iter()
        .zip(b)
        .zip(scale)
        .all(|((x, y), s)| (x - y).abs() < radius * s)
}

/// Components at −1, 0 and 1 (σ = 0.5), equally likely: the multistart's and the trust
/// region's tests plan on this line.
#[cfg(test)]
pub(crate) fn three_components() -> crate::gmm::Gmm {
    let comp = |m: f64| crate::gmm::Component {
        mean: vec![m],
        cov: vec![vec![0.25]],
        prior: 1.0 / 3.0,
    };
    crate::gmm::Gmm::new(vec![comp(-1.0), comp(0.0), comp(1.0)]).unwrap()
}
