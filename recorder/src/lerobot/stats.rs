//! `meta/stats.json`: per feature min, max, mean, std, count and the
//! quantiles LeRobot's normalisers read (q01, q10, q50, q90, q99).
//!
//! Computed exactly over every frame, where LeRobot samples: vectors per
//! dimension (numpy's `std` with ddof 0, quantiles with numpy's default
//! linear interpolation); colour per channel in [0, 1], from a 256-bin
//! histogram of the source pixels (exact for 8-bit values), shaped
//! (3, 1, 1) as LeRobot's image statistics are. `count` is the number of
//! frames, as LeRobot counts it for both.

use serde_json::{Value, json};

/// The quantiles LeRobot 0.4 writes (`DEFAULT_QUANTILES`).
pub const QUANTILES: [(f64, &str); 5] = [
    (0.01, "q01"),
    (0.10, "q10"),
    (0.50, "q50"),
    (0.90, "q90"),
    (0.99, "q99"),
];

/// Statistics of a `rows × width` row-major matrix, per column.
pub fn vector_stats(values: &[f64], width: usize) -> Value {
    let rows = values.len() / width.max(1);
    let mut out = serde_json::Map::new();
    let mut min = Vec::with_capacity(width);
    let mut max = Vec::with_capacity(width);
    let mut mean = Vec::with_capacity(width);
    let mut std = Vec::with_capacity(width);
    let mut qs: Vec<Vec<f64>> = vec![Vec::with_capacity(width); QUANTILES.len()];
    let mut column = Vec::with_capacity(rows);
    for d in 0..width {
        column.clear();
        column.extend((0..rows).map(|r| values[r * width + d]));
        let n = column.len().max(1) as f64;
        let m = column.iter().sum::<f64>() / n;
        let var = column.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n;
        column.sort_by(f64::total_cmp);
        min.push(column.first().copied().unwrap_or(0.0));
        max.push(column.last().copied().unwrap_or(0.0));
        mean.push(m);
        std.push(var.sqrt());
        for (q, (p, _)) in qs.iter_mut().zip(QUANTILES) {
            q.push(sorted_quantile(&column, p));
        }
    }
    out.insert("min".into(), json!(min));
    out.insert("max".into(), json!(max));
    out.insert("mean".into(), json!(mean));
    out.insert("std".into(), json!(std));
    out.insert("count".into(), json!([rows]));
    for (q, (_, key)) in qs.into_iter().zip(QUANTILES) {
        out.insert(key.into(), json!(q));
    }
    Value::Object(out)
}

/// numpy's default (linear) quantile of sorted values.
fn sorted_quantile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let h = (sorted.len() - 1) as f64 * p;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// Per-channel histograms of 8-bit RGB frames.
#[derive(Clone, Debug)]
pub struct ColorHistogram {
    pub bins: [[u64; 256]; 3],
    pub frames: u64,
}

impl Default for ColorHistogram {
    fn default() -> Self {
        Self {
            bins: [[0; 256]; 3],
            frames: 0,
        }
    }
}

impl ColorHistogram {
    /// Adds one interleaved RGB8 frame.
    pub fn add_rgb8(&mut self, rgb: &[u8]) {
        let [r, g, b] = &mut self.bins;
        for px in rgb.chunks_exact(3) {
            r[px[0] as usize] += 1;
            g[px[1] as usize] += 1;
            b[px[2] as usize] += 1;
        }
        self.frames += 1;
    }

    /// LeRobot's image statistics: values in [0, 1], each shaped (3, 1, 1).
    pub fn stats(&self) -> Value {
        let per_channel = |f: &dyn Fn(&[u64; 256]) -> f64| -> Value {
            json!(
                self.bins
                    .iter()
                    .map(|h| vec![vec![f(h)]])
                    .collect::<Vec<_>>()
            )
        };
        let total = |h: &[u64; 256]| h.iter().sum::<u64>().max(1) as f64;
        let mean = |h: &[u64; 256]| {
            h.iter()
                .enumerate()
                .map(|(v, n)| v as f64 / 255.0 * *n as f64)
                .sum::<f64>()
                / total(h)
        };
        let std = |h: &[u64; 256]| {
            let m = mean(h);
            let var = h
                .iter()
                .enumerate()
                .map(|(v, n)| {
                    let d = v as f64 / 255.0 - m;
                    d * d * *n as f64
                })
                .sum::<f64>()
                / total(h);
            var.sqrt()
        };
        let min = |h: &[u64; 256]| h.iter().position(|n| *n > 0).unwrap_or(0) as f64 / 255.0;
        let max = |h: &[u64; 256]| h.iter().rposition(|n| *n > 0).unwrap_or(0) as f64 / 255.0;
        let mut out = serde_json::Map::new();
        out.insert("min".into(), per_channel(&min));
        out.insert("max".into(), per_channel(&max));
        out.insert("mean".into(), per_channel(&mean));
        out.insert("std".into(), per_channel(&std));
        out.insert("count".into(), json!([self.frames]));
        for (p, key) in QUANTILES {
            out.insert(
                key.into(),
                per_channel(&|h: &[u64; 256]| histogram_quantile(h, p)),
            );
        }
        Value::Object(out)
    }
}

/// numpy's linear quantile of the values a histogram of 8-bit values
/// holds, in [0, 1].
fn histogram_quantile(h: &[u64; 256], p: f64) -> f64 {
    let n: u64 = h.iter().sum();
    if n == 0 {
        return 0.0;
    }
    let pos = (n - 1) as f64 * p;
    let lo = pos.floor() as u64;
    let value_at = |rank: u64| {
        let mut seen = 0;
        for (v, c) in h.iter().enumerate() {
            seen += c;
            if seen > rank {
                return v as f64;
            }
        }
        255.0
    };
    let (a, b) = (value_at(lo), value_at((lo + 1).min(n - 1)));
    (a + (pos - lo as f64) * (b - a)) / 255.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_match_numpys_linear_rule() {
        // np.quantile([1, 2, 3, 4], [0.01, 0.1, 0.5, 0.9, 0.99])
        let s = [1.0, 2.0, 3.0, 4.0];
        let want = [1.03, 1.3, 2.5, 3.7, 3.97];
        for ((p, _), w) in QUANTILES.iter().zip(want) {
            assert!((sorted_quantile(&s, *p) - w).abs() < 1e-12);
        }
    }

    #[test]
    fn vector_stats_are_per_column() {
        let v = vector_stats(&[1.0, 10.0, 3.0, 30.0], 2);
        assert_eq!(v["min"], json!([1.0, 10.0]));
        assert_eq!(v["max"], json!([3.0, 30.0]));
        assert_eq!(v["mean"], json!([2.0, 20.0]));
        assert_eq!(v["std"], json!([1.0, 10.0]));
        assert_eq!(v["count"], json!([2]));
    }

    #[test]
    fn histogram_stats_equal_the_pixels_stats() {
        let mut h = ColorHistogram::default();
        let frame: Vec<u8> = (0..300u32).map(|i| (i * 7 % 256) as u8).collect();
        h.add_rgb8(&frame);
        let s = h.stats();
        for c in 0..3 {
            let px: Vec<f64> = frame
                .iter()
                .skip(c)
                .step_by(3)
                .map(|v| f64::from(*v) / 255.0)
                .collect();
            let v = vector_stats(&px, 1);
            for key in [
                "min", "max", "mean", "std", "q01", "q10", "q50", "q90", "q99",
            ] {
                let got = s[key][c][0][0].as_f64().unwrap_or(f64::NAN);
                let want = v[key][0].as_f64().unwrap_or(f64::NAN);
                assert!(
                    (got - want).abs() < 1e-12,
                    "{key} channel {c}: {got} vs {want}"
                );
            }
        }
        assert_eq!(s["count"], json!([1]));
    }
}
