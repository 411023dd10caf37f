//! The benches' one pseudo-random source: xorshift64, uniform on [0, 1), seeded the same
//! in every run so that the records (and so the timings) are comparable across runs.

pub fn uniform() -> impl FnMut() -> f64 {
    let mut state = 0x9E3779B97F4A7C15u64;
    move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    }
}
