//! The object-template stream: a camera device that gives the template crop
//! ([`super::camera::template_crop`]) of another camera's newest frame, so
//! that the session polls, records and shows it like any camera. The crop
//! follows the object's true bounds in the simulated world (a real lab
//! would take them from a detector).

use std::sync::{Arc, Mutex};

use super::camera::template_crop;
use super::handles::Sim;
use crate::error::Result;
use crate::traits::RgbdCamera;
use crate::types::{Intrinsics, RgbdFrame};

/// The template camera's name (the recorder's topic `/camera/scene_template/…`).
pub const TEMPLATE_CAMERA: &str = "scene_template";

type Slot = Arc<Mutex<Option<RgbdFrame>>>;

/// Wraps the source camera: every frame it gives also leaves its crop for
/// the [`TemplateCamera`].
pub struct CroppingCamera {
    inner: Box<dyn RgbdCamera>,
    sim: Sim,
    object: usize,
    size: u32,
    slot: Slot,
}

/// Gives the newest crop once, like a camera gives a frame once.
pub struct TemplateCamera {
    slot: Slot,
    intrinsics: Intrinsics,
}

impl std::fmt::Debug for CroppingCamera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CroppingCamera")
            .field("camera", &self.inner.name())
            .field("object", &self.object)
            .finish()
    }
}

impl std::fmt::Debug for TemplateCamera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TemplateCamera").finish()
    }
}

/// Splits `camera` into itself and a template camera cropping `object` to
/// `size × size`. Poll the first before the second (the session polls its
/// cameras in order) so that each crop belongs to the frame just taken.
pub fn with_template(
    camera: Box<dyn RgbdCamera>,
    sim: &Sim,
    object: usize,
    size: u32,
) -> (CroppingCamera, TemplateCamera) {
    let slot: Slot = Arc::new(Mutex::new(None));
    let k = camera.intrinsics();
    let intrinsics = Intrinsics {
        width: size,
        height: size,
        fx: k.fx,
        fy: k.fy,
        cx: 0.5 * f64::from(size) - 0.5,
        cy: 0.5 * f64::from(size) - 0.5,
    };
    (
        CroppingCamera {
            inner: camera,
            sim: sim.clone(),
            object,
            size,
            slot: slot.clone(),
        },
        TemplateCamera { slot, intrinsics },
    )
}

impl RgbdCamera for CroppingCamera {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn intrinsics(&self) -> Intrinsics {
        self.inner.intrinsics()
    }

    fn poll(&mut self) -> Result<Option<RgbdFrame>> {
        let frame = self.inner.poll()?;
        if let Some(f) = &frame {
            let bounds = self.sim.with_world(|w| w.object_bounds(self.object));
            let crop = bounds
                .and_then(|b| template_crop(f, &b, self.size))
                .map(|mut c| {
                    c.camera = TEMPLATE_CAMERA.to_string();
                    c
                });
            if let Ok(mut s) = self.slot.lock() {
                *s = crop;
            }
        }
        Ok(frame)
    }
}

impl RgbdCamera for TemplateCamera {
    fn name(&self) -> &str {
        TEMPLATE_CAMERA
    }

    fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    fn poll(&mut self) -> Result<Option<RgbdFrame>> {
        Ok(self.slot.lock().ok().and_then(|mut s| s.take()))
    }
}
