"""Load a sama policy (weights.safetensors of a run directory) into PyTorch and check it.

    pip install torch safetensors      # CPU wheels are enough
    python tools/load_policy.py RUN_DIR [CHECK.json]

pi and mu become nn.Sequential modules with the file's tensor names (pi.0.weight … pi.4.bias,
mu.0.weight … mu.2.bias), and phi (after Phase 2) a module with phi.mlp (Linear, ReLU, Linear,
ReLU), phi.conv (3 × Conv1d(32, 32, 8, stride 4) with ReLU) and phi.head (Linear(128, 8)); the
normalizations come along as plain tensors. A file with metadata `phi_input = pairs+force`
adds to each history row the residual force of paper eq. 8 on the nominal mass (see
`sama_policy::PhiInput`), which `estimate` computes from consecutive rows; `pairs+force+alpha`
adds the angular acceleration on the nominal inertia after it; `pairs+split-force+alpha` splits
the force at the body's z axis (the part across it, 3, then the part along it, 1) before the
angular acceleration, and the skip path reads the part across. A file with phi.skip (`[phase2]
phi_skip = true`) adds to ẑ a linear map of the mean residual force of the newest 8 rows
(metadata `phi_skip_rows`, `sama_policy::PHI_SKIP_ROWS`). A file with metadata `latent =
mass-force` (`[phase1] latent`, `sama_policy::Latent`) holds in z's last four entries the
normalized mass and external force, and `estimate` computes ẑ's horizontal force from the newest
8 rows with phi's mass estimate. With CHECK.json (from
`cargo run --release -p sama-learn --example policy_check -- RUN_DIR CHECK.json`: inputs and
the Rust outputs) it prints the largest differences.

From Python (with tools/ on sys.path, e.g. `sys.path.insert(0, "tools")`):

    from load_policy import SamaPolicy
    policy = SamaPolicy("runs/sama-100-ft-heart-seed0/weights.safetensors")
    obs = policy.observation(x, window)   # x [B, 12], window [B, 25, 12] or [B, 300], world frame
    thrusts = policy(obs, env)            # env [B, 13] (sama-true-z); phi: policy.estimate(...)

x = (p, v, roll/pitch/yaw, ω) as in docs/simulator.md (z up, ZYX Euler angles, ω in the body
frame); the window's point n is the reference at t + n·0.04 s (p, v, then six zeros); the
thrusts are the rotors in the order of the vehicle file's `rotors`, in N.
Needs: torch, safetensors.
"""
import json
import sys

try:
    import torch
    from torch import nn
    from safetensors import safe_open
    from safetensors.torch import load_file
except ImportError as err:  # the one message a user needs, not a traceback
    sys.exit(f"load_policy.py needs PyTorch and safetensors ({err}): pip install torch safetensors")

DT_S = 0.002  # the history's step (500 Hz)
GRAVITY = 9.81
WINDOW_LEN = 25  # reference points, 0.04 s apart
FORCE_ROWS = 8  # the rows the mass-force latent averages (sama_policy::PHI_SKIP_ROWS)
# Entries of e (SI units, `sama_sim::EnvParams::NAMES` order; sama_policy::E_MASS, E_INERTIA,
# E_FEXT, E_TEXT)
E_MASS = 0
E_INERTIA = slice(1, 4)
E_FEXT = slice(7, 10)
E_FEXT_XY = slice(7, 9)
E_FEXT_Z = 9
E_TEXT = slice(10, 13)


def sequential(tensors, prefix):
    """nn.Sequential(Linear, ReLU, …, Linear) holding the tensors `prefix.<i>.weight/bias`."""
    layers = []
    i = 0
    while f"{prefix}.{i}.weight" in tensors:
        out_features, in_features = tensors[f"{prefix}.{i}.weight"].shape
        if layers:
            layers.append(nn.ReLU())
        layers.append(nn.Linear(in_features, out_features))
        i += 2
    net = nn.Sequential(*layers)
    if layers:
        net.load_state_dict({k[len(prefix) + 1:]: v for k, v in tensors.items() if k.startswith(prefix + ".")})
    return net


class Phi(nn.Module):
    """ẑ = head(flatten(conv(mlp(u).T))) over a history u [B, 400, 12 + rotors], newest row first."""

    def __init__(self, tensors, skip_rows=8):
        super().__init__()
        c, d = tensors["phi.mlp.0.weight"].shape
        self.skip_rows = skip_rows  # metadata `phi_skip_rows`
        self.force_at = 12 + tensors["norm.act.mean"].shape[0]  # f̂ after the state and thrusts
        n_latent = tensors["phi.head.weight"].shape[0]
        self.mlp = nn.Sequential(nn.Linear(d, c), nn.ReLU(), nn.Linear(c, c), nn.ReLU())
        self.conv = nn.Sequential(
            nn.Conv1d(c, c, 8, stride=4), nn.ReLU(),
            nn.Conv1d(c, c, 8, stride=4), nn.ReLU(),
            nn.Conv1d(c, c, 8, stride=4), nn.ReLU(),
        )
        self.head = nn.Linear(4 * c, n_latent)
        # the linear skip path: the newest 8 rows' residual force, averaged → ẑ
        self.skip = nn.Linear(3, n_latent) if "phi.skip.weight" in tensors else None
        self.load_state_dict({k[4:]: v for k, v in tensors.items() if k.startswith("phi.")})

    def forward(self, u):
        h = self.mlp(u).transpose(1, 2)
        z = self.head(self.conv(h).flatten(1))
        if self.skip is not None:
            f = u[:, :self.skip_rows, self.force_at:self.force_at + 3]
            z = z + self.skip(f.mean(dim=1))
        return z


class SamaPolicy(nn.Module):
    """a = act_mean + act_std * pi([(o - obs_mean) / obs_std, mu((e - env_mean) / env_std)])."""

    def __init__(self, path):
        super().__init__()
        # a file sama would refuse is refused here too, naming the file (and the tensor)
        try:
            t = load_file(path)
            with safe_open(path, "pt") as f:
                self.metadata = f.metadata() or {}
        except Exception as err:  # safetensors raises its own error types, and OSError
            raise ValueError(f"{path}: not a readable safetensors file: {err}") from None
        for name, tensor in t.items():
            if not torch.isfinite(tensor).all():
                raise ValueError(f"{path}: tensor `{name}` holds a value that is not finite")
        self.pi = sequential(t, "pi")
        self.mu = sequential(t, "mu") if "mu.0.weight" in t else None
        self.latent = self.metadata.get("latent", "learned")
        if self.latent not in ("learned", "mass-force"):
            raise ValueError(f"{path}: metadata `latent` must be learned or mass-force, got `{self.latent}`")
        if self.latent == "mass-force" and (self.mu is None or self.mu[-1].out_features < 4):
            raise ValueError(f"{path}: metadata `latent` mass-force needs mu with at least 4 outputs")
        rows = int(self.metadata.get("phi_skip_rows", "8"))
        self.phi = Phi(t, rows) if "phi.mlp.0.weight" in t else None
        for name in ["obs", "env", "act"]:
            self.register_buffer(f"{name}_mean", t[f"norm.{name}.mean"])
            self.register_buffer(f"{name}_std", t[f"norm.{name}.std"])

    def observation(self, x, window):
        """o = [x, x_ref] [B, 312] as sama builds it (`sama_policy::observation`) in the file's
        reference frame (metadata `ref_frame`): the window's positions relative to the vehicle's
        and, in the heading frames, every horizontal vector rotated by −yaw."""
        frame = self.metadata.get("ref_frame", "heading")
        x = torch.as_tensor(x, dtype=torch.float32)
        ref = torch.as_tensor(window, dtype=torch.float32).reshape(x.shape[0], WINDOW_LEN, 12).clone()
        x = x.clone()
        if frame != "absolute":
            ref[..., 0:3] -= x[:, None, 0:3]
        if frame == "heading-local":
            x[:, 0:3] = 0.0
        if frame in ("heading", "heading-local"):
            # in f64 as sama does (its sin/cos of the f32 yaw are exact to f32 rounding)
            yaw = x[:, 8].double()
            s, c = torch.sin(yaw).float(), torch.cos(yaw).float()

            def rotate(v, k, s, c):
                a, b = v[..., k].clone(), v[..., k + 1].clone()
                v[..., k], v[..., k + 1] = c * a + s * b, -s * a + c * b

            rotate(x, 3, s, c)
            for k in (0, 3):
                rotate(ref, k, s[:, None], c[:, None])
        return torch.cat([x, ref.reshape(x.shape[0], -1)], dim=1)

    def encode(self, env):
        """z from e [B, 13] (SI units): mu(e_n), with `latent = mass-force` its last four
        entries e_n's mass and force."""
        e = (env - self.env_mean) / self.env_std
        z = self.mu(e)
        if self.latent == "mass-force":  # z = (mu(e)[:-4], m_n, f_ext_n)
            z = torch.cat([z[..., :-4], e[..., E_MASS:E_MASS + 1], e[..., E_FEXT]], dim=-1)
        return z

    def forward(self, obs, env):
        o = (obs - self.obs_mean) / self.obs_std
        if self.mu is not None:
            o = torch.cat([o, self.encode(env)], dim=-1)
        return self.act_mean + self.act_std * self.pi(o)

    def residual_force_n(self, x_hist, a_hist):
        """f̂ of each row from the row after it [N] [B, 399, 3] (see `residual_force`)."""
        m = self.env_mean[E_MASS]
        prev_x, prev_a = x_hist[:, 1:], a_hist[:, 1:]
        (sr, cr), (sp, cp), (sy, cy) = (
            (torch.sin(prev_x[..., k]), torch.cos(prev_x[..., k])) for k in (6, 7, 8)
        )
        # z_B in the world frame, R = Rz(yaw) Ry(pitch) Rx(roll)
        z_body = torch.stack([cy * sp * cr + sy * sr, sy * sp * cr - cy * sr, cp * cr], dim=-1)
        f = m * (x_hist[:, :-1, 3:6] - prev_x[..., 3:6]) / DT_S
        f = f - prev_a.sum(-1, keepdim=True) * z_body
        f[..., 2] += m * GRAVITY
        return f, z_body

    def residual_force(self, x_hist, a_hist, split=False):
        """f̂ of each row from the row after it (the step before), normalized [B, 400, 3]:
        m̄ (v_t − v_{t−1}) / Δt − (Σ a_{t−1}) R(η_{t−1}) z + m̄ g z over the training half-width
        of f_ext. The oldest row has no pair before it (0); phi never reads it (rows 340…399).
        With `split`: f̂_⊥ = f̂ − (f̂ · b₃) b₃ and f̂_∥ = f̂ · b₃, b₃ = R(η_{t−1}) z, [B, 400, 4]
        (f̂_∥ over the z half-width)."""
        f, z_body = self.residual_force_n(x_hist, a_hist)
        if split:
            along = (f * z_body).sum(-1, keepdim=True)
            f = torch.cat([(f - along * z_body) / self.env_std[E_FEXT], along / self.env_std[E_FEXT_Z]], -1)
        else:
            f = f / self.env_std[E_FEXT]
        return torch.cat([f, torch.zeros_like(f[:, :1])], dim=1)

    def angular_acceleration(self, x_hist):
        """α̂ of each row from the row after it, normalized [B, 400, 3]: J̄ (ω_t − ω_{t−1}) / Δt
        over the training half-width of tau_ext; 0 in the oldest row, as the force."""
        a = self.env_mean[E_INERTIA] * (x_hist[:, :-1, 9:12] - x_hist[:, 1:, 9:12]) / DT_S
        a = torch.cat([a, torch.zeros_like(a[:, :1])], dim=1)
        return a / self.env_std[E_TEXT]

    def estimate(self, x_hist, a_hist):
        """ẑ from states [B, 400, 12] and rotor thrusts [B, 400, rotors], newest first."""
        u = [(x_hist - self.obs_mean[:12]) / self.obs_std[:12],
             (a_hist - self.act_mean) / self.act_std]
        kind = self.metadata.get("phi_input", "pairs")
        if kind in ("pairs+force", "pairs+force+alpha", "pairs+split-force+alpha"):
            u.append(self.residual_force(x_hist, a_hist, kind == "pairs+split-force+alpha"))
        if kind in ("pairs+force+alpha", "pairs+split-force+alpha"):
            u.append(self.angular_acceleration(x_hist))
        z = self.phi(torch.cat(u, dim=-1))
        if self.latent == "mass-force":
            # ẑ_f,h = (<f̂_h> − (m̄ − m̂) <v̇_h>) / σ_f over the newest rows, m̂ from ẑ's mass entry
            n = FORCE_ROWS
            f = self.residual_force_n(x_hist, a_hist)[0][:, :n, :2].mean(dim=1)
            v_dot = ((x_hist[:, :n, 3:5] - x_hist[:, 1:n + 1, 3:5]) / DT_S).mean(dim=1)
            m_bar = self.env_mean[E_MASS]
            m_hat = m_bar + self.env_std[E_MASS] * z[:, -4:-3]
            force = (f - (m_bar - m_hat) * v_dot) / self.env_std[E_FEXT_XY]
            z = torch.cat([z[:, :-3], force, z[:, -1:]], dim=-1)
        return z


if __name__ == "__main__":
    if len(sys.argv) not in (2, 3):
        sys.exit(__doc__.split("\n\n")[1])
    try:
        policy = SamaPolicy(f"{sys.argv[1]}/weights.safetensors")
    except ValueError as err:
        sys.exit(f"error: {err}")
    print(policy.metadata)
    print(policy)
    if len(sys.argv) > 2:
        check = json.load(open(sys.argv[2]))
        with torch.no_grad():
            a = policy(torch.tensor(check["obs"]), torch.tensor(check["env"]))
        diff = (a - torch.tensor(check["act"])).abs().max().item()
        print(f"largest difference to sama's own forward pass: {diff:.3g} N")
        if "x" in check:
            o = policy.observation(check["x"], check["window"])
            diff = (o - torch.tensor(check["obs"])).abs().max().item()
            print(f"largest difference to sama's observation: {diff:.3g}")
        if policy.phi is not None and "z_hat" in check:
            with torch.no_grad():
                z = policy.estimate(torch.tensor(check["x_hist"]), torch.tensor(check["a_hist"]))
            diff = (z - torch.tensor(check["z_hat"])).abs().max().item()
            print(f"phi: largest difference to sama's incremental ẑ: {diff:.3g}")
