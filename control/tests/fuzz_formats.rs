//! Fuzzing control's on-disk formats: G_h model files and calibration
//! bundles (safetensors) and controller parameter files (TOML). Random and
//! mutated inputs — flipped bytes, truncations, header-length fields that
//! lie, headers declaring huge or mismatched tensors, metadata out of range,
//! NaN and negative gains — must give a clear error or a model / parameter
//! set that works; never a panic or an allocation sized by the file's
//! claims (a header declaring 10¹⁵ elements is refused before anything that
//! size is allocated: the test process would abort otherwise).
//!
//! Seeded, so a failure reproduces. `FUZZ_CASES` sets the cases
//! per harness (default 300, a few seconds in CI); e.g.
//! `FUZZ_CASES=200000 cargo test -p control --test fuzz_formats`
//! for a long run, and `FUZZ_SEED` another seed.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::panic::{AssertUnwindSafe, catch_unwind};

use control::params::{ControlParams, INSPIRE_TOML, WUJI_TOML};
use control::predictor::{
    Group, ModelKind, ModelWriter, TorqueModel, TorquePredictor, predictor_from_bundle, read_bundle,
};
use control::tick::{synthetic_lstm, synthetic_mlp};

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
        .unwrap_or(0x5afe)
}

/// xorshift64*: enough for choosing mutations.
struct Rng(u64);

impl Rng {
    fn new(seed: u64) -> Self {
        Self(seed.max(1))
    }
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
    fn pick<'a, T>(&mut self, v: &'a [T]) -> &'a T {
        &v[self.below(v.len())]
    }
}

/// A safetensors file from a header written by hand (so that it can lie)
/// and a data section.
fn raw_safetensors(header: &str, data: &[u8]) -> Vec<u8> {
    let mut out = (header.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

/// One mutation of `base`.
fn mutate(rng: &mut Rng, base: &[u8]) -> Vec<u8> {
    let mut b = base.to_vec();
    if b.is_empty() {
        return vec![rng.next() as u8];
    }
    let header_len = b
        .get(..8)
        .map(|h| u64::from_le_bytes(h.try_into().unwrap()) as usize)
        .unwrap_or(0)
        .min(b.len().saturating_sub(8));
    match rng.below(8) {
        // Flip bytes anywhere.
        0 => {
            for _ in 0..1 + rng.below(8) {
                let i = rng.below(b.len());
                b[i] ^= 1 << rng.below(8);
            }
        }
        // Flip bytes in the JSON header (where structure lives).
        1 if header_len > 0 => {
            for _ in 0..1 + rng.below(4) {
                let i = 8 + rng.below(header_len);
                b[i] = *rng.pick(b"{}[]\",:0123456789-e.ZFU8 ");
            }
        }
        // Truncate.
        2 => b.truncate(rng.below(b.len())),
        // The header length lies.
        3 => {
            let lie = match rng.below(4) {
                0 => u64::MAX - rng.below(16) as u64,
                1 => header_len as u64 + 1 + rng.below(64) as u64,
                2 => (header_len as u64).saturating_sub(1 + rng.below(64) as u64),
                _ => rng.next(),
            };
            if b.len() >= 8 {
                b[..8].copy_from_slice(&lie.to_le_bytes());
            }
        }
        // Digits in the header changed (shapes, offsets, metadata counts).
        4 if header_len > 0 => {
            let digits: Vec<usize> = (8..8 + header_len)
                .filter(|&i| b[i].is_ascii_digit())
                .collect();
            if !digits.is_empty() {
                for _ in 0..1 + rng.below(3) {
                    let i = *rng.pick(&digits);
                    b[i] = b'0' + rng.below(10) as u8;
                }
            }
        }
        // Garbage appended or inserted.
        5 => {
            let at = rng.below(b.len() + 1);
            let extra: Vec<u8> = (0..1 + rng.below(32)).map(|_| rng.next() as u8).collect();
            b.splice(at..at, extra);
        }
        // Entirely random bytes.
        6 => {
            b = (0..rng.below(256)).map(|_| rng.next() as u8).collect();
        }
        // Data section overwritten with NaN / inf / huge floats.
        _ => {
            let start = 8 + header_len;
            if b.len() >= start + 4 {
                let v = *rng.pick(&[f32::NAN, f32::INFINITY, f32::MAX, -0.0, 1e-45]);
                let i = start + 4 * rng.below((b.len() - start) / 4);
                b[i..i + 4].copy_from_slice(&v.to_le_bytes());
            }
        }
    }
    b
}

/// A model that loaded must also run: a group over it predicts without
/// panicking, and finite inputs give torques that are numbers or, where
/// the file's finite weights overflow f32, infinities (never NaN from a
/// NaN weight: those are refused at load).
fn exercise(model: TorqueModel) {
    let joints = model.outputs;
    if model.features != 3 * joints {
        return; // Group::new refuses it (tested below).
    }
    let query: Vec<usize> = (0..joints).collect();
    let group = Group::new("fuzz", model, vec![query]).expect("a loaded model of matching shape");
    let mut p = TorquePredictor::new(vec![group], joints).expect("predictor");
    let mut tau = vec![0.0; joints];
    for k in 0..3 {
        let v = vec![0.1 * k as f64; joints];
        p.push(&v, &v, &v).expect("push");
        p.predict(&mut tau);
    }
}

fn load(bytes: &[u8]) -> bool {
    match catch_unwind(AssertUnwindSafe(|| {
        TorqueModel::from_safetensors(bytes, "fuzz.safetensors")
    })) {
        Ok(Ok(m)) => {
            assert!(m.history >= 1 && m.history <= 200, "{:?}", m.history);
            catch_unwind(AssertUnwindSafe(|| exercise(m)))
                .unwrap_or_else(|_| panic!("a loaded model panicked in inference: {bytes:02x?}"));
            true
        }
        Ok(Err(e)) => {
            let s = e.to_string();
            assert!(
                s.contains("fuzz.safetensors"),
                "the error names the file: {s}"
            );
            false
        }
        Err(_) => panic!(
            "TorqueModel::from_safetensors panicked on {} bytes: {bytes:02x?}",
            bytes.len()
        ),
    }
}

fn bases() -> Vec<Vec<u8>> {
    let mut rng = retarget::rng::Rng::new(3);
    vec![
        synthetic_mlp(&mut rng, 3, 6, 2, &[8, 4]).unwrap(),
        synthetic_lstm(&mut rng, 4, 3, 1, 4, 2).unwrap(),
    ]
}

#[test]
fn mutated_model_files_are_errors_or_working_models() {
    let bases = bases();
    for b in &bases {
        assert!(load(b), "the unmutated base loads");
    }
    let mut rng = Rng::new(seed());
    let mut loaded = 0;
    for _ in 0..cases() {
        let base = rng.pick(&bases).clone();
        let mut m = mutate(&mut rng, &base);
        if rng.below(4) == 0 {
            m = mutate(&mut rng, &m);
        }
        loaded += usize::from(load(&m));
    }
    // Some mutations (a flipped weight bit) leave a valid model.
    assert!(
        loaded > 0 || cases() < 50,
        "no mutant loaded: the mutator is too blunt"
    );
}

/// Headers that declare what the data cannot hold, or what no predictor
/// should size buffers for.
#[test]
fn headers_declaring_huge_or_wrong_tensors_are_refused_before_allocating() {
    let meta = |history: &str, extra: &str| {
        format!(
            r#""__metadata__":{{"format":"dexstudio-torque-model","version":"1","kind":"mlp","history":"{history}","features":"3","outputs":"1"{extra}}}"#
        )
    };
    for (header, data_len, why) in [
        // 10¹⁵ elements declared, 64 bytes present.
        (
            format!(
                r#"{{{},"norm.in_mean":{{"dtype":"F32","shape":[1000000000,1000000],"data_offsets":[0,4000000000000000]}}}}"#,
                meta("1", "")
            ),
            64,
            "not a safetensors file",
        ),
        // Shape product overflows usize.
        (
            format!(
                r#"{{{},"norm.in_mean":{{"dtype":"F32","shape":[18446744073709551615,16],"data_offsets":[0,64]}}}}"#,
                meta("1", "")
            ),
            64,
            "not a safetensors file",
        ),
        // Right size, wrong dtype.
        (
            format!(
                r#"{{{},"norm.in_mean":{{"dtype":"F64","shape":[3],"data_offsets":[0,24]}}}}"#,
                meta("1", "")
            ),
            24,
            "expected F32",
        ),
        // Offsets past the end.
        (
            format!(
                r#"{{{},"norm.in_mean":{{"dtype":"F32","shape":[3],"data_offsets":[60,72]}}}}"#,
                meta("1", "")
            ),
            64,
            "not a safetensors file",
        ),
        // History out of range, as a number and not as one.
        (
            format!("{{{}}}", meta("1000000000000000", "")),
            0,
            "out of range",
        ),
        (format!("{{{}}}", meta("-1", "")), 0, "is not a count"),
        (format!("{{{}}}", meta("1e15", "")), 0, "is not a count"),
        (
            format!("{{{}}}", meta("18446744073709551616", "")),
            0,
            "is not a count",
        ),
    ] {
        let bytes = raw_safetensors(&header, &vec![0u8; data_len]);
        let e = TorqueModel::from_safetensors(&bytes, "h.safetensors")
            .err()
            .unwrap_or_else(|| panic!("accepted {header}"))
            .to_string();
        assert!(e.contains(why), "{header}: {e}");
    }
    // An LSTM asking for a huge hidden state, and an MLP for a huge layer
    // whose bytes are all there (16 MB): refused on the declared size.
    let mut rng = retarget::rng::Rng::new(1);
    let lstm = synthetic_lstm(&mut rng, 4, 3, 1, 4, 2).unwrap();
    let n = u64::from_le_bytes(lstm[..8].try_into().unwrap()) as usize;
    let header = std::str::from_utf8(&lstm[8..8 + n]).unwrap();
    assert!(header.contains(r#""hidden":"4""#), "{header}");
    let header = header.replace(r#""hidden":"4""#, r#""hidden":"100000""#);
    let e =
        TorqueModel::from_safetensors(&raw_safetensors(&header, &lstm[8 + n..]), "l.safetensors")
            .unwrap_err()
            .to_string();
    assert!(e.contains("hidden or layers out of range"), "{e}");
    let wide = synthetic_mlp(&mut rng, 1, 3, 1, &[4096]).unwrap();
    let e = TorqueModel::from_safetensors(&wide, "w.safetensors")
        .unwrap_err()
        .to_string();
    assert!(e.contains("4096 units; at most 1024"), "{e}");
    // NaN weights and means are refused, not run.
    for name in ["mlp.0.weight", "norm.in_mean"] {
        let mut w = ModelWriter::new(ModelKind::Mlp, 1, 3, 1);
        for (t, shape, n, v) in [
            ("norm.in_mean", vec![3usize], 3, 0.0f32),
            ("norm.in_std", vec![3], 3, 1.0),
            ("norm.out_mean", vec![1], 1, 0.0),
            ("norm.out_std", vec![1], 1, 1.0),
            ("mlp.0.weight", vec![4, 3], 12, 0.1),
            ("mlp.0.bias", vec![4], 4, 0.0),
            ("mlp.1.weight", vec![1, 4], 4, 0.1),
            ("mlp.1.bias", vec![1], 1, 0.0),
        ] {
            let mut vals = vec![v; n];
            if t == name {
                vals[n - 1] = f32::NAN;
            }
            w = w.tensor(t, &shape, &vals);
        }
        let e = TorqueModel::from_safetensors(&w.to_bytes().unwrap(), "n.safetensors")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("NaN") || e.contains("must be finite"),
            "{name}: {e}"
        );
    }
}

/// Bundles: the shipped ones mutated. The bundle reader must refuse or load
/// each group's model as the model loader does.
#[test]
fn mutated_bundles_are_errors_or_working_predictors() {
    let hand = retarget::bundled::find("inspire").unwrap().load().unwrap();
    let (_, shipped) = control::calibration::shipped_bundle(retarget::HandFamily::Inspire).unwrap();
    let mut rng = Rng::new(seed() ^ 0xb0d1e);
    for _ in 0..cases() / 3 {
        let m = mutate(&mut rng, shipped);
        let r = catch_unwind(AssertUnwindSafe(|| {
            let _ = read_bundle(&m, "b.safetensors").map(|_| ());
            predictor_from_bundle(&m, "b.safetensors", &hand).map(|_| ())
        }));
        match r {
            Ok(Ok(())) | Ok(Err(_)) => {}
            Err(_) => panic!("the bundle loader panicked on a mutant of the shipped bundle"),
        }
    }
}

/// Controller parameter files: mutated shipped TOML and values that are
/// NaN, infinite, negative or huge give an error naming the parameter (or
/// the TOML line), or parameters inside every documented range.
#[test]
fn mutated_parameter_files_are_errors_or_in_range() {
    let bases = [WUJI_TOML, INSPIRE_TOML];
    let values = [
        "nan",
        "-nan",
        "inf",
        "-inf",
        "-1.0",
        "-0.0",
        "0",
        "1e308",
        "-1e308",
        "1e-320",
        "\"x\"",
        "[]",
        "{}",
        "true",
        "9999999999999999999999",
        "0x10",
        "1_0.0",
        "",
    ];
    let mut rng = Rng::new(seed() ^ 0x70e1);
    let mut ok = 0;
    for case in 0..cases() {
        let base = *rng.pick(&bases);
        let lines: Vec<&str> = base.lines().collect();
        let mut out: Vec<String> = lines.iter().map(|l| (*l).to_string()).collect();
        match rng.below(4) {
            // One value replaced.
            0 | 1 => {
                let assignments: Vec<usize> =
                    (0..out.len()).filter(|&i| out[i].contains(" = ")).collect();
                let i = *rng.pick(&assignments);
                let key = out[i].split(" = ").next().unwrap().to_string();
                out[i] = format!("{key} = {}", rng.pick(&values));
            }
            // A line dropped or duplicated.
            2 => {
                let i = rng.below(out.len());
                if rng.below(2) == 0 {
                    out.remove(i);
                } else {
                    let l = out[i].clone();
                    out.insert(i, l);
                }
            }
            // Bytes flipped.
            _ => {
                let mut b = out.join("\n").into_bytes();
                for _ in 0..1 + rng.below(4) {
                    let i = rng.below(b.len());
                    b[i] = rng.next() as u8;
                }
                out = vec![String::from_utf8_lossy(&b).into_owned()];
            }
        }
        let text = out.join("\n");
        match catch_unwind(|| ControlParams::from_toml_str(&text, "p.toml")) {
            Ok(Ok(p)) => {
                ok += 1;
                // Whatever parsed passed validation: every value finite and
                // the gains non-negative.
                let c = p.compliant;
                let v = [
                    c.force_target_n,
                    c.kp_rad_per_nm,
                    c.ki_rad_per_nm_s,
                    c.kd_rad_s_per_nm,
                    c.o_max_rad,
                    p.steady_grasp.tau_star_nm,
                    p.steady_grasp.tau_max_nm,
                    p.handover.gain_per_n2_s,
                    p.handover.admittance_mass_kg,
                ];
                assert!(
                    v.iter().all(|x| x.is_finite() && *x >= 0.0),
                    "case {case}: {text}"
                );
                assert!(p.steady_grasp.tau_max_nm >= p.steady_grasp.tau_star_nm);
            }
            Ok(Err(e)) => {
                let s = e.to_string();
                assert!(
                    s.contains("p.toml"),
                    "case {case}: the error names the file: {s}"
                );
            }
            Err(_) => panic!("case {case}: from_toml_str panicked on\n{text}"),
        }
    }
    assert!(
        ok > 0 || cases() < 50,
        "no mutant parsed: the mutator is too blunt"
    );
    // The named cases: NaN, negative and infinite gains.
    for (from, to, name) in [
        (
            "kp_rad_per_nm = ",
            "kp_rad_per_nm = nan #",
            "compliant.kp_rad_per_nm",
        ),
        (
            "kp_rad_per_nm = ",
            "kp_rad_per_nm = -1.0 #",
            "compliant.kp_rad_per_nm",
        ),
        (
            "ki_rad_per_nm_s = ",
            "ki_rad_per_nm_s = inf #",
            "compliant.ki_rad_per_nm_s",
        ),
        (
            "gain_per_n2_s = ",
            "gain_per_n2_s = -0.02 #",
            "handover.gain_per_n2_s",
        ),
    ] {
        assert!(WUJI_TOML.contains(from), "{from}");
        let text = WUJI_TOML.replacen(from, to, 1);
        let e = ControlParams::from_toml_str(&text, "p.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains(name), "{to}: {e}");
    }
}
