//! Scenario: MARC trained with PyTorch from a LeRobot export comes back to
//! Rust unchanged. One simulated episode with its cameras is recorded,
//! exported with `dexstudio export lerobot` and loaded by the Rust trainer's
//! loader; `python/check_marc_data.py` checks the PyTorch trainer's reader
//! against it (kept ticks, states, actions, every prepared depth frame
//! equal, colour within the H.264 error); `python/train_marc.py` trains the
//! `tiny` config for 3 steps on one process, resumes it to 5, and trains 2
//! steps on two processes (torchrun, gloo: the DDP path); its presets are
//! checked against `PolicyConfig`'s; each checkpoint is loaded with `Policy::load`, its
//! metadata checked (the config is `PolicyConfig::tiny()`, the normalisation
//! the Rust loader's) and one chunk inferred.
//!
//! The Python is the LeRobot venv of `app/tests/lerobot_export.rs` (torch,
//! safetensors, pyarrow and PyAV come with lerobot): `./x test` makes it and
//! sets `DEXSTUDIO_LEROBOT_PYTHON` and `DEXSTUDIO_REQUIRE_LEROBOT=1`;
//! `DEXSTUDIO_TORCH_PYTHON` points at another Python with those packages
//! (e.g. `/tmp/torch-venv/bin/python` + `pip install pyarrow av`). Without
//! any the test fails saying how to get one, unless
//! `DEXSTUDIO_REQUIRE_LEROBOT=0` says to skip the Python part.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

use control::policy::{Image, Observation, ObservationStep, Policy, PolicyConfig, PolicyDataset};
use dexstudio::cli::export::{LerobotArgs, run_lerobot};
use dexstudio::cli::record::{CameraMode, RecordArgs, run};
use dexstudio::cli::sim::Task;

/// A Python with torch, safetensors, pyarrow and av (see the module doc).
fn torch_python() -> Result<PathBuf, String> {
    for var in ["DEXSTUDIO_TORCH_PYTHON", "DEXSTUDIO_LEROBOT_PYTHON"] {
        if let Ok(p) = std::env::var(var) {
            return Ok(PathBuf::from(p));
        }
    }
    let cache = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
        .map(|c| c.join("dexstudio"));
    cache
        .and_then(|c| std::fs::read_dir(c).ok())
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("lerobot-venv-"))
                && p.join(".dexstudio-complete").exists()
        })
        .max()
        .map(|v| v.join("bin/python"))
        .ok_or_else(|| {
            "no Python with torch for python/train_marc.py: run ./x test (it makes the LeRobot \
             venv under ~/.cache/dexstudio), or set DEXSTUDIO_TORCH_PYTHON to a Python with \
             torch, safetensors, pyarrow and av"
                .to_string()
        })
}

fn python_script(name: &str) -> String {
    format!("{}/../python/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// Runs `py ARGS…` with one CPU thread per process; its stdout.
fn run_python(py: &Path, args: &[&str]) -> String {
    let o = Command::new(py)
        .args(args)
        .env("OMP_NUM_THREADS", "1")
        .env("PYTHONWARNINGS", "ignore")
        .output()
        .unwrap_or_else(|e| panic!("running {}: {e}", py.display()));
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success(),
        "{} {args:?} failed:\n{stdout}\n{stderr}",
        py.display()
    );
    eprintln!("{stdout}");
    stdout
}

/// One observation at the recorded cameras' sizes, every finger present.
fn observation() -> Observation {
    let step = || {
        let mut state = [0f32; control::policy::STEP_DIM];
        state[control::policy::spec::offset::PRESENCE..].fill(1.0);
        let rgb = |w: usize, h: usize| Image::rgb8(w, h, vec![120; w * h * 3]).unwrap();
        let depth = |w: usize, h: usize| Image::depth_mm(w, h, vec![600; w * h]).unwrap();
        ObservationStep {
            state,
            images: [
                Some(rgb(320, 240)),
                Some(depth(320, 240)),
                Some(rgb(320, 240)),
                Some(depth(320, 240)),
                Some(rgb(96, 96)),
            ],
        }
    };
    Observation {
        steps: [step(), step()],
    }
}

#[test]
fn pytorch_trains_from_the_lerobot_export_and_rust_loads_the_checkpoint() {
    let base = std::env::temp_dir().join(format!("dexstudio-train-marc-py-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let rec = base.join("episodes");
    let report = run(&RecordArgs {
        task: Task::PickPlace,
        object: "guava".into(),
        cameras: CameraMode::Sync,
        ..RecordArgs::test_args("inspire", rec.clone(), 1)
    })
    .unwrap();
    assert_eq!(report.episodes.len(), 1);
    let out = base.join("lerobot");
    run_lerobot(&LerobotArgs {
        paths: vec![rec.clone()],
        out: out.clone(),
        fps: None,
        only_success: false,
        episodes: None,
        overwrite: false,
        ffmpeg: PathBuf::from("ffmpeg"),
    })
    .unwrap();

    // The Rust trainer's view of the same episode (and its cache, which
    // check_marc_data.py compares with).
    let tiny = PolicyConfig::tiny();
    let loaded =
        dexstudio::policy::dataset::load_demos(std::slice::from_ref(&rec), &tiny, &mut |_, _| {})
            .unwrap();
    assert_eq!(loaded.demos.len(), 1, "skipped: {:?}", loaded.skipped);
    let rust_norm = PolicyDataset::new(loaded.demos).unwrap().norm;

    let require = std::env::var("DEXSTUDIO_REQUIRE_LEROBOT").map_or(true, |v| v != "0");
    let py = match torch_python() {
        Ok(py) => py,
        Err(why) if require => panic!("{why} (DEXSTUDIO_REQUIRE_LEROBOT=0 skips this part)"),
        Err(why) => {
            eprintln!("skipped the PyTorch training check: {why}");
            return;
        }
    };
    // The presets are PolicyConfig's, field for field (a change to
    // control::policy::config must be mirrored in python/train_marc.py).
    let mut differ = Vec::new();
    for (name, cfg) in [
        ("paper", PolicyConfig::paper()),
        ("cpu", PolicyConfig::cpu()),
        ("tiny", PolicyConfig::tiny()),
    ] {
        let toml = run_python(
            &py,
            &[
                &python_script("train_marc.py"),
                "--config",
                name,
                "--print-config",
            ],
        );
        let theirs =
            PolicyConfig::from_toml(&toml).unwrap_or_else(|e| panic!("{name}: {e}\n{toml}"));
        if theirs != cfg {
            differ.push(format!("`{name}`:\n  python {theirs:?}\n  rust   {cfg:?}"));
        }
    }
    assert!(
        differ.is_empty(),
        "python/train_marc.py's presets are not PolicyConfig's: {}",
        differ.join("\n")
    );

    let (out_s, rec_s) = (out.to_str().unwrap(), rec.to_str().unwrap());
    let check = run_python(
        &py,
        &[&python_script("check_marc_data.py"), out_s, rec_s, "tiny"],
    );
    assert!(check.contains("ok: 1 episodes"), "{check}");

    let expect = |ckpt: &Path, steps: usize| {
        let policy = Policy::load(ckpt).unwrap_or_else(|e| panic!("{}: {e}", ckpt.display()));
        let meta = policy.meta();
        assert_eq!(
            meta.config,
            PolicyConfig {
                steps,
                ..PolicyConfig::tiny()
            }
        );
        assert_eq!(meta.steps, steps);
        assert_eq!(meta.hands, ["inspire"]);
        assert_eq!(
            meta.norm, rust_norm,
            "the normalisation differs from the Rust loader's"
        );
        assert!(meta.train_loss.is_finite());
        let chunk = policy.infer(&observation(), &[], 1).unwrap();
        assert_eq!(chunk.steps.len(), tiny.horizon);
        assert!(chunk.steps.iter().flatten().all(|v| v.is_finite()));
    };

    let one = base.join("one.safetensors");
    let log = run_python(
        &py,
        &[
            &python_script("train_marc.py"),
            "--dataset",
            out_s,
            "--config",
            "tiny",
            "--steps",
            "3",
            "--threads",
            "1",
            "--device",
            "cpu",
            "--out",
            one.to_str().unwrap(),
        ],
    );
    assert!(log.contains("3 steps"), "{log}");
    expect(&one, 3);
    // --resume continues the file: its weights, its step count.
    let log = run_python(
        &py,
        &[
            &python_script("train_marc.py"),
            "--dataset",
            out_s,
            "--config",
            "tiny",
            "--steps",
            "5",
            "--resume",
            "--threads",
            "1",
            "--device",
            "cpu",
            "--out",
            one.to_str().unwrap(),
        ],
    );
    assert!(log.contains("resuming") && log.contains("5 steps"), "{log}");
    expect(&one, 5);

    // Two processes (gloo): each takes half the batch, DDP averages.
    let two = base.join("two.safetensors");
    let log = run_python(
        &py,
        &[
            "-m",
            "torch.distributed.run",
            "--nproc_per_node",
            "2",
            "--master_port",
            &(29_500 + std::process::id() % 1000).to_string(),
            &python_script("train_marc.py"),
            "--dataset",
            out_s,
            "--config",
            "tiny",
            "--steps",
            "2",
            "--threads",
            "1",
            "--device",
            "cpu",
            "--out",
            two.to_str().unwrap(),
        ],
    );
    assert!(log.contains("(2 processes × 4)"), "{log}");
    expect(&two, 2);
    let _ = std::fs::remove_dir_all(&base);
}
