//! The switching process of e (paper §IV-A): at every 2 ms step each entry of e independently
//! re-draws uniformly from its range with probability p (train 0.001, test 0.002).
//!
//! Randomness is a ChaCha8 stream seeded from a `u64`: portable and the same on every machine.
//! Uniform draws are made here from raw 64-bit words (53 mantissa bits), so they do not depend on
//! a distribution implementation that could change between `rand` versions.

use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::params::{EnvParams, ParamRanges, N_PARAMS};

/// A uniform number in [0, 1) from the top 53 bits of one 64-bit word.
#[inline]
pub fn unit_uniform(rng: &mut impl RngCore) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A uniform number in [lo, hi] (exactly `lo` when the range is a point).
#[inline]
pub fn uniform(rng: &mut impl RngCore, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * unit_uniform(rng)
}

/// A seeded ChaCha8 generator; `stream` separates independent uses of one seed.
pub fn seeded_rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

/// How e is chosen at t = 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InitialParams {
    /// Drawn uniformly from the ranges.
    Sample,
    /// The nominal vector (clamped into the ranges).
    Nominal,
}

/// The piecewise-constant random process e_t.
#[derive(Debug, Clone)]
pub struct ParamProcess {
    low: [f64; N_PARAMS],
    high: [f64; N_PARAMS],
    switch_probability: f64,
    current: EnvParams,
    rng: ChaCha8Rng,
}

impl ParamProcess {
    /// A process over `ranges` re-drawing each entry with probability `switch_probability` per
    /// step; the seed fixes the whole realization.
    pub fn new(
        ranges: &ParamRanges,
        switch_probability: f64,
        initial: InitialParams,
        nominal: &EnvParams,
        seed: u64,
    ) -> Self {
        let (low, high) = (ranges.low().to_array(), ranges.high().to_array());
        let mut rng = seeded_rng(seed, 0);
        let mut e = [0.0; N_PARAMS];
        for i in 0..N_PARAMS {
            e[i] = match initial {
                InitialParams::Sample => uniform(&mut rng, low[i], high[i]),
                InitialParams::Nominal => nominal.get(i).clamp(low[i], high[i]),
            };
        }
        ParamProcess {
            low,
            high,
            switch_probability,
            current: EnvParams::from_array(e),
            rng,
        }
    }

    /// The current e.
    pub fn current(&self) -> &EnvParams {
        &self.current
    }

    /// Advances one step; returns whether any entry changed.
    pub fn advance(&mut self) -> bool {
        if self.switch_probability <= 0.0 {
            return false;
        }
        let mut e = self.current.to_array();
        let mut changed = false;
        for i in 0..N_PARAMS {
            if unit_uniform(&mut self.rng) < self.switch_probability {
                e[i] = uniform(&mut self.rng, self.low[i], self.high[i]);
                changed = true;
            }
        }
        if changed {
            self.current = EnvParams::from_array(e);
        }
        changed
    }
}
