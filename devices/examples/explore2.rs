#![allow(clippy::unwrap_used, clippy::expect_used)]
use ::devices::sim::*;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3, Matrix3, Rotation3};

fn main() {
    let hand = retarget::bundled::find("wuji").unwrap().load().unwrap();
    let mut cfg = WorldConfig::default();
    if let Ok(d) = std::env::var("DAMP") { cfg.contact.damping_ratio = d.parse().unwrap(); }
    if let Ok(d) = std::env::var("TR") { cfg.contact.tangential_ratio = d.parse().unwrap(); }
    let mut world = SimWorld::new("wuji", hand.clone(), cfg).unwrap();
    // palm up: x_r = +z, z_r = +x, y_r = z × x = +y... (x,y,z) columns
    let x = Vector3::z(); let z = Vector3::x(); let y = z.cross(&x);
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z])));
    let root = Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.15), rot);
    world.teleport_arm(&root);
    let spec = ObjectKind::from_name(&std::env::args().nth(1).unwrap_or("mango".into())).unwrap().spec();
    let obj_pose = Isometry3::from_parts(Translation3::new(0.07, 0.0, 0.15 + 0.011 + spec.grasp_radius_m + 0.01), spec.rest_rotation);
    let o = world.add_body(spec, obj_pose);
    for k in 0..3000 {
        if k == 1000 {
            let mut q = world.q_rad().to_vec();
            for f in &hand.fingers { for (i, &d) in f.dofs.iter().enumerate() { if i != 1 { q[d] = 0.9; } } }
            world.command_hand(&q).unwrap();
        }
        world.step();
        if (58..135).contains(&k) { println!("ww k={k} w={:?} n={}", world.object_angvel(o), world.contacts().len()); }
        if k < 200 && !world.contacts().is_empty() {
            let v = world.object_velocity(o).unwrap();
            let pz = world.object_pose(o).unwrap().translation.z;
            println!("  k={k} z={pz:.5} vz={:.4} root={:.6}", v.z, world.root_in_world().translation.z);
            for c in world.contacts() { println!("  k={k} {} {:?} d={:.3}mm fn={:.2} f=[{:.2},{:.2},{:.2}] n=[{:.2},{:.2},{:.2}] p=[{:.3},{:.3},{:.3}] v=[{:.3},{:.3},{:.3}]", hand.model.links[c.link].name, c.touched, c.depth_m*1e3, c.normal_force_n, c.force_on_body_n.x, c.force_on_body_n.y, c.force_on_body_n.z, c.normal_in_world.x, c.normal_in_world.y, c.normal_in_world.z, c.point_in_world.x, c.point_in_world.y, c.point_in_world.z, v.x, v.y, v.z); }
        }
        if k % 100 == 0 {
            let p = world.object_pose(o).unwrap();
            let v = world.object_velocity(o).unwrap();
            println!("t={:.2} z={:.4} x={:.4} |v|={:.3} grip={:.2} n={}", world.time_s(), p.translation.z, p.translation.x, v.norm(), world.grip_force_n(o), world.contacts().len());
        }
    }
}
