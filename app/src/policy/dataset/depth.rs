//! Depth frames as the recorder writes them: `foxglove.RawImage`, encoding
//! `16UC1`, little-endian millimetres (0 = no return).
//!
//! Decoded from the protobuf wire format by hand: the app does not depend on
//! the Foxglove SDK or prost, and the recorder's reader only offers colour
//! frames ready-made. Fields (foxglove's `RawImage.proto`): 2 width, 3
//! height, 5 step (fixed32), 4 encoding (string), 6 data (bytes); the
//! others (timestamp, frame id) are skipped.

use anyhow::{Result, bail, ensure};
use control::policy::Image;

/// Decodes one depth message into an [`Image`] of millimetres.
pub fn decode_depth_mm(message: &[u8]) -> Result<Image> {
    let mut width = 0u32;
    let mut height = 0u32;
    let mut step = 0u32;
    let mut encoding: &[u8] = b"";
    let mut data: &[u8] = b"";
    let mut r = Wire { bytes: message };
    while !r.bytes.is_empty() {
        let key = r.varint()?;
        let (field, wire_type) = (key >> 3, key & 7);
        match wire_type {
            0 => {
                r.varint()?;
            }
            1 => {
                r.take(8)?;
            }
            2 => {
                let n = usize::try_from(r.varint()?)?;
                let v = r.take(n)?;
                match field {
                    4 => encoding = v,
                    6 => data = v,
                    _ => {}
                }
            }
            5 => {
                let b = r.take(4)?;
                let v = u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                match field {
                    2 => width = v,
                    3 => height = v,
                    5 => step = v,
                    _ => {}
                }
            }
            t => bail!("a depth message with protobuf wire type {t}"),
        }
    }
    ensure!(
        encoding == b"16UC1",
        "depth encoding {:?}, expected 16UC1",
        String::from_utf8_lossy(encoding)
    );
    let (w, h) = (width as usize, height as usize);
    let row_bytes = w * 2;
    let step = if step == 0 { row_bytes } else { step as usize };
    ensure!(
        w > 0 && h > 0 && step >= row_bytes && data.len() >= step * (h - 1) + row_bytes,
        "a depth frame of {w} × {h} (step {step}) with {} bytes",
        data.len()
    );
    let mut mm = Vec::with_capacity(w * h);
    for row in 0..h {
        let line = &data[row * step..row * step + row_bytes];
        mm.extend(
            line.chunks_exact(2)
                .map(|p| u16::from_le_bytes([p[0], p[1]])),
        );
    }
    Ok(Image::depth_mm(w, h, mm)?)
}

struct Wire<'a> {
    bytes: &'a [u8],
}

impl<'a> Wire<'a> {
    fn varint(&mut self) -> Result<u64> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let Some((&b, rest)) = self.bytes.split_first() else {
                bail!("a depth message cut off inside a varint");
            };
            self.bytes = rest;
            v |= u64::from(b & 0x7f) << shift;
            if b & 0x80 == 0 {
                return Ok(v);
            }
        }
        bail!("a depth message with a varint over 64 bits")
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        ensure!(
            n <= self.bytes.len(),
            "a depth message cut off: a field of {n} bytes, {} left",
            self.bytes.len()
        );
        let (v, rest) = self.bytes.split_at(n);
        self.bytes = rest;
        Ok(v)
    }
}
