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

use crate::weights::{Dense, Mlp, PolicyWeights};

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

    /// Normalized thrusts for a batch: `obs` `[b, 312]`, `env` `[b, 13]` (both normalized).
    pub fn forward(&self, obs: Tensor<2>, env: Tensor<2>) -> Tensor<2> {
        let input = if self.mu.is_empty() {
            obs
        } else {
            let z = mlp_forward(&self.mu, env);
            Tensor::cat(vec![obs, z], 1)
        };
        mlp_forward(&self.pi, input)
    }
}

/// Adam with the paper's settings (lr 1e-3, default betas) over one [`PolicyNet`], whose state
/// survives a checkpoint.
pub struct Trainer {
    net: PolicyNet,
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
            optim: AdamConfig::new().init(),
            device,
            lr,
        }
    }

    /// One Adam step on a minibatch (rows already normalized): returns the batch's MSE.
    pub fn step(&mut self, obs: Vec<f32>, env: Vec<f32>, act: Vec<f32>, rows: usize) -> f64 {
        let n_obs = obs.len() / rows;
        let n_env = env.len() / rows;
        let n_act = act.len() / rows;
        let o = Tensor::<2>::from_data(TensorData::new(obs, [rows, n_obs]), &self.device);
        let e = Tensor::<2>::from_data(TensorData::new(env, [rows, n_env]), &self.device);
        let a = Tensor::<2>::from_data(TensorData::new(act, [rows, n_act]), &self.device);
        let pred = self.net.forward(o, e);
        let loss = (pred - a).powi_scalar(2).mean();
        let value: f64 = loss.clone().into_scalar::<f32>() as f64;
        let grads = GradientsParams::from_grads(loss.backward(), &self.net);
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
        self.optim
            .into_bytes()
            .map(|b| b.to_vec())
            .map_err(|e| format!("{e:?}"))
    }

    /// A trainer at `w` with Adam's state restored from `bytes`.
    pub fn resume(w: &PolicyWeights, lr: f64, bytes: Vec<u8>) -> Result<Self, String> {
        let mut t = Trainer::new(w, lr);
        let optim = std::mem::replace(&mut t.optim, AdamConfig::new().init());
        t.optim = optim
            .from_bytes(burn::tensor::Bytes::from_bytes_vec(bytes))
            .map_err(|e| format!("{e:?}"))?;
        Ok(t)
    }
}
