//! Demonstrations in memory, as the trainer reads them: per session tick the
//! state and the action, per image stream its frames (already resized) and
//! which frame was the latest at each tick; the normalisation statistics.

use serde::{Deserialize, Serialize};

use super::config::{PolicyConfig, whole_frame};
use super::error::{PolicyError, Result};
use super::spec::{ACTION_DIM, N_STREAMS, STEP_DIM, Stream};

/// An image of one stream: 8-bit RGB or depth in millimetres (0 = no
/// return), row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: usize,
    pub height: usize,
    pub pixels: Pixels,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Pixels {
    Rgb8(Vec<u8>),
    DepthMm(Vec<u16>),
}

impl Image {
    pub fn rgb8(width: usize, height: usize, data: Vec<u8>) -> Result<Self> {
        if data.len() != width * height * 3 || width == 0 || height == 0 {
            return Err(PolicyError::Observation(format!(
                "an RGB image of {width}×{height} needs {} bytes, got {}",
                width * height * 3,
                data.len()
            )));
        }
        Ok(Self {
            width,
            height,
            pixels: Pixels::Rgb8(data),
        })
    }

    pub fn depth_mm(width: usize, height: usize, data: Vec<u16>) -> Result<Self> {
        if data.len() != width * height || width == 0 || height == 0 {
            return Err(PolicyError::Observation(format!(
                "a depth image of {width}×{height} needs {} values, got {}",
                width * height,
                data.len()
            )));
        }
        Ok(Self {
            width,
            height,
            pixels: Pixels::DepthMm(data),
        })
    }

    pub fn is_depth(&self) -> bool {
        matches!(self.pixels, Pixels::DepthMm(_))
    }

    /// Resized to `width × height`: colour by area averaging (box filter
    /// over the source pixels each target pixel covers, bilinear when
    /// enlarging), depth by the nearest source pixel so that edges never
    /// average a surface with "no return".
    pub fn resized(&self, width: usize, height: usize) -> Image {
        if width == self.width && height == self.height {
            return self.clone();
        }
        let sx = self.width as f64 / width as f64;
        let sy = self.height as f64 / height as f64;
        match &self.pixels {
            Pixels::DepthMm(src) => {
                let mut out = vec![0u16; width * height];
                for j in 0..height {
                    let y = (((j as f64 + 0.5) * sy) as usize).min(self.height - 1);
                    for i in 0..width {
                        let x = (((i as f64 + 0.5) * sx) as usize).min(self.width - 1);
                        out[j * width + i] = src[y * self.width + x];
                    }
                }
                Image {
                    width,
                    height,
                    pixels: Pixels::DepthMm(out),
                }
            }
            Pixels::Rgb8(src) => {
                let mut out = vec![0u8; width * height * 3];
                for j in 0..height {
                    let (y0, y1) = span(j, sy, self.height);
                    for i in 0..width {
                        let (x0, x1) = span(i, sx, self.width);
                        let mut acc = [0u32; 3];
                        for y in y0..y1 {
                            for x in x0..x1 {
                                let p = 3 * (y * self.width + x);
                                for c in 0..3 {
                                    acc[c] += u32::from(src[p + c]);
                                }
                            }
                        }
                        let n = ((y1 - y0) * (x1 - x0)).max(1) as u32;
                        for c in 0..3 {
                            out[3 * (j * width + i) + c] = ((acc[c] + n / 2) / n) as u8;
                        }
                    }
                }
                Image {
                    width,
                    height,
                    pixels: Pixels::Rgb8(out),
                }
            }
        }
    }

    /// Writes `channels × h × w` network inputs of the window at (x0, y0):
    /// colour as ImageNet-normalised RGB, depth clipped to `depth_max_m`
    /// and mapped to [−1, 1].
    pub fn write_input(
        &self,
        x0: usize,
        y0: usize,
        w: usize,
        h: usize,
        depth_max_m: f32,
        out: &mut [f32],
    ) {
        const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
        const STD: [f32; 3] = [0.229, 0.224, 0.225];
        match &self.pixels {
            Pixels::Rgb8(src) => {
                for c in 0..3 {
                    for y in 0..h {
                        for x in 0..w {
                            let p = 3 * ((y0 + y) * self.width + x0 + x) + c;
                            out[(c * h + y) * w + x] =
                                (f32::from(src[p]) / 255.0 - MEAN[c]) / STD[c];
                        }
                    }
                }
            }
            Pixels::DepthMm(src) => {
                for y in 0..h {
                    for x in 0..w {
                        let d_m = f32::from(src[(y0 + y) * self.width + x0 + x]) / 1000.0;
                        out[y * w + x] = 2.0 * (d_m.min(depth_max_m) / depth_max_m) - 1.0;
                    }
                }
            }
        }
    }
}

/// The window of `img` a fractional region `[x0, y0, w, h]` covers (at
/// least one pixel).
fn region(img: &Image, roi: [f32; 4]) -> Image {
    let px = |f: f32, n: usize| ((f64::from(f) * n as f64).round() as usize).min(n);
    let (x0, y0) = (
        px(roi[0], img.width).min(img.width - 1),
        px(roi[1], img.height).min(img.height - 1),
    );
    let w = px(roi[2], img.width).clamp(1, img.width - x0);
    let h = px(roi[3], img.height).clamp(1, img.height - y0);
    if (x0, y0, w, h) == (0, 0, img.width, img.height) {
        return img.clone();
    }
    let rows = (y0..y0 + h).map(|y| y * img.width + x0);
    let pixels = match &img.pixels {
        Pixels::Rgb8(src) => Pixels::Rgb8(
            rows.flat_map(|r| src[3 * r..3 * (r + w)].iter().copied())
                .collect(),
        ),
        Pixels::DepthMm(src) => {
            Pixels::DepthMm(rows.flat_map(|r| src[r..r + w].iter().copied()).collect())
        }
    };
    Image {
        width: w,
        height: h,
        pixels,
    }
}

/// A camera frame as the policy stores it, the one preparation training
/// and inference share: the scene camera's streams cut to
/// [`PolicyConfig::scene_roi`], then every stream resized (cameras to
/// `resize_w × resize_h`, the template to `template_size²`).
pub fn stream_frame(cfg: &PolicyConfig, s: Stream, img: &Image) -> Image {
    match s {
        Stream::Template => img.resized(cfg.template_size, cfg.template_size),
        Stream::SceneRgb | Stream::SceneDepth if cfg.scene_roi != whole_frame() => {
            region(img, cfg.scene_roi).resized(cfg.resize_w, cfg.resize_h)
        }
        _ => img.resized(cfg.resize_w, cfg.resize_h),
    }
}

/// The source rows (or columns) target pixel `i` covers at scale `s`.
fn span(i: usize, s: f64, n: usize) -> (usize, usize) {
    let a = ((i as f64 * s).floor() as usize).min(n - 1);
    let b = (((i + 1) as f64 * s).ceil() as usize).clamp(a + 1, n);
    (a, b)
}

/// No frame of a stream yet at a tick.
pub const NO_FRAME: u32 = u32::MAX;

/// One demonstration: `states[t]` and `actions[t]` per session tick,
/// `frames[s]` the frames of stream `s` (resized for the config) and
/// `frame_at[s][t]` the latest of them at tick t ([`NO_FRAME`] before the
/// first).
#[derive(Clone, Debug, Default)]
pub struct Demo {
    /// The episode's id (its file name), stored in the checkpoint.
    pub id: String,
    pub hand: String,
    pub states: Vec<[f32; STEP_DIM]>,
    pub actions: Vec<[f32; ACTION_DIM]>,
    pub frames: [Vec<Image>; N_STREAMS],
    pub frame_at: [Vec<u32>; N_STREAMS],
}

impl Demo {
    pub fn len(&self) -> usize {
        self.states.len()
    }

    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }

    /// A demonstration of random images and smooth states and actions at
    /// the sizes `cfg` needs, for benchmarks and tests (nothing to learn).
    pub fn synthetic(cfg: &super::config::PolicyConfig, id: &str, ticks: usize, seed: u64) -> Self {
        let mut rng = retarget::rng::Rng::new(seed);
        let mut d = Demo {
            id: id.into(),
            hand: "inspire".into(),
            ..Demo::default()
        };
        for t in 0..ticks {
            let x = t as f32 / ticks.max(1) as f32;
            d.states
                .push(std::array::from_fn(|i| (x * (i as f32 + 1.0)).sin()));
            d.actions
                .push(std::array::from_fn(|i| (x * (i as f32 + 2.0)).cos()));
        }
        for (s_idx, s) in super::spec::Stream::ALL.iter().enumerate() {
            let (w, h) = if *s == super::spec::Stream::Template {
                (cfg.template_size, cfg.template_size)
            } else {
                (cfg.resize_w, cfg.resize_h)
            };
            for _ in 0..ticks {
                let img = if s.is_depth() {
                    Image {
                        width: w,
                        height: h,
                        pixels: Pixels::DepthMm(
                            (0..w * h)
                                .map(|_| (rng.uniform() * 1500.0) as u16)
                                .collect(),
                        ),
                    }
                } else {
                    Image {
                        width: w,
                        height: h,
                        pixels: Pixels::Rgb8(
                            (0..w * h * 3)
                                .map(|_| (rng.uniform() * 255.0) as u8)
                                .collect(),
                        ),
                    }
                };
                d.frames[s_idx].push(img);
            }
            d.frame_at[s_idx] = (0..ticks as u32).collect();
        }
        d
    }

    /// Every array the same length, every value finite, every frame index
    /// in range.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(PolicyError::Dataset(format!("{}: {m}", self.id)));
        if self.states.len() < 2 {
            return bad(format!(
                "{} ticks; a demonstration needs at least 2",
                self.states.len()
            ));
        }
        if self.actions.len() != self.states.len() {
            return bad(format!(
                "{} states but {} actions",
                self.states.len(),
                self.actions.len()
            ));
        }
        if let Some(t) = self
            .states
            .iter()
            .position(|s| s.iter().any(|v| !v.is_finite()))
        {
            return bad(format!("a non-finite state at tick {t}"));
        }
        if let Some(t) = self
            .actions
            .iter()
            .position(|a| a.iter().any(|v| !v.is_finite()))
        {
            return bad(format!("a non-finite action at tick {t}"));
        }
        for s in 0..N_STREAMS {
            if self.frame_at[s].len() != self.states.len() {
                return bad(format!(
                    "stream {s}: {} frame indexes for {} ticks",
                    self.frame_at[s].len(),
                    self.states.len()
                ));
            }
            if self.frame_at[s]
                .iter()
                .any(|&i| i != NO_FRAME && i as usize >= self.frames[s].len())
            {
                return bad(format!(
                    "stream {s}: a frame index past its {} frames",
                    self.frames[s].len()
                ));
            }
        }
        Ok(())
    }
}

/// Per-dimension min/max mapping to [−1, 1].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MinMax {
    pub min: Vec<f32>,
    pub max: Vec<f32>,
}

impl MinMax {
    pub fn fit<'a>(dim: usize, rows: impl Iterator<Item = &'a [f32]>) -> Self {
        let mut min = vec![f32::INFINITY; dim];
        let mut max = vec![f32::NEG_INFINITY; dim];
        for r in rows {
            for ((lo, hi), v) in min.iter_mut().zip(max.iter_mut()).zip(r) {
                *lo = lo.min(*v);
                *hi = hi.max(*v);
            }
        }
        for (lo, hi) in min.iter_mut().zip(max.iter_mut()) {
            if !lo.is_finite() || !hi.is_finite() {
                (*lo, *hi) = (0.0, 0.0);
            }
        }
        Self { min, max }
    }

    pub fn dim(&self) -> usize {
        self.min.len()
    }

    /// To [−1, 1]; a dimension with no range maps to 0.
    pub fn normalize(&self, x: &[f32], out: &mut [f32]) {
        for i in 0..x.len().min(out.len()) {
            let r = self.max[i] - self.min[i];
            out[i] = if r < 1e-6 {
                0.0
            } else {
                2.0 * (x[i] - self.min[i]) / r - 1.0
            };
        }
    }

    pub fn denormalize(&self, y: &[f32], out: &mut [f32]) {
        for i in 0..y.len().min(out.len()) {
            let r = self.max[i] - self.min[i];
            out[i] = if r < 1e-6 {
                self.min[i]
            } else {
                (y[i].clamp(-1.0, 1.0) + 1.0) * 0.5 * r + self.min[i]
            };
        }
    }
}

/// The normalisation of the state (per observation step) and the action.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normalization {
    pub state: MinMax,
    pub action: MinMax,
}

/// The training demonstrations and their statistics.
#[derive(Clone, Debug)]
pub struct PolicyDataset {
    pub demos: Vec<Demo>,
    pub norm: Normalization,
}

impl PolicyDataset {
    pub fn new(demos: Vec<Demo>) -> Result<Self> {
        if demos.is_empty() {
            return Err(PolicyError::Dataset("no demonstrations to train on".into()));
        }
        for d in &demos {
            d.validate()?;
        }
        let state = MinMax::fit(
            STEP_DIM,
            demos.iter().flat_map(|d| d.states.iter().map(|s| &s[..])),
        );
        let action = MinMax::fit(
            ACTION_DIM,
            demos.iter().flat_map(|d| d.actions.iter().map(|a| &a[..])),
        );
        Ok(Self {
            demos,
            norm: Normalization { state, action },
        })
    }

    pub fn ticks(&self) -> usize {
        self.demos.iter().map(Demo::len).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn area_resize_averages_and_depth_resize_picks() {
        let rgb: Vec<u8> = (0..4 * 2 * 3)
            .map(|i| if (i / 3) % 2 == 0 { 0 } else { 200 })
            .collect();
        let img = Image::rgb8(4, 2, rgb).unwrap().resized(2, 1);
        assert_eq!(img.pixels, Pixels::Rgb8(vec![100; 6]));
        let d = Image::depth_mm(4, 2, vec![0, 500, 0, 500, 0, 500, 0, 500])
            .unwrap()
            .resized(2, 1);
        assert!(
            matches!(d.pixels, Pixels::DepthMm(ref v) if v.iter().all(|&x| x == 0 || x == 500))
        );
        assert!(Image::rgb8(2, 2, vec![0; 5]).is_err());
    }

    #[test]
    fn the_scene_roi_cuts_the_scene_streams_only() {
        // 4 × 4 depth frame whose value is its pixel index.
        let d = Image::depth_mm(4, 4, (0..16).collect()).unwrap();
        let mut cfg = super::super::config::PolicyConfig::tiny();
        (cfg.resize_w, cfg.resize_h) = (2, 2);
        cfg.scene_roi = [0.5, 0.25, 0.5, 0.5];
        // Columns 2–3 of rows 1–2, at their own size.
        let f = stream_frame(&cfg, Stream::SceneDepth, &d);
        assert_eq!(f.pixels, Pixels::DepthMm(vec![6, 7, 10, 11]));
        // The wrist camera sees its whole frame (nearest of each 2 × 2 block).
        let w = stream_frame(&cfg, Stream::WristDepth, &d);
        assert_eq!(w.pixels, Pixels::DepthMm(vec![5, 7, 13, 15]));
        cfg.scene_roi = whole_frame();
        assert_eq!(stream_frame(&cfg, Stream::SceneDepth, &d), w);
        cfg.scene_roi = [0.6, 0.0, 0.5, 1.0];
        assert!(cfg.validate().is_err());
    }

    #[test]
    fn min_max_maps_to_unit_range_and_back() {
        let rows = [[0.0f32, 5.0, 1.0], [2.0, 5.0, -1.0]];
        let m = MinMax::fit(3, rows.iter().map(|r| &r[..]));
        let mut n = [0.0; 3];
        m.normalize(&[1.0, 5.0, 1.0], &mut n);
        assert_eq!(n, [0.0, 0.0, 1.0]);
        let mut back = [0.0; 3];
        m.denormalize(&n, &mut back);
        assert_eq!(back, [1.0, 5.0, 1.0]);
    }

    #[test]
    fn a_demo_with_nan_or_no_ticks_is_refused() {
        assert!(PolicyDataset::new(vec![]).is_err());
        let mut d = Demo {
            id: "e".into(),
            states: vec![[0.0; STEP_DIM]; 3],
            actions: vec![[0.0; ACTION_DIM]; 3],
            frame_at: std::array::from_fn(|_| vec![NO_FRAME; 3]),
            ..Demo::default()
        };
        d.validate().unwrap();
        d.actions[1][2] = f32::NAN;
        let e = d.validate().unwrap_err().to_string();
        assert!(e.contains("non-finite action at tick 1"), "{e}");
    }
}
