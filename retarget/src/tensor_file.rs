//! safetensors files written the same, byte for byte, for the same content.
//! `safetensors::serialize` writes the `__metadata__` entries in `HashMap`
//! order, which changes from process to process; every model file the
//! project writes (latents, torque predictors, policy checkpoints) goes
//! through [`serialize`], which rewrites the JSON header with its keys
//! sorted, at the same length, so a retrained artefact can be compared with
//! the shipped one by its bytes and a seeded fuzz of the format sees the
//! same base file on every run.

use std::collections::{BTreeMap, HashMap};

use safetensors::View;

/// `safetensors::serialize` with the header's keys in sorted order.
pub fn serialize<V: View>(
    views: Vec<(String, V)>,
    meta: HashMap<String, String>,
) -> Result<Vec<u8>, String> {
    let mut bytes = safetensors::serialize(views, Some(meta)).map_err(|e| e.to_string())?;
    sort_header(&mut bytes)?;
    Ok(bytes)
}

/// A top-level header entry: the metadata (a sorted map of strings) or a
/// tensor's description (as parsed: `dtype`, `shape`, `data_offsets` in
/// the order serde_json's map keeps, fixed either way).
#[derive(serde::Serialize)]
#[serde(untagged)]
enum Entry {
    Meta(BTreeMap<String, String>),
    Tensor(serde_json::Value),
}

/// Rewrites the header in place with the top level's and `__metadata__`'s
/// keys sorted, padded with spaces to its old length (the same content in
/// compact JSON: never longer).
fn sort_header(bytes: &mut [u8]) -> Result<(), String> {
    let len: [u8; 8] = bytes
        .get(..8)
        .and_then(|b| b.try_into().ok())
        .ok_or("a safetensors file shorter than its header length")?;
    let n = usize::try_from(u64::from_le_bytes(len)).map_err(|e| e.to_string())?;
    let header = bytes
        .get_mut(8..8 + n)
        .ok_or("a safetensors header longer than the file")?;
    let top: BTreeMap<String, serde_json::Value> =
        serde_json::from_slice(header).map_err(|e| e.to_string())?;
    let mut sorted = BTreeMap::new();
    for (k, v) in top {
        let entry = if k == "__metadata__" {
            Entry::Meta(serde_json::from_value(v).map_err(|e| e.to_string())?)
        } else {
            Entry::Tensor(v)
        };
        sorted.insert(k, entry);
    }
    let out = serde_json::to_vec(&sorted).map_err(|e| e.to_string())?;
    if out.len() > n {
        return Err(format!(
            "the sorted safetensors header is {} bytes, longer than its {n}",
            out.len()
        ));
    }
    header[..out.len()].copy_from_slice(&out);
    header[out.len()..].fill(b' ');
    Ok(())
}

/// FNV-1a, 64 bit: a content hash that stays the same across Rust versions
/// (std's hasher makes no such promise) — the identity of a shipped artefact
/// (latent and calibration ids) and of cached data.
#[derive(Clone, Copy, Debug)]
pub struct Fnv1a(u64);

impl Default for Fnv1a {
    fn default() -> Self {
        Self::new()
    }
}

impl Fnv1a {
    pub fn new() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }

    pub fn write(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.0 ^= u64::from(*b);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }

    pub fn finish(&self) -> u64 {
        self.0
    }
}

/// [`Fnv1a`] of `bytes`.
pub fn content_hash(bytes: &[u8]) -> u64 {
    let mut h = Fnv1a::new();
    h.write(bytes);
    h.finish()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use safetensors::{Dtype, SafeTensors, tensor::TensorView};

    fn file() -> Vec<u8> {
        let a = [1u8, 2, 3, 4, 5, 6, 7, 8];
        let b = [9u8; 4];
        let views = vec![
            (
                "w".to_owned(),
                TensorView::new(Dtype::F32, vec![2], &a).unwrap(),
            ),
            (
                "b".to_owned(),
                TensorView::new(Dtype::F32, vec![1], &b).unwrap(),
            ),
        ];
        let meta: HashMap<String, String> = (0..24)
            .map(|i| (format!("key{i}"), format!("value {i}")))
            .collect();
        serialize(views, meta).unwrap()
    }

    /// The same content gives the same bytes, whatever order the HashMaps
    /// iterate in (each one built afresh has its own random order), and
    /// the file reads back with every tensor and entry.
    #[test]
    fn the_same_content_is_the_same_bytes() {
        let first = file();
        for _ in 0..16 {
            assert_eq!(file(), first);
        }
        let st = SafeTensors::deserialize(&first).unwrap();
        assert_eq!(st.tensor("w").unwrap().data(), &[1, 2, 3, 4, 5, 6, 7, 8]);
        assert_eq!(st.tensor("b").unwrap().data(), &[9; 4]);
        let (_, meta) = SafeTensors::read_metadata(&first).unwrap();
        let m = meta.metadata().as_ref().unwrap();
        assert_eq!(m.len(), 24);
        assert_eq!(m["key7"], "value 7");
    }
}
