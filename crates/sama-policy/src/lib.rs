//! # sama-policy
//!
//! What goes onboard: the learned policy a = pi([o_n, z]) with z = mu(e_n) (paper eq. 6–7) or
//! with the estimate ẑ = phi(x_{t−400:t−1}, a_{t−400:t−1}) of the adaptation module (paper
//! §III-B Phase 2), in f32, `#![no_std]`, with no allocation at all. [`Policy::from_bytes`]
//! reads the run's `weights.safetensors` in place (the tensors stay in the byte buffer, read
//! little-endian as they are used) and [`Policy::act`] computes one action with scratch on the
//! stack. phi runs incrementally on a [`History`] the caller owns: per step
//! [`Policy::phi_estimate`], then [`Policy::act`], then [`Policy::phi_push`].
//!
//! The observation o = [x (12), x_ref (300)] is built by [`observation`] exactly as training
//! built it ([`RefFrame`]), so a flight controller needs only this crate and the file.

#![no_std]

// Only for the run-time choice of the AVX kernel on x86-64 hosts (feature `std`).
#[cfg(feature = "std")]
extern crate std;

mod json;
mod net;
mod phi;

pub use net::{
    Latent, Policy, PolicyError, Shape, E_FEXT, E_INERTIA, E_MASS, E_TEXT, MASS_FORCE_ENTRIES,
    MAX_WIDTH,
};
pub use phi::{
    History, PhiInput, GRAVITY_M_S2, PHI_CHANNELS, PHI_CONVS, PHI_DT_S, PHI_FLAT, PHI_HISTORY,
    PHI_KERNEL, PHI_MAX_INPUT, PHI_MAX_ROTORS, PHI_OUT_LEN, PHI_SKIP_ROWS, PHI_STRIDE,
};

/// Dimension of the state x (p, v, roll/pitch/yaw, ω).
pub const N_STATE: usize = 12;
/// Points of the reference window.
pub const WINDOW_LEN: usize = 25;
/// Dimension of the reference window x_ref (25 × 12).
pub const N_REF: usize = WINDOW_LEN * N_STATE;
/// Dimension of the observation o = [x, x_ref].
pub const N_OBS: usize = N_STATE + N_REF;
/// Dimension of e.
pub const N_ENV: usize = 13;

/// How the reference window enters the observation (the `ref_frame` of the weights file).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RefFrame {
    /// The window's positions minus the current position, and every horizontal vector (the
    /// window's offsets and velocities, the vehicle's velocity) rotated by −ψ into the heading
    /// frame.
    Heading,
    /// As [`RefFrame::Heading`], with the vehicle's own position p (world frame) left out (set
    /// to 0): the expert's action does not depend on where the vehicle is, only on where it is
    /// relative to the reference, which the window's offsets already give.
    HeadingLocal,
    /// The window's positions minus the current position (velocities as they are).
    Relative,
    /// The window as the trajectory gives it (world frame).
    Absolute,
}

impl RefFrame {
    /// The name in files.
    pub fn as_str(&self) -> &'static str {
        match self {
            RefFrame::Heading => "heading",
            RefFrame::HeadingLocal => "heading-local",
            RefFrame::Relative => "relative",
            RefFrame::Absolute => "absolute",
        }
    }

    /// The frame called `s`.
    pub fn parse(s: &str) -> Option<Self> {
        [
            RefFrame::Heading,
            RefFrame::HeadingLocal,
            RefFrame::Relative,
            RefFrame::Absolute,
        ]
        .into_iter()
        .find(|f| f.as_str() == s)
    }
}

/// Whether entry `i` of the observation o is 0 by construction: the reference window's
/// attitudes and rates (entries 6…11 of each of its points; a `RefWindow` holds positions and
/// velocities only), in every [`RefFrame`].
pub const fn zero_by_construction(i: usize) -> bool {
    i >= N_STATE && i < N_OBS && (i - N_STATE) % N_STATE >= 6
}

/// Writes o = [x, x_ref] into `out` ([`N_OBS`]) from the state `x` ([`N_STATE`]) and the
/// reference window `window` ([`N_REF`], 25 points × (p, v, 0…) row-major, world frame).
pub fn observation(x: &[f32], window: &[f32], frame: RefFrame, out: &mut [f32]) {
    out[..N_STATE].copy_from_slice(&x[..N_STATE]);
    let o = &mut out[N_STATE..N_OBS];
    o.copy_from_slice(&window[..N_REF]);
    if frame == RefFrame::Absolute {
        return;
    }
    for k in 0..WINDOW_LEN {
        for j in 0..3 {
            o[12 * k + j] -= x[j];
        }
    }
    if frame == RefFrame::HeadingLocal {
        out[..3].fill(0.0);
    }
    if matches!(frame, RefFrame::Heading | RefFrame::HeadingLocal) {
        let (s, c) = libm_sincos(x[8]);
        let rotate = |v: &mut [f32]| {
            let (a, b) = (v[0], v[1]);
            v[0] = c * a + s * b;
            v[1] = -s * a + c * b;
        };
        rotate(&mut out[3..5]);
        for k in 0..WINDOW_LEN {
            rotate(&mut out[N_STATE + 12 * k..N_STATE + 12 * k + 2]);
            rotate(&mut out[N_STATE + 12 * k + 3..N_STATE + 12 * k + 5]);
        }
    }
}

/// sin and cos of an f32 without std: in f64, reduced to r ∈ [−π/4, π/4] by multiples of π/2,
/// then the Taylor series of sin and cos to r¹⁷ and r¹⁶ (error below 1e-16 there, far under
/// f32's resolution), rounded to f32. Training builds its observations with this same function.
pub(crate) fn libm_sincos(a: f32) -> (f32, f32) {
    use core::f64::consts::FRAC_PI_2;
    // (−1)^n / (2n+1)! and (−1)^n / (2n)!, n = 0…8
    const SIN: [f64; 9] = [
        1.0,
        -1.0 / 6.0,
        1.0 / 120.0,
        -1.0 / 5040.0,
        1.0 / 362_880.0,
        -1.0 / 39_916_800.0,
        1.0 / 6_227_020_800.0,
        -1.0 / 1_307_674_368_000.0,
        1.0 / 355_687_428_096_000.0,
    ];
    const COS: [f64; 9] = [
        1.0,
        -1.0 / 2.0,
        1.0 / 24.0,
        -1.0 / 720.0,
        1.0 / 40_320.0,
        -1.0 / 3_628_800.0,
        1.0 / 479_001_600.0,
        -1.0 / 87_178_291_200.0,
        1.0 / 20_922_789_888_000.0,
    ];
    let x = a as f64;
    let q = x / FRAC_PI_2;
    let k = (if q >= 0.0 { q + 0.5 } else { q - 0.5 }) as i64;
    let r = x - k as f64 * FRAC_PI_2;
    let r2 = r * r;
    let (mut s, mut c) = (0.0, 0.0);
    for n in (0..9).rev() {
        s = s * r2 + SIN[n];
        c = c * r2 + COS[n];
    }
    let (sr, cr) = (s * r, c);
    let (sin, cos) = match k.rem_euclid(4) {
        0 => (sr, cr),
        1 => (cr, -sr),
        2 => (-sr, -cr),
        _ => (-cr, sr),
    };
    (sin as f32, cos as f32)
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::{observation, RefFrame, N_OBS, N_REF, N_STATE};

    /// `heading-local` is `heading` with the vehicle's own position left out, and every frame
    /// reads back from its name.
    #[test]
    fn heading_local_is_heading_without_the_position() {
        let x: [f32; N_STATE] = core::array::from_fn(|i| 0.3 * i as f32 - 1.0);
        let w: [f32; N_REF] = core::array::from_fn(|i| (i as f32 * 0.37).sin());
        let (mut heading, mut local) = ([0.0f32; N_OBS], [0.0f32; N_OBS]);
        observation(&x, &w, RefFrame::Heading, &mut heading);
        observation(&x, &w, RefFrame::HeadingLocal, &mut local);
        assert_eq!(local[..3], [0.0; 3]);
        assert_eq!(local[3..], heading[3..]);
        assert_eq!(heading[..3], x[..3]);
        for f in [
            RefFrame::Heading,
            RefFrame::HeadingLocal,
            RefFrame::Relative,
            RefFrame::Absolute,
        ] {
            assert_eq!(RefFrame::parse(f.as_str()), Some(f));
        }
    }

    #[test]
    fn sincos_matches_std_to_f32_precision() {
        let mut worst = 0.0f32;
        for k in -20_000..=20_000 {
            let a = k as f32 * 7.3e-4; // ±14.6 rad
            let (s, c) = super::libm_sincos(a);
            let (s0, c0) = (a as f64).sin_cos();
            worst = worst
                .max((s as f64 - s0).abs() as f32)
                .max((c as f64 - c0).abs() as f32);
        }
        assert!(worst <= 1.2e-7, "worst error {worst}");
    }
}
