//! A small PNG line plot (axes, ticks, labels in a built-in 5×7 font): for
//! reports written next to models, where a person would rather look than
//! read numbers.

use std::path::Path;

use anyhow::{Context, Result};

const W: usize = 960;
const H: usize = 420;
const LEFT: usize = 70;
const RIGHT: usize = 20;
const TOP: usize = 40;
const BOTTOM: usize = 40;

/// 5×7 glyphs, rows top to bottom, `#` = ink.
fn glyph(c: char) -> Option<[&'static str; 7]> {
    Some(match c {
        '0' => [
            " ### ", "#   #", "#  ##", "# # #", "##  #", "#   #", " ### ",
        ],
        '1' => [
            "  #  ", " ##  ", "  #  ", "  #  ", "  #  ", "  #  ", " ### ",
        ],
        '2' => [
            " ### ", "#   #", "    #", "   # ", "  #  ", " #   ", "#####",
        ],
        '3' => [
            "#####", "   # ", "  #  ", "   # ", "    #", "#   #", " ### ",
        ],
        '4' => [
            "   # ", "  ## ", " # # ", "#  # ", "#####", "   # ", "   # ",
        ],
        '5' => [
            "#####", "#    ", "#### ", "    #", "    #", "#   #", " ### ",
        ],
        '6' => [
            "  ## ", " #   ", "#    ", "#### ", "#   #", "#   #", " ### ",
        ],
        '7' => [
            "#####", "    #", "   # ", "  #  ", " #   ", " #   ", " #   ",
        ],
        '8' => [
            " ### ", "#   #", "#   #", " ### ", "#   #", "#   #", " ### ",
        ],
        '9' => [
            " ### ", "#   #", "#   #", " ####", "    #", "   # ", " ##  ",
        ],
        '.' => [
            "     ", "     ", "     ", "     ", "     ", " ##  ", " ##  ",
        ],
        '-' => [
            "     ", "     ", "     ", "#####", "     ", "     ", "     ",
        ],
        '+' => [
            "     ", "  #  ", "  #  ", "#####", "  #  ", "  #  ", "     ",
        ],
        ':' => [
            "     ", " ##  ", " ##  ", "     ", " ##  ", " ##  ", "     ",
        ],
        '(' => [
            "   # ", "  #  ", " #   ", " #   ", " #   ", "  #  ", "   # ",
        ],
        ')' => [
            " #   ", "  #  ", "   # ", "   # ", "   # ", "  #  ", " #   ",
        ],
        '/' => [
            "     ", "    #", "   # ", "  #  ", " #   ", "#    ", "     ",
        ],
        '=' => [
            "     ", "     ", "#####", "     ", "#####", "     ", "     ",
        ],
        ',' => [
            "     ", "     ", "     ", "     ", " ##  ", "  #  ", " #   ",
        ],
        ' ' => ["     "; 7],
        'A' => [
            " ### ", "#   #", "#   #", "#####", "#   #", "#   #", "#   #",
        ],
        'B' => [
            "#### ", "#   #", "#   #", "#### ", "#   #", "#   #", "#### ",
        ],
        'C' => [
            " ### ", "#   #", "#    ", "#    ", "#    ", "#   #", " ### ",
        ],
        'D' => [
            "#### ", "#   #", "#   #", "#   #", "#   #", "#   #", "#### ",
        ],
        'E' => [
            "#####", "#    ", "#    ", "#### ", "#    ", "#    ", "#####",
        ],
        'F' => [
            "#####", "#    ", "#    ", "#### ", "#    ", "#    ", "#    ",
        ],
        'G' => [
            " ### ", "#   #", "#    ", "# ###", "#   #", "#   #", " ####",
        ],
        'H' => [
            "#   #", "#   #", "#   #", "#####", "#   #", "#   #", "#   #",
        ],
        'I' => [
            " ### ", "  #  ", "  #  ", "  #  ", "  #  ", "  #  ", " ### ",
        ],
        'J' => [
            "  ###", "   # ", "   # ", "   # ", "   # ", "#  # ", " ##  ",
        ],
        'K' => [
            "#   #", "#  # ", "# #  ", "##   ", "# #  ", "#  # ", "#   #",
        ],
        'L' => [
            "#    ", "#    ", "#    ", "#    ", "#    ", "#    ", "#####",
        ],
        'M' => [
            "#   #", "## ##", "# # #", "# # #", "#   #", "#   #", "#   #",
        ],
        'N' => [
            "#   #", "#   #", "##  #", "# # #", "#  ##", "#   #", "#   #",
        ],
        'O' => [
            " ### ", "#   #", "#   #", "#   #", "#   #", "#   #", " ### ",
        ],
        'P' => [
            "#### ", "#   #", "#   #", "#### ", "#    ", "#    ", "#    ",
        ],
        'Q' => [
            " ### ", "#   #", "#   #", "#   #", "# # #", "#  # ", " ## #",
        ],
        'R' => [
            "#### ", "#   #", "#   #", "#### ", "# #  ", "#  # ", "#   #",
        ],
        'S' => [
            " ####", "#    ", "#    ", " ### ", "    #", "    #", "#### ",
        ],
        'T' => [
            "#####", "  #  ", "  #  ", "  #  ", "  #  ", "  #  ", "  #  ",
        ],
        'U' => [
            "#   #", "#   #", "#   #", "#   #", "#   #", "#   #", " ### ",
        ],
        'V' => [
            "#   #", "#   #", "#   #", "#   #", "#   #", " # # ", "  #  ",
        ],
        'W' => [
            "#   #", "#   #", "#   #", "# # #", "# # #", "# # #", " # # ",
        ],
        'X' => [
            "#   #", "#   #", " # # ", "  #  ", " # # ", "#   #", "#   #",
        ],
        'Y' => [
            "#   #", "#   #", " # # ", "  #  ", "  #  ", "  #  ", "  #  ",
        ],
        'Z' => [
            "#####", "    #", "   # ", "  #  ", " #   ", "#    ", "#####",
        ],
        _ => return None,
    })
}

struct Canvas {
    px: Vec<u8>,
}

impl Canvas {
    fn set(&mut self, x: i64, y: i64, rgb: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < W && (y as usize) < H {
            let i = 3 * (y as usize * W + x as usize);
            self.px[i..i + 3].copy_from_slice(&rgb);
        }
    }

    fn line(&mut self, (x0, y0): (f64, f64), (x1, y1): (f64, f64), rgb: [u8; 3], thick: bool) {
        let steps = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
        for k in 0..=steps {
            let t = k as f64 / steps as f64;
            let (x, y) = (x0 + (x1 - x0) * t, y0 + (y1 - y0) * t);
            let (xi, yi) = (x.round() as i64, y.round() as i64);
            self.set(xi, yi, rgb);
            if thick {
                self.set(xi, yi + 1, rgb);
                self.set(xi + 1, yi, rgb);
            }
        }
    }

    /// Text at (x, y) top-left, 2× scale; unknown characters are skipped.
    fn text(&mut self, x: usize, y: usize, s: &str, rgb: [u8; 3]) {
        let mut cx = x as i64;
        for c in s.chars().flat_map(char::to_uppercase) {
            if let Some(g) = glyph(c) {
                for (r, row) in g.iter().enumerate() {
                    for (col, ch) in row.chars().enumerate() {
                        if ch == '#' {
                            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                                self.set(
                                    cx + 2 * col as i64 + dx,
                                    y as i64 + 2 * r as i64 + dy,
                                    rgb,
                                );
                            }
                        }
                    }
                }
            }
            cx += 12;
        }
    }
}

fn nice_step(span: f64) -> f64 {
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let r = raw / mag;
    mag * if r < 1.5 {
        1.0
    } else if r < 3.5 {
        2.0
    } else if r < 7.5 {
        5.0
    } else {
        10.0
    }
}

/// Plots each series (values at x = 0, 1, 2, …) in its colour.
pub fn line_plot(path: &Path, title: &str, series: &[(&[f64], [u8; 3])]) -> Result<()> {
    let mut c = Canvas {
        px: vec![255; W * H * 3],
    };
    let n = series
        .iter()
        .map(|(s, _)| s.len())
        .max()
        .unwrap_or(0)
        .max(2);
    let finite = series
        .iter()
        .flat_map(|(s, _)| s.iter())
        .filter(|v| v.is_finite());
    let (mut lo, mut hi) = finite.fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
    if lo > hi {
        (lo, hi) = (0.0, 1.0);
    }
    if hi - lo < 1e-9 {
        hi += 0.5;
        lo -= 0.5;
    }
    let pad = 0.05 * (hi - lo);
    let (lo, hi) = (lo - pad, hi + pad);
    let (pw, ph) = ((W - LEFT - RIGHT) as f64, (H - TOP - BOTTOM) as f64);
    let to_px = |i: f64, v: f64| {
        (
            LEFT as f64 + pw * i / (n - 1) as f64,
            TOP as f64 + ph * (hi - v) / (hi - lo),
        )
    };
    let grey = [200, 200, 200];
    let ink = [60, 60, 60];
    // Grid and y ticks.
    let step = nice_step(hi - lo);
    let mut v = (lo / step).ceil() * step;
    while v <= hi {
        let (_, y) = to_px(0.0, v);
        c.line((LEFT as f64, y), ((W - RIGHT) as f64, y), grey, false);
        let v0 = if v.abs() < step * 1e-6 { 0.0 } else { v };
        let label = if step >= 1.0 {
            format!("{v0:.0}")
        } else {
            format!("{v0:.prec$}", prec = (-step.log10().floor()) as usize)
        };
        c.text(4, (y - 7.0).max(0.0) as usize, &label, ink);
        v += step;
    }
    // x ticks (steps).
    let xstep = nice_step(n as f64).max(1.0);
    let mut i = 0.0;
    while i < n as f64 {
        let (x, _) = to_px(i, lo);
        c.line((x, TOP as f64), (x, (H - BOTTOM) as f64), grey, false);
        c.text(x as usize, H - BOTTOM + 8, &format!("{i:.0}"), ink);
        i += xstep;
    }
    // Axes.
    c.line(
        (LEFT as f64, TOP as f64),
        (LEFT as f64, (H - BOTTOM) as f64),
        ink,
        false,
    );
    c.line(
        (LEFT as f64, (H - BOTTOM) as f64),
        ((W - RIGHT) as f64, (H - BOTTOM) as f64),
        ink,
        false,
    );
    for (s, rgb) in series {
        for k in 1..s.len() {
            if s[k - 1].is_finite() && s[k].is_finite() {
                c.line(
                    to_px((k - 1) as f64, s[k - 1]),
                    to_px(k as f64, s[k]),
                    *rgb,
                    true,
                );
            }
        }
    }
    c.text(LEFT, 12, title, [0, 0, 0]);
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), W as u32, H as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().context("writing the plot")?;
    w.write_image_data(&c.px).context("writing the plot")?;
    w.finish().context("writing the plot")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_a_png_with_both_series_drawn() {
        let dir = std::env::temp_dir().join(format!("dexstudio-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap_or_default();
        let p = dir.join("p.png");
        let a: Vec<f64> = (0..100).map(|i| (i as f64 * 0.1).sin()).collect();
        let b: Vec<f64> = a.iter().map(|v| v * 0.9).collect();
        line_plot(
            &p,
            "true vs predicted 0.25 N.m",
            &[(&a, [0, 0, 0]), (&b, [220, 40, 40])],
        )
        .unwrap_or_else(|e| panic!("{e:#}"));
        let bytes = std::fs::read(&p).unwrap_or_default();
        let dec = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut r = dec.read_info().unwrap_or_else(|e| panic!("{e}"));
        let mut buf = vec![0; r.output_buffer_size().unwrap_or(0)];
        r.next_frame(&mut buf).unwrap_or_else(|e| panic!("{e}"));
        assert!(buf.chunks_exact(3).any(|p| p == [220, 40, 40]));
        assert!(buf.chunks_exact(3).any(|p| p == [0, 0, 0]));
    }
}
