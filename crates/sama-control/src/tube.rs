//! The tube Z: an axis-aligned box that holds the error e = x − x̌ of the ancillary closed loop
//! under disturbances w ∈ W (paper §IV-A, "computed via Monte Carlo simulation").
//!
//! ```text
//! e_{k+1} = (A + B K) e_k + G w_k,   w_k ~ U(W) i.i.d. at every 2 ms control step,   e_0 = 0
//! Z = { e : |e_j| ≤ z_j },   z_j = max over rollouts and steps of |e_{k,j}|
//! ```
//!
//! This is the paper's Monte-Carlo box, **not** a worst-case bound: a disturbance that stays at
//! a corner of W for long (the minimal robust invariant set) drives the error out of it
//! (docs/expert.md gives the numbers). The expert knows the true external force and torque
//! through its affine term, so W only has to cover what remains.
#![allow(non_snake_case)]

use std::sync::Arc;

use nalgebra::{SMatrix, SVector};
use sama_sim::process::{seeded_rng, unit_uniform};

use crate::linearize::{NU, NW, NX};
use crate::split::{state_axis, AXES};

/// Settings of the Monte-Carlo tube.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TubeSettings {
    /// Independent rollouts.
    pub rollouts: usize,
    /// Steps per rollout (at the control step).
    pub steps: usize,
    /// Seed of the rollouts (the tube is a deterministic function of the design).
    pub seed: u64,
}

/// The random numbers of the tube's rollouts, uniform in [0, 1), NW per step: the same for
/// every design (W is fixed by the training ranges), so an expert draws them once and each
/// re-design only scales them. Cheap to clone (shared).
#[derive(Debug, Clone)]
pub struct TubeDraws {
    settings: TubeSettings,
    unit: Arc<[f64]>,
}

impl TubeDraws {
    /// The draws of `settings`.
    pub fn new(settings: &TubeSettings) -> Self {
        let mut rng = seeded_rng(settings.seed, 0x7475_6265); // "tube"
        let unit = (0..settings.rollouts * settings.steps * NW)
            .map(|_| unit_uniform(&mut rng))
            .collect();
        TubeDraws {
            settings: *settings,
            unit,
        }
    }

    /// The settings they were drawn for.
    pub fn settings(&self) -> &TubeSettings {
        &self.settings
    }
}

/// The half-widths z of the Monte-Carlo tube for the closed loop A + B K with disturbance
/// input G and w uniform in [−w_max, w_max] (each w_j = −w_max,j + 2 w_max,j · u from the
/// draws, as [`sama_sim::process::uniform`] computes it).
///
/// When A + B K and G are block diagonal on the four hover axes ([`crate::split`]) — the
/// hover model's K always is — each axis is rolled out on its own with 4 × 4 blocks: the same
/// products in the same order without the exact zeros, so the same bits as the dense loop
/// (`tube_axes_equal_the_dense_loop_bit_for_bit`), about four times faster.
///
/// An axis's half-widths come from `cache` when its closed-loop block, disturbance block and W
/// are bit for bit those of an axis computed before (the axis's rollouts are a function of
/// exactly these and the draws, so the result is the same bits): a re-design after a change of
/// J_x then rolls out the y–roll axis alone, the other axes' blocks do not contain J_x. Pass
/// `&mut TubeCache::default()` for a tube computed from scratch.
pub fn monte_carlo_tube(
    A: &SMatrix<f64, NX, NX>,
    B: &SMatrix<f64, NX, NU>,
    K: &SMatrix<f64, NU, NX>,
    G: &SMatrix<f64, NX, NW>,
    w_max: &SVector<f64, NW>,
    draws: &TubeDraws,
    cache: &mut TubeCache,
) -> SVector<f64, NX> {
    let A_K = A + B * K;
    let lo = -w_max;
    let span = w_max - lo;
    let mut z = SVector::<f64, NX>::zeros();
    let Some(blocks) = axis_blocks(&A_K, G) else {
        dense_tube(&A_K, G, &lo, &span, draws, &mut z);
        return z;
    };
    for (states, block) in AXES.iter().zip(&blocks) {
        let key = block.key(&lo, &span);
        let za = match cache.axes.get(&key) {
            Some(za) => {
                cache.hits += 1;
                *za
            }
            None => {
                let za = axis_tube(block, &lo, &span, draws);
                if cache.axes.len() >= TUBE_CACHE_SIZE {
                    cache.axes.clear();
                }
                cache.axes.insert(key, za);
                za
            }
        };
        for (r, &i) in states.iter().enumerate() {
            z[i] = za[r];
        }
    }
    z
}

/// Axes kept by a [`TubeCache`] before it starts over.
const TUBE_CACHE_SIZE: usize = 256;

/// The bits of an axis's closed-loop block, disturbance block, entries of w, their bounds and
/// the axis's dimensions.
type AxisKey = [u64; 31];

/// Half-widths of single axes' tubes, by the exact bits of what they were computed from
/// ([`monte_carlo_tube`]). Valid for one set of [`TubeDraws`]: an [`crate::Rtmpc`]
/// keeps one next to its draws.
#[derive(Debug, Clone, Default)]
pub struct TubeCache {
    axes: std::collections::HashMap<AxisKey, [f64; 4]>,
    hits: usize,
}

impl TubeCache {
    /// How many axes were taken from the cache.
    pub fn hits(&self) -> usize {
        self.hits
    }
}

/// The closed loop of one axis, padded to 4 states and 2 disturbance entries with zeros
/// (adding an exact zero leaves a sum's bits unchanged).
#[derive(Debug, Clone, Copy)]
struct AxisBlock {
    a: [[f64; 4]; 4],
    g: [[f64; 2]; 4],
    /// The entries of w that enter this axis (padding repeats the first with a zero column).
    w: [usize; 2],
    /// The axis's states and entries of w (at most 4 and 2).
    dims: (usize, usize),
}

impl AxisBlock {
    /// What the axis's rollouts depend on besides the draws, as bits.
    fn key(&self, lo: &SVector<f64, NW>, span: &SVector<f64, NW>) -> AxisKey {
        let mut k = [0u64; 31];
        let rows = self.a.iter().zip(&self.g);
        for (r, (a, g)) in rows.enumerate() {
            for c in 0..4 {
                k[4 * r + c] = a[c].to_bits();
            }
            k[16 + 2 * r] = g[0].to_bits();
            k[17 + 2 * r] = g[1].to_bits();
        }
        for c in 0..2 {
            k[24 + c] = self.w[c] as u64;
            k[26 + c] = lo[self.w[c]].to_bits();
            k[28 + c] = span[self.w[c]].to_bits();
        }
        k[30] = (self.dims.0 as u64) << 8 | self.dims.1 as u64;
        k
    }
}

/// The blocks of A_K and G on the four axes, or None if any entry couples two axes or an axis
/// takes more than two entries of w.
fn axis_blocks(A_K: &SMatrix<f64, NX, NX>, G: &SMatrix<f64, NX, NW>) -> Option<[AxisBlock; 4]> {
    let axis_of = state_axis();
    let mut w_axis = [usize::MAX; NW];
    for i in 0..NX {
        for j in 0..NX {
            if axis_of[i] != axis_of[j] && A_K[(i, j)] != 0.0 {
                return None;
            }
        }
        for k in 0..NW {
            if G[(i, k)] != 0.0 {
                if w_axis[k] != usize::MAX && w_axis[k] != axis_of[i] {
                    return None;
                }
                w_axis[k] = axis_of[i];
            }
        }
    }
    let mut blocks = [AxisBlock {
        a: [[0.0; 4]; 4],
        g: [[0.0; 2]; 4],
        w: [0; 2],
        dims: (0, 0),
    }; 4];
    for (k, states) in AXES.iter().enumerate() {
        let ws: Vec<usize> = (0..NW).filter(|&j| w_axis[j] == k).collect();
        if ws.len() > 2 || states.len() > 4 {
            return None;
        }
        let b = &mut blocks[k];
        b.dims = (states.len(), ws.len());
        for (c, &j) in ws.iter().enumerate() {
            b.w[c] = j;
        }
        for (r, &i) in states.iter().enumerate() {
            for (c, &j) in states.iter().enumerate() {
                b.a[r][c] = A_K[(i, j)];
            }
            for (c, &j) in ws.iter().enumerate() {
                b.g[r][c] = G[(i, j)];
            }
        }
    }
    Some(blocks)
}

/// One axis's rollouts: e ← A e + G w per step, z = max |e|. The sums run over ascending
/// state and disturbance indices, as nalgebra's dense product does. Rollouts are independent,
/// so four run side by side (the same arithmetic per rollout; the maximum does not depend on
/// the order).
fn axis_tube(
    b: &AxisBlock,
    lo: &SVector<f64, NW>,
    span: &SVector<f64, NW>,
    draws: &TubeDraws,
) -> [f64; 4] {
    const GROUP: usize = 4;
    let rollouts = draws.settings.rollouts;
    let mut z = [0.0_f64; 4];
    let mut r = 0;
    let group = |g: usize, r: usize, z: &mut [f64; 4]| match (b.dims, g) {
        ((2, 1), GROUP) => rollout_group::<2, 1, GROUP>(b, lo, span, draws, r, z),
        ((2, 1), _) => rollout_group::<2, 1, 1>(b, lo, span, draws, r, z),
        (_, GROUP) => rollout_group::<4, 2, GROUP>(b, lo, span, draws, r, z),
        _ => rollout_group::<4, 2, 1>(b, lo, span, draws, r, z),
    };
    while r + GROUP <= rollouts {
        group(GROUP, r, &mut z);
        r += GROUP;
    }
    while r < rollouts {
        group(1, r, &mut z);
        r += 1;
    }
    z
}

/// Rollouts `first` … `first + G − 1` of one axis with its first S states and W entries of w
/// (the rest of the block is zero), their maxima folded into `z`.
fn rollout_group<const S: usize, const W: usize, const G: usize>(
    b: &AxisBlock,
    lo: &SVector<f64, NW>,
    span: &SVector<f64, NW>,
    draws: &TubeDraws,
    first: usize,
    z: &mut [f64; 4],
) {
    let steps = draws.settings.steps;
    let mut e = [[0.0_f64; S]; G];
    let mut zg = [[0.0_f64; S]; G];
    for s in 0..steps {
        for (g, (eg, zg)) in e.iter_mut().zip(zg.iter_mut()).enumerate() {
            let at = ((first + g) * steps + s) * NW;
            let u = &draws.unit[at..at + NW];
            let w: [f64; W] = std::array::from_fn(|c| lo[b.w[c]] + span[b.w[c]] * u[b.w[c]]);
            let next: [f64; S] = std::array::from_fn(|i| {
                let (a, gi) = (&b.a[i], &b.g[i]);
                let mut ae = a[0] * eg[0];
                for j in 1..S {
                    ae += a[j] * eg[j];
                }
                let mut gw = gi[0] * w[0];
                for c in 1..W {
                    gw += gi[c] * w[c];
                }
                ae + gw
            });
            *eg = next;
            for (zi, ei) in zg.iter_mut().zip(eg.iter()) {
                *zi = zi.max(ei.abs());
            }
        }
    }
    for zg in &zg {
        for (zi, v) in z.iter_mut().zip(zg) {
            *zi = zi.max(*v);
        }
    }
}

/// The rollouts with the full matrices (any A_K, G).
fn dense_tube(
    A_K: &SMatrix<f64, NX, NX>,
    G: &SMatrix<f64, NX, NW>,
    lo: &SVector<f64, NW>,
    span: &SVector<f64, NW>,
    draws: &TubeDraws,
    z: &mut SVector<f64, NX>,
) {
    let TubeSettings {
        rollouts, steps, ..
    } = draws.settings;
    for r in 0..rollouts {
        let mut e = SVector::<f64, NX>::zeros();
        let base = r * steps * NW;
        for u in draws.unit[base..base + steps * NW].chunks_exact(NW) {
            let w = SVector::<f64, NW>::from_fn(|j, _| lo[j] + span[j] * u[j]);
            e = A_K * e + G * w;
            *z = z.sup(&e.abs());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sama_sim::process::uniform;
    use sama_sim::Vehicle;

    use crate::{
        disturbance_input, hover_jacobian, lqr, zero_order_hold, zero_order_hold_disturbance,
    };

    /// The loop as it was before the per-axis path: draws from the generator, dense products.
    fn reference_tube(
        A: &SMatrix<f64, NX, NX>,
        B: &SMatrix<f64, NX, NU>,
        K: &SMatrix<f64, NU, NX>,
        G: &SMatrix<f64, NX, NW>,
        w_max: &SVector<f64, NW>,
        settings: &TubeSettings,
    ) -> SVector<f64, NX> {
        let A_K = A + B * K;
        let mut rng = seeded_rng(settings.seed, 0x7475_6265);
        let mut z = SVector::<f64, NX>::zeros();
        for _ in 0..settings.rollouts {
            let mut e = SVector::<f64, NX>::zeros();
            for _ in 0..settings.steps {
                let w = SVector::<f64, NW>::from_fn(|j, _| uniform(&mut rng, -w_max[j], w_max[j]));
                e = A_K * e + G * w;
                z = z.sup(&e.abs());
            }
        }
        z
    }

    #[test]
    fn cached_axes_are_the_fresh_bits_and_only_changed_axes_roll_out() {
        use crate::{RtmpcConfig, RtmpcDesign};
        let vehicle = Vehicle::hexacopter();
        let cfg = RtmpcConfig::default();
        let draws = TubeDraws::new(&cfg.tube_settings());
        let mut cache = TubeCache::default();
        let e0 = vehicle.nominal_params();
        let mut e1 = e0;
        e1.jx *= 1.3; // enters the y–roll axis only
        let mut e2 = e1;
        e2.mass *= 0.8; // enters x, y and z, not yaw
        let expected_hits = [(e0, 0), (e1, 3), (e2, 4), (e0, 8)];
        for (e, hits) in expected_hits {
            let cached =
                RtmpcDesign::with_draws(&vehicle, &e, &cfg, &draws, &mut cache).expect("design");
            assert_eq!(cache.hits(), hits);
            let fresh =
                RtmpcDesign::with_draws(&vehicle, &e, &cfg, &draws, &mut TubeCache::default())
                    .expect("design");
            assert_eq!(cached.tube.map(f64::to_bits), fresh.tube.map(f64::to_bits));
            assert_eq!(cached, fresh);
        }
    }

    #[test]
    fn tube_axes_equal_the_dense_loop_bit_for_bit() {
        let fresh = TubeCache::default;
        let vehicle = Vehicle::hexacopter();
        let settings = TubeSettings {
            rollouts: 3,
            steps: 400,
            seed: 7,
        };
        let draws = TubeDraws::new(&settings);
        let w_max = SVector::<f64, NW>::from([1.3, 1.3, 1.3, 0.21, 0.21, 0.021]);
        for (k, mass) in [0.8, 1.0, 1.7, 2.6].into_iter().enumerate() {
            let mut e = vehicle.nominal_params();
            e.mass = mass;
            e.jx *= 1.0 + 0.2 * k as f64;
            e.cdv = 0.1 * k as f64;
            let cont = hover_jacobian(&e);
            let fine = zero_order_hold(&cont, 0.002);
            let G = zero_order_hold_disturbance(&cont, &disturbance_input(&e), 0.002);
            let Qa = SMatrix::<f64, NX, NX>::from_diagonal(&SVector::from([
                100.0, 100.0, 100.0, 10.0, 10.0, 10.0, 1.0, 1.0, 1.0, 0.1, 0.1, 0.1,
            ]));
            let Ra =
                SMatrix::<f64, NU, NU>::from_diagonal(&SVector::from([1.0, 100.0, 100.0, 100.0]));
            let (K, _) = lqr(&fine.A, &fine.B, &Qa, &Ra).unwrap();
            assert!(axis_blocks(&(fine.A + fine.B * K), &G).is_some());
            let ours = monte_carlo_tube(&fine.A, &fine.B, &K, &G, &w_max, &draws, &mut fresh());
            let reference = reference_tube(&fine.A, &fine.B, &K, &G, &w_max, &settings);
            assert_eq!(
                ours.map(f64::to_bits),
                reference.map(f64::to_bits),
                "mass {mass}"
            );
            // a coupled closed loop takes the dense path, with the same draws
            let mut K2 = K;
            K2[(1, 0)] += 1e-3;
            let ours = monte_carlo_tube(&fine.A, &fine.B, &K2, &G, &w_max, &draws, &mut fresh());
            let reference = reference_tube(&fine.A, &fine.B, &K2, &G, &w_max, &settings);
            assert_eq!(ours.map(f64::to_bits), reference.map(f64::to_bits));
        }
    }
}
