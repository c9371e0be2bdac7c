//! Renders the scene and wrist cameras of the default world with the mango
//! and writes raw RGB plus 16-bit depth next to each other:
//!
//!     cargo run -p devices --example camera_snapshot -- OUT_DIR

use devices::sim::camera::{CameraConfig, render_now};
use devices::sim::{ObjectKind, Renderer, Scene, Sim, SimWorld, WorldConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::path::PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| ".".into()));
    let hand = retarget::bundled::find("wuji").ok_or("no wuji")?.load()?;
    let mut w = SimWorld::new(hand, WorldConfig::default())?;
    let obj = w.add_object(ObjectKind::Mango, 0.0, 0.0);
    w.add_object(ObjectKind::StackedCups, 0.1, 0.2);
    w.add_object(ObjectKind::Egg, -0.05, 0.15);
    let sim = Sim::new(w, None, Some(obj));
    sim.advance(0.2);
    let mut scene = Scene::default();
    let mut rng = retarget::rng::Rng::new(1);
    for config in [CameraConfig::scene(Some(obj)), CameraConfig::wrist()] {
        let mut r = Renderer::new(config.width, config.height)?;
        let (frame, template) = render_now(&sim, &mut r, &config, &mut scene, &mut rng)?;
        for f in std::iter::once(frame).chain(template) {
            let name = f.camera.replace('/', "_");
            std::fs::write(
                out.join(format!(
                    "{name}_{}x{}.rgb",
                    f.intrinsics.width, f.intrinsics.height
                )),
                &f.rgb,
            )?;
            let depth: Vec<u8> = f.depth_mm.iter().flat_map(|d| d.to_le_bytes()).collect();
            std::fs::write(
                out.join(format!(
                    "{name}_{}x{}.depth",
                    f.intrinsics.width, f.intrinsics.height
                )),
                depth,
            )?;
            println!("{name}: {} × {}", f.intrinsics.width, f.intrinsics.height);
        }
        println!("adapter: {}", r.adapter_name());
    }
    Ok(())
}
