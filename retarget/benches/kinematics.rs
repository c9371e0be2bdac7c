//! Kinematics cost per evaluation on the bundled `wuji` (20 dofs, 26 links):
//! forward kinematics of every link, then the translational Jacobians of the
//! tip, DIP and PIP points of every finger (15 Jacobians of 3 × 20).
//! Target (issue 2): ≤ 2 µs per evaluation on one core. `fk_only` and the
//! `inspire` case are there to compare against.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Matrix3xX, Vector3};
use retarget::{Hand, LinkPoses, bundled};
use std::hint::black_box;

fn setup(name: &str) -> (Hand, Vec<f64>) {
    let hand = bundled::find(name).expect("bundled").load().expect("load");
    let q = hand.model.mid_configuration();
    (hand, q)
}

fn fk_and_jacobians(c: &mut Criterion) {
    for name in ["wuji", "inspire"] {
        let (hand, q) = setup(name);
        let m = &hand.model;
        let mut poses = LinkPoses::new(m);
        let mut jacs: Vec<Matrix3xX<f64>> = (0..hand.fingers.len() * 3)
            .map(|_| Matrix3xX::zeros(m.dof_count()))
            .collect();
        c.bench_function(&format!("{name}/fk_all_links+tip_dip_pip_jacobians"), |b| {
            b.iter(|| {
                m.forward_unchecked(black_box(&q), &mut poses);
                for (f, j) in hand.fingers.iter().zip(jacs.chunks_mut(3)) {
                    let tip = poses.point_in_root(f.tip_link, &Vector3::from(f.tip_in_link));
                    m.point_jacobian_root(&poses, f.tip_link, &tip, &mut j[0]);
                    let dip = poses.root_from_link[f.dip_link].translation;
                    m.point_jacobian_root(&poses, f.dip_link, &dip, &mut j[1]);
                    let pip = poses.root_from_link[f.pip_link].translation;
                    m.point_jacobian_root(&poses, f.pip_link, &pip, &mut j[2]);
                }
                black_box(&jacs);
            })
        });
        c.bench_function(&format!("{name}/fk_only"), |b| {
            b.iter(|| {
                m.forward_unchecked(black_box(&q), &mut poses);
                black_box(&poses);
            })
        });
    }
}

criterion_group!(benches, fk_and_jacobians);
criterion_main!(benches);
