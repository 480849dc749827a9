//! Seeded randomness for the simulations (every simulated participant and demonstration set is
//! reproducible from its seed).

pub use lcm::SplitMix64;

/// Uniform in [0, 1).
pub fn uniform(rng: &mut SplitMix64) -> f64 {
    (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

/// Standard normal (Box–Muller).
pub fn normal(rng: &mut SplitMix64) -> f64 {
    let u = uniform(rng).max(1e-300);
    let v = uniform(rng);
    (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
}
