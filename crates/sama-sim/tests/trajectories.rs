//! The heart and the eight of DESIGN.md §3, reference windows, and user CSV trajectories.

use sama_sim::trajectory::SampledTrajectory;
use sama_sim::{Trajectory, WINDOW_DT, WINDOW_LEN};

fn samples(t: &Trajectory, dt: f64) -> Vec<(f64, sama_sim::RefPoint)> {
    let n = (t.duration_s() / dt).round() as usize;
    (0..=n)
        .map(|k| (k as f64 * dt, t.sample(k as f64 * dt)))
        .collect()
}

#[test]
fn curves_last_ten_seconds_with_hover_at_both_ends() {
    for t in [Trajectory::heart(), Trajectory::eight()] {
        assert_eq!(t.duration_s(), 10.0);
        for time in [0.0, 0.5, 1.0, 9.0, 9.5, 10.0, 12.0] {
            let p = t.sample(time);
            assert!(p.velocity_world.norm() < 1e-12, "{} at {time}", t.name());
            assert!((p.position_world - t.sample(0.0).position_world).norm() < 1e-12);
        }
        assert_eq!(t.sample(3.0).position_world.z, 1.0);
    }
}

#[test]
fn top_speed_is_about_3_2_m_per_s() {
    for t in [Trajectory::heart(), Trajectory::eight()] {
        let top = samples(&t, 0.001)
            .iter()
            .map(|(_, p)| p.velocity_world.norm())
            .fold(0.0, f64::max);
        assert!((3.0..3.4).contains(&top), "{}: top speed {top}", t.name());
    }
}

#[test]
fn about_half_of_each_curve_lies_in_px_not_positive() {
    for t in [Trajectory::heart(), Trajectory::eight()] {
        let s = samples(&t, 0.001);
        let moving: Vec<_> = s
            .iter()
            .filter(|(time, _)| (1.0..=9.0).contains(time))
            .collect();
        let left = moving
            .iter()
            .filter(|(_, p)| p.position_world.x <= 0.0)
            .count();
        let frac = left as f64 / moving.len() as f64;
        assert!((0.4..0.6).contains(&frac), "{}: {frac}", t.name());
    }
}

#[test]
fn velocities_are_the_derivative_of_positions() {
    let h = 1e-6;
    for t in [Trajectory::heart(), Trajectory::eight()] {
        for k in 0..200 {
            let time = 1.0 + 0.04 * k as f64 + 0.013;
            let fd =
                (t.sample(time + h).position_world - t.sample(time - h).position_world) / (2.0 * h);
            let v = t.sample(time).velocity_world;
            assert!(
                (fd - v).norm() < 1e-6,
                "{} at {time}: {fd} vs {v}",
                t.name()
            );
        }
    }
}

#[test]
fn heart_matches_the_formula_at_quarter_phase() {
    // At τ = 1/2 the minimum-jerk phase is s = π: x = 0, y = k(−13 − 5 + 2 − 1) = −17k.
    let p = Trajectory::heart().sample(5.0).position_world;
    assert!(p.x.abs() < 1e-12);
    assert!((p.y + 17.0 * 3.0 / 32.0).abs() < 1e-12);
    let q = Trajectory::eight().sample(5.0).position_world;
    assert!(q.x.abs() < 1e-12 && q.y.abs() < 1e-12);
}

#[test]
fn window_holds_25_points_at_0_04_s() {
    let t = Trajectory::heart();
    let w = t.window(2.0);
    assert_eq!(w.points.len(), WINDOW_LEN);
    for (n, p) in w.points.iter().enumerate() {
        let r = t.sample(2.0 + n as f64 * WINDOW_DT).to_state();
        assert_eq!(*p, r);
        assert!(p.rows(6, 6).iter().all(|v| *v == 0.0));
    }
    let flat = w.flatten();
    assert_eq!(flat.len(), 300);
    assert_eq!(flat[12], w.points[1][0]);
}

#[test]
fn csv_trajectory_interpolates_differentiates_and_holds_its_end() {
    let text = "t,px,py,pz\n0,0,0,1\n1,1,0,1\n2,1,2,1\n";
    let t =
        Trajectory::Samples(SampledTrajectory::from_csv(text, "line.csv", "line".into()).unwrap());
    assert_eq!(t.duration_s(), 2.0);
    let p = t.sample(0.5);
    assert!((p.position_world.x - 0.5).abs() < 1e-15);
    // Central differences: v(1) = (p(2) − p(0)) / 2 = (0.5, 1, 0).
    assert!((t.sample(1.0).velocity_world - nalgebra::Vector3::new(0.5, 1.0, 0.0)).norm() < 1e-15);
    assert_eq!(
        t.sample(5.0).position_world,
        nalgebra::Vector3::new(1.0, 2.0, 1.0)
    );
    assert_eq!(t.sample(5.0).velocity_world.norm(), 0.0);
    let with_v = "t,px,py,pz,vx,vy,vz\n0,0,0,1,1,0,0\n1,1,0,1,1,0,0\n";
    let t = SampledTrajectory::from_csv(with_v, "v.csv", "v".into()).unwrap();
    assert_eq!(Trajectory::Samples(t).sample(0.5).velocity_world.x, 1.0);
}

#[test]
fn bad_csv_trajectories_name_file_line_and_rule() {
    let cases = [
        ("t,px,py\n0,0,0\n", "field `pz`"),
        (
            "t,px,py,pz\n0,0,0,1\n0,1,0,1\n",
            "bad.csv:3: column `t`: must increase strictly",
        ),
        (
            "t,px,py,pz\n0,0,zero,1\n1,0,0,1\n",
            "bad.csv:2: column `py`: expected a number, got `zero`",
        ),
        ("t,px,py,pz\n0,0,0,1\n", "needs at least 2 samples"),
        (
            "t,px,py,pz,vx\n0,0,0,1,1\n1,0,0,1,1\n",
            "all three velocity columns",
        ),
        ("t,px,py,pz\n0,0,0,1\n1,0,0\n", "bad.csv:3"),
        ("t,px,py,pz\n0,0,0,inf\n1,0,0,1\n", "must be finite"),
    ];
    for (text, expected) in cases {
        let err = SampledTrajectory::from_csv(text, "bad.csv", "bad".into())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains(expected) && err.contains("bad.csv"),
            "{err:?} should contain {expected:?}"
        );
        assert!(!err.contains('\n'));
    }
}

/// The built-in curves stay inside the hexacopter's X; a file that leaves it is named with the
/// first entry and time it does.
#[test]
fn a_reference_outside_the_state_bounds_is_found() {
    let vehicle = sama_sim::Vehicle::hexacopter();
    let bounds = vehicle.state_bounds();
    assert_eq!(Trajectory::heart().leaves(bounds), None);
    assert_eq!(Trajectory::eight().leaves(bounds), None);
    // 0 → 6 m along x in 1 s: 6 m/s, beyond v_max, and then beyond the flight space
    let fast = "t,px,py,pz\n0,0,0,1\n1,6,0,1\n";
    let t =
        Trajectory::Samples(SampledTrajectory::from_csv(fast, "fast.csv", "fast".into()).unwrap());
    let why = t.leaves(bounds).expect("leaves X");
    assert!(why.contains("v_x = 6.000 m/s"), "{why}");
}
