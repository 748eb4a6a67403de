//! The learned networks as plain f32 arrays, their normalization, and their safetensors file
//! (which `sama-policy` flies: the forward pass lives there, once, for training's evaluation and
//! for the flight controller alike).
//!
//! The file holds, in PyTorch's layout (`weight` is `[out, in]`), the tensors of
//!
//! ```text
//! pi = nn.Sequential(Linear(320, 256), ReLU(), Linear(256, 256), ReLU(), Linear(256, 6))
//!      → pi.0.weight, pi.0.bias, pi.2.weight, pi.2.bias, pi.4.weight, pi.4.bias
//! mu = nn.Sequential(Linear(13, 128), ReLU(), Linear(128, 8))
//!      → mu.0.weight, mu.0.bias, mu.2.weight, mu.2.bias           (absent for SA)
//! norm.obs.mean, norm.obs.std   (312)  o_n = (o − mean) / std
//! norm.env.mean, norm.env.std   (13)   e_n = (e − mean) / std
//! norm.act.mean, norm.act.std   (6)    a = mean + std · pi(o_n, z)
//! phi.mlp.0, phi.mlp.2          Linear(18, 32), ReLU, Linear(32, 32), ReLU   (after Phase 2)
//! phi.conv.0, .2, .4            Conv1d(32, 32, 8, stride 4), ReLU after each
//! phi.head                      Linear(128, 8)
//! phi.skip                      Linear(3, 8) on the mean of the newest 8 rows' residual force,
//!                               added to ẑ (`[phase2] phi_skip`)
//! ```
//!
//! phi reads a history `[400, 12 + rotors]`, newest row first, each row (x, a) normalized with
//! the first 12 entries of `norm.obs` and with `norm.act` (`sama-policy` documents the layout
//! and the start-of-episode fill); with metadata `phi_input = pairs+force` each row adds the
//! residual force (3 entries, `sama_policy::PhiInput`) and `phi.mlp.0` takes 12 + rotors + 3;
//! with `pairs+force+alpha` the angular acceleration follows (3 more: 12 + rotors + 6).
//!
//! and metadata `format = sama-policy`, `version`, `ref_frame`, `method`, `phi_input`, and
//! `latent = mass-force` where z holds e's mass and force (`sama_policy::Latent`). The policy is
//! a = denorm(pi([o_n, z])) with z = mu(e_n) (paper eq. 6–7); SA is a = denorm(pi(o_n)).

use std::collections::BTreeMap;
use std::fmt;

use rand::RngCore;
use safetensors::tensor::{Dtype, SafeTensors};
use sama_sim::process::uniform;

use crate::features::{RefFrame, N_ENV, N_OBS};
pub use sama_policy::{Latent, PhiInput};

/// The format tag in the safetensors metadata.
pub const FORMAT: &str = "sama-policy";
/// The version of the tensor layout; a file of another version is refused.
pub const FORMAT_VERSION: &str = "1";

/// A weights file that cannot be used, with the file and the rule it breaks.
#[derive(Debug, thiserror::Error)]
#[error("{file}: {rule}")]
pub struct WeightsError {
    /// The file (or `<bytes>`).
    pub file: String,
    /// What is wrong.
    pub rule: String,
}

fn werr(file: &str, rule: impl Into<String>) -> WeightsError {
    WeightsError {
        file: file.to_string(),
        rule: rule.into(),
    }
}

/// The safetensors bytes of f32 tensors `(name, shape, little-endian data)` with `metadata`.
///
/// Written here rather than with `safetensors::serialize`, whose header comes from a `HashMap`
/// and so changes its byte order from run to run: a run must give the same file bit for bit.
/// The layout is the format's: an 8-byte little-endian header length, the JSON header (keys
/// sorted, padded with spaces to a multiple of 8), then the data in header order.
fn serialize_f32(
    mut named: Vec<(String, Vec<usize>, Vec<u8>)>,
    metadata: BTreeMap<String, String>,
) -> Vec<u8> {
    named.sort_by(|a, b| a.0.cmp(&b.0));
    let mut header = serde_json::Map::new();
    header.insert("__metadata__".into(), serde_json::json!(metadata));
    let mut offset = 0usize;
    for (name, shape, bytes) in &named {
        header.insert(
            name.clone(),
            serde_json::json!({"dtype": "F32", "shape": shape, "data_offsets": [offset, offset + bytes.len()]}),
        );
        offset += bytes.len();
    }
    let mut text = serde_json::Value::Object(header).to_string().into_bytes();
    while text.len() % 8 != 0 {
        text.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + text.len() + offset);
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(&text);
    for (_, _, bytes) in &named {
        out.extend_from_slice(bytes);
    }
    out
}

/// One fully connected layer y = W x + b.
#[derive(Debug, Clone, PartialEq)]
pub struct Dense {
    /// Inputs.
    pub n_in: usize,
    /// Outputs.
    pub n_out: usize,
    /// W, `[n_out, n_in]` row-major (PyTorch's `nn.Linear.weight`).
    pub weight: Vec<f32>,
    /// b, `[n_out]`.
    pub bias: Vec<f32>,
}

impl Dense {
    /// PyTorch's default initialization of `nn.Linear`: W and b uniform in ±1/√n_in.
    pub fn init(n_in: usize, n_out: usize, rng: &mut impl RngCore) -> Self {
        let k = 1.0 / (n_in as f64).sqrt();
        let mut draw =
            |n: usize| -> Vec<f32> { (0..n).map(|_| uniform(rng, -k, k) as f32).collect() };
        let weight = draw(n_in * n_out);
        let bias = draw(n_out);
        Dense {
            n_in,
            n_out,
            weight,
            bias,
        }
    }
}

/// A 1-D convolution without padding (PyTorch's `nn.Conv1d(c_in, c_out, kernel, stride)`).
#[derive(Debug, Clone, PartialEq)]
pub struct Conv1d {
    /// Input channels.
    pub c_in: usize,
    /// Output channels.
    pub c_out: usize,
    /// Kernel size.
    pub kernel: usize,
    /// Stride.
    pub stride: usize,
    /// W, `[c_out, c_in, kernel]` row-major (`nn.Conv1d.weight`).
    pub weight: Vec<f32>,
    /// b, `[c_out]`.
    pub bias: Vec<f32>,
}

impl Conv1d {
    /// PyTorch's default initialization: W and b uniform in ±1/√(c_in · kernel).
    pub fn init(
        c_in: usize,
        c_out: usize,
        kernel: usize,
        stride: usize,
        rng: &mut impl RngCore,
    ) -> Self {
        let d = Dense::init(c_in * kernel, c_out, rng);
        Conv1d {
            c_in,
            c_out,
            kernel,
            stride,
            weight: d.weight,
            bias: d.bias,
        }
    }
}

/// The adaptation module phi (paper §V-A): a per-step MLP (ReLU after both layers), three
/// ReLU convolutions over time, a linear head.
#[derive(Debug, Clone, PartialEq)]
pub struct PhiWeights {
    /// `phi.mlp.0`, `phi.mlp.2`: (12 + rotors) → 32 → 32.
    pub mlp: Vec<Dense>,
    /// `phi.conv.0`, `.2`, `.4`: Conv1d(32, 32, 8, stride 4).
    pub conv: Vec<Conv1d>,
    /// `phi.head`: 128 → latent.
    pub head: Dense,
    /// `phi.skip`: the linear skip path from the mean residual force of the newest
    /// [`sama_policy::PHI_SKIP_ROWS`] rows to the latent, added to the head's ẑ (our addition,
    /// `[phase2] phi_skip`); None: the paper's phi.
    pub skip: Option<PhiSkip>,
}

/// phi's linear skip path ([`PhiWeights::skip`]).
#[derive(Debug, Clone, PartialEq)]
pub struct PhiSkip {
    /// Where the residual force f̂_n starts in a history row (12 + rotors).
    pub at: usize,
    /// `phi.skip`: 3 → latent.
    pub map: Dense,
}

impl PhiWeights {
    /// The paper's architecture for history rows of `row_len` entries
    /// ([`PhiInput::row_len`]) and latent `n_latent`, PyTorch's default initialization; with
    /// `skip_at` (where f̂_n is in a row), the linear skip path too, at zero (phi starts as the
    /// paper's).
    pub fn init(
        row_len: usize,
        n_latent: usize,
        skip_at: Option<usize>,
        rng: &mut impl RngCore,
    ) -> Self {
        use sama_policy::{PHI_CHANNELS as C, PHI_CONVS, PHI_FLAT, PHI_KERNEL, PHI_STRIDE};
        let mlp = vec![Dense::init(row_len, C, rng), Dense::init(C, C, rng)];
        let conv = (0..PHI_CONVS)
            .map(|_| Conv1d::init(C, C, PHI_KERNEL, PHI_STRIDE, rng))
            .collect();
        let head = Dense::init(PHI_FLAT, n_latent, rng);
        let skip = skip_at.map(|at| PhiSkip {
            at,
            map: Dense {
                n_in: 3,
                n_out: n_latent,
                weight: vec![0.0; 3 * n_latent],
                bias: vec![0.0; n_latent],
            },
        });
        PhiWeights {
            mlp,
            conv,
            head,
            skip,
        }
    }
}

/// A multilayer perceptron: ReLU after every layer but the last.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    /// The layers, input first.
    pub layers: Vec<Dense>,
}

impl Mlp {
    /// Layers of widths `sizes` (`[n_in, hidden…, n_out]`), PyTorch's default initialization.
    pub fn init(sizes: &[usize], rng: &mut impl RngCore) -> Self {
        Mlp {
            layers: sizes
                .windows(2)
                .map(|w| Dense::init(w[0], w[1], rng))
                .collect(),
        }
    }

    /// Input width.
    pub fn n_in(&self) -> usize {
        self.layers[0].n_in
    }

    /// Output width.
    pub fn n_out(&self) -> usize {
        self.layers[self.layers.len() - 1].n_out
    }
}

/// Per-feature affine normalization x_n = (x − mean) / std.
#[derive(Debug, Clone, PartialEq)]
pub struct Normalizer {
    /// Mean per feature.
    pub mean: Vec<f32>,
    /// Standard deviation per feature (> 0).
    pub std: Vec<f32>,
}

/// The smallest standard deviation a fitted normalizer ([`Normalizer::fit`]) uses: features
/// that are constant in the data (the zero angles of the reference) pass through shifted but
/// not amplified.
pub const MIN_STD: f64 = 1e-3;

impl Normalizer {
    /// The identity on `n` features.
    pub fn identity(n: usize) -> Self {
        Normalizer {
            mean: vec![0.0; n],
            std: vec![1.0; n],
        }
    }

    /// Mean and standard deviation of the rows of `data` (row-major, `n` per row), each
    /// standard deviation at least `floor[j]` (and [`MIN_STD`]).
    pub fn fit(data: &[f32], n: usize, floor: &[f32]) -> Self {
        let rows = data.len() / n;
        if rows == 0 {
            return Self::identity(n);
        }
        let mut mean = vec![0.0f64; n];
        for r in data.chunks_exact(n) {
            for (m, v) in mean.iter_mut().zip(r) {
                *m += *v as f64;
            }
        }
        mean.iter_mut().for_each(|m| *m /= rows as f64);
        let mut var = vec![0.0f64; n];
        for r in data.chunks_exact(n) {
            for ((s, v), m) in var.iter_mut().zip(r).zip(&mean) {
                *s += (*v as f64 - m).powi(2);
            }
        }
        Normalizer {
            mean: mean.iter().map(|m| *m as f32).collect(),
            std: var
                .iter()
                .zip(floor)
                .map(|(s, f)| (s / rows as f64).sqrt().max(*f as f64).max(MIN_STD) as f32)
                .collect(),
        }
    }

    /// The affine map of each range [lo, hi] onto [−1, 1] (mean = midpoint, std = half-width);
    /// a range of zero width (a parameter held fixed in training) is only shifted (std 1).
    ///
    /// No floor in SI units: a small vehicle's ranges are small in SI units (a 30 g vehicle's
    /// inertia of 1.4e-5 ± 3e-6 kg m²) and must still span ±1 (before session 13 the half-width
    /// was floored at [`MIN_STD`], which hid the rotational drag of the built-in vehicles from
    /// mu; docs/learning.md).
    pub fn from_ranges(ranges: &[[f64; 2]]) -> Self {
        Normalizer {
            mean: ranges
                .iter()
                .map(|r| (0.5 * (r[0] + r[1])) as f32)
                .collect(),
            std: ranges
                .iter()
                .map(|r| {
                    let half = (0.5 * (r[1] - r[0])) as f32;
                    if half > 0.0 && half.is_normal() {
                        half
                    } else {
                        1.0
                    }
                })
                .collect(),
        }
    }

    /// Normalizes `x` into `out`.
    #[inline]
    pub fn apply(&self, x: &[f32], out: &mut [f32]) {
        for (((o, v), m), s) in out.iter_mut().zip(x).zip(&self.mean).zip(&self.std) {
            *o = (v - m) / s;
        }
    }

    /// Normalizes `x` in place.
    pub fn apply_in_place(&self, x: &mut [f32]) {
        for ((v, m), s) in x.iter_mut().zip(&self.mean).zip(&self.std) {
            *v = (*v - m) / s;
        }
    }
}

/// The Phase-1 policy: pi, and mu unless it is SA, with the normalizations.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyWeights {
    /// The base policy pi on [o_n, z] (or o_n for SA) → normalized rotor thrusts.
    pub pi: Mlp,
    /// The environment encoder mu on e_n → z (None for SA).
    pub mu: Option<Mlp>,
    /// The adaptation module phi on the history → ẑ (after Phase 2).
    pub phi: Option<PhiWeights>,
    /// What phi's history rows hold (metadata `phi_input`, written with phi).
    pub phi_input: PhiInput,
    /// What z holds (metadata `latent`, written when not the paper's).
    pub latent: Latent,
    /// Normalization of the observation o = [x, x_ref].
    pub obs_norm: Normalizer,
    /// Normalization of e.
    pub env_norm: Normalizer,
    /// Normalization of the rotor thrusts.
    pub act_norm: Normalizer,
    /// How x_ref enters o.
    pub ref_frame: RefFrame,
    /// The training method (metadata).
    pub method: String,
}

/// Widths of the networks (paper §V-A).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Architecture {
    /// Rotor thrusts out.
    pub n_act: usize,
    /// Latent z (0 for SA: no mu).
    pub n_latent: usize,
    /// Hidden width of pi (2 hidden layers, 3 linear layers).
    pub pi_hidden: usize,
    /// Hidden width of mu (1 hidden layer, 2 linear layers).
    pub mu_hidden: usize,
}

impl PolicyWeights {
    /// Freshly initialized networks with identity normalizations.
    pub fn init(
        arch: &Architecture,
        ref_frame: RefFrame,
        method: &str,
        rng: &mut impl RngCore,
    ) -> Self {
        let h = arch.pi_hidden;
        let pi = Mlp::init(&[N_OBS + arch.n_latent, h, h, arch.n_act], rng);
        let mu =
            (arch.n_latent > 0).then(|| Mlp::init(&[N_ENV, arch.mu_hidden, arch.n_latent], rng));
        PolicyWeights {
            pi,
            mu,
            phi: None,
            phi_input: PhiInput::Pairs,
            latent: Latent::Learned,
            obs_norm: Normalizer::identity(N_OBS),
            env_norm: Normalizer::identity(N_ENV),
            act_norm: Normalizer::identity(arch.n_act),
            ref_frame,
            method: method.to_string(),
        }
    }

    /// Pi alone, its latent an input: these weights without mu and phi (what the fine-tuning
    /// of pi on ẑ trains).
    pub fn pi_alone(&self) -> PolicyWeights {
        PolicyWeights {
            mu: None,
            phi: None,
            // z is an input here, whatever it holds
            latent: Latent::Learned,
            ..self.clone()
        }
    }

    /// Latent width (0 for SA).
    pub fn n_latent(&self) -> usize {
        self.mu.as_ref().map_or(0, Mlp::n_out)
    }

    /// Rotor thrusts out.
    pub fn n_act(&self) -> usize {
        self.pi.n_out()
    }

    /// The safetensors bytes of these weights (layout in the module docs).
    pub fn to_safetensors(&self) -> Vec<u8> {
        let mut named: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
        let mut push = |name: String, shape: Vec<usize>, v: &[f32]| {
            named.push((
                name,
                shape,
                v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            ));
        };
        let mut mlp = |prefix: &str, m: &Mlp| {
            for (i, l) in m.layers.iter().enumerate() {
                push(
                    format!("{prefix}.{}.weight", 2 * i),
                    vec![l.n_out, l.n_in],
                    &l.weight,
                );
                push(format!("{prefix}.{}.bias", 2 * i), vec![l.n_out], &l.bias);
            }
        };
        mlp("pi", &self.pi);
        if let Some(mu) = &self.mu {
            mlp("mu", mu);
        }
        if let Some(phi) = &self.phi {
            for (i, l) in phi.mlp.iter().enumerate() {
                push(
                    format!("phi.mlp.{}.weight", 2 * i),
                    vec![l.n_out, l.n_in],
                    &l.weight,
                );
                push(format!("phi.mlp.{}.bias", 2 * i), vec![l.n_out], &l.bias);
            }
            for (i, c) in phi.conv.iter().enumerate() {
                push(
                    format!("phi.conv.{}.weight", 2 * i),
                    vec![c.c_out, c.c_in, c.kernel],
                    &c.weight,
                );
                push(format!("phi.conv.{}.bias", 2 * i), vec![c.c_out], &c.bias);
            }
            let h = &phi.head;
            push("phi.head.weight".into(), vec![h.n_out, h.n_in], &h.weight);
            push("phi.head.bias".into(), vec![h.n_out], &h.bias);
            if let Some(PhiSkip { map: k, .. }) = &phi.skip {
                push("phi.skip.weight".into(), vec![k.n_out, k.n_in], &k.weight);
                push("phi.skip.bias".into(), vec![k.n_out], &k.bias);
            }
        }
        for (name, n) in [
            ("obs", &self.obs_norm),
            ("env", &self.env_norm),
            ("act", &self.act_norm),
        ] {
            push(format!("norm.{name}.mean"), vec![n.mean.len()], &n.mean);
            push(format!("norm.{name}.std"), vec![n.std.len()], &n.std);
        }
        let mut meta = BTreeMap::from([
            ("format".to_string(), FORMAT.to_string()),
            ("version".to_string(), FORMAT_VERSION.to_string()),
            ("ref_frame".to_string(), self.ref_frame.as_str().to_string()),
            ("method".to_string(), self.method.clone()),
            ("activation".to_string(), "relu".to_string()),
        ]);
        if self.latent != Latent::Learned {
            meta.insert("latent".into(), self.latent.as_str().into());
        }
        if let Some(phi) = &self.phi {
            meta.insert("phi_input".into(), self.phi_input.as_str().into());
            if phi.skip.is_some() {
                // the rows the skip path averages, so that a build of another count refuses it
                let rows = sama_policy::PHI_SKIP_ROWS.to_string();
                meta.insert("phi_skip_rows".into(), rows);
            }
        }
        serialize_f32(named, meta)
    }

    /// Weights from safetensors bytes; `file` names them in errors. The architecture is read
    /// from the shapes and must match `expect` (if given).
    pub fn from_safetensors(
        bytes: &[u8],
        file: &str,
        expect: Option<&Architecture>,
    ) -> Result<Self, WeightsError> {
        let (_, header) = SafeTensors::read_metadata(bytes)
            .map_err(|e| werr(file, format!("not a safetensors file ({e})")))?;
        let meta = header.metadata().clone().unwrap_or_default();
        let get_meta = |k: &str| meta.get(k).cloned();
        if get_meta("format").as_deref() != Some(FORMAT) {
            return Err(werr(
                file,
                format!("metadata `format` must be `{FORMAT}` (not a sama policy file)"),
            ));
        }
        let version = get_meta("version").unwrap_or_default();
        if version != FORMAT_VERSION {
            return Err(werr(
                file,
                format!(
                    "metadata `version` is `{version}`, this build reads version {FORMAT_VERSION}"
                ),
            ));
        }
        if let Some(a) = get_meta("activation").filter(|a| a != "relu") {
            return Err(werr(
                file,
                format!(
                    "metadata `activation` must be relu (the only activation this build \
                     computes), got `{a}`"
                ),
            ));
        }
        let frame = get_meta("ref_frame").unwrap_or_default();
        let ref_frame = RefFrame::parse(&frame).ok_or_else(|| {
            werr(
                file,
                format!(
                    "metadata `ref_frame` must be heading, heading-local, relative or absolute, got `{frame}`"
                ),
            )
        })?;
        let st = SafeTensors::deserialize(bytes)
            .map_err(|e| werr(file, format!("not a safetensors file ({e})")))?;
        let tensor = |name: &str| -> Result<(Vec<usize>, Vec<f32>), WeightsError> {
            let t = st
                .tensor(name)
                .map_err(|_| werr(file, format!("tensor `{name}` is missing")))?;
            if t.dtype() != Dtype::F32 {
                return Err(werr(
                    file,
                    format!("tensor `{name}` must be F32, got {:?}", t.dtype()),
                ));
            }
            let v: Vec<f32> = t
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            if let Some(bad) = v.iter().find(|x| !x.is_finite()) {
                return Err(werr(
                    file,
                    format!("tensor `{name}` holds a non-finite value ({bad})"),
                ));
            }
            Ok((t.shape().to_vec(), v))
        };
        let mlp = |prefix: &str| -> Result<Option<Mlp>, WeightsError> {
            let mut layers: Vec<Dense> = Vec::new();
            loop {
                let wname = format!("{prefix}.{}.weight", 2 * layers.len());
                if st.tensor(&wname).is_err() {
                    break;
                }
                let (ws, w) = tensor(&wname)?;
                let (bs, b) = tensor(&format!("{prefix}.{}.bias", 2 * layers.len()))?;
                if ws.len() != 2 || bs != [ws[0]] {
                    return Err(werr(
                        file,
                        format!(
                            "`{wname}` must be [out, in] with a bias [out], got {ws:?} and {bs:?}"
                        ),
                    ));
                }
                if let Some(prev) = layers.last() {
                    if prev.n_out != ws[1] {
                        return Err(werr(
                            file,
                            format!(
                                "`{wname}` takes {} inputs, the layer before gives {}",
                                ws[1], prev.n_out
                            ),
                        ));
                    }
                }
                layers.push(Dense {
                    n_in: ws[1],
                    n_out: ws[0],
                    weight: w,
                    bias: b,
                });
            }
            Ok((!layers.is_empty()).then_some(Mlp { layers }))
        };
        let pi = mlp("pi")?.ok_or_else(|| werr(file, "tensor `pi.0.weight` is missing"))?;
        let mu = mlp("mu")?;
        let norm = |name: &str, n: usize| -> Result<Normalizer, WeightsError> {
            let (ms, mean) = tensor(&format!("norm.{name}.mean"))?;
            let (ss, std) = tensor(&format!("norm.{name}.std"))?;
            if ms != [n] || ss != [n] {
                return Err(werr(
                    file,
                    format!("`norm.{name}` must have {n} entries, got {ms:?} and {ss:?}"),
                ));
            }
            if std.iter().any(|s| *s <= 0.0) {
                return Err(werr(file, format!("`norm.{name}.std` must be positive")));
            }
            Ok(Normalizer { mean, std })
        };
        let n_latent = mu.as_ref().map_or(0, Mlp::n_out);
        if pi.n_in() != N_OBS + n_latent {
            return Err(werr(
                file,
                format!("`pi.0.weight` takes {} inputs, expected {N_OBS} + {n_latent} (observation + latent)", pi.n_in()),
            ));
        }
        if let Some(mu) = &mu {
            if mu.n_in() != N_ENV {
                return Err(werr(
                    file,
                    format!("`mu.0.weight` takes {} inputs, expected {N_ENV}", mu.n_in()),
                ));
            }
        }
        // a named value of the metadata, `default` without the key
        fn named<T>(
            file: &str,
            value: Option<String>,
            key: &str,
            default: T,
            parse: fn(&str) -> Option<T>,
            rule: &str,
        ) -> Result<T, WeightsError> {
            match value {
                None => Ok(default),
                Some(v) => parse(&v)
                    .ok_or_else(|| werr(file, format!("metadata `{key}` {rule}, got `{v}`"))),
            }
        }
        let phi_input = named(
            file,
            get_meta("phi_input"),
            "phi_input",
            PhiInput::Pairs,
            PhiInput::parse,
            PhiInput::RULE,
        )?;
        let latent = named(
            file,
            get_meta("latent"),
            "latent",
            Latent::Learned,
            Latent::parse,
            Latent::RULE,
        )?;
        if latent == Latent::MassForce
            && mu.as_ref().map_or(0, Mlp::n_out) < sama_policy::MASS_FORCE_ENTRIES
        {
            return Err(werr(
                file,
                "metadata `latent` mass-force needs mu with at least 4 outputs (the mass and the \
                 force take z's last 4)",
            ));
        }
        let phi = match st.tensor("phi.mlp.0.weight") {
            Err(_) => None,
            Ok(_) => {
                // sama-policy checks the whole architecture; read what it accepts
                sama_policy::Policy::from_bytes(bytes).map_err(|e| werr(file, e.to_string()))?;
                let dense = |name: &str| -> Result<Dense, WeightsError> {
                    let (ws, weight) = tensor(&format!("{name}.weight"))?;
                    let (_, bias) = tensor(&format!("{name}.bias"))?;
                    Ok(Dense {
                        n_in: ws[1],
                        n_out: ws[0],
                        weight,
                        bias,
                    })
                };
                let conv = |name: &str| -> Result<Conv1d, WeightsError> {
                    let (ws, weight) = tensor(&format!("{name}.weight"))?;
                    let (_, bias) = tensor(&format!("{name}.bias"))?;
                    Ok(Conv1d {
                        c_out: ws[0],
                        c_in: ws[1],
                        kernel: ws[2],
                        stride: sama_policy::PHI_STRIDE,
                        weight,
                        bias,
                    })
                };
                Some(PhiWeights {
                    mlp: vec![dense("phi.mlp.0")?, dense("phi.mlp.2")?],
                    conv: vec![
                        conv("phi.conv.0")?,
                        conv("phi.conv.2")?,
                        conv("phi.conv.4")?,
                    ],
                    head: dense("phi.head")?,
                    skip: match st.tensor("phi.skip.weight") {
                        Err(_) => None,
                        Ok(_) => Some(PhiSkip {
                            // sama-policy (above) refuses a skip path on rows without the force
                            at: phi_input.force_at(pi.n_out()).ok_or_else(|| {
                                werr(file, "`phi.skip` needs rows with the residual force")
                            })?,
                            map: dense("phi.skip")?,
                        }),
                    },
                })
            }
        };
        let w = PolicyWeights {
            phi,
            phi_input,
            latent,
            obs_norm: norm("obs", N_OBS)?,
            env_norm: norm("env", N_ENV)?,
            act_norm: norm("act", pi.n_out())?,
            pi,
            mu,
            ref_frame,
            method: get_meta("method").unwrap_or_default(),
        };
        if let Some(a) = expect {
            let got = w.architecture();
            if got != *a {
                return Err(werr(
                    file,
                    format!("architecture {got} does not match the expected {a}"),
                ));
            }
        }
        Ok(w)
    }

    /// The widths read back from the layers.
    pub fn architecture(&self) -> Architecture {
        Architecture {
            n_act: self.n_act(),
            n_latent: self.n_latent(),
            pi_hidden: self.pi.layers[0].n_out,
            mu_hidden: self.mu.as_ref().map_or(0, |m| m.layers[0].n_out),
        }
    }
}

impl fmt::Display for Architecture {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "(pi hidden {}, mu hidden {}, latent {}, rotors {})",
            self.pi_hidden, self.mu_hidden, self.n_latent, self.n_act
        )
    }
}
