//! Planning with its preflight: the shipped sample-removal sequence, and a
//! 10,000-waypoint cut (a spiral in the case study's cutting plane, 0.05 mm
//! between waypoints, the other arm clamping the plate as an obstacle).

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use tendon::path::{Planner, Sequence};
use tendon::profile::Profile;

const EXAMPLE: &str = include_str!("../profiles/paths/sample-removal.toml");

/// The example's clamp and approach, then a spiral cut of `n` waypoints.
fn spiral(n: usize) -> Sequence {
    let mut points = String::new();
    for k in 0..n {
        let t = k as f64 / n as f64;
        let angle = t * 12.0 * std::f64::consts::PI;
        let r = 10.0 + 8.0 * t;
        points += &format!("[{:.4}, {:.4}, 530.0],\n", -80.0 + r * angle.cos(), r * angle.sin());
    }
    let head = EXAMPLE
        .split("# Plunge at the corner")
        .next()
        .unwrap_or(EXAMPLE)
        .replace("-100.0, -20.0, 526.0", "-70.0, 0.0, 526.0");
    let text =
        format!("{head}\n[[stages]]\nkind = \"cut\"\narm = \"left\"\nfeed_mm_s = 1.0\nwaypoints = [\n{points}]\n");
    Sequence::from_toml(&text, "spiral.toml").expect("the spiral reads")
}

fn planning(c: &mut Criterion) {
    let profile = Profile::builtin().expect("valid");
    let planner = Planner::new(&profile);
    let example = Sequence::from_toml(EXAMPLE, "sample-removal.toml").expect("reads");
    assert!(planner.plan(&example).passed());
    c.bench_function("plan the sample-removal sequence, preflight included", |b| {
        b.iter(|| planner.plan(black_box(&example)))
    });
    let long = spiral(10_000);
    let plan = planner.plan(&long);
    assert!(plan.passed(), "{:?}", plan.failures);
    let mut group = c.benchmark_group("long");
    group.sample_size(10);
    group.bench_function("plan a 10,000-waypoint cut, preflight included", |b| {
        b.iter(|| planner.plan(black_box(&long)))
    });
    group.finish();
}

criterion_group!(benches, planning);
criterion_main!(benches);
