//! pi and mu as burn modules for training (burn `=0.22.1`, Flex CPU backend with autodiff,
//! DESIGN.md §5). All burn API use of Phase 1 is in this module, so a burn upgrade touches one
//! place.
//!
//! The modules are built from, and read back into, [`PolicyWeights`]: initialization and
//! inference stay in plain f32 code, seeded by us (same seed → same weights, bit for bit).

use burn::module::{Module, Param, ParamId};
use burn::nn::Linear;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{activation::relu, Device, Tensor, TensorData};

use crate::weights::{Dense, Latent, Mlp, PolicyWeights};

/// The device training runs on: burn's Flex CPU backend with autodiff.
pub fn training_device() -> Device {
    Device::flex().autodiff()
}

/// pi and mu, trained jointly end to end (paper §IV-B): MSE between pi([o_n, mu(e_n)]) and the
/// expert's normalized rotor thrusts. SA has no mu (empty).
#[derive(Module, Debug)]
pub struct PolicyNet {
    pi: Vec<Linear>,
    mu: Vec<Linear>,
}

/// A parameter with a fixed id: Adam's saved state is keyed by parameter id, so a network
/// rebuilt from a checkpoint must carry the ids of the one that was saved.
fn param<const D: usize>(t: Tensor<D>, id: u64) -> Param<Tensor<D>> {
    let (_, value, mapper) = Param::from_tensor(t).consume();
    Param::from_mapped_value(ParamId::from(id), value, mapper)
}

fn to_linear(d: &Dense, id: u64, device: &Device) -> Linear {
    // burn stores W as [in, out]; the file (PyTorch) as [out, in]
    let mut t = vec![0.0f32; d.n_in * d.n_out];
    for o in 0..d.n_out {
        for i in 0..d.n_in {
            t[i * d.n_out + o] = d.weight[o * d.n_in + i];
        }
    }
    Linear {
        weight: param(
            Tensor::from_data(TensorData::new(t, [d.n_in, d.n_out]), device),
            2 * id,
        ),
        bias: Some(param(
            Tensor::from_data(TensorData::new(d.bias.clone(), [d.n_out]), device),
            2 * id + 1,
        )),
    }
}

/// The mean of `t`'s entries as a step reports it: summed in f64 on the host, in row-major
/// order, so the same on every CPU. burn-flex's `mean` adds in SIMD lanes as wide as the
/// CPU's (4 on NEON, 8 on AVX2, 16 on AVX-512), and its f32 result differed in the last bits
/// between this machine, an emulated Haswell and aarch64 (session 45, `tools/cpu_invariance.sh`);
/// the gradient of that mean, 1/N on every entry, does not depend on the order, so the weights
/// did not differ.
fn reported_mean<const D: usize>(t: Tensor<D>) -> f64 {
    let v = t.into_data().try_to_vec::<f32>().expect("f32 loss terms");
    v.iter().map(|&x| f64::from(x)).sum::<f64>() / v.len().max(1) as f64
}

fn to_dense(l: &Linear) -> Dense {
    let w = l.weight.val();
    let [n_in, n_out] = w.dims();
    let t: Vec<f32> = w.into_data().try_to_vec::<f32>().expect("f32 weights");
    let mut weight = vec![0.0f32; n_in * n_out];
    for o in 0..n_out {
        for i in 0..n_in {
            weight[o * n_in + i] = t[i * n_out + o];
        }
    }
    let bias = match &l.bias {
        Some(b) => b.val().into_data().try_to_vec::<f32>().expect("f32 bias"),
        None => vec![0.0; n_out],
    };
    Dense {
        n_in,
        n_out,
        weight,
        bias,
    }
}

fn mlp_forward(layers: &[Linear], mut x: Tensor<2>) -> Tensor<2> {
    let n = layers.len();
    for (i, l) in layers.iter().enumerate() {
        x = l.forward(x);
        if i + 1 < n {
            x = relu(x);
        }
    }
    x
}

impl PolicyNet {
    /// The modules holding `w`'s networks on `device`.
    pub fn from_weights(w: &PolicyWeights, device: &Device) -> Self {
        PolicyNet {
            pi: (w.pi.layers.iter().enumerate())
                .map(|(i, d)| to_linear(d, i as u64, device))
                .collect(),
            mu: (w.mu.iter().flat_map(|m| m.layers.iter()).enumerate())
                .map(|(i, d)| to_linear(d, 100 + i as u64, device))
                .collect(),
        }
    }

    /// Writes the networks back into `w` (normalizations untouched).
    pub fn write_into(&self, w: &mut PolicyWeights) {
        w.pi = Mlp {
            layers: self.pi.iter().map(to_dense).collect(),
        };
        if !self.mu.is_empty() {
            w.mu = Some(Mlp {
                layers: self.mu.iter().map(to_dense).collect(),
            });
        }
    }

    /// Normalized thrusts for a batch: `obs` `[b, 312]`, `env` `[b, 13]` (both normalized), z
    /// as `latent` says (with [`Latent::MassForce`] its last four entries are e_n's mass and
    /// f_ext, as `sama_policy::Policy::encode` computes them).
    pub fn forward(&self, obs: Tensor<2>, env: Tensor<2>, latent: Latent) -> Tensor<2> {
        let input = if self.mu.is_empty() {
            obs
        } else {
            let z = mlp_forward(&self.mu, env.clone());
            let z = match latent {
                Latent::Learned => z,
                Latent::MassForce => {
                    // e_n's mass and f_ext, as `Policy::encode`
                    let k = z.dims()[1];
                    let learned = z.narrow(1, 0, k - sama_policy::MASS_FORCE_ENTRIES);
                    let mass = env.clone().narrow(1, sama_policy::E_MASS, 1);
                    let force = env.narrow(1, sama_policy::E_FEXT, 3);
                    Tensor::cat(vec![learned, mass, force], 1)
                }
            };
            Tensor::cat(vec![obs, z], 1)
        };
        mlp_forward(&self.pi, input)
    }
}

/// Adam with default betas, its state restored from a checkpoint's `bytes` if given.
fn adam(bytes: Option<Vec<u8>>) -> Result<ModuleOptimizer, String> {
    let optim = AdamConfig::new().init();
    match bytes {
        None => Ok(optim),
        Some(b) => optim
            .from_bytes(burn::tensor::Bytes::from_bytes_vec(b))
            .map_err(|e| format!("{e:?}")),
    }
}

/// Whether `bytes` decode as an Adam state (a checkpoint's, read back).
pub(crate) fn check_adam_bytes(bytes: &[u8]) -> Result<(), String> {
    adam(Some(bytes.to_vec())).map(|_| ())
}

/// Adam's state as bytes (for the checkpoint).
fn adam_bytes(optim: &ModuleOptimizer) -> Result<Vec<u8>, String> {
    optim
        .into_bytes()
        .map(|b| b.to_vec())
        .map_err(|e| format!("{e:?}"))
}

/// Adam with the paper's settings (lr 1e-3, default betas) over one [`PolicyNet`], whose state
/// survives a checkpoint.
pub struct Trainer {
    net: PolicyNet,
    latent: Latent,
    optim: ModuleOptimizer,
    device: Device,
    lr: f64,
}

impl Trainer {
    /// A trainer starting from `w` with a fresh Adam state.
    pub fn new(w: &PolicyWeights, lr: f64) -> Self {
        let device = training_device();
        Trainer {
            net: PolicyNet::from_weights(w, &device),
            latent: w.latent,
            optim: adam(None).expect("a fresh Adam needs no bytes"),
            device,
            lr,
        }
    }

    /// Sets Adam's learning rate for the next steps.
    pub fn set_learning_rate(&mut self, lr: f64) {
        self.lr = lr;
    }

    /// One Adam step on a minibatch (rows already normalized): returns the batch's MSE.
    pub fn step(&mut self, obs: Vec<f32>, env: Vec<f32>, act: Vec<f32>, rows: usize) -> f64 {
        let n_obs = obs.len() / rows;
        let n_env = env.len() / rows;
        let n_act = act.len() / rows;
        let o = Tensor::<2>::from_data(TensorData::new(obs, [rows, n_obs]), &self.device);
        let e = Tensor::<2>::from_data(TensorData::new(env, [rows, n_env]), &self.device);
        let a = Tensor::<2>::from_data(TensorData::new(act, [rows, n_act]), &self.device);
        let pred = self.net.forward(o, e, self.latent);
        let terms = (pred - a).powi_scalar(2);
        let value = reported_mean(terms.clone());
        let grads = GradientsParams::from_grads(terms.mean().backward(), &self.net);
        let net = std::mem::replace(
            &mut self.net,
            PolicyNet {
                pi: Vec::new(),
                mu: Vec::new(),
            },
        );
        self.net = self.optim.step(self.lr, net, grads);
        value
    }

    /// The current networks written into `w`.
    pub fn write_into(&self, w: &mut PolicyWeights) {
        self.net.write_into(w);
    }

    /// Adam's state as bytes (for the checkpoint).
    pub fn optimizer_bytes(&self) -> Result<Vec<u8>, String> {
        adam_bytes(&self.optim)
    }

    /// A trainer at `w` with Adam's state restored from `bytes`.
    pub fn resume(w: &PolicyWeights, lr: f64, bytes: Vec<u8>) -> Result<Self, String> {
        Ok(Trainer {
            optim: adam(Some(bytes))?,
            ..Trainer::new(w, lr)
        })
    }
}

// ---------------------------------------------------------------------------------------------
// phi (Phase 2)

use burn::tensor::module::conv1d;
use burn::tensor::ops::ConvOptions;
use sama_policy::{PHI_HISTORY, PHI_KERNEL, PHI_OUT_LEN, PHI_STRIDE};

use crate::weights::{Conv1d, PhiSkip, PhiWeights};

/// Rows of the history that phi's convolutions read (0…339 of the 400, newest first): a chunk
/// of `b` consecutive windows needs `b + PHI_SPAN − 1` rows.
pub const PHI_SPAN: usize = {
    let s = PHI_STRIDE;
    // receptive field of D₃ (1 + 7·(1 + 4 + 16)) plus the head's reach back (3 · 64)
    1 + (PHI_KERNEL - 1) * (1 + s + s * s) + (PHI_OUT_LEN - 1) * s * s * s
};
const _: () = assert!(PHI_SPAN == 340 && PHI_SPAN <= PHI_HISTORY);

/// phi as a burn module. The convolutions' parameters are used two ways: with stride 4 on one
/// window (the paper's network, [`PhiNet::forward_windows`]) and, for training, with stride 1
/// and dilation 1, 4, 16 over a chunk of consecutive windows ([`PhiNet::forward_chunks`]),
/// which computes every window of the chunk at once from shared per-step features.
#[derive(Module, Debug)]
pub struct PhiNet {
    mlp: Vec<Linear>,
    conv_w: Vec<Param<Tensor<3>>>,
    conv_b: Vec<Param<Tensor<1>>>,
    head: Linear,
    /// The linear skip path ([`sama_policy::PHI_SKIP_ROWS`]), if phi has one.
    skip: Option<Linear>,
    /// Where the residual force f̂_n is in a row (read by the skip path).
    skip_at: usize,
}

const PHI_ID: u64 = 1000;

impl PhiNet {
    /// The modules holding `w` on `device`.
    pub fn from_weights(w: &PhiWeights, device: &Device) -> Self {
        let conv_w = (w.conv.iter().enumerate())
            .map(|(i, c)| {
                let t = TensorData::new(c.weight.clone(), [c.c_out, c.c_in, c.kernel]);
                param(Tensor::from_data(t, device), PHI_ID + 2 * i as u64)
            })
            .collect();
        let conv_b = (w.conv.iter().enumerate())
            .map(|(i, c)| {
                let t = TensorData::new(c.bias.clone(), [c.c_out]);
                param(Tensor::from_data(t, device), PHI_ID + 2 * i as u64 + 1)
            })
            .collect();
        PhiNet {
            mlp: (w.mlp.iter().enumerate())
                .map(|(i, d)| to_linear(d, PHI_ID / 2 + 10 + i as u64, device))
                .collect(),
            conv_w,
            conv_b,
            head: to_linear(&w.head, PHI_ID / 2 + 20, device),
            skip: (w.skip.as_ref()).map(|s| to_linear(&s.map, PHI_ID / 2 + 30, device)),
            skip_at: w.skip.as_ref().map_or(0, |s| s.at),
        }
    }

    /// The networks as plain weights.
    pub fn to_weights(&self) -> PhiWeights {
        let conv = (self.conv_w.iter().zip(&self.conv_b))
            .map(|(w, b)| {
                let [c_out, c_in, kernel] = w.val().dims();
                Conv1d {
                    c_in,
                    c_out,
                    kernel,
                    stride: PHI_STRIDE,
                    weight: w.val().into_data().try_to_vec::<f32>().expect("f32"),
                    bias: b.val().into_data().try_to_vec::<f32>().expect("f32"),
                }
            })
            .collect();
        PhiWeights {
            mlp: self.mlp.iter().map(to_dense).collect(),
            conv,
            head: to_dense(&self.head),
            skip: self.skip.as_ref().map(|l| PhiSkip {
                at: self.skip_at,
                map: to_dense(l),
            }),
        }
    }

    /// The skip path's input for `b` windows starting at rows 0…b−1 of `rows` `[n, len, d]`
    /// (newest first): the mean of each window's newest [`sama_policy::PHI_SKIP_ROWS`] residual
    /// forces f̂_n, as `[n, b, 3]`.
    fn skip_input(&self, rows: &Tensor<3>, b: usize) -> Tensor<3> {
        let f = rows.clone().narrow(2, self.skip_at, 3);
        let mut sum = f.clone().narrow(1, 0, b);
        for j in 1..sama_policy::PHI_SKIP_ROWS {
            sum = sum + f.clone().narrow(1, j, b);
        }
        sum.div_scalar(sama_policy::PHI_SKIP_ROWS as f32)
    }

    /// Per-step features h = ReLU(W₂ ReLU(W₁ u + b₁) + b₂) of `u` `[n, len, 18]`, as
    /// `[n, len, 32]` (channels last).
    fn project(&self, u: Tensor<3>) -> Tensor<3> {
        let mut h = u;
        for l in &self.mlp {
            h = relu(per_chunk(l, h));
        }
        h
    }

    /// Convolution l of the paper's network (stride 4) on channels-first `x` `[n, 32, len]`,
    /// burn's conv1d.
    fn conv_window(&self, l: usize, x: Tensor<3>) -> Tensor<3> {
        let opts = ConvOptions::new([PHI_STRIDE], [0], [1], 1);
        relu(conv1d(
            x,
            self.conv_w[l].val(),
            Some(self.conv_b[l].val()),
            opts,
        ))
    }

    /// ẑ for whole windows `[b, 400, 18]` (newest row first): the paper's network, exactly as
    /// PyTorch computes it. Used to check [`PhiNet::forward_chunks`] and `sama-policy`.
    pub fn forward_windows(&self, windows: Tensor<3>) -> Tensor<2> {
        let skip = self
            .skip
            .as_ref()
            .map(|s| per_chunk(s, self.skip_input(&windows, 1)).squeeze_dim::<2>(1));
        // channels first for burn's conv1d
        let mut x = self.project(windows).swap_dims(1, 2);
        for l in 0..self.conv_w.len() {
            x = self.conv_window(l, x);
        }
        let [b, c, len] = x.dims();
        let z = self.head.forward(x.reshape([b, c * len]));
        match skip {
            None => z,
            Some(s) => z + s,
        }
    }

    /// ẑ for every window of `n` chunks: `rows` `[n, b + PHI_SPAN − 1, 18]` holds, per chunk, the
    /// history rows newest first, so that the window starting at row `u` is rows u…u+339 (its
    /// rows 340…399 are not read). Returns `[n · b, latent]`, chunk-major, window u = 0…b−1.
    ///
    /// Layer l with stride 4 on each window is layer l with stride 1 and dilation 4^l on the
    /// chunk, read every 4^l: the per-step MLP and every convolution are computed once per row
    /// instead of once per window. The chunk stays channels-last (`[n, len, 32]`, as the
    /// per-step MLP leaves it) and each convolution is one matrix product over its 8 taps
    /// ([`PhiNet::conv_taps`]).
    pub fn forward_chunks(&self, rows: Tensor<3>) -> Tensor<2> {
        let [n, len, _] = rows.dims();
        let b = len + 1 - PHI_SPAN;
        let skip = self
            .skip
            .as_ref()
            .map(|s| per_chunk(s, self.skip_input(&rows, b)));
        let mut x = self.project(rows);
        let mut dil = 1;
        for l in 0..self.conv_w.len() {
            x = self.conv_taps(l, x, dil);
            dil *= PHI_STRIDE;
        }
        // window u reads D₃ at u + 64 k, k = 0…3; flatten as PyTorch ([c, k] → c · 4 + k)
        let c = x.dims()[2];
        let taps: Vec<Tensor<3>> = (0..PHI_OUT_LEN)
            .map(|k| x.clone().narrow(1, k * dil, b))
            .collect();
        let flat = Tensor::stack::<4>(taps, 3) // [n, b, c, 4]
            .reshape([n, b, c * PHI_OUT_LEN]);
        let z = per_chunk(&self.head, flat);
        let z = match skip {
            None => z,
            Some(s) => z + s,
        };
        let latent = z.dims()[2];
        z.reshape([n * b, latent])
    }

    /// Convolution l with stride 1 and dilation `dil` on channels-last `x` `[n, len, c]`, as
    /// one matrix product: y[t] = ReLU(b + Σₖ W[:, :, k] x[t + k·dil]) with the taps side by side
    /// (`[n, len', 8 · c]`, k-major) against W laid out as `[8 · c, c']`, chunk by chunk
    /// ([`per_chunk`] says why). burn-flex's direct
    /// dilated conv1d (and its transpose in the backward pass) took a third of Phase 2's time.
    fn conv_taps(&self, l: usize, x: Tensor<3>, dil: usize) -> Tensor<3> {
        let [_, len, c] = x.dims();
        let [c_out, _, kernel] = self.conv_w[l].val().dims();
        let out = len - (kernel - 1) * dil;
        let taps: Vec<Tensor<3>> = (0..kernel)
            .map(|k| x.clone().narrow(1, k * dil, out))
            .collect();
        // the taps side by side, [n, out, 8 · c]; W [c', c, k] → [k, c, c'] → [1, k · c, c'],
        // one product per chunk ([`per_chunk`])
        let cols = Tensor::cat(taps, 2);
        let w = self.conv_w[l]
            .val()
            .permute([2, 1, 0])
            .reshape([1, kernel * c, c_out]);
        let bias = self.conv_b[l].val().reshape([1, 1, c_out]);
        relu(cols.matmul(w) + bias)
    }
}

/// `l` on each chunk of `x` `[n, len, d]` as a product of its own (a batched matmul), not as one
/// product over all `n · len` rows: the weight's gradient is then each chunk's sum over its
/// `len` rows, added chunk by chunk. gemm sums a product's inner dimension in blocks of kc ≥ 512
/// terms, kc sized from the L1 cache's associativity (gemm-common 0.19, `kernel_params`: 512 on an
/// 8-way L1, 1024 on a 12-way one), so a sum over more rows than 512 rounds differently from one
/// CPU to another; with chunks of at most 512 rows (the default's 4 × 128 windows: 467 rows each)
/// no sum depends on kc (docs/adaptation.md, "The same bits on every CPU";
/// `tools/cpu_invariance.sh`). The forward pass is the same arithmetic as one product (each output
/// sums its `d` inputs in order).
fn per_chunk(l: &Linear, x: Tensor<3>) -> Tensor<3> {
    let y = x.matmul(l.weight.val().unsqueeze::<3>());
    match &l.bias {
        Some(b) => y + b.val().unsqueeze::<3>(),
        None => y,
    }
}

/// Adam (lr from the config) over phi, with pi and mu frozen (they are not in it): the MSE
/// between ẑ and z = mu(e) (paper §III-B Phase 2).
pub struct PhiTrainer {
    net: PhiNet,
    optim: ModuleOptimizer,
    device: Device,
    lr: f64,
    /// M of the loss (ẑ − z)ᵀ M (ẑ − z) / latent; the MSE without one.
    metric: Option<Tensor<2>>,
    /// Pi, frozen, for the action loss ([`ActionBatch`]).
    pi: Option<PolicyNet>,
}

/// The expert's labels inside a minibatch's windows, for phi's action loss
/// (`[phase2] action_loss_weight`): `weight` times the mean over them and their rotors of
/// (pi([o_n, ẑ_j]) − u*_n)², through the frozen pi of [`PhiTrainer::set_pi`].
#[derive(Debug, Clone, Default)]
pub struct ActionBatch {
    /// Each label's window: its row in the minibatch's ẑ (chunk · windows + window).
    pub windows: Vec<i64>,
    /// Each label's normalized observation o_n, `[labels, 312]`.
    pub obs: Vec<f32>,
    /// Each label's normalized expert thrusts u*_n, `[labels, n_act]`.
    pub act: Vec<f32>,
    /// The action loss's weight.
    pub weight: f64,
}

/// The two parts of one minibatch's loss in [`PhiTrainer::step`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhiStepLoss {
    /// ℓ_z: phi's regression loss on z.
    pub z: f64,
    /// ℓ_a: the action loss, unweighted, where the minibatch had labels.
    pub action: Option<f64>,
}

impl PhiTrainer {
    /// A trainer starting from `w`; Adam's state from `optimizer` bytes if given.
    pub fn new(w: &PhiWeights, lr: f64, optimizer: Option<Vec<u8>>) -> Result<Self, String> {
        let device = training_device();
        Ok(PhiTrainer {
            net: PhiNet::from_weights(w, &device),
            optim: adam(optimizer)?,
            device,
            lr,
            metric: None,
            pi: None,
        })
    }

    /// Pi of `w`, frozen (not in the optimizer, no gradients of its own), for the action loss
    /// from now on.
    pub fn set_pi(&mut self, w: &PolicyWeights) {
        self.pi = Some(PolicyNet::from_weights(&w.pi_alone(), &self.device).no_grad());
    }

    /// The loss (ẑ − z)ᵀ M (ẑ − z) / n from now on, M row-major `[n, n]` (n the latent size).
    pub fn set_metric(&mut self, m: &[f32], n: usize) {
        self.metric = Some(Tensor::<2>::from_data(
            TensorData::new(m.to_vec(), [n, n]),
            &self.device,
        ));
    }

    /// One Adam step on `n` chunks: `rows` `[n, len, d]` (see [`PhiNet::forward_chunks`]),
    /// `z` `[n · (len − 339), latent]` in the same order, on the loss ℓ_z (the MSE, or with a
    /// metric M ([`PhiTrainer::set_metric`]) the mean of (ẑ − z)ᵀ M (ẑ − z) / latent) plus,
    /// with `actions` (and a pi from [`PhiTrainer::set_pi`]), λ ℓ_a, the action loss weighted.
    /// Returns the two parts, ℓ_z and ℓ_a (unweighted), at the weights before the step.
    pub fn step(
        &mut self,
        rows: Vec<f32>,
        n: usize,
        d: usize,
        z: Vec<f32>,
        actions: Option<ActionBatch>,
    ) -> PhiStepLoss {
        let len = rows.len() / (n * d);
        let b = len + 1 - PHI_SPAN;
        let nz = z.len() / (n * b);
        let x = Tensor::<3>::from_data(TensorData::new(rows, [n, len, d]), &self.device);
        let target = Tensor::<2>::from_data(TensorData::new(z, [n * b, nz]), &self.device);
        let z_hat = self.net.forward_chunks(x);
        let diff = z_hat.clone() - target;
        let terms = match &self.metric {
            None => diff.powi_scalar(2),
            Some(m) => diff.clone().matmul(m.clone()) * diff,
        };
        let mut value = PhiStepLoss {
            z: reported_mean(terms.clone()),
            action: None,
        };
        let mut loss = terms.mean();
        debug_assert!(
            actions.is_none() || self.pi.is_some(),
            "an action loss needs a pi: PhiTrainer::set_pi"
        );
        if let (Some(a), Some(pi)) = (actions, &self.pi) {
            let k = a.windows.len();
            if k > 0 {
                let idx = Tensor::<1, burn::tensor::Int>::from_data(
                    TensorData::new(a.windows, [k]),
                    &self.device,
                );
                let n_obs = a.obs.len() / k;
                let n_act = a.act.len() / k;
                let o = Tensor::<2>::from_data(TensorData::new(a.obs, [k, n_obs]), &self.device);
                let u = Tensor::<2>::from_data(TensorData::new(a.act, [k, n_act]), &self.device);
                let pred = mlp_forward(&pi.pi, Tensor::cat(vec![o, z_hat.select(0, idx)], 1));
                let terms = (pred - u).powi_scalar(2);
                value.action = Some(reported_mean(terms.clone()));
                loss = loss + terms.mean().mul_scalar(a.weight);
            }
        }
        let grads = GradientsParams::from_grads(loss.backward(), &self.net);
        let empty = PhiNet {
            mlp: Vec::new(),
            conv_w: Vec::new(),
            conv_b: Vec::new(),
            head: self.net.head.clone(),
            skip: None,
            skip_at: 0,
        };
        let net = std::mem::replace(&mut self.net, empty);
        self.net = self.optim.step(self.lr, net, grads);
        value
    }

    /// The learning rate of the next steps.
    pub fn set_learning_rate(&mut self, lr: f64) {
        self.lr = lr;
    }

    /// The current phi.
    pub fn weights(&self) -> PhiWeights {
        self.net.to_weights()
    }

    /// Adam's state as bytes (for the checkpoint).
    pub fn optimizer_bytes(&self) -> Result<Vec<u8>, String> {
        adam_bytes(&self.optim)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sama_sim::process::{seeded_rng, uniform};

    /// Why Phase 2 gives the same weights on every CPU ([`per_chunk`]): over a minibatch of 4
    /// chunks, each weight's gradient is, to the bit, the sum chunk after chunk of each chunk's
    /// own gradient, so no product sums across chunks, where gemm's block size would decide
    /// the rounding. A chunk alone has a quarter of the loss's terms, so its gradient is
    /// exactly 4× its part of the minibatch's.
    #[test]
    fn a_weight_s_gradient_is_the_sum_of_its_chunks_gradients() {
        let device = training_device();
        let mut rng = seeded_rng(11, 0);
        let (n, b, d) = (4, 128, 24);
        let mut w = PhiWeights::init(d, 8, Some(18), &mut rng);
        let skip = &mut w.skip.as_mut().expect("skip").map.weight;
        skip.iter_mut()
            .for_each(|v| *v = uniform(&mut rng, -0.5, 0.5) as f32);
        let net = PhiNet::from_weights(&w, &device);
        let len = b + PHI_SPAN - 1;
        let rows: Vec<f32> = (0..n * len * d)
            .map(|_| uniform(&mut rng, -1.0, 1.0) as f32)
            .collect();
        // every weight matrix (the biases' sums run over rows in one order on every CPU)
        let grads_of = |rows: &[f32], n: usize| -> Vec<Vec<f32>> {
            let x = Tensor::<3>::from_data(TensorData::new(rows.to_vec(), [n, len, d]), &device);
            let grads = net.forward_chunks(x).powi_scalar(2).mean().backward();
            let conv = net.conv_w.iter().map(|p| p.val().grad(&grads));
            let conv = conv.map(|g| g.expect("a gradient").into_data());
            let dense = net.mlp.iter().chain([&net.head]).chain(net.skip.as_ref());
            let dense = dense.map(|l| l.weight.val().grad(&grads).expect("a gradient"));
            (conv.chain(dense.map(|g| g.into_data())))
                .map(|g| g.try_to_vec::<f32>().expect("f32"))
                .collect()
        };
        let whole = grads_of(&rows, n);
        let mut sum: Vec<Vec<f32>> = whole.iter().map(|g| vec![0.0; g.len()]).collect();
        for chunk in rows.chunks(len * d) {
            for (s, g) in sum.iter_mut().zip(grads_of(chunk, 1)) {
                s.iter_mut().zip(g).for_each(|(s, g)| *s += g / n as f32);
            }
        }
        for (k, (s, g)) in sum.iter().zip(&whole).enumerate() {
            let differ = s.iter().zip(g).filter(|(a, b)| a != b).count();
            assert_eq!(
                differ,
                0,
                "weight {k}: {differ} of {} entries differ",
                g.len()
            );
            assert!(g.iter().any(|&v| v != 0.0), "weight {k}: no gradient");
        }
    }
}
