//! Colour frames as PNG.
//!
//! PNG, not JPEG: lossless, so a replayed frame is the recorded frame bit for
//! bit (template crops and pose estimation see what the camera saw), and the
//! `png` crate's fdeflate "fast" mode encodes a 320 × 240 frame in about a
//! millisecond — well inside the writer's budget (see the `writer` bench).
//! Rendered and real RGB frames both compress 2–4× losslessly.

use crate::error::{RecorderError, Result};

/// Encode packed RGB8 (`width × height × 3`) into `out` (cleared first).
pub fn encode_png_rgb8(rgb: &[u8], width: u32, height: u32, out: &mut Vec<u8>) -> Result<()> {
    let expected = width as usize * height as usize * 3;
    if rgb.len() != expected {
        return Err(RecorderError::Image(format!(
            "RGB frame of {width} × {height} needs {expected} bytes, got {}",
            rgb.len()
        )));
    }
    out.clear();
    let mut enc = png::Encoder::new(&mut *out, width, height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_compression(png::Compression::Fast);
    let mut w = enc
        .write_header()
        .map_err(|e| RecorderError::Image(e.to_string()))?;
    w.write_image_data(rgb)
        .map_err(|e| RecorderError::Image(e.to_string()))?;
    w.finish()
        .map_err(|e| RecorderError::Image(e.to_string()))?;
    Ok(())
}

/// Decode a PNG into packed RGB8; returns (width, height, pixels).
pub fn decode_png_rgb8(data: &[u8]) -> Result<(u32, u32, Vec<u8>)> {
    let err = |e: png::DecodingError| RecorderError::Image(e.to_string());
    let mut dec = png::Decoder::new(std::io::Cursor::new(data));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = dec.read_info().map_err(err)?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| RecorderError::Image("PNG too large".into()))?;
    let mut buf = vec![0; size];
    let info = reader.next_frame(&mut buf).map_err(err)?;
    buf.truncate(info.buffer_size());
    let (w, h) = (info.width, info.height);
    let rgb = match info.color_type {
        png::ColorType::Rgb => buf,
        png::ColorType::Rgba => buf
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect(),
        png::ColorType::Grayscale => buf.iter().flat_map(|&g| [g, g, g]).collect(),
        png::ColorType::GrayscaleAlpha => buf.chunks_exact(2).flat_map(|p| [p[0]; 3]).collect(),
        other => {
            return Err(RecorderError::Image(format!(
                "unsupported PNG colour type {other:?}"
            )));
        }
    };
    Ok((w, h, rgb))
}

/// Decode a depth message as the recorder writes it (`foxglove.RawImage`,
/// encoding `16UC1`, little-endian millimetres, 0 = no return); returns
/// (width, height, millimetres row-major).
pub fn decode_depth_mm(message: &[u8]) -> Result<(u32, u32, Vec<u16>)> {
    use prost::Message as _;
    let m = foxglove::messages::RawImage::decode(message)
        .map_err(|e| RecorderError::Image(format!("depth message: {e}")))?;
    if m.encoding != "16UC1" {
        return Err(RecorderError::Image(format!(
            "depth encoding {:?}; the recorder writes 16UC1",
            m.encoding
        )));
    }
    let (w, h) = (m.width as usize, m.height as usize);
    let step = m.step as usize;
    if step < w * 2 || m.data.len() < step * h {
        return Err(RecorderError::Image(format!(
            "depth frame of {w} × {h} with step {step} holds {} bytes",
            m.data.len()
        )));
    }
    let mut mm = Vec::with_capacity(w * h);
    for row in m.data.chunks_exact(step).take(h) {
        mm.extend(
            row[..w * 2]
                .chunks_exact(2)
                .map(|b| u16::from_le_bytes([b[0], b[1]])),
        );
    }
    Ok((m.width, m.height, mm))
}

/// The image bytes (PNG as the recorder writes them) of one
/// `foxglove.CompressedImage` message.
pub fn compressed_image_data(message: &[u8]) -> Result<Vec<u8>> {
    use prost::Message as _;
    foxglove::messages::CompressedImage::decode(message)
        .map(|m| m.data.to_vec())
        .map_err(|e| RecorderError::Image(format!("colour message: {e}")))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn png_round_trip_is_lossless() {
        let (w, h) = (37u32, 23u32);
        let rgb: Vec<u8> = (0..w * h * 3).map(|i| (i * 7 % 251) as u8).collect();
        let mut out = Vec::new();
        encode_png_rgb8(&rgb, w, h, &mut out).unwrap();
        assert_eq!(decode_png_rgb8(&out).unwrap(), (w, h, rgb));
        assert!(encode_png_rgb8(&[0; 5], 2, 2, &mut out).is_err());
        assert!(decode_png_rgb8(b"not a png").is_err());
    }
}
