//! Seeded random values of LCM types, for property tests, fuzzing and benchmarks.
//!
//! Generated types implement [`Random`] so that a test can draw valid messages of any type
//! (length members agree with their arrays, recursion is bounded) from one `u64` seed.

/// SplitMix64: tiny, seedable, and the same sequence on every platform.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (n > 0); the modulo bias is irrelevant for test data.
    pub fn below(&mut self, n: u64) -> u64 {
        self.next_u64() % n.max(1)
    }
}

/// A value drawn at random; `depth` bounds recursion through variable arrays of structs.
pub trait Random: Sized {
    fn random(rng: &mut SplitMix64, depth: u32) -> Self;
}

macro_rules! int_random {
    ($($t:ty),*) => {$(
        impl Random for $t {
            fn random(rng: &mut SplitMix64, _depth: u32) -> Self {
                rng.next_u64() as $t
            }
        }
    )*};
}
int_random!(i8, u8, i16, i32, i64);

impl Random for bool {
    fn random(rng: &mut SplitMix64, _depth: u32) -> Self {
        rng.next_u64() & 1 == 1
    }
}

// Finite values and infinities, never NaN: a NaN's payload need not survive other decoders.
const SPECIAL: [f64; 8] = [
    0.0,
    -0.0,
    1.0,
    -1.5,
    f64::INFINITY,
    f64::NEG_INFINITY,
    f64::MIN_POSITIVE,
    f64::MAX,
];

impl Random for f64 {
    fn random(rng: &mut SplitMix64, _depth: u32) -> Self {
        if rng.below(4) == 0 {
            return SPECIAL[rng.below(SPECIAL.len() as u64) as usize];
        }
        let v = f64::from_bits(rng.next_u64());
        if v.is_nan() {
            (rng.next_u64() >> 11) as f64 / (1u64 << 40) as f64
        } else {
            v
        }
    }
}

impl Random for f32 {
    fn random(rng: &mut SplitMix64, _depth: u32) -> Self {
        if rng.below(4) == 0 {
            return SPECIAL[rng.below(SPECIAL.len() as u64) as usize] as f32;
        }
        let v = f32::from_bits(rng.next_u64() as u32);
        if v.is_nan() {
            (rng.next_u64() >> 40) as f32 / 1024.0
        } else {
            v
        }
    }
}

const ALPHABET: [char; 12] = ['a', 'Z', '0', ' ', '_', '/', 'é', 'ß', '→', '😀', '\n', '"'];

impl Random for String {
    fn random(rng: &mut SplitMix64, _depth: u32) -> Self {
        let n = rng.below(12);
        (0..n)
            .map(|_| ALPHABET[rng.below(ALPHABET.len() as u64) as usize])
            .collect()
    }
}

/// A length for a variable dimension: small, and 0 once the depth budget is spent so that
/// recursive types terminate.
pub fn random_len(rng: &mut SplitMix64, depth: u32) -> u64 {
    if depth == 0 {
        0
    } else {
        rng.below(4)
    }
}
