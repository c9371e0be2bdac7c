#![allow(clippy::unwrap_used, clippy::expect_used)]
//! One simulated RGB-D frame: scene snapshot + render + colour and depth
//! read back, 240 × 320 (issue target: ≥ 30 frames/s on a 2-core CPU with
//! software Vulkan).
//!
//!     cargo bench -p devices --bench camera

use criterion::{Criterion, criterion_group, criterion_main};
use devices::sim::camera::{CameraConfig, render_now};
use devices::sim::{ObjectKind, Renderer, Scene, Sim, SimWorld, WorldConfig};

fn bench(c: &mut Criterion) {
    let hand = retarget::bundled::find("wuji").unwrap().load().unwrap();
    let mut w = SimWorld::new("wuji", hand, WorldConfig::default()).unwrap();
    let obj = w.add_object(ObjectKind::Mango, 0.0, 0.0);
    w.add_object(ObjectKind::StackedCups, 0.1, 0.2);
    let sim = Sim::new(w, None, Some(obj));
    let mut scene = Scene::default();
    let mut rng = retarget::rng::Rng::new(1);
    for config in [CameraConfig::scene(Some(obj)), CameraConfig::wrist()] {
        let mut r = match Renderer::new(config.width, config.height) {
            Ok(r) => r,
            Err(e) => {
                eprintln!("camera bench skipped: {e}");
                return;
            }
        };
        eprintln!("adapter: {}", r.adapter_name());
        c.bench_function(&format!("rgbd_frame_{}_320x240", config.name), |b| {
            b.iter(|| render_now(&sim, &mut r, &config, &mut scene, &mut rng).unwrap());
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
