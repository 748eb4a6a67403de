//! Pi's hover thrust against a steady horizontal force (a diagnostic, docs/adaptation.md).
//!
//! For F = 0 … 8 N along +y_W on the nominal vehicle (the midpoints of Table I), at rest on the
//! reference with the roll that balances F (tan φ = F / m g), with z = mu(e) for that e: pi's
//! rotor thrusts, and the net force they leave on the vehicle, (T sin φ − F, T cos φ − m g),
//! where the expert's static answer leaves none.
//!
//! `cargo run --release -p sama-policy --example hover_force -- RUN_DIR/weights.safetensors`

use sama_policy::{observation, Policy, N_OBS, N_REF, N_STATE};

fn main() -> Result<(), String> {
    let path = std::env::args()
        .nth(1)
        .ok_or("usage: hover_force WEIGHTS.safetensors")?;
    let bytes = std::fs::read(&path).map_err(|e| format!("{path}: {e}"))?;
    let p = Policy::from_bytes(&bytes[..]).map_err(|e| format!("{path}: {e}"))?;
    let (m, g) = (1.3f32, 9.81f32);
    println!("F [N]  roll [rad]  T [N]  T/(m g)  needed  net y [N]  net z [N]");
    for f in [0.0f32, 1.0, 2.0, 2.6, 3.5, 4.5, 6.0, 8.0] {
        // e in the order of EnvParams::to_array: m, Jx, Jy, Jz, c_dv, c_dω, l, f_ext, τ_ext
        let e = [
            m, 8.2e-3, 8.2e-3, 1.25e-2, 0.1, 1e-4, 0.165, 0.0, f, 0.0, 0.0, 0.0, 0.0,
        ];
        let mut z = vec![0.0f32; p.n_latent()];
        p.encode(&e, &mut z);
        let phi = (f / (m * g)).atan();
        let mut x = [0.0f32; N_STATE];
        x[2] = 1.0;
        x[6] = phi;
        let mut window = [0.0f32; N_REF];
        for k in 0..N_REF / N_STATE {
            window[N_STATE * k + 2] = 1.0;
        }
        let mut o = [0.0f32; N_OBS];
        observation(&x, &window, p.ref_frame(), &mut o);
        let mut a = vec![0.0f32; p.n_act()];
        p.act(&o, &z, &mut a);
        let t: f32 = a.iter().sum();
        println!(
            "{f:5.1}  {phi:10.3}  {t:5.2}  {:7.4}  {:6.4}  {:9.3}  {:9.3}",
            t / (m * g),
            (1.0 + (f / (m * g)).powi(2)).sqrt(),
            t * phi.sin() - f,
            t * phi.cos() - m * g
        );
    }
    Ok(())
}
