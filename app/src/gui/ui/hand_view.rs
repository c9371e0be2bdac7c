//! The 3-D view of the hand: collision primitives drawn with a perspective
//! camera that orbits (drag) and zooms (scroll); double-click resets.

use egui::{Color32, Pos2, Sense, Shape, Stroke, Ui, Vec2};
use nalgebra::Vector3;
use retarget::model::Shape as Geometry;
use retarget::{FingerName, Transform3};

use super::UiCommand;
use crate::gui::scene::HandScene;

/// Persisted view state (not a runtime handle).
#[derive(Clone, Debug, PartialEq)]
pub struct OrbitCamera {
    pub yaw_rad: f64,
    pub pitch_rad: f64,
    pub distance_m: f64,
    /// Look-at point in the hand's root frame.
    pub target_in_root: Vector3<f64>,
}

impl Default for OrbitCamera {
    fn default() -> Self {
        Self {
            yaw_rad: 0.6,
            pitch_rad: 0.35,
            distance_m: 0.42,
            target_in_root: Vector3::new(0.0, 0.0, 0.09),
        }
    }
}

pub(crate) struct Projector {
    eye: Vector3<f64>,
    right: Vector3<f64>,
    up: Vector3<f64>,
    forward: Vector3<f64>,
    center: Pos2,
    focal_px: f64,
}

impl Projector {
    pub(crate) fn new(cam: &OrbitCamera, rect: egui::Rect) -> Self {
        let (sy, cy) = cam.yaw_rad.sin_cos();
        let (sp, cp) = cam.pitch_rad.sin_cos();
        let eye = cam.target_in_root + cam.distance_m * Vector3::new(cp * cy, cp * sy, sp);
        let forward = (cam.target_in_root - eye).normalize();
        let right = forward.cross(&Vector3::z()).normalize();
        let up = right.cross(&forward);
        Self {
            eye,
            right,
            up,
            forward,
            center: rect.center(),
            focal_px: f64::from(rect.width().min(rect.height())) * 1.4,
        }
    }

    /// Screen position and depth (m); `None` behind the camera.
    pub(crate) fn project(&self, p: &Vector3<f64>) -> Option<(Pos2, f64)> {
        let v = p - self.eye;
        let z = v.dot(&self.forward);
        if z < 1e-3 {
            return None;
        }
        let x = v.dot(&self.right) / z * self.focal_px;
        let y = v.dot(&self.up) / z * self.focal_px;
        Some((self.center + Vec2::new(x as f32, -y as f32), z))
    }
}

/// Drag orbits (when `drag_orbits`), scroll zooms inside `zoom_m`,
/// double-click resets to `reset`.
pub(crate) fn orbit(
    ui: &Ui,
    response: &egui::Response,
    camera: &mut OrbitCamera,
    drag_orbits: bool,
    reset: OrbitCamera,
    zoom_m: (f64, f64),
) {
    if drag_orbits && response.dragged() {
        let d = response.drag_delta();
        camera.yaw_rad -= f64::from(d.x) * 0.01;
        camera.pitch_rad = (camera.pitch_rad + f64::from(d.y) * 0.01).clamp(-1.5, 1.5);
    }
    if response.hovered() {
        let scroll = ui.input(|i| i.smooth_scroll_delta.y);
        camera.distance_m =
            (camera.distance_m * (-f64::from(scroll) * 0.002).exp()).clamp(zoom_m.0, zoom_m.1);
    }
    if response.double_clicked() {
        *camera = reset;
    }
}

/// Which finger owns each link (for colour); `None` for the palm.
pub(crate) fn link_owners(hand: &retarget::Hand) -> Vec<Option<FingerName>> {
    let m = &hand.model;
    let mut owner = vec![None; m.links.len()];
    for f in &hand.fingers {
        let mut l = f.tip_link;
        loop {
            owner[l] = Some(f.name);
            if l == f.base_link {
                break;
            }
            match m.links[l].parent_link {
                Some(p) if p != hand.palm_link => l = p,
                _ => break,
            }
        }
    }
    owner
}

pub(crate) fn finger_color(name: Option<FingerName>) -> Color32 {
    match name {
        Some(FingerName::Thumb) => Color32::from_rgb(230, 120, 80),
        Some(FingerName::Index) => Color32::from_rgb(90, 170, 230),
        Some(FingerName::Middle) => Color32::from_rgb(120, 200, 120),
        Some(FingerName::Ring) => Color32::from_rgb(200, 170, 90),
        Some(FingerName::Pinky) => Color32::from_rgb(190, 120, 200),
        None => Color32::from_rgb(150, 150, 160),
    }
}

fn shade(c: Color32, k: f64) -> Color32 {
    let k = k.clamp(0.25, 1.0) as f32;
    Color32::from_rgb(
        (f32::from(c.r()) * k) as u8,
        (f32::from(c.g()) * k) as u8,
        (f32::from(c.b()) * k) as u8,
    )
}

pub fn show(ui: &mut Ui, scene: &HandScene, camera: &mut OrbitCamera) -> Vec<UiCommand> {
    let (rect, response) = ui.allocate_exact_size(ui.available_size(), Sense::click_and_drag());
    orbit(
        ui,
        &response,
        camera,
        true,
        OrbitCamera::default(),
        (0.1, 3.0),
    );
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 0.0, Color32::from_rgb(28, 30, 36));
    let proj = Projector::new(camera, rect);
    let light = Vector3::new(0.4, 0.3, 0.85).normalize();
    let m = &scene.hand.model;

    let owner = link_owners(&scene.hand);

    let mut shapes: Vec<(f64, Shape)> = Vec::new();
    // Ground grid under the wrist, for orientation.
    let grid = Color32::from_rgb(50, 54, 62);
    for i in -4..=4 {
        let t = f64::from(i) * 0.025;
        for (a, b) in [
            (Vector3::new(t, -0.1, 0.0), Vector3::new(t, 0.1, 0.0)),
            (Vector3::new(-0.1, t, 0.0), Vector3::new(0.1, t, 0.0)),
        ] {
            if let (Some((pa, _)), Some((pb, _))) = (proj.project(&a), proj.project(&b)) {
                painter.line_segment([pa, pb], Stroke::new(1.0, grid));
            }
        }
    }
    for (li, link) in m.links.iter().enumerate() {
        let root_from_link = &scene.poses.root_from_link[li];
        let color = finger_color(owner[li]);
        let mut drew = false;
        for c in &link.collisions {
            let t = root_from_link.compose(&c.link_from_shape);
            drew |= push_geometry(&mut shapes, &proj, &t, &c.shape, color, &light);
        }
        // Skeleton for links without primitives (vendor files with meshes only).
        if !drew && let Some(p) = link.parent_link {
            let a = scene.poses.root_from_link[p].translation;
            let b = root_from_link.translation;
            if let (Some((pa, da)), Some((pb, db))) = (proj.project(&a), proj.project(&b)) {
                let w = (0.012 * proj.focal_px / (0.5 * (da + db))) as f32;
                shapes.push((
                    0.5 * (da + db),
                    Shape::line_segment([pa, pb], Stroke::new(w.max(1.0), color)),
                ));
            }
        }
    }
    // Fingertips.
    for f in &scene.hand.fingers {
        let tip = scene
            .poses
            .point_in_root(f.tip_link, &Vector3::from(f.tip_in_link));
        if let Some((p, d)) = proj.project(&tip) {
            shapes.push((d - 0.02, Shape::circle_filled(p, 4.0, Color32::WHITE)));
        }
    }
    shapes.sort_by(|a, b| b.0.total_cmp(&a.0));
    painter.extend(shapes.into_iter().map(|(_, s)| s));
    painter.text(
        rect.left_top() + Vec2::new(8.0, 8.0),
        egui::Align2::LEFT_TOP,
        format!(
            "{} — drag to orbit, scroll to zoom, double-click to reset",
            scene.hand_name
        ),
        egui::FontId::proportional(13.0),
        Color32::from_gray(200),
    );
    Vec::new()
}

pub(crate) fn push_geometry(
    out: &mut Vec<(f64, Shape)>,
    proj: &Projector,
    root_from_shape: &Transform3,
    geometry: &Geometry,
    color: Color32,
    light: &Vector3<f64>,
) -> bool {
    match geometry {
        Geometry::Capsule { radius_m, length_m } | Geometry::Cylinder { radius_m, length_m } => {
            let half = Vector3::new(0.0, 0.0, 0.5 * length_m);
            let a = root_from_shape.transform_point(&(-half));
            let b = root_from_shape.transform_point(&half);
            let (Some((pa, da)), Some((pb, db))) = (proj.project(&a), proj.project(&b)) else {
                return true;
            };
            let depth = 0.5 * (da + db);
            let w = (2.0 * radius_m * proj.focal_px / depth) as f32;
            let axis = (b - a).normalize();
            let k = 0.55 + 0.45 * (1.0 - axis.dot(light).powi(2)).sqrt();
            let c = shade(color, k);
            out.push((depth, Shape::line_segment([pa, pb], Stroke::new(w, c))));
            out.push((depth, Shape::circle_filled(pa, w / 2.0, c)));
            out.push((depth, Shape::circle_filled(pb, w / 2.0, c)));
            true
        }
        Geometry::Sphere { radius_m } => {
            let c0 = root_from_shape.translation;
            if let Some((p, d)) = proj.project(&c0) {
                out.push((
                    d,
                    Shape::circle_filled(p, (radius_m * proj.focal_px / d) as f32, color),
                ));
            }
            true
        }
        Geometry::Box { size_m } => {
            let h = size_m * 0.5;
            // Six faces as (normal axis, sign).
            for axis in 0..3 {
                for sign in [-1.0, 1.0] {
                    let mut n = Vector3::zeros();
                    n[axis] = sign;
                    let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
                    let corners: Vec<Vector3<f64>> =
                        [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
                            .iter()
                            .map(|&(a, b)| {
                                let mut p = Vector3::zeros();
                                p[axis] = sign * h[axis];
                                p[u] = a * h[u];
                                p[v] = b * h[v];
                                root_from_shape.transform_point(&p)
                            })
                            .collect();
                    let n_root = root_from_shape.transform_vector(&n);
                    let center = corners.iter().sum::<Vector3<f64>>() / 4.0;
                    if n_root.dot(&(center - proj.eye)) >= 0.0 {
                        continue; // back face
                    }
                    let pts: Option<Vec<(Pos2, f64)>> =
                        corners.iter().map(|c| proj.project(c)).collect();
                    let Some(pts) = pts else { continue };
                    // Faces seen edge-on or a few pixels big are skipped:
                    // near-degenerate polygons make feathering spikes.
                    let area = polygon_area(&pts);
                    if area < 4.0 {
                        continue;
                    }
                    let depth = pts.iter().map(|p| p.1).sum::<f64>() / 4.0;
                    let c = shade(color, 0.45 + 0.55 * n_root.dot(light).abs());
                    out.push((
                        depth,
                        Shape::convex_polygon(
                            pts.iter().map(|p| p.0).collect(),
                            c,
                            Stroke::new(0.5, shade(c, 0.7)),
                        ),
                    ));
                }
            }
            true
        }
        Geometry::Mesh { .. } => false,
    }
}

fn polygon_area(pts: &[(Pos2, f64)]) -> f32 {
    let mut twice = 0.0;
    for i in 0..pts.len() {
        let (a, b) = (pts[i].0, pts[(i + 1) % pts.len()].0);
        twice += a.x * b.y - b.x * a.y;
    }
    (twice * 0.5).abs()
}
