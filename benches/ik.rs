//! Speed of the incremental IK. Targets (issue 3): one solve after a 1 mm / 1 degree
//! jog from a converged shape, median < 50 us and 99th percentile < 200 us; both
//! arms with the clearance constraint active, median < 150 us; a 1,000-point path
//! for one arm < 50 ms.

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use std::time::Instant;
use tendon::ik::{Mode, Obstacle, Request, Settings, Target, solve, solve_pair};
use tendon::kinematics::tool_pose;
use tendon::math::{Rotation, Vec3};
use tendon::motors::arm_motors;
use tendon::profile::Profile;
use tendon::shape::ArmShape;

fn working_shape() -> ArmShape {
    let d = f64::to_radians;
    ArmShape::from_theta_phi([(d(37.1), d(-118.0)), (d(42.4), d(43.0)), (d(45.6), d(19.0))])
}

/// Jog targets from the working pose: 1 mm along x, y, z and 1 degree about them.
fn jogs(start: &tendon::math::Pose) -> Vec<Target> {
    let mut out = Vec::new();
    for axis in [Vec3::x(), Vec3::y(), Vec3::z()] {
        for sign in [1.0, -1.0] {
            out.push(Target { position: start.translation.vector + axis * sign, rotation: start.rotation });
            let turn = Rotation::from_scaled_axis(axis * sign * 1f64.to_radians());
            out.push(Target { position: start.translation.vector, rotation: turn * start.rotation });
        }
    }
    out
}

fn percentiles(label: &str, mut times: Vec<f64>) {
    times.sort_by(f64::total_cmp);
    let at = |p: f64| times[((times.len() - 1) as f64 * p).round() as usize];
    println!(
        "{label}: {} solves, median {:.1} us, p99 {:.1} us, max {:.1} us",
        times.len(),
        at(0.5),
        at(0.99),
        at(1.0)
    );
}

fn ik(c: &mut Criterion) {
    let Ok(profile) = Profile::builtin() else { panic!("the built-in profile is valid") };
    let left = profile.arm("left").expect("left");
    let right = profile.arm("right").expect("right");
    let settings = Settings::new(&profile);
    let motors_left = arm_motors(&profile, left).expect("motors");
    let motors_right = arm_motors(&profile, right).expect("motors");
    let start = working_shape();
    let pose = tool_pose(left, &start);
    let targets = jogs(&pose);

    // Each solve timed on its own, for the median and the tail.
    for mode in [Mode::Pose, Mode::Axis] {
        let mut times = Vec::new();
        for _ in 0..200 {
            for target in &targets {
                let request = Request { arm: left, motors: motors_left, start, target: *target, mode };
                let t = Instant::now();
                let solution = solve(&request, None, &settings);
                times.push(t.elapsed().as_secs_f64() * 1e6);
                assert!(solution.reached, "{:?}", solution.limit);
            }
        }
        percentiles(&format!("jog 1 mm / 1 deg, one arm, {} mode", mode.name()), times);
    }

    let mut group = c.benchmark_group("ik");
    for mode in [Mode::Pose, Mode::Axis] {
        let mut k = 0;
        group.bench_function(format!("jog_one_arm_{}", mode.name()), |b| {
            b.iter_batched(
                || {
                    k = (k + 1) % targets.len();
                    Request { arm: left, motors: motors_left, start, target: targets[k], mode }
                },
                |request| solve(black_box(&request), None, &settings),
                BatchSize::SmallInput,
            )
        });
    }

    // Both arms, mirror images, close enough (16 mm beyond the margin, tools
    // included) that sphere pairs are within the clearance activation and enter
    // every step.
    let d = f64::to_radians;
    let start = ArmShape::from_theta_phi([(d(44.0), d(-118.0)), (d(42.4), d(43.0)), (d(45.6), d(19.0))]);
    let pose = tool_pose(left, &start);
    let right_start = ArmShape::from_theta_phi(start.theta_phi().map(|(t, p)| (t, std::f64::consts::PI - p)));
    let right_pose = tool_pose(right, &right_start);
    let obstacle = Obstacle { arm: right, shape: right_start };
    let pair_targets: Vec<(Target, Target)> = jogs(&pose).into_iter().zip(jogs(&right_pose)).collect();
    {
        let mut times = Vec::new();
        let mut active = 0;
        for _ in 0..100 {
            for (a, b) in &pair_targets {
                let ra = Request { arm: left, motors: motors_left, start, target: *a, mode: Mode::Axis };
                let rb = Request { arm: right, motors: motors_right, start: right_start, target: *b, mode: Mode::Axis };
                let t = Instant::now();
                let [sa, sb] = solve_pair(&ra, &rb, &settings);
                times.push(t.elapsed().as_secs_f64() * 1e6);
                active += usize::from(sa.convex_steps + sb.convex_steps > 0);
                assert!(sa.reached && sb.reached, "{:?} {:?}", sa.limit, sb.limit);
            }
        }
        println!("(pair: {active} of {} solves took a convex-program step)", times.len());
        percentiles("jog both arms, clearance active, axis mode", times);
    }
    // Both arms pushed 1-2.5 mm towards each other from 3 mm beyond the margin:
    // the clearance binds and the steps are convex programs.
    {
        let close = ArmShape::from_theta_phi([(d(42.0), d(-118.0)), (d(42.4), d(43.0)), (d(45.6), d(19.0))]);
        let close_right = ArmShape::from_theta_phi(close.theta_phi().map(|(t, p)| (t, std::f64::consts::PI - p)));
        let (pl, pr) = (tool_pose(left, &close), tool_pose(right, &close_right));
        let mut times = Vec::new();
        let mut blocked = 0;
        for k in 0..400 {
            let dx = Vec3::new(1.0 + (k % 4) as f64 * 0.5, 0.0, 0.0);
            let ta = Target { position: pl.translation.vector + dx, rotation: pl.rotation };
            let tb = Target { position: pr.translation.vector - dx, rotation: pr.rotation };
            let ra = Request { arm: left, motors: motors_left, start: close, target: ta, mode: Mode::Axis };
            let rb = Request { arm: right, motors: motors_right, start: close_right, target: tb, mode: Mode::Axis };
            let t = Instant::now();
            let [sa, _] = solve_pair(&ra, &rb, &settings);
            times.push(t.elapsed().as_secs_f64() * 1e6);
            blocked += usize::from(!sa.reached);
        }
        println!("(binding pair: {blocked} of {} jogs stopped by the clearance)", times.len());
        percentiles("jog both arms into each other, clearance binding, axis mode", times);
    }
    let mut k = 0;
    group.bench_function("jog_both_arms_clearance", |b| {
        b.iter_batched(
            || {
                k = (k + 1) % pair_targets.len();
                let (a, t) = pair_targets[k];
                (
                    Request { arm: left, motors: motors_left, start, target: a, mode: Mode::Axis },
                    Request { arm: right, motors: motors_right, start: right_start, target: t, mode: Mode::Axis },
                )
            },
            |(ra, rb)| solve_pair(black_box(&ra), black_box(&rb), &settings),
            BatchSize::SmallInput,
        )
    });

    // A 1,000-point path: a 20 mm circle in 1,000 steps, the other arm as obstacle.
    let circle: Vec<Target> = (0..1000)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / 1000.0;
            let p = pose.translation.vector + Vec3::new(10.0 * a.cos() - 10.0, 10.0 * a.sin(), 0.0);
            Target { position: p, rotation: pose.rotation }
        })
        .collect();
    group.sample_size(20);
    for (name, other) in [("path_1000_points_one_arm", None), ("path_1000_points_with_obstacle", Some(&obstacle))] {
        group.bench_function(name, |b| {
            b.iter(|| {
                let mut shape = start;
                for target in &circle {
                    let request =
                        Request { arm: left, motors: motors_left, start: shape, target: *target, mode: Mode::Axis };
                    shape = solve(&request, other, &settings).shape;
                }
                shape
            })
        });
    }
    group.finish();
}

criterion_group!(benches, ik);
criterion_main!(benches);
