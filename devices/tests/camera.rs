#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Simulated RGB-D: depth against known geometry, deprojection, the template
//! crop, the camera thread, and a clear error without an adapter.

use devices::RgbdCamera;
use devices::sim::camera::{CameraConfig, CameraMount, look_at, template_crop};
use devices::sim::{
    ObjectKind, Primitive, Renderer, Scene, ScenePart, Sim, SimCamera, SimWorld, WorldConfig,
};
use devices::{Intrinsics, RgbdFrame};
use nalgebra::{Isometry3, Point3, Vector3};

fn part(primitive: Primitive, x: f64, y: f64, z: f64, color_rgb: [u8; 3]) -> ScenePart {
    ScenePart {
        primitive,
        part_in_world: Isometry3::translation(x, y, z),
        color_rgb,
    }
}

fn renderer(w: u32, h: u32) -> Renderer {
    Renderer::new(w, h).expect("a wgpu adapter (lavapipe from mesa-vulkan-drivers on CI)")
}

#[test]
fn depth_of_a_plane_and_a_box_at_known_distances() {
    // A floor whose top is at z = 0 and a 20 cm cube on it, seen from 1 m
    // straight above.
    let scene = Scene {
        parts: vec![
            part(
                Primitive::Cuboid {
                    half_m: [1.0, 1.0, 0.01],
                },
                0.0,
                0.0,
                -0.01,
                [120, 120, 120],
            ),
            part(
                Primitive::Cuboid {
                    half_m: [0.1, 0.1, 0.1],
                },
                0.0,
                0.0,
                0.1,
                [200, 40, 40],
            ),
        ],
    };
    let k = Intrinsics::from_fov(320, 240, 60f64.to_radians());
    let cam = look_at(
        &Vector3::new(0.0, 0.0, 1.0),
        &Vector3::zeros(),
        &Vector3::y(),
    );
    let img = renderer(320, 240).render(&scene, &k, &cam).unwrap();
    let at = |u: usize, v: usize| img.depth_mm[v * 320 + u];
    // Centre: the cube's top at 0.8 m; a corner: the floor at 1.0 m.
    assert!(
        (i32::from(at(160, 120)) - 800).abs() <= 2,
        "cube top {}",
        at(160, 120)
    );
    assert!(
        (i32::from(at(5, 5)) - 1000).abs() <= 2,
        "floor {}",
        at(5, 5)
    );
    // The cube's edge projects where the intrinsics say: 0.1 m at 0.8 m.
    let edge_u = k.cx + k.fx * 0.1 / 0.8;
    let inside = (edge_u - 2.0) as usize;
    let outside = (edge_u + 2.0) as usize;
    assert!((i32::from(at(inside, 120)) - 800).abs() <= 2);
    assert!((i32::from(at(outside, 120)) - 1000).abs() <= 2);
    // The cube is red, the floor grey.
    let px = |u: usize, v: usize| &img.rgb[3 * (v * 320 + u)..3 * (v * 320 + u) + 3];
    assert!(px(160, 120)[0] > 2 * px(160, 120)[1], "{:?}", px(160, 120));
    assert!((i32::from(px(5, 5)[0]) - i32::from(px(5, 5)[1])).abs() < 10);
}

#[test]
fn a_pixel_of_the_object_deprojects_onto_it() {
    let ball = Vector3::new(0.05, 0.02, 0.032);
    let radius = 0.032;
    let scene = Scene {
        parts: vec![
            part(
                Primitive::Cuboid {
                    half_m: [0.6, 0.45, 0.02],
                },
                0.0,
                0.0,
                -0.02,
                [150, 115, 85],
            ),
            part(
                Primitive::Ball { radius_m: radius },
                ball.x,
                ball.y,
                ball.z,
                [150, 200, 80],
            ),
        ],
    };
    let k = Intrinsics::from_fov(320, 240, 70f64.to_radians());
    let cam = look_at(
        &Vector3::new(-0.4, -0.1, 0.45),
        &Vector3::new(0.0, 0.0, 0.0),
        &Vector3::z(),
    );
    let img = renderer(320, 240).render(&scene, &k, &cam).unwrap();
    // Project the ball's centre, read the depth there, deproject.
    let c = cam.inverse().transform_point(&Point3::from(ball));
    let (u, v) = (k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy);
    let (ui, vi) = (u.round() as usize, v.round() as usize);
    let z = f64::from(img.depth_mm[vi * 320 + ui]) * 1e-3;
    let p_cam = k.deproject(ui as f64, vi as f64, z);
    let p_world = cam.transform_point(&Point3::from(p_cam)).coords;
    let off_surface = ((p_world - ball).norm() - radius).abs();
    assert!(
        off_surface < 0.002,
        "deprojected point is {off_surface} m off the ball's surface"
    );
}

#[test]
fn the_template_crop_frames_the_object() {
    let hand = retarget::bundled::find("wuji").unwrap().load().unwrap();
    let mut w = SimWorld::new(hand, WorldConfig::default()).unwrap();
    let obj = w.add_object(ObjectKind::Mango, 0.0, 0.05);
    let mut scene = Scene::default();
    w.scene(&mut scene);
    let config = CameraConfig::scene(Some(obj));
    let k = config.intrinsics();
    let CameraMount::Fixed(cam) = config.mount else {
        panic!()
    };
    let img = renderer(k.width, k.height)
        .render(&scene, &k, &cam)
        .unwrap();
    let frame = RgbdFrame {
        t_ns: 0,
        camera: "scene".into(),
        intrinsics: k,
        camera_in_world: cam,
        rgb: img.rgb,
        depth_mm: img.depth_mm,
    };
    let t = template_crop(&frame, &w.object_bounds(obj).unwrap(), 64).unwrap();
    assert_eq!(
        (t.intrinsics.width, t.rgb.len(), t.depth_mm.len()),
        (64, 64 * 64 * 3, 64 * 64)
    );
    // The crop's centre shows the mango (orange: red > green > blue).
    let c = &t.rgb[3 * (32 * 64 + 32)..3 * (32 * 64 + 32) + 3];
    assert!(c[0] > c[1] && c[1] > c[2], "centre colour {c:?}");
    // The crop's intrinsics project the mango's centre to the crop's centre.
    let p = cam.inverse().transform_point(&Point3::from(
        w.object_pose(obj).unwrap().translation.vector,
    ));
    let u = t.intrinsics.fx * p.x / p.z + t.intrinsics.cx;
    let v = t.intrinsics.fy * p.y / p.z + t.intrinsics.cy;
    assert!(
        (u - 31.5).abs() < 6.0 && (v - 31.5).abs() < 6.0,
        "({u}, {v})"
    );
}

#[test]
fn cameras_run_on_their_own_thread_at_the_simulated_rate() {
    let hand = retarget::bundled::find("inspire").unwrap().load().unwrap();
    let mut w = SimWorld::new(hand, WorldConfig::default()).unwrap();
    let obj = w.add_object(ObjectKind::Guava, 0.0, 0.0);
    let sim = Sim::new(w, None, Some(obj));
    let mut scene_cam = SimCamera::start(&sim, CameraConfig::scene(Some(obj))).unwrap();
    let mut wrist = SimCamera::start(&sim, CameraConfig::wrist()).unwrap();
    let mut frames = Vec::new();
    let mut wrist_frames = 0;
    let mut templates = 0;
    // Advance slowly enough for the renderer to keep up: 0.3 s simulated.
    for _ in 0..30 {
        sim.advance(0.01);
        std::thread::sleep(std::time::Duration::from_millis(40));
        if let Some(f) = scene_cam.poll().unwrap() {
            frames.push(f.t_ns);
        }
        wrist_frames += usize::from(wrist.poll().unwrap().is_some());
        templates += usize::from(scene_cam.poll_template().unwrap().is_some());
    }
    assert!(frames.len() >= 5, "{} scene frames", frames.len());
    assert!(
        frames.windows(2).all(|p| p[1] > p[0]),
        "capture times increase: {frames:?}"
    );
    assert!(wrist_frames >= 5 && templates >= 5);
    assert_eq!(scene_cam.intrinsics().width, 320);
}

#[test]
fn no_adapter_is_a_clear_error() {
    let e = Renderer::with_backends(320, 240, wgpu_backends_none()).unwrap_err();
    assert!(e.to_string().contains("no graphics adapter"), "{e}");
}

fn wgpu_backends_none() -> devices::sim::render::Backends {
    devices::sim::render::Backends::empty()
}
