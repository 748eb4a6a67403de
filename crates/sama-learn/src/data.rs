//! The aggregated dataset D of (input, output) pairs (paper §IV-B), stored compactly.
//!
//! Tube-guided augmentation draws N_samples states around one labelled step, and all of them
//! share that step's reference window and e. So a *context* (window 300 + e 13) is stored once
//! per labelled step and each *sample* keeps only its state x (12), its label (rotor thrusts)
//! and the index of its context: 18 floats a sample instead of 331 (sama-100 aggregates a
//! million samples over 51 demonstrations: 72 MB instead of 1.3 GB). Observations are built
//! per minibatch.

use std::io::{Read, Write};

use sama_sim::{EnvParams, RefWindow, RotorThrusts, State};

use crate::features::{RefFrame, N_ENV, N_OBS, N_REF, N_STATE};

/// Floats of one context: the reference window (world frame) and e.
pub const CONTEXT_LEN: usize = N_REF + N_ENV;

/// The samples gathered so far.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Dataset {
    /// Rotor thrusts per sample.
    pub n_act: usize,
    contexts: Vec<f32>,
    states: Vec<f32>,
    actions: Vec<f32>,
    context_of: Vec<u32>,
}

impl Dataset {
    /// An empty dataset for `n_act` rotors.
    pub fn new(n_act: usize) -> Self {
        Dataset {
            n_act,
            ..Default::default()
        }
    }

    /// Samples held.
    pub fn len(&self) -> usize {
        self.context_of.len()
    }

    /// Whether no sample is held.
    pub fn is_empty(&self) -> bool {
        self.context_of.is_empty()
    }

    /// Labelled steps (contexts) held.
    pub fn contexts(&self) -> usize {
        self.contexts.len() / CONTEXT_LEN
    }

    /// Starts a context (a labelled step) with its window and e; samples pushed next refer to it.
    pub fn push_context(&mut self, window: &RefWindow, e: &EnvParams) {
        for p in &window.points {
            self.contexts.extend(p.iter().map(|v| *v as f32));
        }
        self.contexts.extend(e.to_array().iter().map(|v| *v as f32));
    }

    /// A sample (x, a) of the latest context.
    pub fn push_sample(&mut self, x: &State, a: &RotorThrusts) {
        debug_assert!(self.contexts() > 0, "push a context first");
        self.states.extend(x.iter().map(|v| *v as f32));
        self.actions.extend(a.as_slice().iter().map(|v| *v as f32));
        self.context_of.push(self.contexts() as u32 - 1);
    }

    /// Appends `other` (its contexts renumbered after ours).
    pub fn append(&mut self, other: &Dataset) {
        let base = self.contexts() as u32;
        self.contexts.extend_from_slice(&other.contexts);
        self.states.extend_from_slice(&other.states);
        self.actions.extend_from_slice(&other.actions);
        self.context_of
            .extend(other.context_of.iter().map(|c| c + base));
    }

    /// The observation o = [x, x_ref] of sample `i` into `out` ([`N_OBS`]).
    pub fn observation(&self, i: usize, frame: RefFrame, out: &mut [f32]) {
        let x = &self.states[N_STATE * i..N_STATE * (i + 1)];
        let c = self.context_of[i] as usize * CONTEXT_LEN;
        sama_policy::observation(x, &self.contexts[c..c + N_REF], frame, out);
    }

    /// e of sample `i`.
    pub fn environment(&self, i: usize) -> &[f32] {
        let c = self.context_of[i] as usize * CONTEXT_LEN + N_REF;
        &self.contexts[c..c + N_ENV]
    }

    /// The label (rotor thrusts) of sample `i`.
    pub fn action(&self, i: usize) -> &[f32] {
        &self.actions[self.n_act * i..self.n_act * (i + 1)]
    }

    /// All labels, row-major.
    pub fn actions(&self) -> &[f32] {
        &self.actions
    }

    /// The observations of all samples, row-major (for fitting the normalization).
    pub fn observations(&self, frame: RefFrame) -> Vec<f32> {
        let mut out = vec![0.0; self.len() * N_OBS];
        for (i, row) in out.chunks_exact_mut(N_OBS).enumerate() {
            self.observation(i, frame, row);
        }
        out
    }

    const MAGIC: &'static [u8; 8] = b"SAMADS01";

    /// Writes the dataset in a little-endian binary form (the checkpoint).
    pub fn write(&self, out: &mut impl Write) -> std::io::Result<()> {
        out.write_all(Self::MAGIC)?;
        for n in [self.n_act, self.contexts(), self.len()] {
            out.write_all(&(n as u64).to_le_bytes())?;
        }
        let mut buf = Vec::with_capacity(
            4 * (self.contexts.len() + self.states.len() + self.actions.len() + self.len()),
        );
        for v in self
            .contexts
            .iter()
            .chain(&self.states)
            .chain(&self.actions)
        {
            buf.extend_from_slice(&v.to_le_bytes());
        }
        for c in &self.context_of {
            buf.extend_from_slice(&c.to_le_bytes());
        }
        out.write_all(&buf)
    }

    /// Reads what [`Dataset::write`] wrote; the error says what is wrong.
    pub fn read(input: &mut impl Read) -> Result<Self, String> {
        let mut bytes = Vec::new();
        input.read_to_end(&mut bytes).map_err(|e| e.to_string())?;
        if bytes.len() < 32 || &bytes[..8] != Self::MAGIC {
            return Err("not a sama dataset (bad header)".into());
        }
        let word = |k: usize| {
            u64::from_le_bytes(bytes[8 + 8 * k..16 + 8 * k].try_into().expect("8 bytes")) as usize
        };
        let (n_act, n_ctx, n) = (word(0), word(1), word(2));
        // checked: the counts come from the file
        let sizes = n_ctx
            .checked_mul(CONTEXT_LEN)
            .zip(n_act.checked_add(N_STATE).and_then(|w| n.checked_mul(w)))
            .and_then(|(a, b)| a.checked_add(b));
        let expected = sizes.and_then(|f| f.checked_add(n)?.checked_mul(4)?.checked_add(32));
        let (Some(floats), Some(expected)) = (sizes, expected) else {
            return Err("corrupted header (sizes overflow)".into());
        };
        if bytes.len() != expected {
            return Err(format!(
                "truncated: {} bytes, expected {expected}",
                bytes.len()
            ));
        }
        let body = &bytes[32..];
        let f = |k: usize| f32::from_le_bytes(body[4 * k..4 * k + 4].try_into().expect("4 bytes"));
        let mut at = 0;
        let mut take = |len: usize| -> Vec<f32> {
            let v = (at..at + len).map(f).collect();
            at += len;
            v
        };
        let contexts = take(n_ctx * CONTEXT_LEN);
        let states = take(n * N_STATE);
        let actions = take(n * n_act);
        let context_of: Vec<u32> = (0..n)
            .map(|k| {
                u32::from_le_bytes(
                    body[4 * (floats + k)..4 * (floats + k) + 4]
                        .try_into()
                        .expect("4 bytes"),
                )
            })
            .collect();
        if context_of.iter().any(|c| *c as usize >= n_ctx) {
            return Err("a sample refers to a context that does not exist".into());
        }
        Ok(Dataset {
            n_act,
            contexts,
            states,
            actions,
            context_of,
        })
    }
}
