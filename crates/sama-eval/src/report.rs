//! The report of a reproduction: the checks of the paper's claims, the figures (Fig. 3–7) and
//! `report.md` with the paper's numbers beside ours.

use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::experiments::{curves, CurvePoint, ReproduceDir, Results, Timing, Trace};
use crate::plot::{Figure, Legend, Panel, Series};
use crate::EvalError;

/// Table II of the paper: APE [m] on (heart + wind, eight + model-error).
pub const PAPER_TABLE2: [(&str, f64, f64); 4] = [
    ("expert", 0.058, 0.104),
    ("rtmpc-do", 0.125, 0.163),
    ("sa", 0.278, 0.322),
    ("sama", 0.110, 0.175),
];

/// Table III of the paper: setup, mean, SD, min, max [ms].
pub const PAPER_TABLE3: [(&str, &str, f64, f64, f64, f64); 4] = [
    ("expert", "CVXPY", 9.51, 6.16, 5.04, 62.2),
    ("rtmpc-do", "CVXPY", 19.0, 14.0, 13.5, 937.0),
    ("sa", "PyTorch", 0.491, 7.55e-2, 0.458, 1.54),
    ("sama", "PyTorch", 0.772, 3.68e-2, 0.669, 1.58),
];

/// The paper's Table II on heart + wind over its expert's APE: (sama, rtmpc-do, sa).
pub fn paper_over_expert() -> [f64; 3] {
    let ape = |name: &str| {
        PAPER_TABLE2
            .iter()
            .find(|(n, _, _)| *n == name)
            .map_or(f64::NAN, |(_, heart, _)| *heart)
    };
    let e = ape("expert");
    [ape("sama") / e, ape("rtmpc-do") / e, ape("sa") / e]
}

/// The paper's claims, checked on our numbers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checks {
    /// Table II, heart + wind: expert < sama ≤ rtmpc-do < sa.
    pub table2_heart_order: bool,
    /// The four APEs of that ordering (expert, sama, rtmpc-do, sa) [m].
    pub table2_heart_ape_m: [f64; 4],
    /// Heart + wind, each APE over the expert's (sama, rtmpc-do, sa): how close each
    /// controller comes to the RTMPC that knows e, the scale on which the ordering is decided
    /// (the paper's: [`paper_over_expert`]).
    pub table2_heart_over_expert: [f64; 3],
    /// Fig. 3: dagger's final demonstrations and training-environment APE [m].
    pub dagger_final: (usize, f64),
    /// The fewest demonstrations after which sama-100-ft's APE is at most dagger's final one
    /// (None: never within the run).
    pub ft_demos_to_match: Option<usize>,
    /// ft_demos_to_match / dagger's demonstrations (the paper claims ≤ 1/2).
    pub demo_ratio: Option<f64>,
    /// demo_ratio ≤ 0.5.
    pub fig3_claim: bool,
}

/// results.json: the deterministic results, the curves and the checks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResultsFile {
    /// Every run, Table II and the traces.
    #[serde(flatten)]
    pub results: Results,
    /// Fig. 3–4: per method and iteration, mean and SD over seeds.
    pub curves: Vec<CurvePoint>,
    /// The claims.
    pub checks: Checks,
}

fn ape(results: &Results, case: usize, controller: &str) -> f64 {
    results
        .table2
        .get(case)
        .and_then(|c| c.rows.iter().find(|r| r.controller == controller))
        .map_or(f64::NAN, |r| r.summary.ape_mean_m)
}

/// The checks of the claims on `results` with their `curves`.
pub fn checks(results: &Results, curves: &[CurvePoint]) -> Checks {
    let a = |c| ape(results, 0, c);
    let (e, s, d, sa) = (a("expert"), a("sama"), a("rtmpc-do"), a("sa"));
    let last_dagger = curves.iter().rfind(|p| p.method == "dagger");
    let dagger_final = last_dagger.map_or((0, f64::NAN), |p| (p.demos, p.train_ape_m.0));
    let ft_demos_to_match = curves
        .iter()
        .filter(|p| p.method == "sama-100-ft" && p.train_ape_m.0 <= dagger_final.1)
        .map(|p| p.demos)
        .min();
    let demo_ratio = ft_demos_to_match
        .filter(|_| dagger_final.0 > 0)
        .map(|d| d as f64 / dagger_final.0 as f64);
    Checks {
        table2_heart_order: e < s && s <= d && d < sa,
        table2_heart_ape_m: [e, s, d, sa],
        table2_heart_over_expert: [s / e, d / e, sa / e],
        dagger_final,
        ft_demos_to_match,
        demo_ratio,
        fig3_claim: demo_ratio.is_some_and(|r| r <= 0.5),
    }
}

/// The palette index of a controller or method (the same colour in every figure).
fn color_of(name: &str) -> usize {
    match name {
        "expert" | "dagger" => 7,
        "rtmpc-do" | "sama-25" => 1,
        "sa" | "sama-50" => 2,
        "sama" | "sama-100-ft" => 0,
        "sama-100" => 3,
        _ => 6,
    }
}

fn label_of(name: &str) -> &str {
    match name {
        "expert" => "Expert (RTMPC, true e)",
        "rtmpc-do" => "RTMPC+DO",
        "sa" => "SA (not adaptive)",
        "sama" => "SAMA-100-FT (ours)",
        other => other,
    }
}

/// Fig. 3 (`test` false) or Fig. 4: APE and robustness against demonstrations and training
/// time, mean ± SD over seeds.
fn curve_figure(curves: &[CurvePoint], timing: &Timing, results: &Results, test: bool) -> Figure {
    let env = if test { "test" } else { "training" };
    let mut panels = Vec::new();
    for (x_time, metric) in [(false, 0), (false, 1), (true, 0), (true, 1)] {
        let mut series = Vec::new();
        for m in &results.config.curve_methods {
            let name = m.to_string();
            let pts: Vec<&CurvePoint> = curves.iter().filter(|p| p.method == name).collect();
            let x = |p: &CurvePoint| {
                if x_time {
                    // mean over seeds of the cumulative training time after this iteration
                    let walls: Vec<f64> = results
                        .runs
                        .iter()
                        .filter(|r| r.is_curve() && r.method == name)
                        .filter_map(|r| {
                            timing
                                .runs
                                .iter()
                                .find(|(n, _)| *n == r.run)
                                .and_then(|(_, w)| w.get(p.iteration).copied())
                        })
                        .collect();
                    crate::experiments::mean_sd(&walls).0 / 60.0
                } else {
                    p.demos as f64
                }
            };
            let y = |p: &CurvePoint| {
                let v = match (test, metric) {
                    (false, 0) => p.train_ape_m,
                    (false, _) => p.train_robustness,
                    (true, 0) => p.test_ape_m,
                    (true, _) => p.test_robustness,
                };
                if metric == 1 {
                    (100.0 * v.0, 100.0 * v.1)
                } else {
                    v
                }
            };
            let mut s = Series::line(
                name.clone(),
                color_of(&name),
                pts.iter().map(|p| (x(p), y(p).0)).collect(),
            );
            s.band = pts
                .iter()
                .map(|p| (x(p), y(p).0 - y(p).1, y(p).0 + y(p).1))
                .collect();
            s.markers = true;
            series.push(s);
        }
        panels.push(Panel {
            title: format!(
                "{} in the {env} environment",
                if metric == 0 { "APE" } else { "Robustness" }
            ),
            x_label: if x_time {
                "training time (collection + training) [min]".into()
            } else {
                "demonstrations".into()
            },
            y_label: if metric == 0 {
                "APE [m]".into()
            } else {
                "robustness [%]".into()
            },
            series,
            y_range: (metric == 1).then_some((-5.0, 105.0)),
            headroom: if metric == 0 { 0.45 } else { 0.0 },
            legend: if metric == 1 {
                Legend::MiddleRight
            } else {
                Legend::UpperRight
            },
            ..Panel::default()
        });
    }
    Figure {
        caption: format!(
            "Fig. {}: Phase 1 on the heart, {env} environment (mean ± SD over {} seeds, {} realizations each)",
            if test { 4 } else { 3 },
            results.config.curve_seeds,
            results.config.curve_phase1.eval_episodes
        ),
        panels,
        columns: 2,
        panel_size: (620, 420),
    }
}

/// Spans of `t` where the reference lies in p_x ≤ 0 (where the scenario acts).
fn spans(trace: &Trace) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, &x) in trace.ref_px.iter().enumerate() {
        match (x <= 0.0, start) {
            (true, None) => start = Some(trace.t[i]),
            (false, Some(s)) => {
                out.push((s, trace.t[i]));
                start = None;
            }
            _ => {}
        }
    }
    if let (Some(s), Some(&e)) = (start, trace.t.last()) {
        out.push((s, e));
    }
    out
}

/// Mean position error of a trace while the reference is in p_x ≤ 0 during the trajectory
/// (1 s ≤ t ≤ 9 s, hover excluded) [m]; NaN if the episode ended before.
fn windy_error_m(trace: &Trace) -> f64 {
    let v: Vec<f64> = (0..trace.t.len())
        .filter(|&i| trace.ref_px[i] <= 0.0 && (1.0..=9.0).contains(&trace.t[i]))
        .map(|i| trace.error_m[i])
        .collect();
    if v.is_empty() || !trace.completed {
        f64::NAN
    } else {
        crate::experiments::mean_sd(&v).0
    }
}

/// Fig. 5: position error over time for each controller, and sama's ẑ against z for the two
/// latent dimensions that move most.
fn fig5(traces: &crate::experiments::Traces) -> Figure {
    let windy = traces.traces.first().map(spans).unwrap_or_default();
    let shade = format!("reference in p_x ≤ 0 ({})", traces.scenario);
    // both panels on the time axis of the longest episode (a diverged one ends early)
    let t_end = traces
        .traces
        .iter()
        .filter_map(|t| t.t.last().copied())
        .fold(0.0, f64::max);
    let x_range = Some((0.0, ((t_end / 0.5).ceil() * 0.5).max(0.5)));
    let err = Panel {
        title: "Position error (axis clipped at 2 m; a diverged episode ends early)".into(),
        x_label: "t [s]".into(),
        y_label: "‖p − p_ref‖ [m]".into(),
        series: traces
            .traces
            .iter()
            .map(|t| {
                Series::line(
                    format!("{} (APE {:.3} m)", label_of(&t.controller), t.ape_m),
                    color_of(&t.controller),
                    t.t.iter().copied().zip(t.error_m.iter().copied()).collect(),
                )
            })
            .collect(),
        shade_x: windy.clone(),
        shade_label: shade.clone(),
        x_range,
        y_max: Some(1.5),
        headroom: 0.3,
        ..Panel::default()
    };
    let mut panels = vec![err];
    if let Some(s) = traces.traces.iter().find(|t| !t.z_hat.is_empty()) {
        // the dimensions whose z varies most over the episode
        let mut dims: Vec<(usize, f64)> =
            s.z.iter()
                .enumerate()
                .map(|(d, z)| (d, crate::experiments::mean_sd(z).1))
                .collect();
        dims.sort_by(|a, b| b.1.total_cmp(&a.1));
        let mut series = Vec::new();
        for (k, &(d, _)) in dims.iter().take(2).enumerate() {
            let pts = |v: &Vec<f64>| s.t.iter().copied().zip(v.iter().copied()).collect();
            series.push(Series::line(
                format!("ẑ{} (phi)", d + 1),
                2 * k,
                pts(&s.z_hat[d]),
            ));
            let mut z = Series::line(format!("z{} = mu(e)", d + 1), 2 * k, pts(&s.z[d]));
            z.dashed = true;
            series.push(z);
        }
        panels.push(Panel {
            title: "SAMA's latent: estimate ẑ and target z".into(),
            x_label: "t [s]".into(),
            y_label: "latent [-]".into(),
            series,
            shade_x: windy,
            shade_label: shade,
            x_range,
            headroom: 0.35,
            ..Panel::default()
        });
    }
    Figure {
        caption: format!(
            "Fig. 5: {} under {}, realization 0",
            traces.trajectory, traces.scenario
        ),
        panels,
        columns: 1,
        panel_size: (1000, 380),
    }
}

/// Fig. 6 and 7: top view of each controller's path, the reference, and the half p_x ≤ 0
/// where the scenario acts.
fn top_view(traces: &crate::experiments::Traces, number: usize) -> Figure {
    let mut series = Vec::new();
    if let Some(t) = traces.traces.first() {
        let mut r = Series::line(
            "reference",
            6,
            t.ref_px
                .iter()
                .copied()
                .zip(t.ref_py.iter().copied())
                .collect(),
        );
        r.dashed = true;
        series.push(r);
    }
    for t in &traces.traces {
        series.push(Series::line(
            label_of(&t.controller),
            color_of(&t.controller),
            t.px.iter().copied().zip(t.py.iter().copied()).collect(),
        ));
    }
    let what = if traces.scenario == "wind" {
        "wind: 6 N along +y where p_x ≤ 0"
    } else {
        "model errors where p_x ≤ 0"
    };
    Figure {
        caption: format!(
            "Fig. {number}: {} under {} (top view, realization 0)",
            traces.trajectory, traces.scenario
        ),
        panels: vec![Panel {
            title: "Top view".into(),
            x_label: "p_x [m]".into(),
            y_label: "p_y [m]".into(),
            series,
            shade_x: vec![(f64::MIN, 0.0)],
            shade_label: what.into(),
            vlines: vec![0.0],
            equal_aspect: true,
            headroom: 0.4,
            ..Panel::default()
        }],
        columns: 1,
        panel_size: (760, 700),
    }
}

/// Writes results.json, timing.json, the figures and report.md into `dir`.
pub fn write_report(
    dir: &ReproduceDir,
    results: Results,
    timing: &Timing,
    total_s: f64,
) -> Result<ResultsFile, EvalError> {
    let root = dir.root();
    let curves = curves(&results);
    let checks = checks(&results, &curves);
    let file = ResultsFile {
        results,
        curves,
        checks,
    };
    write_text(
        &root.join("results.json"),
        &serde_json::to_string_pretty(&file).map_err(|e| EvalError::file(root, e))?,
    )?;
    write_text(
        &root.join("timing.json"),
        &serde_json::to_string_pretty(timing).map_err(|e| EvalError::file(root, e))?,
    )?;
    let figs = root.join("figures");
    let r = &file.results;
    curve_figure(&file.curves, timing, r, false).write(&figs.join("fig3-train"))?;
    curve_figure(&file.curves, timing, r, true).write(&figs.join("fig4-test"))?;
    let mut fig_names = vec![
        (
            "fig3-train",
            "Fig. 3: Phase 1 in the training environment".to_string(),
        ),
        (
            "fig4-test",
            "Fig. 4: Phase 1 in the test environment".to_string(),
        ),
    ];
    for (k, t) in r.traces.iter().enumerate() {
        if t.trajectory == "heart" {
            fig5(t).write(&figs.join("fig5-heart-wind"))?;
            fig_names.push((
                "fig5-heart-wind",
                "Fig. 5: position error and ẑ under wind".into(),
            ));
        }
        let (name, number) = if k == 0 {
            ("fig6-heart-wind-top", 6)
        } else {
            ("fig7-eight-model-error-top", 7)
        };
        top_view(t, number).write(&figs.join(name))?;
        fig_names.push((
            name,
            format!(
                "Fig. {number}: {} under {}, top view",
                t.trajectory, t.scenario
            ),
        ));
    }
    write_text(
        &root.join("report.md"),
        &markdown(&file, timing, total_s, &fig_names),
    )?;
    Ok(file)
}

fn write_text(path: &Path, text: &str) -> Result<(), EvalError> {
    sama_sim::io::atomic_write(path, |w| w.write_all(text.as_bytes()))
        .map_err(|e| EvalError::file(path, e))
}

fn markdown(f: &ResultsFile, timing: &Timing, total_s: f64, figs: &[(&str, String)]) -> String {
    let r = &f.results;
    let c = &r.config;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# sama reproduce{}\n\nThe paper's tables and figures (§V), regenerated by `sama reproduce{}` in {:.1} min \
         of wall time on a machine with {} cores (the sessions that ran to the end; a killed one is not counted). Every number below is in `results.json` (deterministic: the same seeds give the same file); \
         what a clock measured (Table III, training times) is in `timing.json`.\n",
        if c.quick { " --quick" } else { "" },
        if c.quick { " --quick" } else { "" },
        total_s / 60.0,
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    let _ = writeln!(
        s,
        "Sizes: Table II policies from Phase 1 with 1 + {} × {} demonstrations and Phase 2 with {} × {} rollouts \
         ({} updates each); Table II over {} realizations (seeds 0…{}); Fig. 3–4 over {} seeds, 1 + {} × {} \
         demonstrations, {} realizations per point.{}\n",
        c.policy_phase1.iterations,
        c.policy_phase1.demos_per_iteration,
        c.policy_phase2.iterations,
        c.policy_phase2.rollouts_per_iteration,
        c.policy_phase2.updates_per_iteration,
        c.table_episodes,
        c.table_episodes.saturating_sub(1),
        c.curve_seeds,
        c.curve_phase1.iterations,
        c.curve_phase1.demos_per_iteration,
        c.curve_phase1.eval_episodes,
        if c.quick {
            " These are the reduced `--quick` sizes: the policies are trained far less than the paper's, \
             so the numbers show the pipeline, not the method's best."
        } else {
            ""
        }
    );

    let _ = writeln!(s, "## Table II: APE in the test scenarios\n");
    let _ = writeln!(
        s,
        "| method | APE ♡ + wind [m] (ours) | robustness | paper | APE ∞ + model-error [m] (ours) | robustness | paper |\n|---|---|---|---|---|---|---|"
    );
    let cell = |case: usize, name: &str| -> (String, String) {
        r.table2
            .get(case)
            .and_then(|col| col.rows.iter().find(|x| x.controller == name))
            .map_or(("–".into(), "–".into()), |x| {
                (
                    format!("{:.3} ± {:.3}", x.summary.ape_mean_m, x.summary.ape_std_m),
                    format!("{:.0} %", 100.0 * x.summary.robustness),
                )
            })
    };
    for (name, ph, pe) in PAPER_TABLE2 {
        let (a, ra) = cell(0, name);
        let (b, rb) = cell(1, name);
        let _ = writeln!(
            s,
            "| {} | {a} | {ra} | {ph:.3} | {b} | {rb} | {pe:.3} |",
            label_of(name)
        );
    }
    let (a, ra) = cell(0, "sama-true-z");
    let (b, rb) = cell(1, "sama-true-z");
    let _ = writeln!(
        s,
        "| sama-true-z (pi with z = mu(e), not deployable) | {a} | {ra} | – | {b} | {rb} | – |"
    );
    for col in &r.table2 {
        if let Some(x) = col.rows.iter().find(|x| x.controller == "sama") {
            let _ = writeln!(
                s,
                "\nR² of ẑ against z = mu(e) on {} + {}: {:.3} (pooled), {:.3} (mean over dimensions).",
                col.trajectory,
                col.scenario,
                x.latent_r2.unwrap_or(f64::NAN),
                x.latent_r2_per_dim.unwrap_or(f64::NAN)
            );
        }
    }
    for col in &r.table2 {
        let diverged: Vec<String> = col
            .rows
            .iter()
            .filter(|x| x.summary.diverged() > 0)
            .map(|x| {
                format!(
                    "{} {} of {}",
                    label_of(&x.controller),
                    x.summary.diverged(),
                    x.summary.episodes
                )
            })
            .collect();
        if !diverged.is_empty() {
            let _ = writeln!(
                s,
                "\nEpisodes that diverged on {} + {} (the APE of each is the mean over the steps it \
                 flew, so the mean above understates their error): {}.",
                col.trajectory,
                col.scenario,
                diverged.join(", ")
            );
        }
    }
    let k = &f.checks;
    let _ = writeln!(
        s,
        "\nThe paper's ordering on heart + wind, expert < sama ≤ rtmpc-do < sa: **{}** here ({:.3} < {:.3} ≤ {:.3} < {:.3}).\n",
        if k.table2_heart_order { "holds" } else { "does not hold" },
        k.table2_heart_ape_m[0],
        k.table2_heart_ape_m[1],
        k.table2_heart_ape_m[2],
        k.table2_heart_ape_m[3]
    );
    let [ps, pd, psa] = paper_over_expert();
    let [os, od, osa] = k.table2_heart_over_expert;
    let _ = writeln!(
        s,
        "Over the expert's APE on heart + wind (the RTMPC that knows e): ours sama {os:.2}×, RTMPC+DO {od:.2}×, SA \
         {osa:.2}×; the paper's sama {ps:.2}×, RTMPC+DO {pd:.2}×, SA {psa:.2}×. The ordering is decided by how close \
         the student and the observer-based RTMPC each come to the expert. {}\n",
        if c.expert.tilt_residual {
            "Here the expert and RTMPC+DO plan with the hover model's tilt residual at the current tilt \
             (our addition, docs/expert.md), which brings RTMPC+DO close to the expert; `sama reproduce \
             --expert-config configs/expert-paper-planner.toml` plans on the paper's hover linearization \
             alone (eq. 10)."
        } else {
            "Here the expert and RTMPC+DO plan on the paper's hover linearization alone (eq. 10; \
             `tilt_residual = false`), without the tilt residual that the default adds (docs/expert.md)."
        }
    );

    let _ = writeln!(s, "## Table III: time per action [ms]\n");
    let _ = writeln!(
        s,
        "One episode of heart + wind, every `act` call timed on one thread (5000 actions). Ours: Rust (the RTMPC on \
         our per-axis active-set QP solver, the policies on `sama-policy`); the paper: CVXPY and PyTorch.\n"
    );
    let _ = writeln!(
        s,
        "| method | ours: mean | SD | min | max | median | paper setup | paper: mean | SD | min | max |\n|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for (name, setup, pm, psd, pmin, pmax) in PAPER_TABLE3 {
        match timing.table3.iter().find(|t| t.controller == name) {
            Some(t) => {
                let _ = writeln!(
                    s,
                    "| {} | {:.4} | {:.4} | {:.4} | {:.3} | {:.4} | {setup} | {pm} | {psd} | {pmin} | {pmax} |",
                    label_of(name),
                    t.mean_ms,
                    t.sd_ms,
                    t.min_ms,
                    t.max_ms,
                    t.median_ms
                );
            }
            None => {
                let _ = writeln!(
                    s,
                    "| {} | – | – | – | – | – | {setup} | {pm} | {psd} | {pmin} | {pmax} |",
                    label_of(name)
                );
            }
        }
    }

    let _ = writeln!(
        s,
        "\n## Fig. 3–4: Phase 1 against demonstrations and training time\n"
    );
    let _ = writeln!(
        s,
        "| method | demonstrations | APE train [m] | robustness train | APE test [m] | robustness test |\n|---|---|---|---|---|---|"
    );
    for p in &f.curves {
        let _ = writeln!(
            s,
            "| {} | {} | {:.3} ± {:.3} | {:.0} ± {:.0} % | {:.3} ± {:.3} | {:.0} ± {:.0} % |",
            p.method,
            p.demos,
            p.train_ape_m.0,
            p.train_ape_m.1,
            100.0 * p.train_robustness.0,
            100.0 * p.train_robustness.1,
            p.test_ape_m.0,
            p.test_ape_m.1,
            100.0 * p.test_robustness.0,
            100.0 * p.test_robustness.1
        );
    }
    let _ = writeln!(
        s,
        "\nThe paper's Fig. 3 claim, sama-100-ft needs at most half of dagger's demonstrations for the same APE: \
         **{}** here (dagger after {} demonstrations: {:.3} m; sama-100-ft reaches it after {}{}).\n",
        if k.fig3_claim { "holds" } else { "does not hold" },
        k.dagger_final.0,
        k.dagger_final.1,
        k.ft_demos_to_match
            .map_or("none of its demonstrations".to_string(), |d| format!("{d} demonstrations")),
        k.demo_ratio
            .map_or(String::new(), |x| format!(", ratio {x:.2}"))
    );

    let _ = writeln!(
        s,
        "The paper (Fig. 3, training environment): tube-guided methods reach full robustness in less than half \
         of dagger's time with 20 % of its demonstrations, and about 5 cm APE in under 10 minutes.\n"
    );
    for t in &r.traces {
        let _ = writeln!(
            s,
            "Fig. {}: mean position error while the reference is in p_x ≤ 0 ({} + {}, realization 0, 1 s ≤ t ≤ 9 s): {}.\n",
            if t.trajectory == "heart" { "5–6" } else { "7" },
            t.trajectory,
            t.scenario,
            t.traces
                .iter()
                .map(|x| {
                    let e = windy_error_m(x);
                    if e.is_nan() {
                        format!("{} diverged", label_of(&x.controller))
                    } else {
                        format!("{} {e:.3} m", label_of(&x.controller))
                    }
                })
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let _ = writeln!(
        s,
        "The paper (Fig. 5): under the 6 N wind SAMA-100-FT tracks within 10 cm at convergence, SA suffers a 50 cm error.\n"
    );
    let _ = writeln!(s, "## Figures\n");
    for (name, title) in figs {
        let _ = writeln!(
            s,
            "### {title}\n\n![{title}](figures/{name}.png)\n\n([SVG](figures/{name}.svg))\n"
        );
    }
    s
}
