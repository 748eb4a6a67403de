//! phi three ways: burn's stride-4 network on whole windows (the paper's, as PyTorch computes
//! it), the dilated chunk form training uses, and `sama-policy`'s incremental form that flies,
//! for every history row (`pairs`, `pairs+force`, `pairs+force+alpha`,
//! `pairs+split-force+alpha`); the residual force
//! and the angular acceleration against the simulator; and the R² that scores ẑ.

use burn::tensor::{Tensor, TensorData};
use rand::RngCore;
use sama_learn::features::{RefFrame, N_STATE};
use sama_learn::net::{training_device, PhiNet, PHI_SPAN};
use sama_learn::phase2::Rollouts;
use sama_learn::weights::{Architecture, PhiInput, PhiWeights, PolicyWeights};
use sama_policy::{History, Policy, PHI_HISTORY};
use sama_sim::process::{seeded_rng, uniform};

const N_ACT: usize = 6;
const T: usize = 700;
const INPUTS: [PhiInput; 4] = [
    PhiInput::Pairs,
    PhiInput::PairsForce,
    PhiInput::PairsForceAlpha,
    PhiInput::PairsSplitForceAlpha,
];
/// The rows with the residual force, which the skip path reads.
const WITH_FORCE: [PhiInput; 3] = [
    PhiInput::PairsForce,
    PhiInput::PairsForceAlpha,
    PhiInput::PairsSplitForceAlpha,
];

/// A policy with phi reading rows of `input` (with the linear skip path at random weights if
/// `skip`) and non-trivial normalizations, and a random episode of (x, a): x a random walk (as
/// a flight's states are close from step to step), a anywhere in the thrust range.
fn setup(input: PhiInput, skip: bool) -> (PolicyWeights, Vec<[f32; N_STATE]>, Vec<[f32; N_ACT]>) {
    let mut rng = seeded_rng(7, 1);
    let arch = Architecture {
        n_act: N_ACT,
        n_latent: 8,
        pi_hidden: 64,
        mu_hidden: 32,
    };
    let mut w = PolicyWeights::init(&arch, RefFrame::Heading, "test", &mut rng);
    for j in 0..N_STATE {
        w.obs_norm.mean[j] = uniform(&mut rng, -1.0, 1.0) as f32;
        w.obs_norm.std[j] = uniform(&mut rng, 0.2, 2.0) as f32;
    }
    for j in 0..N_ACT {
        w.act_norm.mean[j] = uniform(&mut rng, 2.0, 4.0) as f32;
        w.act_norm.std[j] = uniform(&mut rng, 0.5, 1.5) as f32;
    }
    w.env_norm.mean[0] = 1.3;
    for k in 7..10 {
        w.env_norm.std[k] = 2.6;
    }
    // J̄ [kg m²] and the half-width of τ_ext [N m], as the hexacopter's ranges give them
    w.env_norm.mean[1..4].copy_from_slice(&[0.012, 0.012, 0.021]);
    w.env_norm.std[10..13].copy_from_slice(&[0.42, 0.42, 0.042]);
    let skip_at = skip.then_some(N_STATE + N_ACT);
    let mut phi = PhiWeights::init(input.row_len(N_ACT), 8, skip_at, &mut rng);
    if let Some(k) = phi.skip.as_mut().map(|s| &mut s.map) {
        // zero at init: random here, so that the path shows in every output
        k.weight
            .iter_mut()
            .chain(k.bias.iter_mut())
            .for_each(|v| *v = uniform(&mut rng, -0.5, 0.5) as f32);
    }
    w.phi = Some(phi);
    w.phi_input = input;
    let mut xs = Vec::new();
    let mut acts = Vec::new();
    let mut x = [0.0f32; N_STATE];
    x.iter_mut()
        .for_each(|v| *v = uniform(&mut rng, -1.0, 1.0) as f32);
    for _ in 0..T {
        x.iter_mut()
            .for_each(|v| *v += uniform(&mut rng, -2e-3, 2e-3) as f32);
        let mut a = [0.0f32; N_ACT];
        a.iter_mut()
            .for_each(|v| *v = uniform(&mut rng, 0.0, 8.0) as f32);
        xs.push(x);
        acts.push(a);
    }
    let _ = rng.next_u64();
    (w, xs, acts)
}

/// The normalized rows u_t and the fill row, as the policy builds them (each row with the pair
/// before it, none for step 0).
fn rows(
    policy: &Policy<Vec<u8>>,
    xs: &[[f32; N_STATE]],
    acts: &[[f32; N_ACT]],
) -> (Vec<f32>, Vec<f32>) {
    let d = policy.phi_input_len();
    let mut fill = vec![0.0f32; d];
    policy.phi_input(&xs[0], None, None, &mut fill);
    let mut u = vec![0.0f32; T * d];
    for t in 0..T {
        let prev = (t > 0).then(|| (&xs[t - 1][..], &acts[t - 1][..]));
        policy.phi_input(&xs[t], Some(&acts[t]), prev, &mut u[t * d..(t + 1) * d]);
    }
    (fill, u)
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn incremental_phi_equals_burn_on_whole_windows_and_chunks() {
    for input in INPUTS {
        incremental_equals_burn(input, false);
    }
    // the skip path reads the residual force
    for input in WITH_FORCE {
        incremental_equals_burn(input, true);
    }
}

fn incremental_equals_burn(input: PhiInput, skip: bool) {
    let (w, xs, acts) = setup(input, skip);
    let policy = Policy::from_bytes(w.to_safetensors()).expect("valid policy");
    assert!(policy.has_phi());
    assert_eq!(policy.has_phi_skip(), skip);
    assert_eq!(policy.phi_input_kind(), input);
    let d = policy.phi_input_len();
    assert_eq!(d, input.row_len(N_ACT));
    // incremental: ẑ_t before pushing step t; the row pushed is the row training records
    let (fill, u) = rows(&policy, &xs, &acts);
    let mut hist = Box::new(History::new());
    policy.phi_reset(&mut hist, &xs[0]);
    assert_eq!(&hist.last_row()[..d], &fill[..]);
    let mut inc = vec![0.0f32; T * 8];
    for t in 0..T {
        policy.phi_estimate(&hist, &mut inc[t * 8..(t + 1) * 8]);
        policy.phi_push(&mut hist, &xs[t], &acts[t]);
        assert_eq!(&hist.last_row()[..d], &u[t * d..(t + 1) * d], "row {t}");
    }
    // the entries after the pair: 0 without a pair before them, else not
    let pair = N_STATE + N_ACT;
    let extra = |t: usize| u[t * d + pair..(t + 1) * d].to_vec();
    assert_eq!(extra(0), vec![0.0; d - pair], "no pair before step 0");
    for k in 0..d - pair {
        assert!(extra(1)[k].abs() > 1e-3, "{input:?}: {:?}", extra(1));
    }

    let device = training_device();
    let net = PhiNet::from_weights(w.phi.as_ref().expect("phi"), &device);

    // whole windows, newest row first, the fill before step 0
    let ts = [0usize, 1, 5, 63, 339, 340, 341, 399, 400, 401, 555, T - 1];
    let mut win = Vec::with_capacity(ts.len() * PHI_HISTORY * d);
    for &t in &ts {
        for i in 0..PHI_HISTORY {
            let tau = t as isize - 1 - i as isize;
            if tau < 0 {
                win.extend_from_slice(&fill);
            } else {
                win.extend_from_slice(&u[tau as usize * d..(tau as usize + 1) * d]);
            }
        }
    }
    let x = Tensor::<3>::from_data(TensorData::new(win, [ts.len(), PHI_HISTORY, d]), &device);
    let full: Vec<f32> = net
        .forward_windows(x)
        .into_data()
        .try_to_vec()
        .expect("f32");
    let mut worst = 0.0f32;
    for (k, &t) in ts.iter().enumerate() {
        worst = worst.max(max_diff(
            &full[k * 8..(k + 1) * 8],
            &inc[t * 8..(t + 1) * 8],
        ));
    }
    assert!(
        worst <= 1e-5,
        "{input:?}: incremental vs burn whole windows: {worst}"
    );
    let scale = full.iter().map(|v| v.abs()).fold(0.0, f32::max);
    assert!(scale > 1e-3, "the outputs are not all ~0 ({scale})");

    // chunks: the rows of rollouts stored as training stores them
    let mut data = Rollouts::new(d);
    let z: Vec<f32> = (0..T * 8).map(|k| k as f32).collect();
    data.push(&fill, &u, &z);
    for (t0, b) in [(0usize, 64usize), (300, 64), (T - 100, 100), (17, 1)] {
        let (mut r, mut zz) = (Vec::new(), Vec::new());
        data.chunk(0, t0, b, &mut r, &mut zz);
        assert_eq!(r.len(), (b + PHI_SPAN - 1) * d);
        let x = Tensor::<3>::from_data(TensorData::new(r, [1, b + PHI_SPAN - 1, d]), &device);
        let out: Vec<f32> = net.forward_chunks(x).into_data().try_to_vec().expect("f32");
        for uix in 0..b {
            let t = t0 + b - 1 - uix;
            // the targets line up with the windows
            assert_eq!(zz[uix * 8], (t * 8) as f32);
            let diff = max_diff(&out[uix * 8..(uix + 1) * 8], &inc[t * 8..(t + 1) * 8]);
            assert!(
                diff <= 1e-5,
                "{input:?}: chunk ({t0}, {b}) window t = {t}: {diff}"
            );
        }
    }
}

#[test]
fn phi_round_trips_and_bad_phi_is_refused() {
    for (input, skip) in INPUTS
        .map(|i| (i, false))
        .into_iter()
        .chain(WITH_FORCE.map(|i| (i, true)))
    {
        {
            let (w, _, _) = setup(input, skip);
            let bytes = w.to_safetensors();
            let back =
                PolicyWeights::from_safetensors(&bytes, "w.safetensors", None).expect("reads");
            assert_eq!(back, w);
            assert_eq!(back.to_safetensors(), bytes);
        }
    }
    // a skip path that reads more than the residual force: refused, named
    let (mut w, _, _) = setup(PhiInput::PairsForce, true);
    let k = &mut w
        .phi
        .as_mut()
        .and_then(|p| p.skip.as_mut())
        .expect("skip")
        .map;
    k.n_in += N_STATE;
    k.weight = vec![0.1; k.n_in * k.n_out];
    let err = Policy::from_bytes(w.to_safetensors()).expect_err("refused");
    assert_eq!(err.name, "phi.skip.weight", "{err:?}");
    assert!(
        err.rule.contains("3 entries of the residual force"),
        "{err:?}"
    );
    // a skip path over another number of rows than this build's: refused, named
    let (w, _, _) = setup(PhiInput::PairsForce, true);
    let bytes = with_metadata(
        w.to_safetensors(),
        b"\"phi_skip_rows\":\"8\"",
        b"\"phi_skip_rows\":\"9\"",
    );
    let err = Policy::from_bytes(bytes).expect_err("refused");
    assert_eq!(err.name, "phi_skip_rows", "{err:?}");
    // and on rows without the force
    let (mut w, _, _) = setup(PhiInput::PairsForce, true);
    w.phi_input = PhiInput::Pairs;
    w.phi.as_mut().expect("phi").mlp[0] =
        setup(PhiInput::Pairs, false).0.phi.expect("phi").mlp[0].clone();
    let err = Policy::from_bytes(w.to_safetensors()).expect_err("refused");
    assert_eq!(err.name, "phi.skip.weight", "{err:?}");
    assert!(err.rule.contains("residual force"), "{err:?}");
    let (w, _, _) = setup(PhiInput::Pairs, false);
    // rows of the other kind than phi.mlp.0 takes: refused, named
    let mut other = w.clone();
    other.phi_input = PhiInput::PairsForce;
    let err = Policy::from_bytes(other.to_safetensors()).expect_err("refused");
    assert_eq!(err.name, "phi.mlp.0.weight");
    let err = PolicyWeights::from_safetensors(&other.to_safetensors(), "w.safetensors", None)
        .expect_err("refused");
    assert!(err.to_string().contains("phi.mlp.0.weight"), "{err}");
    // a phi of another width is named, with the rule
    let mut bad = w.clone();
    bad.phi.as_mut().expect("phi").head = sama_learn::weights::Dense {
        n_in: 64,
        n_out: 8,
        weight: vec![0.0; 64 * 8],
        bias: vec![0.0; 8],
    };
    let err = PolicyWeights::from_safetensors(&bad.to_safetensors(), "w.safetensors", None)
        .expect_err("refused");
    let msg = err.to_string();
    assert!(
        msg.contains("w.safetensors") && msg.contains("phi.head.weight"),
        "{msg}"
    );
    let err = Policy::from_bytes(bad.to_safetensors()).expect_err("refused");
    assert_eq!(err.name, "phi.head.weight");
}

/// A tilted vehicle moving at (1, 0.5, −0.2) m/s and turning at `rate_body` [rad/s], its six
/// rotors at 2.5 N (no torque), one simulator step (RK4, 2 ms) under `e`: the state before and
/// after it, and the row `policy` makes of the step.
fn one_step(
    policy: &Policy<Vec<u8>>,
    e: &sama_sim::EnvParams,
    rate_body: nalgebra::Vector3<f64>,
) -> (sama_sim::RigidBodyState, sama_sim::RigidBodyState, Vec<f32>) {
    use nalgebra::{UnitQuaternion, Vector3};
    use sama_sim::{rk4_step, RigidBodyState, RotorThrusts, Vehicle, Wrench, DT_S};
    let vehicle = Vehicle::hexacopter();
    let mut s = RigidBodyState::at_rest(Vector3::new(0.5, -0.3, 1.2));
    s.velocity_world = Vector3::new(1.0, 0.5, -0.2);
    s.attitude = UnitQuaternion::from_euler_angles(0.2, -0.1, 0.7).into_inner();
    s.rate_body = rate_body;
    let f = RotorThrusts::from_slice(&[2.5; 6]).expect("six rotors");
    let (thrust_n, torque_body) = vehicle.wrench(&f, e.arm);
    assert!(torque_body.norm() < 1e-12, "equal thrusts make no torque");
    let next = rk4_step(
        &s,
        &Wrench {
            thrust_n,
            torque_body,
        },
        e,
        DT_S,
    );
    let x32 = |s: &RigidBodyState| s.to_state().map(|v| v as f32);
    let (x0, x1) = (x32(&s), x32(&next));
    let a = [2.5f32; 6];
    let mut u = vec![0.0f32; policy.phi_input_len()];
    policy.phi_input(x1.as_slice(), Some(&a), Some((x0.as_slice(), &a)), &mut u);
    (s, next, u)
}

/// `pairs+force`: over one simulator step (RK4, 2 ms) of a tilted, moving vehicle under an
/// external force, the residual force equals f_ext + f_drag on the nominal mass, and adds
/// (m̄ − m)(v̇ + g z) on another mass (paper eq. 8 rearranged).
#[test]
fn residual_force_is_the_external_force_over_a_simulator_step() {
    use nalgebra::Vector3;
    use sama_sim::{Vehicle, DT_S, GRAVITY};
    let (w, _, _) = setup(PhiInput::PairsForce, false);
    let policy = Policy::from_bytes(w.to_safetensors()).expect("valid policy");
    let d = policy.phi_input_len();
    let vehicle = Vehicle::hexacopter();
    let (m_nom, scale) = (w.env_norm.mean[0] as f64, w.env_norm.std[7] as f64);
    for mass in [m_nom, 1.6] {
        let mut e = vehicle.nominal_params();
        e.mass = mass;
        (e.fext_x, e.fext_y, e.fext_z) = (1.0, -2.0, 0.5);
        let (s, next, u) = one_step(&policy, &e, Vector3::zeros());
        let v_dot = (next.velocity_world - s.velocity_world) / DT_S;
        let drag = -e.cdv * (s.velocity_world + next.velocity_world) / 2.0;
        let expect = Vector3::new(e.fext_x, e.fext_y, e.fext_z)
            + drag
            + (m_nom - mass) * (v_dot + Vector3::new(0.0, 0.0, GRAVITY));
        for k in 0..3 {
            let got = u[d - 3 + k] as f64 * scale;
            assert!(
                (got - expect[k]).abs() < 2e-3,
                "mass {mass}, axis {k}: residual {got} N, expected {} N",
                expect[k]
            );
        }
    }
    assert_eq!(sama_policy::GRAVITY_M_S2, GRAVITY as f32);
    assert_eq!(sama_policy::PHI_DT_S, DT_S as f32);
}

/// `pairs+force+alpha`: over one simulator step of a rotating vehicle on the nominal inertia
/// under an external torque, with thrusts that make no torque, J̄ α̂ equals τ_ext − ω × J ω −
/// c_dω ω at the step's middle (eq. 8's rotational row), and the residual force before it is
/// unchanged.
#[test]
fn angular_acceleration_is_the_external_torque_over_a_simulator_step() {
    use nalgebra::Vector3;
    use sama_sim::Vehicle;
    let (mut w, _, _) = setup(PhiInput::PairsForceAlpha, false);
    let vehicle = Vehicle::hexacopter();
    let mut e = vehicle.nominal_params();
    w.env_norm.mean[1..4].copy_from_slice(&[e.jx as f32, e.jy as f32, e.jz as f32]);
    (e.text_x, e.text_y, e.text_z) = (0.2, -0.3, 0.03);
    let policy = Policy::from_bytes(w.to_safetensors()).expect("valid policy");
    let d = policy.phi_input_len();
    assert_eq!(d, N_STATE + N_ACT + 6);
    let (s, next, u) = one_step(&policy, &e, Vector3::new(0.8, -0.5, 1.5));
    let mut only_force = w.clone();
    only_force.phi_input = PhiInput::PairsForce;
    only_force.phi = Some(PhiWeights::init(d - 3, 8, None, &mut seeded_rng(1, 1)));
    let force = Policy::from_bytes(only_force.to_safetensors()).expect("valid policy");
    assert_eq!(
        &u[..d - 3],
        &one_step(&force, &e, s.rate_body).2[..],
        "the pair and the force as pairs+force has them"
    );
    let omega = (s.rate_body + next.rate_body) / 2.0;
    let j = e.inertia();
    let expect = e.torque_ext_body() - omega.cross(&j.component_mul(&omega)) - omega * e.cdw;
    for k in 0..3 {
        let got = u[d - 3 + k] as f64 * w.env_norm.std[10 + k] as f64;
        assert!(
            (got - expect[k]).abs() < 2e-3 * w.env_norm.std[10 + k] as f64,
            "axis {k}: J̄ α̂ {got} N m, expected {} N m",
            expect[k]
        );
    }
}

/// `pairs+split-force+alpha`: over a simulator step of a tilted, turning vehicle of twice the
/// nominal mass under an external force, the row holds f̂_⊥ ⟂ b₃ and f̂_∥ with f̂_⊥ + f̂_∥ b₃
/// = the `pairs+force+alpha` row's f̂, then its α̂; the mass's thrust part, (m̄/m − 1) T b₃, is
/// all in f̂_∥.
#[test]
fn the_split_force_is_the_force_across_and_along_the_thrust() {
    use nalgebra::{UnitQuaternion, Vector3};
    use sama_sim::Vehicle;
    let (w, _, _) = setup(PhiInput::PairsSplitForceAlpha, false);
    let split = Policy::from_bytes(w.to_safetensors()).expect("valid policy");
    let d = split.phi_input_len();
    assert_eq!(d, N_STATE + N_ACT + 7);
    let mut whole = w.clone();
    whole.phi_input = PhiInput::PairsForceAlpha;
    whole.phi = Some(PhiWeights::init(d - 1, 8, None, &mut seeded_rng(1, 1)));
    let whole = Policy::from_bytes(whole.to_safetensors()).expect("valid policy");
    let vehicle = Vehicle::hexacopter();
    let mut e = vehicle.nominal_params();
    e.mass = 2.0 * w.env_norm.mean[0] as f64;
    (e.fext_x, e.fext_y, e.fext_z) = (1.0, -2.0, 0.5);
    let rate = Vector3::new(0.8, -0.5, 1.5);
    let (s, next, u) = one_step(&split, &e, rate);
    let (_, _, v) = one_step(&whole, &e, rate);
    let pair = N_STATE + N_ACT;
    assert_eq!(&u[..pair], &v[..pair], "the pair");
    assert_eq!(&u[pair + 4..], &v[pair + 3..], "α̂");
    // b₃ of the step's first state, from the simulator's attitude
    let b3 = UnitQuaternion::from_quaternion(s.attitude) * Vector3::z();
    let std = &w.env_norm.std[7..10];
    let across = Vector3::from_fn(|k, _| u[pair + k] as f64 * std[k] as f64);
    let along = u[pair + 3] as f64 * std[2] as f64;
    let f = Vector3::from_fn(|k, _| v[pair + k] as f64 * std[k] as f64);
    assert!(
        across.dot(&b3).abs() < 1e-4,
        "f̂_⊥ · b₃ = {}",
        across.dot(&b3)
    );
    assert!(
        (across + along * b3 - f).norm() < 1e-4,
        "{across} + {along} b₃ ≠ {f}"
    );
    // six rotors at 2.5 N on twice the mass: f̂ · b₃ = −T/2 + (f_ext + f_drag) · b₃ / 2
    let drag = -e.cdv * (s.velocity_world + next.velocity_world) / 2.0;
    let f_ext = Vector3::new(e.fext_x, e.fext_y, e.fext_z);
    let expect = -7.5 + 0.5 * (f_ext + drag).dot(&b3);
    assert!(
        (along - expect).abs() < 2e-3,
        "f̂_∥ = {along} N, expected {expect} N"
    );
}

/// `latent = mass-force`: after 40 simulator steps of a tilted vehicle accelerating under a
/// steady external force, on a mass other than the nominal, ẑ's horizontal force entries are
/// f_ext + f_drag of the newest 8 steps (normalized) when phi's mass entry is the true mass,
/// and off by (m̄ − m) v̇ when it is the nominal one (the correction `Latent::MassForce`
/// documents); the other entries are phi's own.
#[test]
fn mass_force_estimate_is_the_external_force_under_a_steady_wind() {
    use nalgebra::{UnitQuaternion, Vector3};
    use sama_learn::weights::Latent;
    use sama_sim::{rk4_step, RigidBodyState, RotorThrusts, Vehicle, Wrench, DT_S};
    let (mut w, _, _) = setup(PhiInput::PairsSplitForceAlpha, false);
    w.latent = Latent::MassForce;
    w.env_norm.std[0] = 0.3;
    let (m_bar, sigma_m, sigma_f) = (1.3, 0.3, 2.6);
    let vehicle = Vehicle::hexacopter();
    let mut e = vehicle.nominal_params();
    e.mass = 1.6;
    (e.fext_x, e.fext_y, e.fext_z) = (-1.5, -4.0, -0.5);
    // equal thrusts make no torque: the attitude holds, the vehicle accelerates sideways
    let a = [2.5f32; N_ACT];
    let f = RotorThrusts::from_slice(&[2.5; N_ACT]).expect("six rotors");
    let (thrust_n, torque_body) = vehicle.wrench(&f, e.arm);
    let wrench = Wrench {
        thrust_n,
        torque_body,
    };
    let mut s = RigidBodyState::at_rest(Vector3::new(0.0, 0.0, 1.0));
    s.velocity_world = Vector3::new(0.5, -0.3, 0.1);
    s.attitude = UnitQuaternion::from_euler_angles(0.3, -0.2, 0.4).into_inner();
    let mut states = vec![s];
    for _ in 0..40 {
        states.push(rk4_step(states.last().unwrap(), &wrench, &e, DT_S));
    }
    // the newest 8 rows hold the steps t − 1 → t, t = 33…40: their mean f_ext + f_drag and v̇
    let (mut force, mut v_dot) = (Vector3::zeros(), Vector3::zeros());
    for t in 33..=40 {
        let (v0, v1) = (states[t - 1].velocity_world, states[t].velocity_world);
        force += (Vector3::new(e.fext_x, e.fext_y, e.fext_z) - e.cdv * (v0 + v1) / 2.0) / 8.0;
        v_dot += (v1 - v0) / DT_S / 8.0;
    }
    assert!(
        v_dot.xy().norm() > 2.0,
        "the test needs an acceleration: {v_dot}"
    );
    let estimate = |m_hat: f64| -> Vec<f32> {
        let mut w = w.clone();
        let head = &mut w.phi.as_mut().expect("phi").head;
        // ẑ = the head's bias, its mass entry m_hat
        head.weight.iter_mut().for_each(|v| *v = 0.0);
        head.bias[4] = ((m_hat - m_bar) / sigma_m) as f32;
        let policy = Policy::from_bytes(w.to_safetensors()).expect("valid policy");
        assert_eq!(policy.latent(), Latent::MassForce);
        let x32 = |s: &RigidBodyState| s.to_state().map(|v| v as f32);
        let mut hist = History::new();
        policy.phi_reset(&mut hist, x32(&states[0]).as_slice());
        for s in &states {
            policy.phi_push(&mut hist, x32(s).as_slice(), &a);
        }
        let mut z_hat = vec![0.0f32; 8];
        policy.phi_estimate(&hist, &mut z_hat);
        // phi's own entries: the bias (the mass, f_z and the first four)
        let bias = &w.phi.as_ref().unwrap().head.bias;
        for k in [0, 1, 2, 3, 4, 7] {
            assert_eq!(z_hat[k], bias[k], "entry {k} is phi's");
        }
        z_hat
    };
    let z_true = estimate(e.mass);
    let z_nominal = estimate(m_bar);
    for k in 0..2 {
        let got = z_true[5 + k] as f64 * sigma_f;
        assert!(
            (got - force[k]).abs() < 2e-3,
            "axis {k}: ẑ's force {got} N with the true mass, f_ext + f_drag {} N",
            force[k]
        );
        let off = (m_bar - e.mass) * v_dot[k];
        let got = z_nominal[5 + k] as f64 * sigma_f;
        assert!(
            (got - force[k] - off).abs() < 2e-3,
            "axis {k}: ẑ's force {got} N with the nominal mass, expected {} N",
            force[k] + off
        );
    }
}

/// The weights file `bytes` with the header text `from` replaced by `to` (of the same length).
fn with_metadata(mut bytes: Vec<u8>, from: &[u8], to: &[u8]) -> Vec<u8> {
    assert_eq!(from.len(), to.len());
    let at = (bytes.windows(from.len()))
        .position(|b| b == from)
        .expect("the header text");
    bytes[at..at + to.len()].copy_from_slice(to);
    bytes
}

/// An unknown `phi_input` in the metadata is refused by both readers, naming the key.
#[test]
fn unknown_phi_input_is_refused() {
    let (w, _, _) = setup(PhiInput::PairsForce, false);
    let bytes = with_metadata(w.to_safetensors(), b"\"pairs+force\"", b"\"pairs-force\"");
    let err = Policy::from_bytes(bytes.clone()).expect_err("refused");
    assert_eq!(err.name, "phi_input");
    let err = PolicyWeights::from_safetensors(&bytes, "w.safetensors", None).expect_err("refused");
    let msg = err.to_string();
    assert!(
        msg.contains("w.safetensors") && msg.contains("phi_input"),
        "{msg}"
    );
}

#[test]
fn latent_r2_leaves_out_dimensions_in_which_z_is_constant() {
    use sama_learn::policy::latent_r2;
    let steps = 100;
    // z constant everywhere: no R² (it used to be 1 − x/1e-25)
    let z = vec![0.7f32; steps * 2];
    assert_eq!(latent_r2(&z, &vec![0.0; steps * 2], 2), None);
    // dimension 0 varies and ẑ follows it; dimension 1 is constant and ẑ is off there
    let mut z = Vec::new();
    let mut z_hat = Vec::new();
    for k in 0..steps {
        let v = (k as f32 * 0.1).sin();
        z.extend([v, 0.7]);
        z_hat.extend([v, -3.0]);
    }
    assert_eq!(latent_r2(&z, &z_hat, 2), Some((1.0, 1.0)));
    // ẑ at z's mean in dimension 0: R² 0
    let mean = z.iter().step_by(2).map(|v| *v as f64).sum::<f64>() / steps as f64;
    let flat: Vec<f32> = (0..steps).flat_map(|_| [mean as f32, 0.7]).collect();
    let (pooled, per_dim) = latent_r2(&z, &flat, 2).unwrap();
    assert!(
        pooled.abs() < 1e-6 && per_dim.abs() < 1e-6,
        "{pooled} {per_dim}"
    );
}
