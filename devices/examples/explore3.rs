#![allow(clippy::unwrap_used, clippy::expect_used)]
use rapier3d_f64::prelude::*;
use rapier3d_f64::math::{Vector, Pose, Rotation};
fn main() {
    let mut w = PhysicsWorld::new();
    w.gravity = Vector::ZERO;
    w.integration_parameters.dt = 0.001;
    w.integration_parameters.num_solver_iterations = std::env::var("IT").map(|s| s.parse().unwrap()).unwrap_or(1);
    let rot = Rotation::from_axis_angle(Vector::Y, std::f64::consts::FRAC_PI_2);
    let b = w.insert_body(RigidBodyBuilder::dynamic().pose(Pose::from_parts(Vector::new(0.0,0.0,0.2), rot)).angvel(Vector::new(0.0, 0.3, 0.0)).can_sleep(false));
    w.insert_collider(ColliderBuilder::capsule_z(0.02, 0.034).mass(0.12), Some(b));
    for k in 0..2000 {
        if std::env::var("RESET").is_ok() { w.bodies.get_mut(b).unwrap().reset_forces(true); }
        w.step();
        if k % 200 == 0 { let bb = w.bodies.get(b).unwrap(); println!("{k} w={:?} |L|?", bb.angvel()); }
    }
}
