//! pi and mu read in place from safetensors bytes, and their forward pass.

use crate::json::{visit, Entry, Item};
use crate::{RefFrame, N_ENV, N_OBS};

/// The widest layer this crate computes (scratch on the stack is two buffers of this size).
pub const MAX_WIDTH: usize = 512;
/// Layers per network at most.
const MAX_LAYERS: usize = 4;

/// Why a weights file cannot be used. No allocation: the details are static text, and the
/// tensor's name where there is one (borrowed from the file).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PolicyError {
    /// What is wrong.
    pub rule: &'static str,
    /// The tensor or metadata key concerned ("" if none).
    pub name: &'static str,
}

impl core::fmt::Display for PolicyError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        if self.name.is_empty() {
            write!(f, "{}", self.rule)
        } else {
            write!(f, "`{}`: {}", self.name, self.rule)
        }
    }
}

fn err(rule: &'static str, name: &'static str) -> PolicyError {
    PolicyError { rule, name }
}

/// f32 values stored little-endian in the data section: where they start, in bytes.
#[derive(Debug, Clone, Copy)]
struct F32s(usize);

impl F32s {
    #[inline]
    fn get(&self, data: &[u8], i: usize) -> f32 {
        let b = &data[self.0 + 4 * i..self.0 + 4 * i + 4];
        f32::from_le_bytes([b[0], b[1], b[2], b[3]])
    }
}

#[derive(Debug, Clone, Copy)]
struct Dense {
    n_in: usize,
    n_out: usize,
    /// `[n_out, n_in]` row-major.
    w: F32s,
    b: F32s,
}

impl Dense {
    /// y = W x + b (ReLU if `relu`).
    #[inline]
    fn forward(&self, data: &[u8], x: &[f32], y: &mut [f32], relu: bool) {
        let row_bytes = 4 * self.n_in;
        for (o, yo) in y[..self.n_out].iter_mut().enumerate() {
            let row = &data[self.w.0 + o * row_bytes..self.w.0 + (o + 1) * row_bytes];
            let mut acc = [0.0f32; 8];
            let head = self.n_in - self.n_in % 8;
            for (wc, xc) in row[..4 * head]
                .chunks_exact(32)
                .zip(x[..head].chunks_exact(8))
            {
                for i in 0..8 {
                    let w = f32::from_le_bytes([
                        wc[4 * i],
                        wc[4 * i + 1],
                        wc[4 * i + 2],
                        wc[4 * i + 3],
                    ]);
                    acc[i] += w * xc[i];
                }
            }
            let mut s = self.b.get(data, o) + acc.iter().sum::<f32>();
            for i in head..self.n_in {
                let w = f32::from_le_bytes([
                    row[4 * i],
                    row[4 * i + 1],
                    row[4 * i + 2],
                    row[4 * i + 3],
                ]);
                s += w * x[i];
            }
            *yo = if relu { s.max(0.0) } else { s };
        }
    }
}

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
        let mut a = [0.0f32; MAX_WIDTH];
        let mut b = [0.0f32; MAX_WIDTH];
        for i in 0..self.n {
            let l = self.layer(i);
            let last = i + 1 == self.n;
            match (i, last) {
                (0, true) => l.forward(data, x, y, false),
                (0, false) => l.forward(data, x, &mut a, true),
                (_, true) if i % 2 == 1 => l.forward(data, &a, y, false),
                (_, true) => l.forward(data, &b, y, false),
                _ if i % 2 == 1 => l.forward(data, &a, &mut b, true),
                _ => l.forward(data, &b, &mut a, true),
            }
        }
    }
}

/// The learned policy over the bytes of a safetensors file, held as `B` (`&[u8]` onboard, an
/// `Arc<[u8]>` or `Vec<u8>` on a host); the tensors are read in place. The layout (see
/// `sama-learn`'s `weights` module): `pi.{0,2,4}.{weight,bias}`, `mu.{0,2}.*`,
/// `norm.{obs,env,act}.{mean,std}`, metadata `format = sama-policy`, `version = 1`,
/// `ref_frame`.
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
    ref_frame: RefFrame,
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

        let (mut format, mut version, mut frame) = ("", "", "");
        visit(header, &mut |item| {
            if let Item::Meta(k, v) = item {
                match k {
                    "format" => format = v,
                    "version" => version = v,
                    "ref_frame" => frame = v,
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
        let ref_frame = RefFrame::parse(frame)
            .ok_or(err("must be heading, relative or absolute", "ref_frame"))?;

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
                return Err(err("has the wrong shape", name));
            }
            let n: usize = shape.iter().product();
            let (start, end) = e.offsets;
            if end > data_len || end - start != 4 * n {
                return Err(err(
                    "data offsets outside the file or of the wrong length",
                    name,
                ));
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
                    return Err(err("must be [out, in]", weights[i]));
                }
                let (n_out, n_in) = (s[0], s[1]);
                if n_out > MAX_WIDTH || n_in == 0 || n_out == 0 {
                    return Err(err("is empty or wider than MAX_WIDTH", weights[i]));
                }
                if i > 0 && m.layer(i - 1).n_out != n_in {
                    return Err(err(
                        "does not take the previous layer's outputs",
                        weights[i],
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
            return Err(err(
                "must take the 312 observations and the latent",
                "pi.0.weight",
            ));
        }
        if pi.n_in() > MAX_WIDTH {
            return Err(err("takes more inputs than MAX_WIDTH", "pi.0.weight"));
        }
        if mu.as_ref().is_some_and(|mu| mu.n_in() != N_ENV) {
            return Err(err("must take the 13 entries of e", "mu.0.weight"));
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
        Ok(Layout {
            data: header_end,
            obs: norm("norm.obs.mean", "norm.obs.std", N_OBS)?,
            env: norm("norm.env.mean", "norm.env.std", N_ENV)?,
            act: norm("norm.act.mean", "norm.act.std", pi.n_out())?,
            pi,
            mu,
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

    /// z = mu(e_n) into `z` ([`Policy::n_latent`] entries) from e (13 entries).
    pub fn encode(&self, e: &[f32], z: &mut [f32]) {
        let data = &self.bytes.as_ref()[self.layout.data..];
        if let Some(mu) = &self.layout.mu {
            let mut en = [0.0f32; N_ENV];
            for i in 0..N_ENV {
                en[i] = (e[i] - self.layout.env.0.get(data, i)) / self.layout.env.1.get(data, i);
            }
            mu.forward(data, &en, z);
        }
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
        self.layout.pi.forward(data, &input[..N_OBS + nz], out);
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
