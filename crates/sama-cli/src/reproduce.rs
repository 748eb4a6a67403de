//! `sama reproduce`: the paper's tables and figures, with a report.

use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Instant;

use anyhow::Result;
use clap::Args;
use serde_json::json;

use sama_eval::experiments::ReproduceProgress;
use sama_eval::{write_report, ReproduceConfig, ReproduceDir, Step};

/// A line on stderr when a step starts and when it ends; the end line says how long the rest
/// should take at the pace of this machine (the cost model's estimates scaled by how long the
/// steps finished so far took against theirs: the same machine can run at half its usual speed).
struct Lines {
    start: Instant,
    /// Per step: its expected time, and its share of the expected total wall time (training
    /// runs share the cores) [s].
    expected: Vec<(f64, f64)>,
    pace: Mutex<Pace>,
}

#[derive(Default)]
struct Pace {
    /// Expected wall time of the steps not yet finished [s].
    left_s: f64,
    /// Wall time and expected time of the steps run in this session [s].
    ran_s: f64,
    ran_expected_s: f64,
}

impl Pace {
    /// A step with `expected` time and `share` of the total ended after `wall`, having done the
    /// share `ran` of its work in this session (0: read back; a resumed training below 1);
    /// while steps are left and some ran: the ratio of wall to expected time so far, and the
    /// time left at that ratio [s].
    fn finish(&mut self, expected: f64, share: f64, wall: f64, ran: f64) -> Option<(f64, f64)> {
        self.left_s = (self.left_s - share).max(0.0);
        if ran > 0.0 {
            self.ran_s += wall;
            self.ran_expected_s += ran * expected;
        }
        (ran > 0.0 && self.ran_expected_s > 0.0 && self.left_s > 0.0).then(|| {
            let ratio = self.ran_s / self.ran_expected_s;
            (ratio, ratio * self.left_s)
        })
    }
}

impl Lines {
    fn new(cfg: &ReproduceConfig) -> Self {
        let expected: Vec<(f64, f64)> = cfg
            .steps()
            .iter()
            .map(|s| (cfg.expected_s(s), cfg.expected_share_s(s)))
            .collect();
        Lines {
            start: Instant::now(),
            pace: Mutex::new(Pace {
                left_s: cfg.expected_total_s(),
                ..Pace::default()
            }),
            expected,
        }
    }
}

impl ReproduceProgress for Lines {
    fn started(&self, k: usize, n: usize, step: &Step, expected_s: f64) {
        say!(
            "[{:>2}/{n}] {} … (about {expected_s:.0} s) at {:.0} s",
            k + 1,
            step.describe(),
            self.start.elapsed().as_secs_f64()
        );
    }

    fn finished(&self, k: usize, n: usize, step: &Step, wall_s: f64, ran: f64) {
        let (expected, share) = self.expected.get(k).copied().unwrap_or_default();
        let left = self
            .pace
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .finish(expected, share, wall_s, ran)
            .map(|(ratio, left_s)| {
                format!(
                    "; about {:.0} min left (the steps so far took {ratio:.1}× their estimate)",
                    left_s / 60.0
                )
            });
        say!(
            "[{:>2}/{n}] {}: {} at {:.0} s{}",
            k + 1,
            step.describe(),
            if ran >= 1.0 {
                format!("done in {wall_s:.1} s")
            } else if ran > 0.0 {
                format!(
                    "resumed, done in {wall_s:.1} s ({:.0} % of its iterations here)",
                    100.0 * ran
                )
            } else {
                "read back from an earlier session".to_string()
            },
            self.start.elapsed().as_secs_f64(),
            left.unwrap_or_default()
        );
    }
}

/// Arguments of `sama reproduce`.
#[derive(Args, Debug)]
pub struct ReproduceArgs {
    /// Everything at a reduced size (5–6 min measured on 2 cores; `--plan` gives the estimate of
    /// each step, which errs high).
    #[arg(long)]
    quick: bool,
    /// Directory of the reproduction (default runs/reproduce, or runs/reproduce-quick); a
    /// killed reproduction continues when run again with the same directory.
    #[arg(long)]
    out: Option<PathBuf>,
    /// List the steps and their expected times, and stop.
    #[arg(long)]
    plan: bool,
    /// Print the checks and the paths as JSON on stdout (with --plan: the steps and their
    /// expected times).
    #[arg(long)]
    json: bool,
    /// The expert's config (TOML; keys left out keep the built-in defaults, configs/expert.toml)
    /// for every policy's teacher and for the expert and RTMPC+DO rows, e.g.
    /// configs/expert-paper-planner.toml: the paper's hover linearization without our tilt
    /// residual (docs/expert.md).
    #[arg(long)]
    expert_config: Option<PathBuf>,
}

/// `sama reproduce`.
pub fn reproduce(args: &ReproduceArgs) -> Result<()> {
    let mut cfg = if args.quick {
        ReproduceConfig::quick()
    } else {
        ReproduceConfig::full()
    };
    if let Some(path) = &args.expert_config {
        cfg.expert = crate::commands::load_expert_config(Some(path))?;
    }
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from(if args.quick {
            "runs/reproduce-quick"
        } else {
            "runs/reproduce"
        })
    });
    if out.exists() && !out.is_dir() {
        anyhow::bail!(
            "{}: --out: exists and is not a directory (a reproduction is a directory of runs, figures and the report)",
            out.display()
        );
    }
    let steps = cfg.steps();
    let expected = cfg.expected_total_s();
    if args.plan {
        for (k, s) in steps.iter().enumerate() {
            say!(
                "[{:>2}/{}] {} (about {:.0} s)",
                k + 1,
                steps.len(),
                s.describe(),
                cfg.expected_s(s)
            );
        }
        say!(
            "about {:.0} min in all on a 2-core machine (the training runs go {} at a time) → {}",
            expected / 60.0,
            sama_eval::experiments::PARALLEL_RUNS,
            out.display()
        );
        if args.json {
            let plan: Vec<_> = steps
                .iter()
                .map(|s| json!({ "step": s.describe(), "expected_s": cfg.expected_s(s) }))
                .collect();
            crate::output::print_json(&json!({
                "out": out.display().to_string(),
                "steps": plan,
                "expected_s": expected,
            }))?;
        }
        return Ok(());
    }
    let dir = ReproduceDir::open(&out, &cfg)?;
    say!(
        "sama reproduce{}: {} steps, expected about {:.0} min on a 2-core machine (finished steps are kept: run it again to continue) → {}",
        if args.quick { " --quick" } else { "" },
        steps.len(),
        expected / 60.0,
        out.display()
    );
    let lines = Lines::new(&cfg);
    let (results, timing) = sama_eval::reproduce(&dir, &cfg, &lines)?;
    let start = lines.start;
    let total_s: f64 = timing.sessions_s.iter().sum();
    let file = write_report(&dir, results, &timing, total_s)?;
    for col in &file.results.table2 {
        let row = |name: &str| {
            col.rows
                .iter()
                .find(|r| r.controller == name)
                .map_or(f64::NAN, |r| r.summary.ape_mean_m)
        };
        say!(
            "Table II {} + {}: expert {:.3}, rtmpc-do {:.3}, sa {:.3}, sama {:.3} m",
            col.trajectory,
            col.scenario,
            row("expert"),
            row("rtmpc-do"),
            row("sa"),
            row("sama")
        );
    }
    let c = &file.checks;
    say!(
        "ordering expert < sama ≤ rtmpc-do < sa on heart + wind: {}; sama-100-ft ≤ 1/2 of dagger's demonstrations: {}",
        if c.table2_heart_order { "holds" } else { "does not hold" },
        if c.fig3_claim { "holds" } else { "does not hold" },
    );
    say!(
        "done in {:.1} min (this session {:.1} min): {}",
        total_s / 60.0,
        start.elapsed().as_secs_f64() / 60.0,
        out.join("report.md").display()
    );
    if args.json {
        crate::output::print_json(&json!({
            "out": out.display().to_string(),
            "report": out.join("report.md").display().to_string(),
            "results": out.join("results.json").display().to_string(),
            "checks": c,
            "wall_s": total_s,
        }))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::Pace;

    #[test]
    fn time_left_scales_the_unfinished_estimate_by_the_pace_so_far() {
        // three steps expected 100 s, 50 s (both training, half of each counts, 2 at a time)
        // and 10 s
        let mut p = Pace {
            left_s: 50.0 + 25.0 + 10.0,
            ..Pace::default()
        };
        // the first was read back: no pace yet
        assert_eq!(p.finish(100.0, 50.0, 0.0, 0.0), None);
        // the second took twice its estimate: 10 s left at 2×
        let (ratio, left) = p.finish(50.0, 25.0, 100.0, 1.0).unwrap();
        assert_eq!((ratio, left), (2.0, 20.0));
        // the last: nothing left to estimate
        assert_eq!(p.finish(10.0, 10.0, 5.0, 1.0), None);
        assert_eq!(p.left_s, 0.0);
    }

    #[test]
    fn a_resumed_step_counts_for_the_share_it_ran() {
        let mut p = Pace {
            left_s: 300.0 + 100.0,
            ..Pace::default()
        };
        // resumed with a quarter of its iterations left: 75 s for a 300 s step is on pace
        let (ratio, left) = p.finish(300.0, 300.0, 75.0, 0.25).unwrap();
        assert_eq!((ratio, left), (1.0, 100.0));
    }
}
