//! The run directory (DESIGN.md §4): what `sama train` writes and what the learned controllers
//! read.
//!
//! ```text
//! DIR/config.toml            the fully resolved training config (format, seed, trajectory,
//!                            scenario, vehicle, [expert], [phase1])
//! DIR/weights.safetensors    the latest policy (pi, mu, normalizations; see `weights`)
//! DIR/metrics.jsonl          one line per finished iteration
//! DIR/summary.json           written when the run ends
//! DIR/checkpoint/phase1.json the last finished iteration and its files:
//! DIR/checkpoint/phase1-<k>.{safetensors,adam,data}
//! DIR/checkpoint/phase2.json the last finished Phase-2 iteration and its files:
//! DIR/checkpoint/phase2-<k>.{safetensors,adam}, phase2-data-<j>.bin (the rollouts of
//!                            iteration j, one file per iteration, all kept)
//! ```
//!
//! Every file is written atomically, and the checkpoint's index last, so a kill at any point
//! leaves a run that `--resume` continues from the last finished iteration.

use std::path::{Path, PathBuf};

use sama_control::RtmpcConfig;
use sama_sim::error::{parse_toml, read_text};
use sama_sim::io::atomic_write;
use serde::{Deserialize, Serialize};

use crate::data::Dataset;
use crate::finetune::Labels;
use crate::phase1::{Checkpoint, CheckpointStore, IterationMetrics, LearnError, Phase1Config};
use crate::phase2::{Phase2Checkpoint, Phase2Config, Phase2Store, Rollouts};
use crate::weights::{Latent, PolicyWeights};

/// The version of the run directory layout; a directory of another version is refused.
pub const RUN_FORMAT: u32 = 1;

/// Everything a training run depends on (`config.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Run directory format ([`RUN_FORMAT`]).
    pub format: u32,
    /// The sama version that made the run (information).
    #[serde(default)]
    pub sama_version: String,
    /// Seed of the run (network initialization, demonstrations, shuffles).
    pub seed: u64,
    /// Trajectory the policy is trained on (name or CSV path).
    pub trajectory: String,
    /// Training environment (scenario name or TOML path).
    pub scenario: String,
    /// Vehicle (name or TOML path).
    pub vehicle: String,
    /// The expert.
    pub expert: RtmpcConfig,
    /// Phase 1.
    pub phase1: Phase1Config,
    /// Phase 2.
    #[serde(default)]
    pub phase2: Phase2Config,
}

impl TrainConfig {
    /// The config with every method default made explicit ([`Phase1Config::resolved`]), as a
    /// run directory records it.
    pub fn resolved(&self) -> Self {
        TrainConfig {
            phase1: self.phase1.resolved(),
            ..self.clone()
        }
    }

    /// The defaults: heart, the `train` scenario, the hexacopter, the built-in expert, and
    /// sama-100-ft with its defaults (the paper's, and our additions that docs/learning.md and
    /// docs/adaptation.md give).
    pub fn defaults() -> Self {
        TrainConfig {
            format: RUN_FORMAT,
            sama_version: env!("CARGO_PKG_VERSION").to_string(),
            seed: 0,
            trajectory: "heart".into(),
            scenario: "train".into(),
            vehicle: "hexacopter".into(),
            expert: RtmpcConfig::default(),
            phase1: Phase1Config::default(),
            phase2: Phase2Config::default(),
        }
    }
}

/// A user's training config file: every field optional, on top of the defaults.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct TrainConfigFile {
    /// A run's own `config.toml` carries these; `format` must be this sama's.
    format: Option<u32>,
    #[serde(rename = "sama_version")] // informational: the version that wrote the file
    _sama_version: Option<String>,
    seed: Option<u64>,
    trajectory: Option<String>,
    scenario: Option<String>,
    vehicle: Option<String>,
    expert: Option<RtmpcConfig>,
    phase1: Option<Phase1Config>,
    phase2: Option<Phase2Config>,
}

impl TrainConfig {
    /// A user config (`sama train --config FILE`): the fields given replace the defaults.
    pub fn from_user_toml(text: &str, file: &str) -> Result<Self, sama_sim::ConfigError> {
        let f: TrainConfigFile = parse_toml(text, file)?;
        if let Some(v) = f.format.filter(|v| *v != RUN_FORMAT) {
            return Err(sama_sim::ConfigError::invalid(
                file,
                "format",
                format!("this sama reads format {RUN_FORMAT}, the file says {v}"),
            ));
        }
        let d = TrainConfig::defaults();
        let c = TrainConfig {
            seed: f.seed.unwrap_or(d.seed),
            trajectory: f.trajectory.unwrap_or(d.trajectory),
            scenario: f.scenario.unwrap_or(d.scenario),
            vehicle: f.vehicle.unwrap_or(d.vehicle),
            expert: f.expert.unwrap_or(d.expert),
            phase1: f.phase1.unwrap_or(d.phase1),
            phase2: f.phase2.unwrap_or(d.phase2),
            ..d
        };
        c.validate(file)?;
        Ok(c)
    }

    /// Checks every section's rules.
    pub fn validate(&self, file: &str) -> Result<(), sama_sim::ConfigError> {
        self.expert
            .validate(file)
            .map_err(|e| e.in_section("expert"))?;
        self.phase1.validate(file)?;
        self.phase2.validate(file)?;
        let stages = self.phase1.plan_stages();
        let n = self.expert.horizon;
        if stages.iter().any(|&k| k == 0 || k > n) || stages.windows(2).any(|w| w[0] >= w[1]) {
            return Err(sama_sim::ConfigError::invalid(
                file,
                "phase1.plan_stages",
                format!(
                    "must be increasing stages of the expert's plan in 1..={n} (expert.horizon), \
                     got {stages:?}"
                ),
            ));
        }
        // the action loss runs pi on phi's raw ẑ, whose horizontal force entries the
        // mass-force latent replaces in flight
        if self.phase1.latent() != Latent::Learned && self.phase2.action_loss_weight > 0.0 {
            return Err(sama_sim::ConfigError::invalid(
                file,
                "phase2.action_loss_weight",
                "must be 0 with phase1.latent = \"mass-force\" (it would train phi on entries \
                 that flight replaces)",
            ));
        }
        Ok(())
    }
}

/// A run directory.
#[derive(Debug, Clone)]
pub struct RunDir {
    root: PathBuf,
    /// The run's resolved config: each checkpoint records what of it shaped its iterations
    /// ([`trained_with`]), and a resumed run whose `config.toml` says otherwise is refused.
    config: TrainConfig,
}

fn file_err(path: &Path, rule: impl Into<String>) -> LearnError {
    LearnError::File {
        file: path.display().to_string(),
        rule: rule.into(),
    }
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), LearnError> {
    atomic_write(path, |w| w.write_all(bytes)).map_err(|rule| LearnError::File {
        file: path.display().to_string(),
        rule,
    })
}

fn read(path: &Path) -> Result<Vec<u8>, LearnError> {
    std::fs::read(path).map_err(|e| file_err(path, format!("cannot read: {e}")))
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CheckpointIndex {
    format: u32,
    iteration: usize,
    weights: String,
    optimizer: String,
    data: String,
    /// What the iterations so far were trained with ([`trained_with`]; absent in a run written
    /// before session 42, which is resumed unchecked).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    trained_with: Option<serde_json::Value>,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Phase2Index {
    format: u32,
    iteration: usize,
    weights: String,
    optimizer: String,
    data: Vec<String>,
    /// M of the `pi-sensitivity` loss (row-major 8 × 8).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    metric: Option<Vec<f32>>,
    /// The expert's labels of the fine-tuning iterations so far (`[phase2]
    /// finetune_iterations`), all in the last iteration's file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    labels: Option<String>,
    /// Adam's state of the fine-tuning of pi (`finetune_optimizer = "carried"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pi_optimizer: Option<String>,
    /// As [`CheckpointIndex::trained_with`], for Phase 2.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    trained_with: Option<serde_json::Value>,
}

/// What a checkpoint of Phase 1 (`phase2` false) or of Phase 2 records that its finished
/// iterations were trained with: the run's resolved config less the keys that may change
/// before `--resume` without mixing two trainings: the run format and version (checked on
/// their own), every `eval_episodes` (evaluation only), the checkpoint's own phase's
/// `iterations` (raised, the run goes on to the new last iteration; Phase 2's falling
/// learning rate and its fine-tuning iterations then follow the new count from the next
/// iteration on), and, for Phase 1, `[phase2]`, which Phase 1 does not read. Everything else
/// (the seed, the expert, every other key of `[phase1]`, and for Phase 2 `[phase2]` and Phase
/// 1's iteration count) must be as it was. The value goes through JSON text and back, as the
/// index stores it, so that an unchanged config compares equal bit for bit.
fn trained_with(config: &TrainConfig, phase2: bool) -> Result<serde_json::Value, String> {
    let mut v = serde_json::to_value(config.resolved()).map_err(|e| e.to_string())?;
    if let Some(top) = v.as_object_mut() {
        top.remove("format");
        top.remove("sama_version");
        if let Some(p1) = top.get_mut("phase1").and_then(|p| p.as_object_mut()) {
            p1.remove("eval_episodes");
            if !phase2 {
                p1.remove("iterations");
            }
        }
        if !phase2 {
            top.remove("phase2");
        } else if let Some(p2) = top.get_mut("phase2").and_then(|p| p.as_object_mut()) {
            p2.remove("eval_episodes");
            p2.remove("iterations");
        }
    }
    serde_json::from_str(&v.to_string()).map_err(|e| e.to_string())
}

/// The first key (dotted, in key order) at which `was` and `now` differ, with both values as
/// JSON text (`nothing` for a key `now` lacks); arrays and scalars compare whole. A key that
/// `was` lacks is skipped: it came after the record was written, and a run's config reads it
/// as what the run was trained with ([`RunDir::open`]).
fn first_difference(
    was: &serde_json::Value,
    now: &serde_json::Value,
    path: &str,
) -> Option<(String, String, String)> {
    use serde_json::Value;
    match (was, now) {
        (Value::Object(a), Value::Object(b)) => {
            for (key, x) in a {
                let at = if path.is_empty() {
                    key.clone()
                } else {
                    format!("{path}.{key}")
                };
                let found = match b.get(key) {
                    Some(y) => first_difference(x, y, &at),
                    None => Some((at, x.to_string(), "nothing".to_string())),
                };
                if found.is_some() {
                    return found;
                }
            }
            None
        }
        _ if was == now => None,
        _ => Some((path.to_string(), was.to_string(), now.to_string())),
    }
}

impl RunDir {
    /// A new run in `root` with `config`: the directory is created, and must not hold a run
    /// already (that one is continued with [`RunDir::open`] instead).
    pub fn create(root: &Path, config: &TrainConfig) -> Result<Self, LearnError> {
        let run = RunDir {
            root: root.to_path_buf(),
            config: config.resolved(),
        };
        if run.config_path().exists() {
            return Err(file_err(
                &run.config_path(),
                "a run exists here already: continue it with `sama train --resume DIR`, or choose another --out",
            ));
        }
        std::fs::create_dir_all(run.checkpoint_dir())
            .map_err(|e| file_err(root, format!("cannot create the run directory: {e}")))?;
        let text = toml::to_string(&run.config)
            .map_err(|e| file_err(&run.config_path(), e.to_string()))?;
        write(&run.config_path(), text.as_bytes())?;
        Ok(run)
    }

    /// An existing run and its config; a directory of another format is refused.
    pub fn open(root: &Path) -> Result<(Self, TrainConfig), LearnError> {
        let path = root.join("config.toml");
        if !path.exists() {
            return Err(file_err(&path, "not a run directory (no config.toml)"));
        }
        let file = path.display().to_string();
        let text = read_text(&path)?;
        // the format first, so that another version's run gets that message, not a field error
        #[derive(Deserialize)]
        struct Format {
            format: Option<u32>,
        }
        let f: Format = parse_toml(&text, &file)?;
        if f.format != Some(RUN_FORMAT) {
            return Err(file_err(
                &path,
                format!(
                    "field `format`: this run directory has format {}, this sama (version {}) reads format {RUN_FORMAT}; retrain it",
                    f.format.map_or("none".to_string(), |v| v.to_string()),
                    env!("CARGO_PKG_VERSION")
                ),
            ));
        }
        let mut config: TrainConfig = parse_toml(&text, &file)?;
        let lacks = keys_lacking(
            &text,
            "phase2",
            [
                "learning_rate_final",
                "loss",
                "finetune_iterations",
                "phi_input",
                "phi_skip",
            ],
        );
        if lacks[0] {
            config.phase2.learning_rate_final = Some(config.phase2.learning_rate);
        }
        if lacks[1] {
            config.phase2.loss = crate::phase2::Phase2Loss::Mse;
        }
        if lacks[2] {
            config.phase2.finetune_iterations = 0;
        }
        if lacks[3] {
            config.phase2.phi_input = crate::weights::PhiInput::Pairs;
        }
        if lacks[4] {
            config.phase2.phi_skip = false;
        }
        // before session 37 the paper's latent and no plan stages were the default, and
        // written only when not; a run from before session 42 trained at a constant rate
        let lacks = keys_lacking(
            &text,
            "phase1",
            ["latent", "plan_stages", "final_learning_rate"],
        );
        if lacks[0] {
            config.phase1.latent = Some(Latent::Learned);
        }
        if lacks[1] {
            config.phase1.plan_stages = Some(Vec::new());
        }
        if lacks[2] {
            config.phase1.final_learning_rate = Some(config.phase1.learning_rate);
        }
        config.validate(&file)?;
        let run = RunDir {
            root: root.to_path_buf(),
            config: config.clone(),
        };
        Ok((run, config))
    }

    /// [`trained_with`] of this run's config, or the error that names the index.
    fn trained_with(&self, index: &str, phase2: bool) -> Result<serde_json::Value, LearnError> {
        trained_with(&self.config, phase2)
            .map_err(|e| file_err(&self.checkpoint_dir().join(index), e))
    }

    /// Refuses to go on from checkpoint `index` if it records settings other than this run's
    /// `config.toml` ([`trained_with`]): going on would mix two trainings in one run.
    fn check_trained_with(
        &self,
        index: &str,
        recorded: Option<&serde_json::Value>,
        phase2: bool,
    ) -> Result<(), LearnError> {
        let Some(was) = recorded else {
            return Ok(());
        };
        let now = self.trained_with(index, phase2)?;
        match first_difference(was, &now, "") {
            None => Ok(()),
            Some((key, was, now)) => Err(file_err(
                &self.checkpoint_dir().join(index),
                format!(
                    "field `{key}` of {}: the checkpoint's iterations were trained with {was}, \
                     the config now says {now}; set it back to resume, or train afresh with \
                     `sama train --config {} --out NEW_DIR`",
                    self.config_path().display(),
                    self.config_path().display()
                ),
            )),
        }
    }

    /// The directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `config.toml`.
    pub fn config_path(&self) -> PathBuf {
        self.root.join("config.toml")
    }

    /// `weights.safetensors`.
    pub fn weights_path(&self) -> PathBuf {
        self.root.join("weights.safetensors")
    }

    /// `metrics.jsonl`.
    pub fn metrics_path(&self) -> PathBuf {
        self.root.join("metrics.jsonl")
    }

    /// `summary.json`.
    pub fn summary_path(&self) -> PathBuf {
        self.root.join("summary.json")
    }

    /// The checkpoint index `name`, if written, checked for this run format.
    fn read_index<T: serde::de::DeserializeOwned>(
        &self,
        name: &str,
        format: impl Fn(&T) -> u32,
    ) -> Result<Option<T>, LearnError> {
        let path = self.checkpoint_dir().join(name);
        if !path.exists() {
            return Ok(None);
        }
        let index: T = serde_json::from_slice(&read(&path)?)
            .map_err(|e| file_err(&path, format!("not a checkpoint index: {e}")))?;
        if format(&index) != RUN_FORMAT {
            return Err(file_err(
                &path,
                format!("checkpoint format {} is not {RUN_FORMAT}", format(&index)),
            ));
        }
        Ok(Some(index))
    }

    /// A file named by a checkpoint index: a plain name inside `checkpoint/` (an index that
    /// names a path elsewhere is refused).
    fn checkpoint_file(&self, index: &str, name: &str) -> Result<PathBuf, LearnError> {
        let plain = !name.is_empty()
            && name != "."
            && name != ".."
            && !name.contains(['/', '\\'])
            && Path::new(name).is_relative();
        if !plain {
            return Err(file_err(
                &self.checkpoint_dir().join(index),
                format!(
                    "names `{name}`: a checkpoint file must be a plain file name in checkpoint/"
                ),
            ));
        }
        Ok(self.checkpoint_dir().join(name))
    }

    /// The Adam state in the file an index names, checked to decode.
    fn read_optimizer(&self, index: &str, name: &str) -> Result<Vec<u8>, LearnError> {
        let path = self.checkpoint_file(index, name)?;
        let bytes = read(&path)?;
        crate::net::check_adam_bytes(&bytes)
            .map_err(|e| file_err(&path, format!("not an optimizer state: {e}")))?;
        Ok(bytes)
    }

    /// The policy in the checkpoint file an index names.
    fn read_checkpoint_weights(
        &self,
        index: &str,
        name: &str,
    ) -> Result<PolicyWeights, LearnError> {
        let path = self.checkpoint_file(index, name)?;
        Ok(PolicyWeights::from_safetensors(
            &read(&path)?,
            &path.display().to_string(),
            None,
        )?)
    }

    /// `checkpoint/`, created if it is missing (a resumed run checks this before it trains).
    pub fn ensure_checkpoint_dir(&self) -> Result<PathBuf, LearnError> {
        let dir = self.checkpoint_dir();
        std::fs::create_dir_all(&dir).map_err(|e| file_err(&dir, format!("cannot create: {e}")))?;
        Ok(dir)
    }

    /// Whether Phase 1 has checkpointed an iteration here.
    pub fn has_phase1(&self) -> bool {
        self.checkpoint_dir().join("phase1.json").exists()
    }

    /// Whether Phase 2 has checkpointed an iteration here.
    pub fn has_phase2(&self) -> bool {
        self.checkpoint_dir().join("phase2.json").exists()
    }

    /// Whether `checkpoint/` is there ([`RunDir::create`] makes it before anything else).
    pub fn has_checkpoint_dir(&self) -> bool {
        self.checkpoint_dir().is_dir()
    }

    fn checkpoint_dir(&self) -> PathBuf {
        self.root.join("checkpoint")
    }

    /// Writes the policy to `weights.safetensors`.
    pub fn write_weights(&self, w: &PolicyWeights) -> Result<(), LearnError> {
        write(&self.weights_path(), &w.to_safetensors())
    }

    /// The bytes of `weights.safetensors` (what the learned controllers fly).
    pub fn read_weights_bytes(&self) -> Result<Vec<u8>, LearnError> {
        read(&self.weights_path())
    }

    /// Rewrites `metrics.jsonl` with `lines`.
    pub fn write_metrics(&self, lines: &[IterationMetrics]) -> Result<(), LearnError> {
        let mut text = String::new();
        for m in lines {
            text.push_str(
                &serde_json::to_string(m)
                    .map_err(|e| file_err(&self.metrics_path(), e.to_string()))?,
            );
            text.push('\n');
        }
        write(&self.metrics_path(), text.as_bytes())
    }

    /// The lines of `metrics.jsonl` of `phase` up to `last` (a line past the checkpoint is from
    /// an iteration that did not finish).
    fn read_metrics(&self, phase: u8, last: usize) -> Result<Vec<IterationMetrics>, LearnError> {
        let mpath = self.metrics_path();
        if !mpath.exists() {
            return Ok(Vec::new());
        }
        let all = read(&mpath)?
            .split(|b| *b == b'\n')
            .filter(|l| !l.is_empty())
            .map(|l| {
                serde_json::from_slice(l).map_err(|e| file_err(&mpath, format!("bad line: {e}")))
            })
            .collect::<Result<Vec<IterationMetrics>, _>>()?;
        Ok(all
            .into_iter()
            .filter(|m| m.phase == phase && m.iteration <= last)
            .collect())
    }

    /// Writes `summary.json`.
    pub fn write_summary(&self, summary: &serde_json::Value) -> Result<(), LearnError> {
        let text = serde_json::to_string_pretty(summary)
            .map_err(|e| file_err(&self.summary_path(), e.to_string()))?;
        write(&self.summary_path(), text.as_bytes())
    }
}

impl CheckpointStore for RunDir {
    fn load(&mut self) -> Result<Option<Checkpoint>, LearnError> {
        let Some(index) = self.read_index::<CheckpointIndex>("phase1.json", |i| i.format)? else {
            return Ok(None);
        };
        self.check_trained_with("phase1.json", index.trained_with.as_ref(), false)?;
        // a run gone on to Phase 2 must not change what Phase 2 started from either (e.g.
        // Phase 1's iteration count), checked before Phase 1 trains anything
        if let Some(p2) = self.read_index::<Phase2Index>("phase2.json", |i| i.format)? {
            self.check_trained_with("phase2.json", p2.trained_with.as_ref(), true)?;
        }
        let weights = self.read_checkpoint_weights("phase1.json", &index.weights)?;
        let optimizer = self.read_optimizer("phase1.json", &index.optimizer)?;
        let dpath = self.checkpoint_file("phase1.json", &index.data)?;
        let data =
            Dataset::read(&mut read(&dpath)?.as_slice()).map_err(|rule| file_err(&dpath, rule))?;
        let metrics = self.read_metrics(1, index.iteration)?;
        Ok(Some(Checkpoint {
            iteration: index.iteration,
            weights,
            optimizer,
            data,
            metrics,
        }))
    }

    fn save(&mut self, c: &Checkpoint) -> Result<(), LearnError> {
        let dir = self.ensure_checkpoint_dir()?;
        let stem = format!("phase1-{}", c.iteration);
        let index = CheckpointIndex {
            format: RUN_FORMAT,
            iteration: c.iteration,
            weights: format!("{stem}.safetensors"),
            optimizer: format!("{stem}.adam"),
            data: format!("{stem}.data"),
            trained_with: Some(self.trained_with("phase1.json", false)?),
        };
        write(&dir.join(&index.weights), &c.weights.to_safetensors())?;
        write(&dir.join(&index.optimizer), &c.optimizer)?;
        let mut bytes = Vec::new();
        c.data
            .write(&mut bytes)
            .map_err(|e| file_err(&dir, e.to_string()))?;
        write(&dir.join(&index.data), &bytes)?;
        self.write_metrics(&c.metrics)?;
        self.write_weights(&c.weights)?;
        let json = serde_json::to_vec_pretty(&index).map_err(|e| file_err(&dir, e.to_string()))?;
        write(&dir.join("phase1.json"), &json)?;
        // the previous iteration's files are no longer referenced
        if c.iteration > 0 {
            for ext in ["safetensors", "adam", "data"] {
                let _ = std::fs::remove_file(dir.join(format!("phase1-{}.{ext}", c.iteration - 1)));
            }
        }
        Ok(())
    }
}

impl Phase2Store for RunDir {
    fn load_phase2(&mut self) -> Result<Option<Phase2Checkpoint>, LearnError> {
        let Some(index) = self.read_index::<Phase2Index>("phase2.json", |i| i.format)? else {
            return Ok(None);
        };
        self.check_trained_with("phase2.json", index.trained_with.as_ref(), true)?;
        let weights = self.read_checkpoint_weights("phase2.json", &index.weights)?;
        let optimizer = self.read_optimizer("phase2.json", &index.optimizer)?;
        if index.data.len() != index.iteration + 1 {
            return Err(file_err(
                &self.checkpoint_dir().join("phase2.json"),
                format!(
                    "field `data`: lists {} rollout files, iterations 0…{} need one each",
                    index.data.len(),
                    index.iteration
                ),
            ));
        }
        let mut data: Option<Rollouts> = None;
        for name in &index.data {
            let path = self.checkpoint_file("phase2.json", name)?;
            let part = Rollouts::from_bytes(&read(&path)?).map_err(|rule| file_err(&path, rule))?;
            match &mut data {
                None => data = Some(part),
                Some(d) if d.row_len == part.row_len => d.append(&part),
                Some(_) => {
                    return Err(file_err(&path, "rows of another width than the first file"))
                }
            }
        }
        let data = data.unwrap_or_else(|| Rollouts::new(0));
        let new_from = data.count();
        let labels = match &index.labels {
            None => Labels::new(weights.n_act()),
            Some(name) => {
                let path = self.checkpoint_file("phase2.json", name)?;
                Labels::from_bytes(&read(&path)?, weights.n_latent())
                    .map_err(|rule| file_err(&path, rule))?
            }
        };
        let pi_optimizer = match &index.pi_optimizer {
            None => None,
            Some(name) => Some(self.read_optimizer("phase2.json", name)?),
        };
        Ok(Some(Phase2Checkpoint {
            labels,
            pi_optimizer,
            iteration: index.iteration,
            metrics: self.read_metrics(2, index.iteration)?,
            weights,
            optimizer,
            data,
            new_from,
            metric: index.metric,
        }))
    }

    fn save_phase2(&mut self, c: &Phase2Checkpoint) -> Result<(), LearnError> {
        let dir = self.ensure_checkpoint_dir()?;
        let stem = format!("phase2-{}", c.iteration);
        let data: Vec<String> = (0..=c.iteration)
            .map(|k| format!("phase2-data-{k}.bin"))
            .collect();
        let index = Phase2Index {
            format: RUN_FORMAT,
            iteration: c.iteration,
            weights: format!("{stem}.safetensors"),
            optimizer: format!("{stem}.adam"),
            data,
            metric: c.metric.clone(),
            // this iteration's own files, so that a kill before the index leaves the last
            // iteration's intact
            labels: (!c.labels.data.is_empty()).then(|| format!("{stem}.labels")),
            pi_optimizer: c.pi_optimizer.as_ref().map(|_| format!("{stem}.pi-adam")),
            trained_with: Some(self.trained_with("phase2.json", true)?),
        };
        if let Some(name) = &index.labels {
            write(&dir.join(name), &c.labels.to_bytes())?;
        }
        if let (Some(name), Some(bytes)) = (&index.pi_optimizer, &c.pi_optimizer) {
            write(&dir.join(name), bytes)?;
        }
        write(&dir.join(&index.weights), &c.weights.to_safetensors())?;
        write(&dir.join(&index.optimizer), &c.optimizer)?;
        write(
            &dir.join(&index.data[c.iteration]),
            &c.data.since(c.new_from).to_bytes(),
        )?;
        let mut lines = self.read_metrics(1, usize::MAX)?;
        lines.extend(c.metrics.iter().cloned());
        self.write_metrics(&lines)?;
        self.write_weights(&c.weights)?;
        let json = serde_json::to_vec_pretty(&index).map_err(|e| file_err(&dir, e.to_string()))?;
        write(&dir.join("phase2.json"), &json)?;
        if c.iteration > 0 {
            for ext in ["safetensors", "adam", "labels", "pi-adam"] {
                let _ = std::fs::remove_file(dir.join(format!("phase2-{}.{ext}", c.iteration - 1)));
            }
            // the one label file of a run written in session 19
            let _ = std::fs::remove_file(dir.join("phase2-labels.bin"));
        }
        Ok(())
    }
}

/// A run's own `config.toml` is fully resolved, so a `[phase2]` without a key was written
/// before that key had a default other than what the run was trained with: without
/// `learning_rate_final` (before session 13) a constant rate, without `loss` (before session
/// 16) the MSE, without `finetune_iterations` (before session 19) no fine-tuning of pi; a
/// `[phase1]` without `latent` or `plan_stages` (before session 37) the paper's latent and no
/// plan stages, without `final_learning_rate` (before session 42) the constant rate. It is
/// read so, and a resumed run goes on as it began. One parse for all `keys`
/// of `section`.
fn keys_lacking<const N: usize>(text: &str, section: &str, keys: [&str; N]) -> [bool; N] {
    let table = text.parse::<toml::Table>().ok();
    let t = table
        .as_ref()
        .and_then(|t| t.get(section))
        .and_then(|v| v.as_table());
    keys.map(|key| t.is_some_and(|t| !t.contains_key(key)))
}

#[cfg(test)]
mod tests {
    use super::RunDir;
    use crate::phase2::{Phase2Checkpoint, Phase2Store, Rollouts};
    use crate::run::TrainConfig;
    use crate::weights::{Architecture, PhiWeights, PolicyWeights};

    /// A small sama-100-ft policy (6 rotors, 8 latent entries) from `rng`.
    fn small_policy(rng: &mut rand_chacha::ChaCha8Rng) -> PolicyWeights {
        let arch = Architecture {
            n_act: 6,
            n_latent: 8,
            pi_hidden: 16,
            mu_hidden: 8,
        };
        PolicyWeights::init(
            &arch,
            crate::features::RefFrame::Heading,
            "sama-100-ft",
            rng,
        )
    }

    /// A Phase-2 checkpoint of iteration 0: `weights` with a fresh phi, its Adam, no data.
    fn phase2_checkpoint(
        mut weights: PolicyWeights,
        rng: &mut rand_chacha::ChaCha8Rng,
    ) -> Phase2Checkpoint {
        let phi = PhiWeights::init(18, 8, None, rng);
        let optimizer = crate::net::PhiTrainer::new(&phi, 1e-3, None)
            .unwrap()
            .optimizer_bytes()
            .unwrap();
        weights.phi = Some(phi);
        Phase2Checkpoint {
            iteration: 0,
            weights,
            optimizer,
            data: Rollouts::new(18),
            new_from: 0,
            metrics: Vec::new(),
            metric: None,
            labels: crate::finetune::Labels::new(6),
            pi_optimizer: None,
        }
    }

    /// A run's `config.toml` from before the falling rate, the weighted loss, the fine-tuning
    /// of pi, the setting of phi's rows and the methods' Phase-1 defaults reads as the constant
    /// rate, the MSE, the frozen pi, the pairs, the paper's latent and no plan stages it was
    /// trained with; one written now reads as written.
    #[test]
    fn a_run_config_without_newer_keys_reads_as_it_was_trained() {
        let root = std::env::temp_dir().join(format!("sama-run-rate-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let now = TrainConfig::defaults().resolved();
        let run = RunDir::create(&root, &now).unwrap();
        assert_eq!(RunDir::open(&root).unwrap().1, now);
        let text = std::fs::read_to_string(run.config_path()).unwrap();
        let old: String = text
            .lines()
            .filter(|l| {
                ![
                    "learning_rate_final",
                    "loss",
                    "finetune_iterations",
                    "phi_input",
                    "phi_skip",
                    "latent",
                    "plan_stages",
                    "final_learning_rate",
                ]
                .iter()
                .any(|k| l.starts_with(k))
            })
            .map(|l| format!("{l}\n"))
            .collect();
        assert_ne!(old, text, "the default writes the key");
        std::fs::write(run.config_path(), &old).unwrap();
        let read = RunDir::open(&root).unwrap().1;
        assert_eq!(
            read.phase2.learning_rate_final,
            Some(now.phase2.learning_rate)
        );
        assert_eq!(read.phase2.loss, crate::phase2::Phase2Loss::Mse);
        assert_eq!(read.phase2.finetune_iterations, 0);
        assert_eq!(read.phase2.phi_input, crate::weights::PhiInput::Pairs);
        assert!(!read.phase2.phi_skip);
        assert_eq!(read.phase1.latent, Some(crate::weights::Latent::Learned));
        assert_eq!(read.phase1.plan_stages, Some(Vec::new()));
        assert_eq!(
            read.phase1.final_learning_rate,
            Some(now.phase1.learning_rate)
        );
        assert_eq!(
            crate::phase1::Phase1Config {
                latent: now.phase1.latent,
                plan_stages: now.phase1.plan_stages.clone(),
                final_learning_rate: now.phase1.final_learning_rate,
                ..read.phase1
            },
            now.phase1
        );
        // straight through serde, the same file would take the new defaults
        let naive: TrainConfig = toml::from_str(&old).unwrap();
        assert_eq!(naive.phase2.learning_rate_final, Some(1e-4));
        assert_eq!(naive.phase2.loss, crate::phase2::Phase2Loss::PiSensitivity);
        assert_eq!(naive.phase2.finetune_iterations, 10);
        assert_eq!(
            naive.phase2.phi_input,
            crate::weights::PhiInput::PairsSplitForceAlpha
        );
        assert!(naive.phase2.phi_skip);
        std::fs::remove_dir_all(&root).unwrap();
    }

    /// The methods' defaults: sama-100-ft takes the mass-force latent and the plan stages, the
    /// other methods neither; a run's `config.toml` records them, so it reads back the same;
    /// `configs/train/paper.toml` turns both off.
    #[test]
    fn the_method_defaults_are_recorded_and_the_paper_config_turns_them_off() {
        use crate::phase1::Method;
        use crate::weights::Latent;
        let d = TrainConfig::defaults();
        assert_eq!(
            (d.phase1.latent(), d.phase1.plan_stages()),
            (Latent::MassForce, &[10, 20][..])
        );
        for (method, latent, stages) in [
            (Method::Sa, Latent::Learned, &[][..]),
            (Method::Dagger, Latent::Learned, &[][..]),
            (Method::Sama(50), Latent::Learned, &[][..]),
        ] {
            let mut c = d.clone();
            c.phase1.method = method;
            assert_eq!(
                (c.phase1.latent(), c.phase1.plan_stages()),
                (latent, stages)
            );
            c.validate("defaults").unwrap();
        }
        let root = std::env::temp_dir().join(format!("sama-run-default-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let run = RunDir::create(&root, &d).unwrap();
        let written = std::fs::read_to_string(run.config_path()).unwrap();
        assert!(
            written.contains("latent = \"mass-force\"")
                && written.contains("plan_stages = [10, 20]")
                && written.contains("final_learning_rate = 0.001"),
            "{written}"
        );
        assert_eq!(RunDir::open(&root).unwrap().1, d.resolved());
        std::fs::remove_dir_all(&root).unwrap();

        let file = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../configs/train/paper.toml"
        );
        let text = std::fs::read_to_string(file).unwrap();
        let c = TrainConfig::from_user_toml(&text, file).unwrap();
        let mut expected = TrainConfig::defaults();
        expected.phase1.latent = Some(Latent::Learned);
        expected.phase1.plan_stages = Some(Vec::new());
        assert_eq!(c, expected);
        let root = std::env::temp_dir().join(format!("sama-run-paper-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let run = RunDir::create(&root, &c).unwrap();
        assert_eq!(RunDir::open(&root).unwrap().1, c.resolved());
        let written = std::fs::read_to_string(run.config_path()).unwrap();
        assert!(written.contains("plan_stages = []"), "{written}");
        std::fs::remove_dir_all(&root).unwrap();
    }

    /// Every config shipped in `configs/train/` reads and passes the rules.
    #[test]
    fn every_shipped_training_config_reads() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/train");
        let mut n = 0;
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let text = std::fs::read_to_string(&path).unwrap();
                let file = path.display().to_string();
                TrainConfig::from_user_toml(&text, &file).unwrap_or_else(|e| panic!("{e}"));
                n += 1;
            }
        }
        assert!(n >= 2, "{n} configs in {dir}");
    }

    /// A Phase-2 checkpoint keeps the `pi-sensitivity` loss's M through `phase2.json`.
    #[test]
    fn a_phase2_checkpoint_keeps_its_metric() {
        let root = std::env::temp_dir().join(format!("sama-run-metric-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let mut run = RunDir::create(&root, &TrainConfig::defaults()).unwrap();
        let mut rng = sama_sim::process::seeded_rng(0, 0);
        let metric: Vec<f32> = (0..64).map(|i| i as f32 / 7.0).collect();
        let mut cp = Phase2Checkpoint {
            metric: Some(metric.clone()),
            ..phase2_checkpoint(small_policy(&mut rng), &mut rng)
        };
        run.save_phase2(&cp).unwrap();
        assert_eq!(run.load_phase2().unwrap().unwrap().metric, Some(metric));
        // the fine-tuning's labels come back as they went in
        let window = sama_sim::Trajectory::resolve("heart").unwrap().window(1.0);
        let e = sama_sim::EnvParams::from_array([1.5; 13]);
        cp.labels.data.push_context(&window, &e);
        cp.labels.data.push_sample(
            &sama_sim::State::from_fn(|i, _| i as f64),
            &sama_sim::RotorThrusts::zeros(6),
        );
        cp.labels.z_hat = (0..8).map(|i| i as f32 - 3.5).collect();
        // and so does a carried Adam of the fine-tuning
        cp.pi_optimizer = Some(
            crate::net::Trainer::new(&cp.weights.pi_alone(), 1e-3)
                .optimizer_bytes()
                .unwrap(),
        );
        run.save_phase2(&cp).unwrap();
        let back = run.load_phase2().unwrap().unwrap();
        assert_eq!(back.labels, cp.labels);
        assert_eq!(back.pi_optimizer, cp.pi_optimizer);
        cp.labels = crate::finetune::Labels::new(6);
        cp.pi_optimizer = None;
        // the MSE's checkpoint writes no such field
        cp.metric = None;
        run.save_phase2(&cp).unwrap();
        let index = std::fs::read_to_string(run.checkpoint_dir().join("phase2.json")).unwrap();
        assert!(!index.contains("metric"), "{index}");
        assert_eq!(run.load_phase2().unwrap().unwrap().metric, None);
        std::fs::remove_dir_all(&root).unwrap();
    }

    /// A checkpoint records what its iterations were trained with, and a run whose
    /// `config.toml` was edited since is resumed only where that cannot mix two trainings:
    /// raising the checkpoint's own phase's iterations and changing how many episodes evaluate
    /// go on; any other key of Phase 1 (here the plan stages) stops Phase 1 and Phase 2, a key
    /// of `[phase2]` or Phase 1's iteration count stops a run that has gone on to Phase 2, and
    /// the error names the index, the field and both values.
    #[test]
    fn a_resumed_run_refuses_a_config_edited_since_its_checkpoint() {
        use crate::phase1::{Checkpoint, CheckpointStore};
        let root = std::env::temp_dir().join(format!("sama-run-edited-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let config = TrainConfig::defaults().resolved();
        let mut run = RunDir::create(&root, &config).unwrap();
        let mut rng = sama_sim::process::seeded_rng(0, 0);
        let weights = small_policy(&mut rng);
        let optimizer = crate::net::Trainer::new(&weights, 1e-3)
            .optimizer_bytes()
            .unwrap();
        run.save(&Checkpoint {
            iteration: 0,
            weights: weights.clone(),
            optimizer,
            data: crate::data::Dataset::new(6),
            metrics: Vec::new(),
        })
        .unwrap();
        // `config.toml` rewritten with `edit` applied to the run's config, and the run opened
        let reopen = |edit: &dyn Fn(&mut TrainConfig)| {
            let mut c = config.clone();
            edit(&mut c);
            std::fs::write(root.join("config.toml"), toml::to_string(&c).unwrap()).unwrap();
            RunDir::open(&root).unwrap().0
        };
        assert!(reopen(&|_| ()).load().unwrap().is_some());
        // a record written before a key existed does not hold it, and is not checked on it
        let index = root.join("checkpoint/phase1.json");
        let mut json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&index).unwrap()).unwrap();
        json["trained_with"]["phase1"]
            .as_object_mut()
            .unwrap()
            .remove("final_learning_rate")
            .unwrap();
        std::fs::write(&index, json.to_string()).unwrap();
        assert!(reopen(&|_| ()).load().unwrap().is_some());
        let allowed = |c: &mut TrainConfig| {
            c.phase1.iterations += 2;
            c.phase1.eval_episodes += 1;
            c.phase2.finetune_epochs += 1;
        };
        assert!(reopen(&allowed).load().unwrap().is_some());
        let err = reopen(&|c| c.phase1.plan_stages = Some(vec![5]))
            .load()
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("phase1.json")
                && err.contains("field `phase1.plan_stages`")
                && err.contains("trained with [10,20]")
                && err.contains("now says [5]"),
            "{err}"
        );
        let err = reopen(&|c| c.expert.horizon += 1)
            .load()
            .unwrap_err()
            .to_string();
        assert!(err.contains("field `expert.horizon`"), "{err}");

        // Phase 2 under the run's own config
        let mut run = reopen(&|_| ());
        run.save_phase2(&phase2_checkpoint(weights, &mut rng))
            .unwrap();
        let mut run = reopen(&|c| {
            c.phase2.iterations += 5;
            c.phase2.eval_episodes += 1;
        });
        assert!(run.load().unwrap().is_some());
        assert!(run.load_phase2().unwrap().is_some());
        for (edit, field) in [
            (
                &(|c: &mut TrainConfig| c.phase2.finetune_epochs += 1) as &dyn Fn(&mut TrainConfig),
                "phase2.finetune_epochs",
            ),
            (
                &|c: &mut TrainConfig| c.phase1.iterations += 1,
                "phase1.iterations",
            ),
        ] {
            let mut run = reopen(edit);
            for err in [
                run.load().map(|_| ()).unwrap_err().to_string(),
                run.load_phase2().map(|_| ()).unwrap_err().to_string(),
            ] {
                assert!(
                    err.contains("phase2.json") && err.contains(&format!("field `{field}`")),
                    "{err}"
                );
            }
        }
        std::fs::remove_dir_all(&root).unwrap();
    }
}
