//! Speed of the robot model. Targets (issue 2): forward kinematics of one arm with
//! its nine cable lengths under 2 us; the pose Jacobian under 10 us.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use tendon::cables::{cable_jacobian, cable_lengths};
use tendon::kinematics::{disks, forward, pose_jacobian};
use tendon::profile::Profile;
use tendon::shape::ArmShape;

fn model(c: &mut Criterion) {
    let Ok(profile) = Profile::builtin() else { panic!("the built-in profile is valid") };
    let arm = &profile.arms[0];
    let shape = ArmShape::from_theta_phi([(0.6, 0.3), (0.4, -1.2), (0.9, 2.4)]);

    c.bench_function("fk_one_arm_with_9_cable_lengths", |b| {
        b.iter(|| {
            let frames = forward(black_box(arm), black_box(&shape));
            let lengths = cable_lengths(black_box(arm), black_box(&shape));
            (frames.tool, lengths)
        })
    });
    c.bench_function("pose_jacobian", |b| b.iter(|| pose_jacobian(black_box(arm), black_box(&shape))));
    c.bench_function("cable_jacobian", |b| b.iter(|| cable_jacobian(black_box(arm), black_box(&shape))));
    c.bench_function("disk_centres_37_disks", |b| b.iter(|| disks(black_box(arm), black_box(&shape))));
}

criterion_group!(benches, model);
criterion_main!(benches);
