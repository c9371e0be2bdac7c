#![allow(clippy::unwrap_used, clippy::expect_used)]
use devices::sim::*;
use devices::ClutchRelay;
use retarget::solver::{RetargetConfig, Retargeter};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let hand_name = args.get(1).map_or("wuji", |s| s.as_str());
    let object = ObjectKind::from_name(args.get(2).map_or("mango", |s| s.as_str())).unwrap();
    let squeeze: f64 = args.get(3).map_or(1.0, |s| s.parse().unwrap());
    let hand = retarget::bundled::find(hand_name).unwrap().load().unwrap();
    let mut cfg = WorldConfig::default();
    if let Ok(d) = std::env::var("DAMP") { cfg.contact.damping_ratio = d.parse().unwrap(); }
    if let Ok(d) = std::env::var("TR") { cfg.contact.tangential_ratio = d.parse().unwrap(); }
    if let Ok(d) = std::env::var("DT") { cfg.dt_s = d.parse().unwrap(); }
    let mut world = SimWorld::new(hand_name, hand.clone(), cfg).unwrap();
    let obj = world.add_object(object, 0.0, 0.0);
    let seed: u64 = args.get(4).map_or(0, |s| s.parse().unwrap());
    let op = ScriptedOperator::new(hand_name, &hand, OperatorConfig { object, squeeze, seed, ..Default::default() }).unwrap();
    let dur = op.duration_s();
    let mut op = op;
    let mut r = Retargeter::new(hand.clone(), RetargetConfig::default()).unwrap();
    let mut relay = ClutchRelay::new();
    let t0 = std::time::Instant::now();
    let mut k = 0u64;
    let mut last_phase = Phase::Done;
    while world.time_s() < dur + 0.5 {
        // 50 Hz control
        if k % ((0.02 / world.config().dt_s).round() as u64) == 0 {
            let s = op.sample(world.time_s());
            let _ = r.solve(&s.keypoints);
            let q = r.q().to_vec();
            world.command_hand(&q).unwrap();
            let target = relay.update(&s.wrist_in_tracker, s.clutch);
            world.command_arm(&target);
            if s.phase != last_phase || k % 500 == 0 || (false) {
                let p = world.object_pose(obj).unwrap();
                let maxf = world.contacts().iter().map(|c| c.normal_force_n).fold(0.0, f64::max);
                let tmax = world.true_torque_nm().iter().map(|t| t.abs()).fold(0.0, f64::max);
                let ft = world.wrist_wrench_raw();
                println!(
                    "t={:.2} {:?} obj=({:.3},{:.3},{:.3}) grip={:.2}N maxc={:.2} n={} tau_max={:.3} root=({:.3},{:.3},{:.3}) ftz={:.2}",
                    world.time_s(), s.phase, p.translation.x, p.translation.y, p.translation.z,
                    world.grip_force_n(obj), maxf, world.contacts().len(), tmax,
                    world.root_in_world().translation.x, world.root_in_world().translation.y, world.root_in_world().translation.z,
                    ft.force_n.norm()
                );
                last_phase = s.phase;
                for c in world.contacts() {
                    if c.normal_force_n > 0.0 {
                        println!("    {} {:?} f={:.1} d={:.1}mm", hand.model.links[c.link].name, c.touched, c.normal_force_n, c.depth_m * 1e3);
                    }
                }
                println!("    v={:?}", world.object_velocity(obj).unwrap().as_slice());
                println!("    q={:?}", world.q_rad().iter().map(|x| (x * 100.0).round() / 100.0).collect::<Vec<_>>());
                println!("    tau={:?}", world.true_torque_nm().iter().map(|x| (x * 100.0).round() / 100.0).collect::<Vec<_>>());
            }
        }
        world.step();
        k += 1;
        if world.time_s() > 2.4 && world.time_s() < 3.2 && k % 50 == 0 {
            let cs: Vec<String> = world.contacts().iter().map(|c| format!("{}:{:?} fn={:.2} d={:.2}mm f=[{:.2},{:.2},{:.2}] n=[{:.2},{:.2},{:.2}] slip={}", hand.model.links[c.link].name, c.touched, c.normal_force_n, c.depth_m*1e3, c.force_on_body_n.x, c.force_on_body_n.y, c.force_on_body_n.z, c.normal_in_world.x, c.normal_in_world.y, c.normal_in_world.z, c.slipping)).collect();
            let v = world.object_velocity(obj).unwrap();
            println!("{:.3} v=[{:.2},{:.2},{:.2}] {}", world.time_s(), v.x, v.y, v.z, cs.join(" | "));
        }
    }
    println!("crushes {:?}", world.crush_events());
    println!("sim {:.1} s in {:.2} s wall", world.time_s(), t0.elapsed().as_secs_f64());
}
