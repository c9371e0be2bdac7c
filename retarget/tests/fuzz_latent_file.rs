//! Fuzzing the hand-pose latent's model file (safetensors): flipped bytes,
//! truncations, header lengths that lie, headers declaring huge or
//! mismatched tensors, NaN weights. Each must be a clear error naming the
//! file, or a model that runs; never a panic, and never an allocation sized
//! by what the header claims (the process would abort).
//!
//! Seeded; `FUZZ_CASES` sets the cases (default 300), e.g.
//! `FUZZ_CASES=100000 cargo test -p retarget --test fuzz_latent_file`;
//! `FUZZ_SEED` another seed.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::panic::{AssertUnwindSafe, catch_unwind};

use retarget::keypoints::{N_VALUES, from_flat, to_flat};
use retarget::latent::{DEFAULT_MODEL, LatentModel, to_safetensors};
use retarget::motion::MotionGenerator;

fn cases() -> usize {
    std::env::var("FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(300)
}

fn seed() -> u64 {
    std::env::var("FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0x1a7e)
}

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

fn header_len(b: &[u8]) -> usize {
    b.get(..8)
        .map(|h| u64::from_le_bytes(h.try_into().unwrap()) as usize)
        .unwrap_or(0)
        .min(b.len().saturating_sub(8))
}

fn mutate(rng: &mut Rng, base: &[u8]) -> Vec<u8> {
    let mut b = base.to_vec();
    if b.is_empty() {
        return vec![rng.next() as u8];
    }
    let h = header_len(&b);
    match rng.below(7) {
        0 => {
            for _ in 0..1 + rng.below(8) {
                let i = rng.below(b.len());
                b[i] ^= 1 << rng.below(8);
            }
        }
        1 if h > 0 => {
            let alphabet = b"{}[]\",:0123456789-e.FUI8 ";
            for _ in 0..1 + rng.below(4) {
                let i = 8 + rng.below(h);
                b[i] = alphabet[rng.below(alphabet.len())];
            }
        }
        2 => b.truncate(rng.below(b.len())),
        3 if b.len() >= 8 => {
            let lie = match rng.below(3) {
                0 => u64::MAX - rng.below(16) as u64,
                1 => (h as u64).wrapping_add(1 + rng.below(64) as u64),
                _ => rng.next(),
            };
            b[..8].copy_from_slice(&lie.to_le_bytes());
        }
        4 if h > 0 => {
            let digits: Vec<usize> = (8..8 + h).filter(|&i| b[i].is_ascii_digit()).collect();
            for _ in 0..1 + rng.below(3) {
                if let Some(&i) = digits.get(rng.below(digits.len())) {
                    b[i] = b'0' + rng.below(10) as u8;
                }
            }
        }
        5 => {
            let start = 8 + h;
            if b.len() >= start + 4 {
                let v = [f32::NAN, f32::INFINITY, f32::MAX][rng.below(3)];
                let i = start + 4 * rng.below((b.len() - start) / 4);
                b[i..i + 4].copy_from_slice(&v.to_le_bytes());
            }
        }
        _ => b = (0..rng.below(512)).map(|_| rng.next() as u8).collect(),
    }
    b
}

fn small_model() -> Vec<u8> {
    model_with_first_weight(0.01)
}

fn model_with_first_weight(w0: f32) -> Vec<u8> {
    let layer = |n_in: usize, n_out: usize| {
        let w: Vec<f32> = (0..n_in * n_out)
            .map(|i| ((i % 7) as f32 - 3.0) * 0.01)
            .collect();
        (w, vec![0.0f32; n_out], n_in, n_out)
    };
    let mut first = layer(N_VALUES, 8);
    first.0[0] = w0;
    to_safetensors(
        4,
        &vec![0.0; N_VALUES],
        &vec![0.05; N_VALUES],
        &[first, layer(8, 4)],
        &[layer(4, 8), layer(8, N_VALUES)],
        &[],
    )
    .unwrap()
}

/// Loads `bytes`; a model that loads must reconstruct a real frame.
fn load(bytes: &[u8], frame: &[f64; N_VALUES]) -> bool {
    let r = catch_unwind(AssertUnwindSafe(|| {
        LatentModel::from_safetensors(bytes, "fuzz.safetensors").map(|mut m| {
            let k = from_flat(frame).unwrap();
            let mut out = k;
            // Ok or a rejection (a mutated normalisation may push the frame
            // out of the valid range); either is an answer.
            let _ = m.reconstruct(&k, &mut out);
        })
    }));
    match r {
        Ok(Ok(())) => true,
        Ok(Err(e)) => {
            assert!(e.to_string().contains("fuzz.safetensors"), "{e}");
            false
        }
        Err(_) => panic!(
            "the latent loader panicked on {} bytes: {bytes:02x?}",
            bytes.len()
        ),
    }
}

#[test]
fn mutated_latent_files_are_errors_or_working_models() {
    let mut g = MotionGenerator::new(Default::default());
    let mut frame = [0.0; N_VALUES];
    to_flat(&g.next_frame(), &mut frame);
    let small = small_model();
    assert!(load(&small, &frame) && load(DEFAULT_MODEL, &frame));
    let mut rng = Rng(seed());
    let mut loaded = 0;
    for k in 0..cases() {
        // Mostly the small model (fast); every tenth case the shipped one.
        let base: &[u8] = if k % 10 == 0 { DEFAULT_MODEL } else { &small };
        let mut m = mutate(&mut rng, base);
        if rng.below(4) == 0 {
            m = mutate(&mut rng, &m);
        }
        loaded += usize::from(load(&m, &frame));
    }
    assert!(
        loaded > 0 || cases() < 50,
        "no mutant loaded: the mutator is too blunt"
    );
}

#[test]
fn huge_declared_tensors_and_nan_weights_are_refused() {
    let meta = r#""__metadata__":{"format":"dexstudio-hand-latent","version":"1","dim":"4"}"#;
    for (header, data_len) in [
        // 10¹⁵ elements declared over 252 bytes.
        (
            format!(
                r#"{{{meta},"norm.mean":{{"dtype":"F32","shape":[1000000000,1000000],"data_offsets":[0,4000000000000000]}}}}"#
            ),
            252,
        ),
        // A shape whose product overflows.
        (
            format!(
                r#"{{{meta},"norm.mean":{{"dtype":"F32","shape":[18446744073709551615,2],"data_offsets":[0,252]}}}}"#
            ),
            252,
        ),
    ] {
        let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
        bytes.extend_from_slice(header.as_bytes());
        bytes.extend(std::iter::repeat_n(0u8, data_len));
        let e = LatentModel::from_safetensors(&bytes, "huge.safetensors")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("huge.safetensors: latent model: not a safetensors file"),
            "{e}"
        );
    }
    // A header length far past the file.
    let mut lie = small_model();
    lie[..8].copy_from_slice(&(1u64 << 60).to_le_bytes());
    assert!(LatentModel::from_safetensors(&lie, "lie").is_err());
    // A NaN weight is refused at load, not met frame after frame.
    for bad in [f32::NAN, f32::INFINITY] {
        let e = LatentModel::from_safetensors(&model_with_first_weight(bad), "nan.safetensors")
            .unwrap_err()
            .to_string();
        assert!(e.contains("encoder.0 has a NaN or infinite weight"), "{e}");
    }
}
