//! UR5 kinematics: forward kinematics, all IK branches (each FK-checked), and the nearest
//! branch, over a fixed set of reachable poses (the cost per call is the median over them).

use criterion::{criterion_group, criterion_main, Criterion};
use forearm_push_core::robot::{Joints, Ur5};
use nalgebra::Isometry3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

/// Random configurations within the joint limits, and their tool poses.
fn workload(ur5: &Ur5, n: usize) -> (Vec<Joints>, Vec<Isometry3<f64>>) {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let limits = ur5.joint_limits();
    let qs: Vec<Joints> = (0..n)
        .map(|_| std::array::from_fn(|i| rng.random_range(limits[i].0..limits[i].1)))
        .collect();
    let poses = qs.iter().map(|q| ur5.fk(q)).collect();
    (qs, poses)
}

fn kinematics(c: &mut Criterion) {
    let ur5 = Ur5::embedded();
    let (qs, poses) = workload(&ur5, 1024);
    let mut k = 0;
    let mut next = || {
        k = (k + 1) % qs.len();
        k
    };
    c.bench_function("fk", |b| b.iter(|| ur5.fk(black_box(&qs[next()]))));
    c.bench_function("ik_all_branches", |b| {
        b.iter(|| ur5.ik_solutions(black_box(&poses[next()])))
    });
    c.bench_function("ik_vec", |b| b.iter(|| ur5.ik(black_box(&poses[next()]))));
    // The reference is a nearby configuration, as in a Cartesian sweep.
    c.bench_function("ik_nearest", |b| {
        b.iter(|| {
            let i = next();
            let q_ref = qs[i].map(|v| v + 0.01);
            ur5.ik_nearest(black_box(&poses[i]), black_box(&q_ref))
        })
    });
    // One configuration of the collision check: every link against the table and the base.
    c.bench_function("first_contact", |b| {
        b.iter(|| ur5.first_contact(black_box(&qs[next()]), black_box(0.01)))
    });
}

criterion_group!(benches, kinematics);
criterion_main!(benches);
