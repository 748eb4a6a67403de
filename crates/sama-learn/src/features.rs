//! The network inputs built from what a controller observes (paper eq. 6–7, §V-A).
//!
//! - the policy's observation o = [x (12), x_ref (300)]: the state and the reference window,
//!   by default with the window's positions taken relative to the current position p and the
//!   horizontal vectors in the heading frame ([`RefFrame::Heading`]; `docs/learning.md` gives the
//!   evidence);
//! - the encoder's input e (13), in [`EnvParams::to_array`] order.

use sama_sim::{EnvParams, RefWindow, State, StateBounds, N_PARAMS, WINDOW_LEN};

pub use sama_policy::{PhiInput, RefFrame, N_ENV, N_OBS, N_REF, N_STATE};

// sama-policy has no dependencies, so it states the sizes itself; they must be the simulator's
const _: () = assert!(N_ENV == N_PARAMS && sama_policy::WINDOW_LEN == WINDOW_LEN);
// and so are the residual force's step and gravity (`PhiInput::PairsForce`)
const _: () = assert!(
    sama_policy::PHI_DT_S == sama_sim::DT_S as f32
        && sama_policy::GRAVITY_M_S2 == sama_sim::GRAVITY as f32
);

/// A `sama-policy` enum (no serde there: it is `no_std` without dependencies) read from its
/// name in a config file by `parse`; the error names `key` and the `expected` names.
fn deserialize_named<'de, D: serde::Deserializer<'de>, T>(
    d: D,
    parse: fn(&str) -> Option<T>,
    key: &str,
    expected: &str,
) -> Result<T, D::Error> {
    use serde::Deserialize;
    let s = String::deserialize(d)?;
    parse(&s).ok_or_else(|| {
        serde::de::Error::custom(format!("unknown {key} `{s}`: expected {expected}"))
    })
}

/// `ref_frame` in config files: `"heading"`, `"heading-local"`, `"relative"` or `"absolute"`.
pub(crate) mod ref_frame_serde {
    use super::RefFrame;
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer>(f: &RefFrame, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(f.as_str())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<RefFrame, D::Error> {
        super::deserialize_named(
            d,
            RefFrame::parse,
            "ref_frame",
            "heading, heading-local, relative or absolute",
        )
    }
}

/// `phi_input` in config files: `"pairs+force"`, `"pairs+force+alpha"`,
/// `"pairs+split-force+alpha"` or `"pairs"`.
pub(crate) mod phi_input_serde {
    use super::PhiInput;
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer>(p: &PhiInput, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(p.as_str())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<PhiInput, D::Error> {
        super::deserialize_named(d, PhiInput::parse, "phi_input", PhiInput::NAMES)
    }
}

/// `latent` in config files: `"learned"` or `"mass-force"` ([`sama_policy::Latent`]); left out,
/// None (the method's default).
pub(crate) mod latent_serde {
    use sama_policy::Latent;
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer>(l: &Option<Latent>, s: S) -> Result<S::Ok, S::Error> {
        match l {
            Some(l) => s.serialize_str(l.as_str()),
            None => s.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Latent>, D::Error> {
        super::deserialize_named(d, Latent::parse, "latent", Latent::NAMES).map(Some)
    }
}

/// Writes o = [x, x_ref] into `out` (length [`N_OBS`]).
pub fn observation(x: &State, window: &RefWindow, frame: RefFrame, out: &mut [f32]) {
    let mut x32 = [0.0f32; N_STATE];
    for (d, s) in x32.iter_mut().zip(x.iter()) {
        *d = *s as f32;
    }
    let mut w32 = [0.0f32; N_REF];
    for (k, p) in window.points.iter().enumerate() {
        for j in 0..12 {
            w32[12 * k + j] = p[j] as f32;
        }
    }
    // the one implementation that the dataset and the onboard policy share (same bits)
    sama_policy::observation(&x32, &w32, frame, out);
}

/// Writes e into `out` (length [`N_ENV`]).
pub fn environment(e: &EnvParams, out: &mut [f32]) {
    for (o, v) in out.iter_mut().zip(e.to_array()) {
        *o = v as f32;
    }
}

/// The smallest standard deviation the observation normalization may use per feature: the
/// `fraction` (default 10 %) of the half-width of the state constraint set X (yaw: of ±π). A
/// demonstration keeps the state in a narrow band (the tube is a few centimetres wide); fitted
/// to it alone, the normalization would blow up the states the student visits later by a
/// factor of 100 or more.
pub fn observation_scale_floor(bounds: &StateBounds, fraction: f64) -> Vec<f32> {
    let (lo, hi) = bounds.as_box();
    let x: Vec<f32> = (0..N_STATE)
        .map(|j| {
            let half = if j == 8 {
                std::f64::consts::PI
            } else {
                0.5 * (hi[j] - lo[j])
            };
            (fraction * half) as f32
        })
        .collect();
    let mut floor = x.clone();
    for _ in 0..WINDOW_LEN {
        floor.extend_from_slice(&x);
    }
    floor
}

#[cfg(test)]
mod tests {
    use sama_sim::EnvParams;

    /// `environment` writes e in the simulator's order; `sama-policy` (which cannot depend on
    /// the simulator) reads the mass, the inertia and the external wrench from it by index.
    #[test]
    fn the_policy_crate_reads_e_by_the_simulator_s_names() {
        let names = EnvParams::NAMES;
        assert_eq!(names[sama_policy::E_MASS], "mass");
        assert_eq!(
            names[sama_policy::E_INERTIA..sama_policy::E_INERTIA + 3],
            ["jx", "jy", "jz"]
        );
        assert_eq!(
            names[sama_policy::E_FEXT..sama_policy::E_FEXT + 3],
            ["fext_x", "fext_y", "fext_z"]
        );
        assert_eq!(
            names[sama_policy::E_TEXT..sama_policy::E_TEXT + 3],
            ["text_x", "text_y", "text_z"]
        );
    }
}
