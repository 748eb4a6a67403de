//! The adaptation module phi (paper §III-B Phase 2, §V-A), computed incrementally.
//!
//! phi maps the last [`PHI_HISTORY`] = 400 (state, action) pairs to ẑ:
//!
//! ```text
//! u_i = [(x − mean_obs[..12]) / std_obs[..12], (a − mean_act) / std_act]   (18 for 6 rotors)
//!       (+ f̂_n, 3 entries, with `phi_input = pairs+force`, and α̂_n, 3 more, with
//!       `pairs+force+alpha`; f̂_⊥ (3), f̂_∥ (1) and α̂_n with `pairs+split-force+alpha`: see
//!       [`PhiInput`])
//! h_i = ReLU(W₂ ReLU(W₁ u_i + b₁) + b₂)                                     (32)  phi.mlp.{0,2}
//! 3 × ReLU(Conv1d(32, 32, kernel 8, stride 4)) over i: 400 → 99 → 23 → 4       phi.conv.{0,2,4}
//! ẑ = W_head flatten(…) + b_head                                 (128 → 8)   phi.head
//!     (+ W_skip mean(f̂_n (or f̂_⊥) of u_0…u_7) + b_skip, with phi.skip: see [`PHI_SKIP_ROWS`])
//! ```
//!
//! The history is ordered **newest first**: row i is the pair of step t−1−i. With kernel 8 and
//! stride 4 the three convolutions read rows 0…339 only (PyTorch's floor in the output lengths);
//! newest first, the 60 rows they never read are the oldest ones, not the latest.
//!
//! Incremental form: with D₀[τ] = h_τ, layer l's outputs for the window ending at t−1 are
//! D_l[t−1−4^l j] where D_l[τ] = ReLU(b + Σ_m W_l[·,·,m] D_{l−1}[τ − 4^{l−1} m]), a causal
//! convolution with dilation 4^{l−1}. Each new pair adds one value to each of D₀…D₃, kept in
//! ring buffers of 8, 29, 113 and 193 entries, and ẑ reads D₃[t−1−64k], k = 0…3. This is the
//! same arithmetic as the full window (`sama-learn`'s test compares the two with burn's).
//!
//! At the start of an episode the history is filled with 400 copies of (x₀, mean_act): the
//! vehicle as if it had hovered at its first state with the mean training thrust. Training
//! fills it the same way.

use crate::net::Dense;

/// Pairs in phi's history.
pub const PHI_HISTORY: usize = 400;
/// The step of the history [s]: one pair per 500 Hz control step (paper §V-A).
pub const PHI_DT_S: f32 = 0.002;
/// Gravity in the residual force [m/s²] (the simulator's g).
pub const GRAVITY_M_S2: f32 = 9.81;
/// Rotors phi takes at most.
pub const PHI_MAX_ROTORS: usize = 20;
/// Channels of the per-step projection and of the convolutions.
pub const PHI_CHANNELS: usize = 32;
/// Kernel size of each convolution.
pub const PHI_KERNEL: usize = 8;
/// Stride of each convolution.
pub const PHI_STRIDE: usize = 4;
/// Number of convolutions.
pub const PHI_CONVS: usize = 3;
/// Time positions after the last convolution (400 → 99 → 23 → 4).
pub const PHI_OUT_LEN: usize = 4;
/// Width of the flattened convolution output.
pub const PHI_FLAT: usize = PHI_CHANNELS * PHI_OUT_LEN;
/// Rows the linear skip path `phi.skip` reads (our addition, `[phase2] phi_skip`): the residual
/// force f̂_n of the newest 8 rows (16 ms; [`PhiInput::PairsForce`], 3 entries), averaged,
/// through one linear map (3 → latent) added to the head's ẑ. f̂ is linear in f_ext (paper
/// eq. 8), so this path carries the force's part of ẑ past the training ranges, where the ReLU
/// layers' fit shrinks toward the mean (docs/adaptation.md, session 27).
pub const PHI_SKIP_ROWS: usize = 8;
/// The largest per-step input (12 state entries, up to 20 rotors, 3 + 1 of the split residual
/// force, 3 of the angular acceleration).
pub const PHI_MAX_INPUT: usize = crate::N_STATE + PHI_MAX_ROTORS + 7;

/// What a row of phi's history holds (metadata `phi_input` of the weights file; a file
/// without it is `pairs`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PhiInput {
    /// The paper's (state, action) pair (x_n, a_n): 12 + rotors entries.
    Pairs,
    /// The pair and the residual force of paper eq. 8 on the nominal mass m̄, world frame,
    ///
    /// f̂_t = m̄ (v_t − v_{t−1}) / Δt − (Σᵢ a_{t−1,i}) R(η_{t−1}) z + m̄ g z,
    ///
    /// normalized per axis by the training half-width of f_ext (`norm.env.std[7..10]`; m̄ is
    /// `norm.env.mean[0]`, Δt = [`PHI_DT_S`]). On a vehicle of mass m it is f_ext + f_drag +
    /// (m̄ − m)(v̇ + g z): what the wind and the mass do, seen one step after they act, where
    /// the pair alone shows them only as a drift of v over many steps. It is 0 in the rows
    /// without a previous pair (the start-of-episode fill and the first step). 12 + rotors + 3.
    PairsForce,
    /// [`PhiInput::PairsForce`] and the angular acceleration over the same step, scaled to a
    /// torque on the nominal inertia J̄ (paper eq. 8's rotational row),
    ///
    /// α̂_t = J̄ (ω_t − ω_{t−1}) / Δt, per body axis,
    ///
    /// normalized by the training half-width of τ_ext (`norm.env.std[10..13]`; J̄ is
    /// `norm.env.mean[1..4]`). On the nominal vehicle it is τ_ext + τ_rotors(a_{t−1}) −
    /// ω × J ω − c_dω ω: an external torque shows in it one step after it acts, and the rotors'
    /// part is linear in the thrusts of the row (the same as a_{t−1} to one step), which phi's
    /// first layer can take off. 0 where the force is 0. 12 + rotors + 6.
    PairsForceAlpha,
    /// [`PhiInput::PairsForceAlpha`] with the residual force split at the body's z axis b₃ =
    /// R(η_{t−1}) z of the step it is taken over (our addition, session 28):
    ///
    /// f̂_⊥ = f̂ − (f̂ · b₃) b₃ (3, world frame, normalized per axis as f̂), f̂_∥ = f̂ · b₃
    /// (1, normalized by the z half-width of f_ext), then α̂.
    ///
    /// A mass error is (m̄/m − 1) T b₃ + (m̄/m − 1)(f_ext + f_drag) in f̂: along b₃ in its
    /// thrust part, which grows with what the policy commands. f̂_⊥ holds no part of the
    /// thrust, so phi's skip path ([`PHI_SKIP_ROWS`]) reads it (docs/adaptation.md, session
    /// 28); the per-step MLP sees the same information as from f̂. 12 + rotors + 7.
    PairsSplitForceAlpha,
}

/// The values [`PhiInput::parse`] reads, in the words of an error message.
macro_rules! phi_input_names {
    () => {
        "pairs, pairs+force, pairs+force+alpha or pairs+split-force+alpha"
    };
}

impl PhiInput {
    /// The values [`PhiInput::parse`] reads, for error messages.
    pub const NAMES: &'static str = phi_input_names!();
    /// The rule a `phi_input` value breaks when it is none of them.
    pub const RULE: &'static str = concat!("must be ", phi_input_names!());

    /// The metadata value.
    pub const fn as_str(self) -> &'static str {
        match self {
            PhiInput::Pairs => "pairs",
            PhiInput::PairsForce => "pairs+force",
            PhiInput::PairsForceAlpha => "pairs+force+alpha",
            PhiInput::PairsSplitForceAlpha => "pairs+split-force+alpha",
        }
    }

    /// From the metadata value (None if it is neither).
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "pairs" => Some(PhiInput::Pairs),
            "pairs+force" => Some(PhiInput::PairsForce),
            "pairs+force+alpha" => Some(PhiInput::PairsForceAlpha),
            "pairs+split-force+alpha" => Some(PhiInput::PairsSplitForceAlpha),
            _ => None,
        }
    }

    /// Where the residual force f̂_n (f̂_⊥ with [`PhiInput::PairsSplitForceAlpha`]) starts in a
    /// row for `n_act` rotors (after the pair), if the row has it: what phi's skip path reads
    /// ([`PHI_SKIP_ROWS`]).
    pub const fn force_at(self, n_act: usize) -> Option<usize> {
        match self {
            PhiInput::Pairs => None,
            PhiInput::PairsForce | PhiInput::PairsForceAlpha | PhiInput::PairsSplitForceAlpha => {
                Some(crate::N_STATE + n_act)
            }
        }
    }

    /// Where the angular acceleration α̂_n starts in a row for `n_act` rotors, if the row has
    /// it.
    pub const fn alpha_at(self, n_act: usize) -> Option<usize> {
        match self {
            PhiInput::Pairs | PhiInput::PairsForce => None,
            PhiInput::PairsForceAlpha => Some(crate::N_STATE + n_act + 3),
            PhiInput::PairsSplitForceAlpha => Some(crate::N_STATE + n_act + 4),
        }
    }

    /// Entries of a row for `n_act` rotors.
    pub const fn row_len(self, n_act: usize) -> usize {
        match self {
            PhiInput::Pairs => crate::N_STATE + n_act,
            PhiInput::PairsForce => crate::N_STATE + n_act + 3,
            PhiInput::PairsForceAlpha => crate::N_STATE + n_act + 6,
            PhiInput::PairsSplitForceAlpha => crate::N_STATE + n_act + 7,
        }
    }
}

const C: usize = PHI_CHANNELS;
const K: usize = PHI_KERNEL;
/// Ring lengths: D₀ holds (K−1)·1 + 1, D₁ (K−1)·4 + 1, D₂ (K−1)·16 + 1, D₃ (OUT−1)·64 + 1.
const R0: usize = (K - 1) + 1;
const R1: usize = (K - 1) * PHI_STRIDE + 1;
const R2: usize = (K - 1) * PHI_STRIDE * PHI_STRIDE + 1;
const R3: usize = (PHI_OUT_LEN - 1) * PHI_STRIDE * PHI_STRIDE * PHI_STRIDE + 1;

// the paper's sizes: 400 → 99 → 23 → 4
const _: () = {
    let l1 = (PHI_HISTORY - K) / PHI_STRIDE + 1;
    let l2 = (l1 - K) / PHI_STRIDE + 1;
    let l3 = (l2 - K) / PHI_STRIDE + 1;
    assert!(l1 == 99 && l2 == 23 && l3 == PHI_OUT_LEN);
};

/// Where phi's tensors are in the file.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PhiLayout {
    /// phi.mlp.0 and phi.mlp.2 (ReLU after both).
    pub mlp: [Dense; 2],
    /// The convolutions as dense maps of the 256 gathered inputs `[c_in, k]` (the row layout of
    /// `nn.Conv1d.weight[c_out]`).
    pub conv: [Dense; PHI_CONVS],
    /// phi.head.
    pub head: Dense,
    /// phi.skip, if the file has it.
    pub skip: Option<SkipLayout>,
}

/// phi's linear skip path ([`PHI_SKIP_ROWS`]).
#[derive(Debug, Clone, Copy)]
pub(crate) struct SkipLayout {
    /// phi.skip: f̂_n → latent.
    pub map: Dense,
    /// Where f̂_n is in a row ([`PhiInput::force_at`]).
    pub force_at: usize,
}

/// phi's state over an episode: the ring buffers of the incremental convolution (about 44 KB,
/// no allocation; keep it in a `static` or a `Box`), the last pair pushed and its row.
#[derive(Debug, Clone)]
pub struct History {
    d0: [[f32; C]; R0],
    d1: [[f32; C]; R1],
    d2: [[f32; C]; R2],
    d3: [[f32; C]; R3],
    /// Index of the newest entry in each ring.
    head: [usize; 4],
    /// The last pair pushed (x, a [N]), if any since the reset.
    pub(crate) prev: Option<([f32; crate::N_STATE], [f32; PHI_MAX_ROTORS])>,
    /// The last row pushed (or the fill row).
    pub(crate) row: [f32; PHI_MAX_INPUT],
    /// f̂_n of the newest [`PHI_SKIP_ROWS`] rows (a ring; newest at `force_head`), for phi.skip.
    force: [[f32; 3]; PHI_SKIP_ROWS],
    force_head: usize,
    /// The horizontal residual force f̂_h [N] and acceleration v̇_h [m/s²] of the same rows (at
    /// `force_head`), for [`crate::Latent::MassForce`]; 0 where a row has no pair before it.
    f_h: [[f32; 2]; PHI_SKIP_ROWS],
    dv_h: [[f32; 2]; PHI_SKIP_ROWS],
}

impl Default for History {
    fn default() -> Self {
        Self::new()
    }
}

impl History {
    /// An empty history (fill it with [`crate::Policy::phi_reset`] before use).
    pub const fn new() -> Self {
        History {
            d0: [[0.0; C]; R0],
            d1: [[0.0; C]; R1],
            d2: [[0.0; C]; R2],
            d3: [[0.0; C]; R3],
            head: [0; 4],
            prev: None,
            row: [0.0; PHI_MAX_INPUT],
            force: [[0.0; 3]; PHI_SKIP_ROWS],
            force_head: 0,
            f_h: [[0.0; 2]; PHI_SKIP_ROWS],
            dv_h: [[0.0; 2]; PHI_SKIP_ROWS],
        }
    }

    /// The means of f̂_h [N] and v̇_h [m/s²] over the newest [`PHI_SKIP_ROWS`] rows.
    pub(crate) fn horizontal_means(&self) -> ([f32; 2], [f32; 2]) {
        let n = PHI_SKIP_ROWS as f32;
        let mean =
            |ring: &[[f32; 2]; PHI_SKIP_ROWS], c: usize| ring.iter().map(|v| v[c]).sum::<f32>() / n;
        (
            [mean(&self.f_h, 0), mean(&self.f_h, 1)],
            [mean(&self.dv_h, 0), mean(&self.dv_h, 1)],
        )
    }

    /// The last row pushed into the history (the fill row after a reset), normalized as phi
    /// reads it; the first [`crate::Policy::phi_input_len`] entries are the row.
    pub fn last_row(&self) -> &[f32; PHI_MAX_INPUT] {
        &self.row
    }
}

/// Index of the entry `j` steps older than the newest in a ring of `len`.
#[inline]
fn back(head: usize, len: usize, j: usize) -> usize {
    (head + len - j) % len
}

impl PhiLayout {
    fn project(&self, data: &[u8], u: &[f32], h: &mut [f32; C]) {
        let mut mid = [0.0f32; C];
        self.mlp[0].forward(data, &u[..self.mlp[0].n_in], &mut mid, true);
        self.mlp[1].forward(data, &mid, h, true);
    }

    /// Layer l's newest output from the ring `input` (newest at `head`, dilation `dil`).
    fn conv(&self, data: &[u8], l: usize, input: &[[f32; C]], head: usize, dil: usize) -> [f32; C] {
        let mut gathered = [0.0f32; C * K];
        for m in 0..K {
            let row = &input[back(head, input.len(), m * dil)];
            for ci in 0..C {
                gathered[ci * K + m] = row[ci];
            }
        }
        let mut y = [0.0f32; C];
        self.conv[l].forward(data, &gathered, &mut y, true);
        y
    }

    /// Fills every ring as if `u` had been the pair at every past step.
    pub fn reset(&self, data: &[u8], hist: &mut History, u: &[f32]) {
        let mut h = [0.0f32; C];
        self.project(data, u, &mut h);
        hist.d0 = [h; R0];
        let d1 = self.conv(data, 0, &hist.d0, 0, 1);
        hist.d1 = [d1; R1];
        let d2 = self.conv(data, 1, &hist.d1, 0, PHI_STRIDE);
        hist.d2 = [d2; R2];
        let d3 = self.conv(data, 2, &hist.d2, 0, PHI_STRIDE * PHI_STRIDE);
        hist.d3 = [d3; R3];
        hist.head = [0; 4];
        hist.force = [self.force_of(u); PHI_SKIP_ROWS];
        hist.force_head = 0;
        hist.f_h = [[0.0; 2]; PHI_SKIP_ROWS];
        hist.dv_h = [[0.0; 2]; PHI_SKIP_ROWS];
    }

    /// f̂_n of row `u` (zeros for rows without it).
    fn force_of(&self, u: &[f32]) -> [f32; 3] {
        let mut f = [0.0f32; 3];
        if let Some(s) = &self.skip {
            f.copy_from_slice(&u[s.force_at..s.force_at + 3]);
        }
        f
    }

    /// Appends the pair `u` (the newest step), with its (f̂_h, v̇_h) (`History::f_h`).
    pub fn push(&self, data: &[u8], hist: &mut History, u: &[f32], horizontal: [[f32; 2]; 2]) {
        let s = PHI_STRIDE;
        let h0 = (hist.head[0] + 1) % R0;
        self.project(data, u, &mut hist.d0[h0]);
        hist.head[0] = h0;
        let h1 = (hist.head[1] + 1) % R1;
        hist.d1[h1] = self.conv(data, 0, &hist.d0, h0, 1);
        hist.head[1] = h1;
        let h2 = (hist.head[2] + 1) % R2;
        hist.d2[h2] = self.conv(data, 1, &hist.d1, h1, s);
        hist.head[2] = h2;
        let h3 = (hist.head[3] + 1) % R3;
        hist.d3[h3] = self.conv(data, 2, &hist.d2, h2, s * s);
        hist.head[3] = h3;
        let hf = (hist.force_head + 1) % PHI_SKIP_ROWS;
        hist.force[hf] = self.force_of(u);
        [hist.f_h[hf], hist.dv_h[hf]] = horizontal;
        hist.force_head = hf;
    }

    /// ẑ from the history into `z_hat`.
    pub fn estimate(&self, data: &[u8], hist: &History, z_hat: &mut [f32]) {
        let mut flat = [0.0f32; PHI_FLAT];
        let dil = PHI_STRIDE * PHI_STRIDE * PHI_STRIDE;
        for k in 0..PHI_OUT_LEN {
            let row = &hist.d3[back(hist.head[3], R3, k * dil)];
            for c in 0..C {
                flat[c * PHI_OUT_LEN + k] = row[c];
            }
        }
        self.head.forward(data, &flat, z_hat, false);
        if let Some(SkipLayout { map: skip, .. }) = &self.skip {
            // the mean of the newest rows' f̂_n, newest row first (as training sums them)
            let mut mean = [0.0f32; 3];
            for j in 0..PHI_SKIP_ROWS {
                let f = &hist.force[back(hist.force_head, PHI_SKIP_ROWS, j)];
                for (m, v) in mean.iter_mut().zip(f) {
                    *m += *v;
                }
            }
            for m in &mut mean {
                *m /= PHI_SKIP_ROWS as f32;
            }
            let mut y = [0.0f32; crate::net::MAX_WIDTH];
            skip.forward(data, &mean, &mut y[..skip.n_out], false);
            for (z, v) in z_hat.iter_mut().zip(&y[..skip.n_out]) {
                *z += *v;
            }
        }
    }
}
