//! Simulated RGB-D cameras: a fixed scene camera and a wrist camera that
//! moves with the hand, each rendering on its own thread at its own rate
//! (never on the control tick), plus the object-template crop stream.
//!
//! A camera thread waits for the simulated clock to reach its next frame
//! time, copies the scene under the world's lock (microseconds), releases it
//! and renders. Headless runs faster than real time get fewer frames per
//! simulated second when rendering cannot keep up; each frame carries the
//! simulated capture time it shows.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use retarget::rng::Rng;

use super::handles::Sim;
use super::render::{Renderer, RgbdImage, Scene};
use crate::error::{DeviceError, Result};
use crate::traits::RgbdCamera;
use crate::types::{Intrinsics, RgbdFrame, TimeNs};

/// Where a camera is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CameraMount {
    /// Fixed in the world (optical frame in the world).
    Fixed(Isometry3<f64>),
    /// On the hand's root link (optical frame in the root frame).
    Wrist(Isometry3<f64>),
}

/// Depth-sensor artefacts, seeded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthNoise {
    /// Share of pixels with no return.
    pub hole_probability: f64,
    /// σ of the depth error at 1 m, mm; grows with z² like a stereo sensor.
    pub sigma_at_1m_mm: f64,
}

impl Default for DepthNoise {
    fn default() -> Self {
        Self {
            hole_probability: 0.01,
            sigma_at_1m_mm: 2.0,
        }
    }
}

/// One camera's configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraConfig {
    pub name: String,
    pub width: u32,
    pub height: u32,
    pub horizontal_fov_rad: f64,
    pub rate_hz: f64,
    pub mount: CameraMount,
    pub depth_noise: Option<DepthNoise>,
    /// Also crop a `size × size` template around this object's projected
    /// bounding box (object index in the world).
    pub template: Option<(usize, u32)>,
    pub seed: u64,
}

/// The optical frame (x right, y down, z forward) of a camera at `eye`
/// looking at `target`, with `up` roughly up in the image.
pub fn look_at(eye: &Vector3<f64>, target: &Vector3<f64>, up: &Vector3<f64>) -> Isometry3<f64> {
    let z = (target - eye).normalize();
    let mut x = z.cross(up);
    if x.norm() < 1e-9 {
        x = z.cross(&Vector3::x());
    }
    let x = x.normalize();
    let y = z.cross(&x);
    let m = Matrix3::from_columns(&[x, y, z]);
    Isometry3::from_parts(
        Translation3::from(*eye),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m)),
    )
}

impl CameraConfig {
    /// The paper's 240 × 320 scene camera, across the table from the arm
    /// looking down at the workspace, 30 Hz.
    pub fn scene(template_object: Option<usize>) -> Self {
        Self {
            name: "scene".into(),
            width: 320,
            height: 240,
            horizontal_fov_rad: 70f64.to_radians(),
            rate_hz: 30.0,
            mount: CameraMount::Fixed(look_at(
                &Vector3::new(0.45, -0.4, 0.55),
                &Vector3::new(0.0, 0.05, 0.02),
                &Vector3::z(),
            )),
            depth_noise: Some(DepthNoise::default()),
            template: template_object.map(|o| (o, 96)),
            seed: 11,
        }
    }

    /// A wrist camera under the wrist on the palm side, looking along the
    /// fingers at what the hand is about to grasp.
    pub fn wrist() -> Self {
        Self {
            name: "wrist".into(),
            width: 320,
            height: 240,
            horizontal_fov_rad: 90f64.to_radians(),
            rate_hz: 30.0,
            mount: CameraMount::Wrist(look_at(
                &Vector3::new(0.04, 0.0, -0.02),
                &Vector3::new(0.09, 0.0, 0.15),
                &(-Vector3::x()),
            )),
            depth_noise: Some(DepthNoise::default()),
            template: None,
            seed: 12,
        }
    }

    pub fn intrinsics(&self) -> Intrinsics {
        Intrinsics::from_fov(self.width, self.height, self.horizontal_fov_rad)
    }
}

/// Adds seeded holes and z²-scaled noise to a depth image (mm).
pub fn add_depth_noise(depth_mm: &mut [u16], noise: &DepthNoise, rng: &mut Rng) {
    for d in depth_mm.iter_mut() {
        if *d == 0 {
            continue;
        }
        if rng.uniform() < noise.hole_probability {
            *d = 0;
            continue;
        }
        let z_m = f64::from(*d) * 1e-3;
        let noisy = f64::from(*d) + noise.sigma_at_1m_mm * z_m * z_m * rng.normal();
        *d = noisy.round().clamp(1.0, 65535.0) as u16;
    }
}

/// The template crop: a square around the object's projected bounding box
/// (1.2× its larger side), resampled to `size × size` (nearest), with the
/// crop's intrinsics. `None` when the object is behind the camera or out of
/// view.
pub fn template_crop(
    frame: &RgbdFrame,
    bounds_in_world: &(Vector3<f64>, Vector3<f64>),
    size: u32,
) -> Option<RgbdFrame> {
    let k = &frame.intrinsics;
    let world_to_cam = frame.camera_in_world.inverse();
    let (lo, hi) = bounds_in_world;
    let (mut u0, mut v0, mut u1, mut v1) = (
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    );
    for i in 0..8 {
        let p = Vector3::new(
            if i & 1 == 0 { lo.x } else { hi.x },
            if i & 2 == 0 { lo.y } else { hi.y },
            if i & 4 == 0 { lo.z } else { hi.z },
        );
        let c = world_to_cam.transform_point(&Point3::from(p));
        if c.z <= 0.01 {
            return None;
        }
        let (u, v) = (k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy);
        u0 = u0.min(u);
        v0 = v0.min(v);
        u1 = u1.max(u);
        v1 = v1.max(v);
    }
    let (w, h) = (f64::from(k.width), f64::from(k.height));
    if u1 < 0.0 || v1 < 0.0 || u0 >= w || v0 >= h {
        return None;
    }
    let side = (1.2 * (u1 - u0).max(v1 - v0)).max(8.0);
    let (cu, cv) = (0.5 * (u0 + u1), 0.5 * (v0 + v1));
    let (x0, y0) = (cu - 0.5 * side, cv - 0.5 * side);
    let scale = f64::from(size) / side;
    let n = size as usize;
    let mut rgb = vec![0u8; n * n * 3];
    let mut depth_mm = vec![0u16; n * n];
    for j in 0..n {
        for i in 0..n {
            let u = (x0 + (i as f64 + 0.5) / scale).floor();
            let v = (y0 + (j as f64 + 0.5) / scale).floor();
            if u < 0.0 || v < 0.0 || u >= w || v >= h {
                continue;
            }
            let src = v as usize * k.width as usize + u as usize;
            rgb[3 * (j * n + i)..3 * (j * n + i) + 3]
                .copy_from_slice(&frame.rgb[3 * src..3 * src + 3]);
            depth_mm[j * n + i] = frame.depth_mm[src];
        }
    }
    Some(RgbdFrame {
        t_ns: frame.t_ns,
        camera: format!("{}/template", frame.camera),
        intrinsics: Intrinsics {
            width: size,
            height: size,
            fx: k.fx * scale,
            fy: k.fy * scale,
            cx: (k.cx + 0.5 - x0) * scale - 0.5,
            cy: (k.cy + 0.5 - y0) * scale - 0.5,
        },
        camera_in_world: frame.camera_in_world,
        rgb,
        depth_mm,
    })
}

#[derive(Debug, Default)]
struct Latest {
    frame: Option<RgbdFrame>,
    template: Option<RgbdFrame>,
    sequence: u64,
    error: Option<String>,
}

/// A simulated RGB-D camera rendering on its own thread.
#[derive(Debug)]
pub struct SimCamera {
    name: String,
    intrinsics: Intrinsics,
    latest: Arc<Mutex<Latest>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    seen: u64,
    template_seen: u64,
}

fn lock(l: &Mutex<Latest>) -> std::sync::MutexGuard<'_, Latest> {
    l.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Renders one frame of `sim` now (no thread): scene snapshot, render,
/// noise, template.
pub fn render_now(
    sim: &Sim,
    renderer: &mut Renderer,
    config: &CameraConfig,
    scene: &mut Scene,
    rng: &mut Rng,
) -> Result<(RgbdFrame, Option<RgbdFrame>)> {
    let (t_ns, camera_in_world, bounds) = sim.with_world(|w| {
        w.scene(scene);
        let cam = match config.mount {
            CameraMount::Fixed(p) => p,
            CameraMount::Wrist(p) => w.root_in_world() * p,
        };
        let bounds = config.template.and_then(|(o, _)| w.object_bounds(o));
        (w.time_ns(), cam, bounds)
    });
    let k = config.intrinsics();
    let RgbdImage {
        rgb, mut depth_mm, ..
    } = renderer.render(scene, &k, &camera_in_world)?;
    if let Some(noise) = &config.depth_noise {
        add_depth_noise(&mut depth_mm, noise, rng);
    }
    let frame = RgbdFrame {
        t_ns,
        camera: config.name.clone(),
        intrinsics: k,
        camera_in_world,
        rgb,
        depth_mm,
    };
    let template = match (config.template, bounds) {
        (Some((_, size)), Some(b)) => template_crop(&frame, &b, size),
        _ => None,
    };
    Ok((frame, template))
}

impl SimCamera {
    /// Starts a camera on `sim`. Fails with a clear error when no graphics
    /// adapter can be created; the rest of the world is unaffected.
    pub fn start(sim: &Sim, config: CameraConfig) -> Result<Self> {
        if !(config.rate_hz.is_finite() && config.rate_hz > 0.0 && config.rate_hz <= 240.0) {
            return Err(DeviceError::Config {
                what: format!("camera {}", config.name),
                reason: format!("rate {} Hz must be in (0, 240]", config.rate_hz),
            });
        }
        let mut renderer = Renderer::new(config.width, config.height)?;
        let latest = Arc::new(Mutex::new(Latest::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let (l, s, sim) = (latest.clone(), stop.clone(), sim.clone());
        let name = config.name.clone();
        let intrinsics = config.intrinsics();
        let thread = std::thread::Builder::new()
            .name(format!("camera {name}"))
            .spawn(move || {
                let period_ns = (1e9 / config.rate_hz).round() as TimeNs;
                let mut next: TimeNs = 0;
                let mut scene = Scene::default();
                let mut rng = Rng::new(config.seed);
                while !s.load(Ordering::Relaxed) {
                    let now = sim.time_ns();
                    if now < next {
                        std::thread::sleep(Duration::from_millis(1));
                        continue;
                    }
                    match render_now(&sim, &mut renderer, &config, &mut scene, &mut rng) {
                        Ok((frame, template)) => {
                            next = frame.t_ns - frame.t_ns % period_ns + period_ns;
                            let mut g = lock(&l);
                            g.frame = Some(frame);
                            if template.is_some() {
                                g.template = template;
                            }
                            g.sequence += 1;
                        }
                        Err(e) => {
                            lock(&l).error = Some(e.to_string());
                            break;
                        }
                    }
                }
            })
            .map_err(|e| DeviceError::Io {
                device: format!("camera {}", intrinsics.width),
                source: e,
            })?;
        Ok(Self {
            name,
            intrinsics,
            latest,
            stop,
            thread: Some(thread),
            seen: 0,
            template_seen: 0,
        })
    }

    /// The newest object-template crop, if a new one arrived.
    pub fn poll_template(&mut self) -> Result<Option<RgbdFrame>> {
        let g = lock(&self.latest);
        if g.sequence == self.template_seen {
            return Ok(None);
        }
        self.template_seen = g.sequence;
        Ok(g.template.clone())
    }
}

impl RgbdCamera for SimCamera {
    fn name(&self) -> &str {
        &self.name
    }

    fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    fn poll(&mut self) -> Result<Option<RgbdFrame>> {
        let g = lock(&self.latest);
        if let Some(e) = &g.error {
            return Err(DeviceError::Unavailable {
                device: format!("camera {}", self.name),
                reason: e.clone(),
            });
        }
        if g.sequence == self.seen {
            return Ok(None);
        }
        self.seen = g.sequence;
        Ok(g.frame.clone())
    }
}

impl Drop for SimCamera {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A simulated camera that renders on the caller's thread when a frame is
/// due at the world's current time: for headless runs where the world runs
/// faster than real time and every frame must be there (a threaded
/// [`SimCamera`] renders at wall speed and skips frames the world outran).
#[derive(Debug)]
pub struct SyncSimCamera {
    sim: Sim,
    config: CameraConfig,
    renderer: Renderer,
    scene: Scene,
    rng: Rng,
    next_ns: TimeNs,
}

impl SyncSimCamera {
    pub fn new(sim: &Sim, config: CameraConfig) -> Result<Self> {
        if !(config.rate_hz.is_finite() && config.rate_hz > 0.0 && config.rate_hz <= 240.0) {
            return Err(DeviceError::Config {
                what: format!("camera {}", config.name),
                reason: format!("rate {} Hz must be in (0, 240]", config.rate_hz),
            });
        }
        Ok(Self {
            sim: sim.clone(),
            renderer: Renderer::new(config.width, config.height)?,
            scene: Scene::default(),
            rng: Rng::new(config.seed),
            next_ns: 0,
            config,
        })
    }
}

impl RgbdCamera for SyncSimCamera {
    fn name(&self) -> &str {
        &self.config.name
    }

    fn intrinsics(&self) -> Intrinsics {
        self.config.intrinsics()
    }

    fn poll(&mut self) -> Result<Option<RgbdFrame>> {
        if self.sim.time_ns() < self.next_ns {
            return Ok(None);
        }
        let (frame, _) = render_now(
            &self.sim,
            &mut self.renderer,
            &self.config,
            &mut self.scene,
            &mut self.rng,
        )?;
        let period_ns = (1e9 / self.config.rate_hz).round() as TimeNs;
        self.next_ns = frame.t_ns - frame.t_ns % period_ns + period_ns;
        Ok(Some(frame))
    }
}
