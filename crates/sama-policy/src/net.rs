//! pi and mu read in place from safetensors bytes, and their forward pass.

use crate::json::{visit, Entry, Item};
use crate::phi::{
    History, PhiInput, PhiLayout, SkipLayout, GRAVITY_M_S2, PHI_CHANNELS, PHI_DT_S, PHI_FLAT,
    PHI_KERNEL, PHI_MAX_INPUT, PHI_MAX_ROTORS,
};
use crate::{RefFrame, N_ENV, N_OBS, N_STATE};

/// The widest layer this crate computes (scratch on the stack is two buffers of this size).
pub const MAX_WIDTH: usize = 512;
/// Layers per network at most.
const MAX_LAYERS: usize = 4;

/// Why a weights file cannot be used. No allocation: the details are static text, the
/// tensor's name where there is one (borrowed from the file), and for a tensor of the wrong
/// shape the shape expected and the one found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PolicyError {
    /// What is wrong.
    pub rule: &'static str,
    /// The tensor or metadata key concerned ("" if none).
    pub name: &'static str,
    /// (expected, found) where a tensor's shape is wrong.
    pub shapes: Option<(Shape, Shape)>,
}

/// A tensor shape of rank ≤ 4 (a dimension of 0 in `dims[..rank]` is shown as `_`: any).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shape {
    /// The dimensions; those past `rank` are unused.
    pub dims: [usize; 4],
    /// How many of `dims` count.
    pub rank: usize,
}

impl Shape {
    fn of(dims: &[usize]) -> Self {
        let mut d = [0; 4];
        d[..dims.len()].copy_from_slice(dims);
        Shape {
            dims: d,
            rank: dims.len(),
        }
    }
}

impl core::fmt::Display for Shape {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "[")?;
        for (i, d) in self.dims[..self.rank].iter().enumerate() {
            let sep = if i > 0 { ", " } else { "" };
            match d {
                0 => write!(f, "{sep}_")?,
                d => write!(f, "{sep}{d}")?,
            }
        }
        write!(f, "]")
    }
}

impl core::fmt::Display for PolicyError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        if self.name.is_empty() {
            write!(f, "{}", self.rule)?;
        } else {
            write!(f, "`{}`: {}", self.name, self.rule)?;
        }
        if let Some((expected, found)) = self.shapes {
            write!(f, " (expected {expected}, found {found})")?;
        }
        Ok(())
    }
}

fn err(rule: &'static str, name: &'static str) -> PolicyError {
    PolicyError {
        rule,
        name,
        shapes: None,
    }
}

/// A shape error: `expected` (0: any size) against `found`.
fn wrong_shape(
    rule: &'static str,
    name: &'static str,
    expected: &[usize],
    found: &[usize],
) -> PolicyError {
    PolicyError {
        shapes: Some((Shape::of(expected), Shape::of(found))),
        ..err(rule, name)
    }
}

/// f32 values stored little-endian in the data section: where they start, in bytes.
#[derive(Debug, Clone, Copy)]
pub(crate) struct F32s(usize);

impl F32s {
    #[inline]
    pub(crate) fn get(&self, data: &[u8], i: usize) -> f32 {
        let b = &data[self.0 + 4 * i..self.0 + 4 * i + 4];
        f32::from_le_bytes([b[0], b[1], b[2], b[3]])
    }
}

#[derive(Debug, Clone, Copy)]
pub(crate) struct Dense {
    pub(crate) n_in: usize,
    pub(crate) n_out: usize,
    /// `[n_out, n_in]` row-major.
    w: F32s,
    b: F32s,
}

impl Dense {
    /// Row `o` of W as bytes.
    #[inline]
    fn row<'a>(&self, data: &'a [u8], o: usize) -> &'a [u8] {
        let rb = 4 * self.n_in;
        &data[self.w.0 + o * rb..self.w.0 + (o + 1) * rb]
    }

    /// b_o + the lanes of `acc` in order + the inputs after the last block of eight.
    #[inline]
    fn finish(&self, data: &[u8], o: usize, acc: &[f32; 8], x: &[f32], relu: bool) -> f32 {
        let row = self.row(data, o);
        let mut s = self.b.get(data, o) + acc.iter().sum::<f32>();
        for i in self.n_in - self.n_in % 8..self.n_in {
            let w =
                f32::from_le_bytes([row[4 * i], row[4 * i + 1], row[4 * i + 2], row[4 * i + 3]]);
            s += w * x[i];
        }
        activate(s, relu)
    }

    /// y = W x + b (ReLU if `relu`): the row kernel ([`RowKernel`]), compiled for AVX where
    /// the CPU has it ([`run`]; the same bits).
    #[inline]
    pub(crate) fn forward(&self, data: &[u8], x: &[f32], y: &mut [f32], relu: bool) {
        run(self, data, x, y, relu);
    }
}

/// y = W x + b row by row: each row is summed in eight lanes over the inputs in blocks of eight,
/// then the lanes in order, then the remaining inputs.
impl RowKernel for Dense {
    fn n_out(&self) -> usize {
        self.n_out
    }

    #[inline(always)]
    fn rows<const R: usize>(&self, data: &[u8], x: &[f32], y: &mut [f32], o: usize, relu: bool) {
        let blocks = self.n_in / 8;
        let lanes = |wc: &[u8; 32], i: usize| {
            f32::from_le_bytes([wc[4 * i], wc[4 * i + 1], wc[4 * i + 2], wc[4 * i + 3]])
        };
        let w: [&[[u8; 32]]; R] =
            core::array::from_fn(|r| &self.row(data, o + r).as_chunks::<32>().0[..blocks]);
        let xb = &x.as_chunks::<8>().0[..blocks];
        let mut acc = [[0.0f32; 8]; R];
        for k in 0..blocks {
            let xc = &xb[k];
            for r in 0..R {
                let wc = &w[r][k];
                for i in 0..8 {
                    acc[r][i] += lanes(wc, i) * xc[i];
                }
            }
        }
        for (r, a) in acc.iter().enumerate() {
            y[o + r] = self.finish(data, o + r, a, x, relu);
        }
    }
}

/// A layer computed row by row: `rows::<R>` writes rows `o..o + R` of y = W x + b.
trait RowKernel {
    /// Rows of the layer.
    fn n_out(&self) -> usize;
    /// Rows `o..o + R`.
    fn rows<const R: usize>(&self, data: &[u8], x: &[f32], y: &mut [f32], o: usize, relu: bool);
}

/// Every row of `k`: [`ROWS`] rows together, so each block of x is loaded once for all of
/// them and their accumulators are independent chains of additions the CPU can overlap (the
/// arithmetic of each row is the same as alone: the same bits for any grouping), then the rest
/// one at a time.
#[inline(always)]
fn by_row_groups<K: RowKernel>(k: &K, data: &[u8], x: &[f32], y: &mut [f32], relu: bool) {
    let mut o = 0;
    while o + ROWS <= k.n_out() {
        k.rows::<ROWS>(data, x, y, o, relu);
        o += ROWS;
    }
    while o < k.n_out() {
        k.rows::<1>(data, x, y, o, relu);
        o += 1;
    }
}

/// A layer's forward pass as the target compiles it; [`run`] compiles it for AVX where the
/// CPU has it. Implementations are `#[inline(always)]`, so that they inline into the AVX
/// function.
trait Kernel {
    /// y = layer(x) (ReLU if `relu`).
    fn portable(&self, data: &[u8], x: &[f32], y: &mut [f32], relu: bool);
}

/// `k.portable(…)`, compiled for AVX when the `std` feature is on and the x86-64 CPU has it
/// (checked at run time; the one `unsafe` call of the crate), else as the target compiles it.
/// The eight lanes of a row's accumulator are then one 256-bit register instead of two SSE2
/// ones, and the multiplications and additions stay separate (no FMA), so every row has the
/// same bits as on SSE2 (test). Measured on pi (docs/benchmarks.md, session 17): 1.35–1.5×
/// faster than SSE2.
#[inline(always)]
fn run<K: Kernel>(k: &K, data: &[u8], x: &[f32], y: &mut [f32], relu: bool) {
    #[cfg(all(feature = "std", target_arch = "x86_64", not(target_feature = "avx")))]
    if std::is_x86_feature_detected!("avx") {
        #[target_feature(enable = "avx")]
        fn avx<K: Kernel>(k: &K, data: &[u8], x: &[f32], y: &mut [f32], relu: bool) {
            k.portable(data, x, y, relu);
        }
        // SAFETY: `avx` requires AVX and nothing else; the CPU has it (just checked).
        #[allow(unsafe_code)]
        unsafe {
            avx(k, data, x, y, relu)
        };
        return;
    }
    k.portable(data, x, y, relu);
}

/// A row kernel (`Dense`, and `Packed` on hosts) runs its rows in groups ([`by_row_groups`]).
impl<K: RowKernel> Kernel for K {
    #[inline(always)]
    fn portable(&self, data: &[u8], x: &[f32], y: &mut [f32], relu: bool) {
        by_row_groups(self, data, x, y, relu);
    }
}

/// ReLU if `relu`.
#[inline(always)]
fn activate(s: f32, relu: bool) -> f32 {
    if relu {
        s.max(0.0)
    } else {
        s
    }
}

/// Rows per pass of [`Dense::forward`]: 5 × 8 lanes of accumulators (ten 4-wide registers on
/// x86-64's SSE2) is the most that stays in registers there. Measured (pi of SA, 312 → 256 →
/// 256 → 6, `examples/time_act`, docs/benchmarks.md): 1 row 13.2 µs, 2 rows 12.5, 3 rows 11.5,
/// 4 rows 10.6, **5 rows 10.3**, 6 rows 11.9, 8 rows 15.0 (spills). A microcontroller build
/// (thumbv7em: 32 scalar f32 registers, no vector unit) should be timed on its own target.
const ROWS: usize = 5;

#[derive(Debug, Clone, Copy)]
struct Mlp {
    layers: [Option<Dense>; MAX_LAYERS],
    n: usize,
}

impl Mlp {
    fn layer(&self, i: usize) -> &Dense {
        self.layers[i].as_ref().expect("layers 0..n are set")
    }

    fn n_in(&self) -> usize {
        self.layer(0).n_in
    }

    fn n_out(&self) -> usize {
        self.layer(self.n - 1).n_out
    }

    /// y = mlp(x): ReLU after every layer but the last.
    fn forward(&self, data: &[u8], x: &[f32], y: &mut [f32]) {
        self.forward_from(0, data, x, y);
    }

    /// y from the input `x` of layer `first` (the activations of the layer before it).
    fn forward_from(&self, first: usize, data: &[u8], x: &[f32], y: &mut [f32]) {
        let mut a = [0.0f32; MAX_WIDTH];
        let mut b = [0.0f32; MAX_WIDTH];
        for i in first..self.n {
            let l = self.layer(i);
            let last = i + 1 == self.n;
            let k = i - first;
            match (k, last) {
                (0, true) => l.forward(data, x, y, false),
                (0, false) => l.forward(data, x, &mut a, true),
                (_, true) if k % 2 == 1 => l.forward(data, &a, y, false),
                (_, true) => l.forward(data, &b, y, false),
                _ if k % 2 == 1 => l.forward(data, &a, &mut b, true),
                _ => l.forward(data, &b, &mut a, true),
            }
        }
    }
}

/// Pi's first layer without the inputs that are zero by construction, for hosts (feature
/// `std`; it holds a copy of the weights it keeps). The reference window's attitude and rate
/// entries (6…11 of each of its 25 points: `RefWindow` holds positions and velocities only)
/// are 150 of pi's 312 + 8 inputs, and normalized by a mean of 0 they stay 0; a product with 0
/// adds an exact zero to its lane, so leaving those inputs out gives the same bits as the full
/// layer (`Dense`'s [`RowKernel`]) as long as every lane keeps its own inputs in their
/// order. The kept inputs of lane i (inputs i, i + 8, …) are packed step by step, zeros where a
/// lane has run out (0 · 0 adds nothing either): for pi of `sama` 28 steps of eight instead of
/// 40 (docs/benchmarks.md, session 18). A call where a left-out input is not 0 (a caller's
/// window with attitudes) takes the full layer.
#[cfg(feature = "std")]
#[derive(Debug, Clone)]
struct Packed {
    n_out: usize,
    /// Steps of eight lanes.
    steps: usize,
    /// The input read at each packed position (`steps` × 8); [`PAD`]: none.
    index: std::vec::Vec<u16>,
    /// The inputs left out.
    skipped: std::vec::Vec<u16>,
    /// Per row, the weights at the packed positions (0 where padded).
    w: std::vec::Vec<[f32; 8]>,
    b: F32s,
}

/// A packed position without an input ([`Packed::index`]).
#[cfg(feature = "std")]
const PAD: u16 = u16::MAX;

#[cfg(feature = "std")]
impl Packed {
    /// `d` without the inputs `skip` names; None where there is nothing to gain (or `d`'s
    /// inputs are not whole blocks of eight, which [`Dense::finish`] would read itself).
    fn new(d: &Dense, data: &[u8], skip: impl Fn(usize) -> bool) -> Option<Packed> {
        use std::vec::Vec;
        if !d.n_in.is_multiple_of(8) || d.n_in > PAD as usize {
            return None;
        }
        let lanes: Vec<Vec<u16>> = (0..8)
            .map(|i| {
                (i..d.n_in)
                    .step_by(8)
                    .filter(|&j| !skip(j))
                    .map(|j| j as u16)
                    .collect()
            })
            .collect();
        let steps = lanes.iter().map(Vec::len).max().unwrap_or(0);
        if steps >= d.n_in / 8 {
            return None;
        }
        let index: Vec<u16> = (0..steps)
            .flat_map(|s| lanes.iter().map(move |l| l.get(s).copied().unwrap_or(PAD)))
            .collect();
        let w = (0..d.n_out)
            .flat_map(|o| {
                let row = d.row(data, o);
                index.as_chunks::<8>().0.iter().map(move |js| {
                    js.map(|j| match j {
                        PAD => 0.0,
                        j => {
                            let b = &row[4 * j as usize..4 * j as usize + 4];
                            f32::from_le_bytes([b[0], b[1], b[2], b[3]])
                        }
                    })
                })
            })
            .collect();
        Some(Packed {
            n_out: d.n_out,
            steps,
            index,
            skipped: (0..d.n_in).filter(|&j| skip(j)).map(|j| j as u16).collect(),
            w,
            b: d.b,
        })
    }

    /// y = W x + b (ReLU if `relu`) as [`Dense::forward`] computes it, if every left-out input
    /// of `x` is 0 (else false, and `y` untouched).
    fn forward(&self, data: &[u8], x: &[f32], y: &mut [f32], relu: bool) -> bool {
        if self.skipped.iter().any(|&j| x[j as usize] != 0.0) {
            return false;
        }
        let mut xp = [0.0f32; MAX_WIDTH];
        for (p, &j) in xp.iter_mut().zip(&self.index) {
            if j != PAD {
                *p = x[j as usize];
            }
        }
        run(self, data, &xp, y, relu);
        true
    }
}

/// The layer on the packed input `xp`: each lane's products in the order of the full layer's
/// rows, the lanes summed as [`Dense::finish`] sums them.
#[cfg(feature = "std")]
impl RowKernel for Packed {
    fn n_out(&self) -> usize {
        self.n_out
    }

    #[inline(always)]
    fn rows<const R: usize>(&self, data: &[u8], xp: &[f32], y: &mut [f32], o: usize, relu: bool) {
        let w: [&[[f32; 8]]; R] =
            core::array::from_fn(|r| &self.w[(o + r) * self.steps..(o + r + 1) * self.steps]);
        let xb = &xp.as_chunks::<8>().0[..self.steps];
        let mut acc = [[0.0f32; 8]; R];
        for k in 0..self.steps {
            let xc = &xb[k];
            for r in 0..R {
                let wc = &w[r][k];
                for i in 0..8 {
                    acc[r][i] += wc[i] * xc[i];
                }
            }
        }
        for (r, a) in acc.iter().enumerate() {
            y[o + r] = activate(self.b.get(data, o + r) + a.iter().sum::<f32>(), relu);
        }
    }
}

/// Pi's second layer by columns, for hosts (feature `std`; it holds a transposed copy of W):
/// its inputs are the first layer's ReLU outputs, about half of them exactly 0 in flight
/// (52 % on heart + wind), and an input that is 0 adds an exact 0 to every row, so its column
/// is skipped. Column j adds W[:, j] x_j into lane j mod 8 of every row's accumulator, inputs in
/// their order, so each lane sums the products of the row kernel in the same order: the same
/// bits as `Dense`'s [`RowKernel`] (test).
#[cfg(feature = "std")]
#[derive(Debug, Clone)]
struct Columns {
    n_in: usize,
    n_out: usize,
    /// Column j of W (the weights of input j for every row) at `j * n_out`.
    wt: std::vec::Vec<f32>,
    b: F32s,
}

/// The widest layer [`Columns`] computes (its accumulators are 8 × this on the stack).
#[cfg(feature = "std")]
const COLUMNS_MAX_OUT: usize = 256;

#[cfg(feature = "std")]
impl Columns {
    /// `d` by columns; None if its inputs are not whole blocks of eight (which
    /// [`Dense::finish`] would add after the lanes) or it is wider than [`COLUMNS_MAX_OUT`].
    fn new(d: &Dense, data: &[u8]) -> Option<Columns> {
        if !d.n_in.is_multiple_of(8) || d.n_out > COLUMNS_MAX_OUT {
            return None;
        }
        let wt = (0..d.n_in)
            .flat_map(|j| {
                (0..d.n_out).map(move |o| {
                    let b = &d.row(data, o)[4 * j..4 * j + 4];
                    f32::from_le_bytes([b[0], b[1], b[2], b[3]])
                })
            })
            .collect();
        Some(Columns {
            n_in: d.n_in,
            n_out: d.n_out,
            wt,
            b: d.b,
        })
    }

    /// y = W x + b (ReLU if `relu`) as [`Dense::forward`] computes it.
    fn forward(&self, data: &[u8], x: &[f32], y: &mut [f32], relu: bool) {
        run(self, data, x, y, relu);
    }
}

/// The columns of the inputs that are not 0, in input order, each into its lane of every row;
/// then each row's lanes summed in order as [`Dense::finish`] sums them.
#[cfg(feature = "std")]
impl Kernel for Columns {
    #[inline(always)]
    fn portable(&self, data: &[u8], x: &[f32], y: &mut [f32], relu: bool) {
        let n = self.n_out;
        // the inputs that are not 0, in order (without a branch per input)
        let mut live = [0u16; MAX_WIDTH];
        let mut count = 0;
        for (j, &v) in x[..self.n_in].iter().enumerate() {
            live[count] = j as u16;
            count += (v != 0.0) as usize;
        }
        let mut acc = [[0.0f32; COLUMNS_MAX_OUT]; 8];
        for &j in &live[..count] {
            let j = j as usize;
            let v = x[j];
            let col = &self.wt[j * n..(j + 1) * n];
            for (a, w) in acc[j % 8][..n].iter_mut().zip(col) {
                *a += w * v;
            }
        }
        for o in 0..n {
            let mut s = acc[0][o];
            for lane in &acc[1..] {
                s += lane[o];
            }
            y[o] = activate(self.b.get(data, o) + s, relu);
        }
    }
}

/// Pi's two hidden layers on a host, each with the same bits as [`Mlp::forward`]: the first
/// packed without the observation's zero entries where it can ([`Packed`]; per call, the full
/// layer where an entry is not 0), the second by columns ([`Columns`]).
#[cfg(feature = "std")]
#[derive(Debug, Clone)]
struct HostPi {
    first: Option<Packed>,
    second: Option<Columns>,
}

#[cfg(feature = "std")]
impl HostPi {
    /// For a pi of three or more layers; `mean_zero(j)`: the observation's normalization maps
    /// a 0 in entry j to 0. None where neither layer gains.
    fn new(pi: &Mlp, data: &[u8], mean_zero: impl Fn(usize) -> bool) -> Option<HostPi> {
        if pi.n < 3 {
            return None;
        }
        let first = Packed::new(pi.layer(0), data, |j| {
            crate::zero_by_construction(j) && mean_zero(j)
        });
        let second = Columns::new(pi.layer(1), data);
        (first.is_some() || second.is_some()).then_some(HostPi { first, second })
    }

    /// y = pi(x), normalized.
    fn forward(&self, pi: &Mlp, data: &[u8], x: &[f32], y: &mut [f32]) {
        let (l0, l1) = (pi.layer(0), pi.layer(1));
        let mut h = [0.0f32; MAX_WIDTH];
        let h = &mut h[..l0.n_out];
        if !self
            .first
            .as_ref()
            .is_some_and(|p| p.forward(data, x, h, true))
        {
            l0.forward(data, x, h, true);
        }
        let mut g = [0.0f32; MAX_WIDTH];
        let g = &mut g[..l1.n_out];
        match &self.second {
            Some(c) => c.forward(data, h, g, true),
            None => l1.forward(data, h, g, true),
        }
        pi.forward_from(2, data, g, y);
    }
}

/// What the latent z holds (metadata `latent` of the weights file; a file without it is
/// `learned`, the paper's).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Latent {
    /// z = mu(e_n), every entry learned (paper eq. 7).
    Learned,
    /// Our addition (session 33, `[phase1] latent = "mass-force"`): z's last four entries are
    /// e's normalized mass and external force, z = (mu(e_n)₁…ₖ₋₄, m_n, f_ext,n (x, y, z in W)),
    /// and mu's last four outputs are unused (the file keeps the paper's shapes). In flight
    /// ([`Policy::phi_estimate`]) phi estimates the mass and f_z, and ẑ's horizontal force is
    /// computed from the history: from paper eq. 8, the residual force on the nominal mass m̄
    /// ([`PhiInput::PairsForce`]) is, across gravity, f̂_h = f_ext,h + f_drag,h + (m̄ − m) v̇_h, so
    ///
    /// ẑ_f,h = (⟨f̂_h⟩ − (m̄ − m̂) ⟨v̇_h⟩) / σ_f,  m̂ = m̄ + σ_m ẑ_m,
    ///
    /// with ⟨·⟩ the mean over the newest [`crate::PHI_SKIP_ROWS`] steps (v̇ by differences over
    /// [`crate::PHI_DT_S`]) and σ the training half-widths (`norm.env.std`). This entry follows
    /// a force past the training ranges, where phi's learned entries fall short of z
    /// (docs/adaptation.md, sessions 32–33).
    MassForce,
}

/// The values [`Latent::parse`] reads, in the words of an error message.
macro_rules! latent_names {
    () => {
        "learned or mass-force"
    };
}

impl Latent {
    /// The values [`Latent::parse`] reads, for error messages.
    pub const NAMES: &'static str = latent_names!();
    /// The rule a `latent` value breaks when it is neither name.
    pub const RULE: &'static str = concat!("must be ", latent_names!());

    /// The metadata value.
    pub const fn as_str(self) -> &'static str {
        match self {
            Latent::Learned => "learned",
            Latent::MassForce => "mass-force",
        }
    }

    /// Whether it is the paper's [`Latent::Learned`].
    pub fn is_learned(&self) -> bool {
        *self == Latent::Learned
    }

    /// From the metadata value (None if it is neither).
    pub fn parse(s: &str) -> Option<Self> {
        [Latent::Learned, Latent::MassForce]
            .into_iter()
            .find(|l| l.as_str() == s)
    }
}

/// Entries at the end of z that [`Latent::MassForce`] sets: m_n, then f_ext,n (x, y, z) (burn's
/// `PolicyNet::forward` in `sama-learn` builds the same).
pub const MASS_FORCE_ENTRIES: usize = 4;

/// The learned policy over the bytes of a safetensors file, held as `B` (`&[u8]` onboard, an
/// `Arc<[u8]>` or `Vec<u8>` on a host); the tensors are read in place. The layout (see
/// `sama-learn`'s `weights` module): `pi.{0,2,4}.{weight,bias}`, `mu.{0,2}.*`,
/// `norm.{obs,env,act}.{mean,std}`, `phi.*` after Phase 2, metadata `format = sama-policy`,
/// `version = 1`, `ref_frame`, `phi_input` (with phi), `latent` (with [`Latent::MassForce`]).
#[derive(Debug, Clone)]
pub struct Policy<B> {
    bytes: B,
    layout: Layout,
}

/// Where everything is in the file.
#[derive(Debug, Clone)]
struct Layout {
    data: usize,
    pi: Mlp,
    mu: Option<Mlp>,
    obs: (F32s, F32s),
    env: (F32s, F32s),
    act: (F32s, F32s),
    phi: Option<PhiLayout>,
    phi_input: PhiInput,
    latent: Latent,
    ref_frame: RefFrame,
    /// Pi's two hidden layers as hosts compute them.
    #[cfg(feature = "std")]
    host_pi: Option<HostPi>,
}

impl Layout {
    fn read(bytes: &[u8]) -> Result<Self, PolicyError> {
        if bytes.len() < 8 {
            return Err(err(
                "not a safetensors file (shorter than its header length)",
                "",
            ));
        }
        let mut len8 = [0u8; 8];
        len8.copy_from_slice(&bytes[..8]);
        let header_len = u64::from_le_bytes(len8);
        if header_len > (bytes.len() - 8) as u64 {
            return Err(err(
                "not a safetensors file (header longer than the file)",
                "",
            ));
        }
        let header_end = 8 + header_len as usize;
        let header = core::str::from_utf8(&bytes[8..header_end])
            .map_err(|_| err("not a safetensors file (header is not UTF-8)", ""))?;
        let data_len = bytes.len() - header_end;

        let (mut format, mut version, mut frame, mut phi_input) = ("", "", "", "pairs");
        let mut latent = "learned";
        let mut activation = "relu";
        // a file without the key (the first ones with phi.skip) averages 8
        let mut skip_rows = PHI_SKIP_ROWS_STR;
        visit(header, &mut |item| {
            if let Item::Meta(k, v) = item {
                match k {
                    "format" => format = v,
                    "version" => version = v,
                    "ref_frame" => frame = v,
                    "phi_input" => phi_input = v,
                    "latent" => latent = v,
                    "activation" => activation = v,
                    "phi_skip_rows" => skip_rows = v,
                    _ => {}
                }
            }
            Ok(())
        })
        .map_err(|rule| err(rule, ""))?;
        if format != "sama-policy" {
            return Err(err(
                "must be `sama-policy` (not a sama policy file)",
                "format",
            ));
        }
        if version != "1" {
            return Err(err("this build reads version 1", "version"));
        }
        if activation != "relu" {
            return Err(err(
                "must be relu (the only activation this build computes)",
                "activation",
            ));
        }
        let ref_frame = RefFrame::parse(frame).ok_or(err(
            "must be heading, heading-local, relative or absolute",
            "ref_frame",
        ))?;
        let phi_input = PhiInput::parse(phi_input).ok_or(err(PhiInput::RULE, "phi_input"))?;
        let latent = Latent::parse(latent).ok_or(err(Latent::RULE, "latent"))?;

        // a tensor by name: its start in the data section, checked against `shape`
        let tensor = |name: &'static str, shape: &[usize]| -> Result<Option<F32s>, PolicyError> {
            let mut found: Option<Entry> = None;
            visit(header, &mut |item| {
                if let Item::Tensor(e) = item {
                    if e.name == name {
                        found = Some(e);
                    }
                }
                Ok(())
            })
            .map_err(|rule| err(rule, ""))?;
            let Some(e) = found else { return Ok(None) };
            if e.dtype != "F32" {
                return Err(err("must be F32", name));
            }
            if e.shape[..e.rank] != *shape {
                return Err(wrong_shape(
                    "has the wrong shape",
                    name,
                    shape,
                    &e.shape[..e.rank],
                ));
            }
            let n: usize = shape.iter().product();
            let (start, end) = e.offsets;
            if end < start || end > data_len || end - start != 4 * n {
                return Err(err(
                    "data offsets outside the file or of the wrong length",
                    name,
                ));
            }
            let values = &bytes[header_end + start..header_end + end];
            if values
                .as_chunks::<4>()
                .0
                .iter()
                .any(|b| !f32::from_le_bytes(*b).is_finite())
            {
                return Err(err("holds a NaN or an infinity", name));
            }
            Ok(Some(F32s(start)))
        };
        // the shape of a tensor by name (to read a layer's widths)
        let shape = |name: &'static str| -> Result<Option<(usize, [usize; 4])>, PolicyError> {
            let mut found = None;
            visit(header, &mut |item| {
                if let Item::Tensor(e) = item {
                    if e.name == name {
                        found = Some((e.rank, e.shape));
                    }
                }
                Ok(())
            })
            .map_err(|rule| err(rule, ""))?;
            Ok(found)
        };
        let mlp = |k: usize| -> Result<Option<Mlp>, PolicyError> {
            let mut m = Mlp {
                layers: [None; MAX_LAYERS],
                n: 0,
            };
            let (weights, biases) = (&WEIGHT_NAMES[k], &BIAS_NAMES[k]);
            for i in 0..=MAX_LAYERS {
                let Some((rank, s)) = shape(weights[i])? else {
                    break;
                };
                if i == MAX_LAYERS {
                    return Err(err("more layers than this build computes", weights[i]));
                }
                if rank != 2 {
                    return Err(wrong_shape(
                        "must be [out, in]",
                        weights[i],
                        &[0, 0],
                        &s[..rank],
                    ));
                }
                let (n_out, n_in) = (s[0], s[1]);
                if n_out > MAX_WIDTH || n_in == 0 || n_out == 0 {
                    return Err(err("is empty or wider than MAX_WIDTH", weights[i]));
                }
                if i > 0 && m.layer(i - 1).n_out != n_in {
                    return Err(wrong_shape(
                        "does not take the previous layer's outputs",
                        weights[i],
                        &[n_out, m.layer(i - 1).n_out],
                        &[n_out, n_in],
                    ));
                }
                m.layers[i] = Some(Dense {
                    n_in,
                    n_out,
                    w: tensor(weights[i], &[n_out, n_in])?.ok_or(err("is missing", weights[i]))?,
                    b: tensor(biases[i], &[n_out])?.ok_or(err("is missing", biases[i]))?,
                });
                m.n = i + 1;
            }
            Ok((m.n > 0).then_some(m))
        };
        let pi = mlp(0)?.ok_or(err("is missing", "pi.0.weight"))?;
        let mu = mlp(1)?;
        let n_latent = mu.as_ref().map_or(0, Mlp::n_out);
        if pi.n_in() != N_OBS + n_latent {
            let n_out = pi.layer(0).n_out;
            return Err(wrong_shape(
                "must take the 312 observations and the latent of mu",
                "pi.0.weight",
                &[n_out, N_OBS + n_latent],
                &[n_out, pi.n_in()],
            ));
        }
        if pi.n_in() > MAX_WIDTH {
            return Err(err("takes more inputs than MAX_WIDTH", "pi.0.weight"));
        }
        if latent == Latent::MassForce && n_latent < MASS_FORCE_ENTRIES {
            return Err(err(
                "mass-force needs mu with at least 4 outputs (the mass and the force take z's last 4)",
                "latent",
            ));
        }
        if let Some(mu) = mu.as_ref().filter(|mu| mu.n_in() != N_ENV) {
            let n_out = mu.layer(0).n_out;
            return Err(wrong_shape(
                "must take the 13 entries of e",
                "mu.0.weight",
                &[n_out, N_ENV],
                &[n_out, mu.n_in()],
            ));
        }
        let data = &bytes[header_end..];
        let norm = |mean: &'static str,
                    std: &'static str,
                    n: usize|
         -> Result<(F32s, F32s), PolicyError> {
            let m = tensor(mean, &[n])?.ok_or(err("is missing", mean))?;
            let s = tensor(std, &[n])?.ok_or(err("is missing", std))?;
            if (0..n).any(|i| s.get(data, i) <= 0.0 || !s.get(data, i).is_finite()) {
                return Err(err("must be positive", std));
            }
            Ok((m, s))
        };
        let obs = norm("norm.obs.mean", "norm.obs.std", N_OBS)?;
        let act = norm("norm.act.mean", "norm.act.std", pi.n_out())?;
        let n_act = pi.n_out();
        let phi = match shape(PHI_NAMES[0].0)? {
            None => None,
            Some(_) => {
                if n_latent == 0 {
                    return Err(err(
                        "phi needs a policy with a latent (this one has no mu)",
                        PHI_NAMES[0].0,
                    ));
                }
                if n_act > PHI_MAX_ROTORS {
                    return Err(err("phi takes at most 20 rotors", PHI_NAMES[0].0));
                }
                // (n_out, n_in, shape) of each dense map, in PHI_NAMES order
                let c = PHI_CHANNELS;
                let row = phi_input.row_len(n_act);
                let specs: [(usize, usize, [usize; 3], usize); 6] = [
                    (c, row, [c, row, 0], 2),
                    (c, c, [c, c, 0], 2),
                    (c, c * PHI_KERNEL, [c, c, PHI_KERNEL], 3),
                    (c, c * PHI_KERNEL, [c, c, PHI_KERNEL], 3),
                    (c, c * PHI_KERNEL, [c, c, PHI_KERNEL], 3),
                    (n_latent, PHI_FLAT, [n_latent, PHI_FLAT, 0], 2),
                ];
                let mut d = [Dense {
                    n_in: 0,
                    n_out: 0,
                    w: F32s(0),
                    b: F32s(0),
                }; 6];
                for (k, (&(wn, bn), (n_out, n_in, s, rank))) in
                    PHI_NAMES.iter().zip(specs).enumerate()
                {
                    let w = tensor(wn, &s[..rank]).map_err(|e| {
                        if e.rule == "has the wrong shape" {
                            PolicyError {
                                rule: "has the wrong shape (phi must be the paper's: 12 + rotors (+ 3 with phi_input = pairs+force, + 6 with pairs+force+alpha, + 7 with pairs+split-force+alpha) → 32 → 32, 3 × Conv1d(32, 32, 8, 4), 128 → latent)",
                                ..e
                            }
                        } else {
                            e
                        }
                    })?;
                    d[k] = Dense {
                        n_in,
                        n_out,
                        w: w.ok_or(err("is missing", wn))?,
                        b: tensor(bn, &[n_out])?.ok_or(err("is missing", bn))?,
                    };
                }
                // the linear skip path (`[phase2] phi_skip`): f̂_n → ẑ
                let skip = match tensor(PHI_SKIP_NAMES.0, &[n_latent, 3]).map_err(|e| {
                    if e.rule == "has the wrong shape" {
                        PolicyError {
                            rule: "has the wrong shape (phi.skip maps the 3 entries of the residual force to the latent)",
                            ..e
                        }
                    } else {
                        e
                    }
                })? {
                    None => None,
                    Some(_) if skip_rows != PHI_SKIP_ROWS_STR => {
                        return Err(err(
                            "must be 8 with phi.skip (the rows this build's skip path averages)",
                            "phi_skip_rows",
                        ))
                    }
                    Some(w) => {
                        let Some(force_at) = phi_input.force_at(n_act) else {
                            return Err(err(
                                "needs rows with the residual force (phi_input pairs+force, pairs+force+alpha or pairs+split-force+alpha)",
                                PHI_SKIP_NAMES.0,
                            ));
                        };
                        let b = tensor(PHI_SKIP_NAMES.1, &[n_latent])?
                            .ok_or(err("is missing", PHI_SKIP_NAMES.1))?;
                        let map = Dense {
                            n_in: 3,
                            n_out: n_latent,
                            w,
                            b,
                        };
                        Some(SkipLayout { map, force_at })
                    }
                };
                Some(PhiLayout {
                    mlp: [d[0], d[1]],
                    conv: [d[2], d[3], d[4]],
                    head: d[5],
                    skip,
                })
            }
        };
        #[cfg(feature = "std")]
        let host_pi = HostPi::new(&pi, data, |j| obs.0.get(data, j) == 0.0);
        Ok(Layout {
            data: header_end,
            #[cfg(feature = "std")]
            host_pi,
            obs,
            env: norm("norm.env.mean", "norm.env.std", N_ENV)?,
            act,
            pi,
            mu,
            phi,
            phi_input,
            latent,
            ref_frame,
        })
    }
}

impl<B: AsRef<[u8]>> Policy<B> {
    /// Reads the policy from the bytes of a `weights.safetensors` file. Everything is checked
    /// here (format, version, dtypes, shapes, offsets), so [`Policy::act`] cannot fail.
    pub fn from_bytes(bytes: B) -> Result<Self, PolicyError> {
        let layout = Layout::read(bytes.as_ref())?;
        Ok(Policy { bytes, layout })
    }

    /// The bytes the policy reads.
    pub fn bytes(&self) -> &B {
        &self.bytes
    }

    /// How the observation is built for this policy.
    pub fn ref_frame(&self) -> RefFrame {
        self.layout.ref_frame
    }

    /// Latent width (0: no mu, an SA policy).
    pub fn n_latent(&self) -> usize {
        self.layout.mu.as_ref().map_or(0, Mlp::n_out)
    }

    /// Rotor thrusts out.
    pub fn n_act(&self) -> usize {
        self.layout.pi.n_out()
    }

    /// z = mu(e_n) into `z` ([`Policy::n_latent`] entries) from e (13 entries); with
    /// [`Latent::MassForce`] its last four entries are e_n's mass and external force.
    pub fn encode(&self, e: &[f32], z: &mut [f32]) {
        let data = &self.bytes.as_ref()[self.layout.data..];
        if let Some(mu) = &self.layout.mu {
            let mut en = [0.0f32; N_ENV];
            for i in 0..N_ENV {
                en[i] = (e[i] - self.layout.env.0.get(data, i)) / self.layout.env.1.get(data, i);
            }
            mu.forward(data, &en, z);
            if self.layout.latent == Latent::MassForce {
                let m = self.n_latent() - MASS_FORCE_ENTRIES;
                z[m] = en[E_MASS];
                z[m + 1..m + 4].copy_from_slice(&en[E_FEXT..E_FEXT + 3]);
            }
        }
    }

    /// What z holds.
    pub fn latent(&self) -> Latent {
        self.layout.latent
    }

    /// Whether the file holds the adaptation module phi (after Phase 2).
    pub fn has_phi(&self) -> bool {
        self.layout.phi.is_some()
    }

    /// Whether phi has the linear skip path `phi.skip` from the residual force ([`crate::PHI_SKIP_ROWS`]).
    pub fn has_phi_skip(&self) -> bool {
        self.layout.phi.as_ref().is_some_and(|p| p.skip.is_some())
    }

    /// What phi's history rows hold.
    pub fn phi_input_kind(&self) -> PhiInput {
        self.layout.phi_input
    }

    /// Width of one history row: 12 + rotors, + 3 with [`PhiInput::PairsForce`], + 6 with
    /// [`PhiInput::PairsForceAlpha`], + 7 with [`PhiInput::PairsSplitForceAlpha`].
    pub fn phi_input_len(&self) -> usize {
        self.layout.phi_input.row_len(self.n_act())
    }

    /// The normalized history row u for state `x` (12) and rotor thrusts `a` ([N]): x by the
    /// first 12 entries of `norm.obs` (they are x), a by `norm.act`; `a = None` gives the row of
    /// the start-of-episode fill (the mean training thrust, normalized 0). With
    /// [`PhiInput::PairsForce`] the residual force f̂ follows, from `prev`, the pair (x, a) of
    /// the step before (0 without one), with [`PhiInput::PairsForceAlpha`] the angular
    /// acceleration α̂ after it, and with [`PhiInput::PairsSplitForceAlpha`] f̂ split into f̂_⊥
    /// and f̂_∥ before α̂.
    pub fn phi_input(
        &self,
        x: &[f32],
        a: Option<&[f32]>,
        prev: Option<(&[f32], &[f32])>,
        u: &mut [f32],
    ) {
        self.phi_row(x, a, prev, u);
    }

    /// [`Policy::phi_input`], returning the residual force f̂ on the nominal mass [N, world
    /// frame] when the row holds it (a pair before, an input with f̂), for [`Policy::phi_push`].
    fn phi_row(
        &self,
        x: &[f32],
        a: Option<&[f32]>,
        prev: Option<(&[f32], &[f32])>,
        u: &mut [f32],
    ) -> Option<[f32; 3]> {
        let data = self.data();
        let (obs, act, env) = (self.layout.obs, self.layout.act, self.layout.env);
        for i in 0..N_STATE {
            u[i] = (x[i] - obs.0.get(data, i)) / obs.1.get(data, i);
        }
        let n_act = self.n_act();
        for i in 0..n_act {
            u[N_STATE + i] = match a {
                Some(a) => (a[i] - act.0.get(data, i)) / act.1.get(data, i),
                None => 0.0,
            };
        }
        // the entries after the pair: 0 without a pair before this one
        let pair = N_STATE + n_act;
        u[pair..self.phi_input_len()].fill(0.0);
        let (xp, ap) = prev?;
        let input = self.layout.phi_input;
        let mut force = None;
        if input != PhiInput::Pairs {
            let (mut f, b3) = residual_force(x, xp, &ap[..n_act], env.0.get(data, E_MASS));
            force = Some(f);
            if input == PhiInput::PairsSplitForceAlpha {
                // f̂_⊥ = f̂ − (f̂ · b₃) b₃, then f̂_∥ = f̂ · b₃
                let along: f32 = (0..3).map(|k| f[k] * b3[k]).sum();
                for k in 0..3 {
                    f[k] -= along * b3[k];
                }
                u[pair + 3] = along / env.1.get(data, E_FEXT + 2);
            }
            for k in 0..3 {
                u[pair + k] = f[k] / env.1.get(data, E_FEXT + k);
            }
        }
        if let Some(at) = input.alpha_at(n_act) {
            for k in 0..3 {
                u[at + k] = env.0.get(data, E_INERTIA + k) * (x[9 + k] - xp[9 + k])
                    / PHI_DT_S
                    / env.1.get(data, E_TEXT + k);
            }
        }
        force
    }

    /// Starts an episode: the history as 400 copies of (x₀, mean thrust) (see [`History`]).
    pub fn phi_reset(&self, hist: &mut History, x0: &[f32]) {
        if let Some(phi) = &self.layout.phi {
            let mut u = [0.0f32; PHI_MAX_INPUT];
            self.phi_input(x0, None, None, &mut u);
            phi.reset(self.data(), hist, &u);
            hist.prev = None;
            hist.row = u;
        }
    }

    /// Appends the pair (x_t, a_t) (state and the rotor thrusts applied at it) to the history.
    pub fn phi_push(&self, hist: &mut History, x: &[f32], a: &[f32]) {
        if let Some(phi) = &self.layout.phi {
            let mut u = [0.0f32; PHI_MAX_INPUT];
            let prev = hist.prev.as_ref().map(|(xp, ap)| (&xp[..], &ap[..]));
            let row_force = self.phi_row(x, Some(a), prev, &mut u);
            // (f̂_h [N], v̇_h [m/s²]) of this step for Latent::MassForce, 0 without a pair before
            let mut horizontal = [[0.0f32; 2]; 2];
            if let (Latent::MassForce, Some((xp, ap))) = (self.layout.latent, prev) {
                // the row's f̂ where it has one (the same bits), else computed here
                let f = row_force.unwrap_or_else(|| {
                    let m_bar = self.layout.env.0.get(self.data(), E_MASS);
                    residual_force(x, xp, &ap[..self.n_act()], m_bar).0
                });
                for k in 0..2 {
                    horizontal[0][k] = f[k];
                    horizontal[1][k] = (x[3 + k] - xp[3 + k]) / PHI_DT_S;
                }
            }
            phi.push(self.data(), hist, &u, horizontal);
            let (mut xp, mut ap) = ([0.0f32; N_STATE], [0.0f32; PHI_MAX_ROTORS]);
            xp.copy_from_slice(&x[..N_STATE]);
            ap[..self.n_act()].copy_from_slice(&a[..self.n_act()]);
            hist.prev = Some((xp, ap));
            hist.row = u;
        }
    }

    /// ẑ_t = phi(x_{t−400:t−1}, a_{t−400:t−1}) into `z_hat` ([`Policy::n_latent`]); with
    /// [`Latent::MassForce`] the horizontal force entries computed (its docs).
    pub fn phi_estimate(&self, hist: &History, z_hat: &mut [f32]) {
        if let Some(phi) = &self.layout.phi {
            let data = self.data();
            phi.estimate(data, hist, z_hat);
            if self.layout.latent == Latent::MassForce {
                let (mean, std) = (&self.layout.env.0, &self.layout.env.1);
                let m = self.n_latent() - MASS_FORCE_ENTRIES;
                let m_bar = mean.get(data, E_MASS);
                let m_hat = m_bar + std.get(data, E_MASS) * z_hat[m];
                let (f, dv) = hist.horizontal_means();
                for c in 0..2 {
                    z_hat[m + 1 + c] = (f[c] - (m_bar - m_hat) * dv[c]) / std.get(data, E_FEXT + c);
                }
            }
        }
    }

    fn data(&self) -> &[u8] {
        &self.bytes.as_ref()[self.layout.data..]
    }

    /// Rotor thrusts [N] into `out` ([`Policy::n_act`]) for the observation `o` ([`N_OBS`],
    /// from [`crate::observation`]) and latent `z` (ignored by an SA policy).
    pub fn act(&self, o: &[f32], z: &[f32], out: &mut [f32]) {
        let data = &self.bytes.as_ref()[self.layout.data..];
        let mut input = [0.0f32; MAX_WIDTH];
        for i in 0..N_OBS {
            input[i] = (o[i] - self.layout.obs.0.get(data, i)) / self.layout.obs.1.get(data, i);
        }
        let nz = self.n_latent();
        input[N_OBS..N_OBS + nz].copy_from_slice(&z[..nz]);
        let input = &input[..N_OBS + nz];
        #[cfg(feature = "std")]
        if let Some(host) = &self.layout.host_pi {
            host.forward(&self.layout.pi, data, input, out);
            self.denormalize(data, out);
            return;
        }
        self.layout.pi.forward(data, input, out);
        self.denormalize(data, out);
    }

    /// The thrusts [N] from pi's normalized outputs, in place.
    fn denormalize(&self, data: &[u8], out: &mut [f32]) {
        for (i, a) in out[..self.n_act()].iter_mut().enumerate() {
            *a = self.layout.act.0.get(data, i) + self.layout.act.1.get(data, i) * *a;
        }
    }
}

/// Tensor names of layers 0…MAX_LAYERS of pi and mu (the indices of `nn.Sequential` with a ReLU
/// between the linear layers); one more than computed, to report a deeper file.
const WEIGHT_NAMES: [[&str; MAX_LAYERS + 1]; 2] = [
    [
        "pi.0.weight",
        "pi.2.weight",
        "pi.4.weight",
        "pi.6.weight",
        "pi.8.weight",
    ],
    [
        "mu.0.weight",
        "mu.2.weight",
        "mu.4.weight",
        "mu.6.weight",
        "mu.8.weight",
    ],
];
const BIAS_NAMES: [[&str; MAX_LAYERS + 1]; 2] = [
    [
        "pi.0.bias",
        "pi.2.bias",
        "pi.4.bias",
        "pi.6.bias",
        "pi.8.bias",
    ],
    [
        "mu.0.bias",
        "mu.2.bias",
        "mu.4.bias",
        "mu.6.bias",
        "mu.8.bias",
    ],
];

/// Index of the mass in e (and in `norm.env`), in the order of `sama_sim::EnvParams::NAMES`
/// (this crate cannot depend on the simulator; a test in `sama-learn` checks the two agree).
pub const E_MASS: usize = 0;
/// Index of J_x in e; J_y, J_z follow.
pub const E_INERTIA: usize = 1;
/// Index of f_ext,x in e; f_ext,y, f_ext,z follow.
pub const E_FEXT: usize = 7;
/// Index of τ_ext,x in e; τ_ext,y, τ_ext,z follow.
pub const E_TEXT: usize = 10;

/// The residual force of paper eq. 8 on the nominal mass `m_nom` [N, world frame] over the step
/// from `(x_prev, a_prev)` to the state `x` ([`PhiInput::PairsForce`]), and the body's z axis
/// b₃ (world frame) the thrust acted along.
fn residual_force(x: &[f32], x_prev: &[f32], a_prev: &[f32], m_nom: f32) -> ([f32; 3], [f32; 3]) {
    let (sr, cr) = crate::libm_sincos(x_prev[6]);
    let (sp, cp) = crate::libm_sincos(x_prev[7]);
    let (sy, cy) = crate::libm_sincos(x_prev[8]);
    // z_B in the world frame: R = Rz(yaw) Ry(pitch) Rx(roll) applied to e_z
    let z_body = [cy * sp * cr + sy * sr, sy * sp * cr - cy * sr, cp * cr];
    let thrust: f32 = a_prev.iter().sum();
    let mut f = [0.0f32; 3];
    for k in 0..3 {
        f[k] = m_nom * (x[3 + k] - x_prev[3 + k]) / PHI_DT_S - thrust * z_body[k];
    }
    f[2] += m_nom * GRAVITY_M_S2;
    (f, z_body)
}

/// [`crate::PHI_SKIP_ROWS`] as the metadata `phi_skip_rows` states it.
const PHI_SKIP_ROWS_STR: &str = "8";
const _: () = assert!(crate::PHI_SKIP_ROWS == 8);

/// The (weight, bias) names of phi's linear skip path ([`crate::PHI_SKIP_ROWS`]), if a file
/// has it.
pub(crate) const PHI_SKIP_NAMES: (&str, &str) = ("phi.skip.weight", "phi.skip.bias");

/// phi's (weight, bias) names in the order of its dense maps.
const PHI_NAMES: [(&str, &str); 6] = [
    ("phi.mlp.0.weight", "phi.mlp.0.bias"),
    ("phi.mlp.2.weight", "phi.mlp.2.bias"),
    ("phi.conv.0.weight", "phi.conv.0.bias"),
    ("phi.conv.2.weight", "phi.conv.2.bias"),
    ("phi.conv.4.weight", "phi.conv.4.bias"),
    ("phi.head.weight", "phi.head.bias"),
];

#[cfg(test)]
mod tests {
    extern crate std;
    use super::{Dense, F32s, Kernel, RowKernel, ROWS};
    use std::vec::Vec;

    /// A layer n_in → n_out with made-up weights and bias, the bytes it reads, and an input.
    fn layer(n_in: usize, n_out: usize) -> (Dense, Vec<u8>, Vec<f32>) {
        let vals: Vec<f32> = (0..n_in * n_out + n_out)
            .map(|i| (i as f32 * 0.618).sin() * 0.3)
            .collect();
        let data = vals.iter().flat_map(|v| v.to_le_bytes()).collect();
        let d = Dense {
            n_in,
            n_out,
            w: F32s(0),
            b: F32s(4 * n_in * n_out),
        };
        let x = (0..n_in).map(|i| (i as f32 * 0.37).cos() * 3.0).collect();
        (d, data, x)
    }

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|f| f.to_bits()).collect()
    }

    /// The kernel chosen at run time (AVX on an x86-64 CPU that has it, with the `std`
    /// feature) gives the bits of the portable one.
    #[test]
    fn the_kernel_chosen_at_run_time_gives_the_portable_bits() {
        for (n_in, n_out) in [(13, 11), (320, 256), (256, 256), (256, 6)] {
            let (d, data, x) = layer(n_in, n_out);
            for relu in [false, true] {
                let mut chosen = std::vec![0.0f32; n_out];
                let mut portable = std::vec![0.0f32; n_out];
                d.forward(&data, &x, &mut chosen, relu);
                d.portable(&data, &x, &mut portable, relu);
                assert_eq!(bits(&chosen), bits(&portable), "{n_in} → {n_out}");
            }
        }
    }

    /// Pi's first layer packed without the window's zero entries gives the bits of the full
    /// layer where those inputs are 0 (SA's 312 inputs and `sama`'s 320, rows in and out of
    /// groups of [`ROWS`]), in 27 and 28 steps of eight instead of 39 and 40, and declines a
    /// call where one of them is not 0.
    #[cfg(feature = "std")]
    #[test]
    fn the_packed_first_layer_gives_the_full_layers_bits() {
        use super::{Packed, N_OBS, N_STATE};
        use crate::zero_by_construction as zero;
        for (n_in, n_out, steps) in [(N_OBS, 256, 27), (N_OBS + 8, 256, 28), (N_OBS + 8, 33, 28)] {
            let (d, data, mut x) = layer(n_in, n_out);
            for (j, v) in x.iter_mut().enumerate() {
                if zero(j) {
                    *v = 0.0;
                }
            }
            let p = Packed::new(&d, &data, zero).expect("320 inputs pack");
            assert_eq!(p.steps, steps, "{n_in} inputs");
            for relu in [false, true] {
                let mut full = std::vec![0.0f32; n_out];
                d.portable(&data, &x, &mut full, relu);
                let mut packed = std::vec![0.0f32; n_out];
                assert!(p.forward(&data, &x, &mut packed, relu));
                assert_eq!(bits(&packed), bits(&full), "{n_in} → {n_out}");
            }
            x[N_STATE + 12 * 3 + 7] = 0.5;
            let mut y = std::vec![0.0f32; n_out];
            assert!(!p.forward(&data, &x, &mut y, true));
        }
    }

    /// Pi's second layer by columns, skipping the inputs that are 0, gives the bits of the
    /// full layer, with ReLU-like inputs (every third one 0) and with none 0.
    #[cfg(feature = "std")]
    #[test]
    fn the_layer_by_columns_gives_the_full_layers_bits() {
        use super::Columns;
        for (n_in, n_out) in [(256, 256), (64, 33), (8, 5)] {
            let (d, data, x) = layer(n_in, n_out);
            let sparse: Vec<f32> = x
                .iter()
                .enumerate()
                .map(|(j, v)| if j % 3 == 0 { 0.0 } else { *v })
                .collect();
            let c = Columns::new(&d, &data).expect("whole blocks of eight");
            for input in [&x, &sparse] {
                for relu in [false, true] {
                    let mut full = std::vec![0.0f32; n_out];
                    d.portable(&data, input, &mut full, relu);
                    let mut by_columns = std::vec![0.0f32; n_out];
                    c.forward(&data, input, &mut by_columns, relu);
                    assert_eq!(bits(&by_columns), bits(&full), "{n_in} → {n_out}");
                }
            }
        }
        let (d, data, _) = layer(13, 11);
        assert!(
            Columns::new(&d, &data).is_none(),
            "13 inputs: a tail after the lanes"
        );
    }

    /// Rows taken [`ROWS`] at a time give the bits of rows taken one at a time, for widths
    /// with and without a remainder of inputs (n_in % 8) and of rows (n_out % ROWS).
    #[test]
    fn grouped_rows_equal_single_rows_bit_for_bit() {
        for (n_in, n_out) in [(5, 3), (8, 7), (13, 11), (18, 32), (312, 256), (256, 6)] {
            let (d, data, x) = layer(n_in, n_out);
            for relu in [false, true] {
                let mut grouped = std::vec![0.0f32; n_out];
                d.portable(&data, &x, &mut grouped, relu);
                let mut single = std::vec![0.0f32; n_out];
                for o in 0..n_out {
                    d.rows::<1>(&data, &x, &mut single, o, relu);
                }
                assert_eq!(
                    bits(&grouped),
                    bits(&single),
                    "{n_in} → {n_out}, ROWS {ROWS}"
                );
            }
        }
    }
}
