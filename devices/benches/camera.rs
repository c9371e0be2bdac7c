#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Simulated RGB-D at 240 × 320 on a 2-core CPU with software Vulkan
//! (issue 23: the renderer ≥ 300 frames/s, `record --cameras sync` ≥ 5×
//! real time). Compares, for the scene and wrist cameras of one world:
//!
//! - `rgbd_frame_*`: one camera alone (`render_now`: snapshot, render,
//!   read back, depth noise, template crop), the per-frame cost before
//!   batching;
//! - `render_only_*`: the renderer without the noise or the crop;
//! - `pair_render_views_one_submission` against `pair_two_submissions`:
//!   both views of one scene snapshot batched, against one `render` each;
//! - `depth_noise`: the seeded depth noise of one frame;
//! - `sync_pair`: both cameras as `record --cameras sync` runs them (one
//!   `SyncSimCamera::batch`, one submission, noise on two cores), per pair
//!   of frames, with the world stepped one frame period (34 physics steps;
//!   `sim_advance_frame` is that step alone, to subtract).
//!
//!     cargo bench -p devices --bench camera

use criterion::{Criterion, criterion_group, criterion_main};
use devices::RgbdCamera;
use devices::sim::camera::{CameraConfig, DepthNoise, add_depth_noise, render_now};
use devices::sim::{ObjectKind, Renderer, Scene, Sim, SimWorld, SyncSimCamera, WorldConfig};

fn bench(c: &mut Criterion) {
    let hand = retarget::bundled::find("wuji").unwrap().load().unwrap();
    let mut w = SimWorld::new(hand, WorldConfig::default()).unwrap();
    let obj = w.add_object(ObjectKind::Mango, 0.0, 0.0);
    w.add_object(ObjectKind::StackedCups, 0.1, 0.2);
    let sim = Sim::new(w, None, Some(obj));
    let mut scene = Scene::default();
    let mut rng = retarget::rng::Rng::new(1);
    let configs = [CameraConfig::scene(Some(obj)), CameraConfig::wrist()];
    let mut depth = Vec::new();
    for config in &configs {
        let mut r = match Renderer::new(config.width, config.height) {
            Ok(r) => r,
            Err(e) => {
                eprintln!("camera bench skipped: {e}");
                return;
            }
        };
        eprintln!("adapter: {}", r.adapter_name());
        c.bench_function(&format!("rgbd_frame_{}_320x240", config.name), |b| {
            b.iter(|| render_now(&sim, &mut r, config, &mut scene, &mut rng).unwrap());
        });
        let k = config.intrinsics();
        let pose = match config.mount {
            devices::sim::CameraMount::Fixed(p) => p,
            devices::sim::CameraMount::Wrist(p) => sim.with_world(|w| w.root_in_world()) * p,
        };
        sim.with_world(|w| w.scene(&mut scene));
        c.bench_function(&format!("render_only_{}_320x240", config.name), |b| {
            b.iter(|| r.render(&scene, &k, &pose).unwrap());
        });
        depth = r.render(&scene, &k, &pose).unwrap().depth_mm;
    }
    {
        use devices::sim::View;
        let mut r = Renderer::new(320, 240).unwrap();
        sim.with_world(|w| w.scene(&mut scene));
        let root = sim.with_world(|w| w.root_in_world());
        let views: Vec<View> = configs
            .iter()
            .map(|c| View {
                intrinsics: c.intrinsics(),
                camera_in_world: match c.mount {
                    devices::sim::CameraMount::Fixed(p) => p,
                    devices::sim::CameraMount::Wrist(p) => root * p,
                },
            })
            .collect();
        let mut out = Vec::new();
        c.bench_function("pair_render_views_one_submission", |b| {
            b.iter(|| {
                out.clear();
                r.render_views(&scene, &views, &mut out).unwrap();
            })
        });
        c.bench_function("pair_two_submissions", |b| {
            b.iter(|| {
                for v in &views {
                    r.render(&scene, &v.intrinsics, &v.camera_in_world).unwrap();
                }
            })
        });
    }
    let noise = DepthNoise::default();
    c.bench_function("depth_noise_320x240", |b| {
        b.iter_batched_ref(
            || depth.clone(),
            |d| add_depth_noise(d, &noise, &mut rng),
            criterion::BatchSize::LargeInput,
        );
    });
    // One frame period rounded up to whole 1 ms physics steps (34), so
    // every iteration has both cameras due.
    let period_s = (1.0 / configs[0].rate_hz * 1e3).ceil() * 1e-3;
    c.bench_function("sim_advance_frame", |b| b.iter(|| sim.advance(period_s)));
    let mut cams = SyncSimCamera::batch(&sim, configs.to_vec()).unwrap();
    c.bench_function("sync_pair_scene_wrist_320x240", |b| {
        b.iter(|| {
            sim.advance(period_s);
            for cam in &mut cams {
                assert!(cam.poll().unwrap().is_some());
            }
        });
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
