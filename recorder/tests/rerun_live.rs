#![cfg(feature = "rerun")]
#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The live view (`recorder::live`) as rerun itself reads it: saved to an
//! `.rrd`, and streamed over gRPC to rerun's own binary (`rerun --save`,
//! from PyPI `rerun-sdk` 0.36.3 in the test venv), each file then read back
//! by `rerun rrd verify` and `rerun rrd print` (`python/check_rerun_live.py`).
//!
//! Python from `DEXSTUDIO_PYTHON`; skipped with a note when it is unset or
//! lacks rerun, unless `DEXSTUDIO_REQUIRE_PYTHON=1` (then it fails).

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use common::{all_records, layout, tmpdir};
use devices::sim::objects::ObjectKind;
use recorder::live::{LiveScene, LiveStatus, LiveTarget, LiveView, LiveViewConfig};

#[path = "../../python/venv.rs"]
mod venv;

fn python() -> Option<String> {
    venv::python_with(&["rerun"], "`rerun-sdk`")
}

fn scene() -> LiveScene {
    let (layout, hand) = layout();
    LiveScene::new(layout, &hand.model, 1_700_000_000_000_000_000)
        .with_sim_world(Some(&ObjectKind::Guava.spec()))
}

/// Logs 30 ticks of every record kind; returns how many were queued.
fn log_ticks(view: &LiveView) -> u64 {
    let (layout, _) = layout();
    let (n_dof, n_links) = (layout.hand.joint_names.len(), layout.links.len());
    let mut n = 0;
    for i in 0..30u64 {
        for r in all_records(1_000_000 + i * 33_000_000, n_dof, n_links) {
            assert!(view.log(r), "dropped at tick {i}");
            n += 1;
        }
        // The view's thread keeps up with 30 Hz; give it the time a
        // session would.
        std::thread::sleep(Duration::from_millis(5));
    }
    n
}

/// `streamed`: written by a stopped viewer, without a footer.
fn check(py: &str, rrd: &Path, streamed: bool) -> serde_json::Value {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../python/check_rerun_live.py");
    let mut cmd = Command::new(py);
    cmd.arg(script).arg(rrd);
    if streamed {
        cmd.arg("--streamed");
    }
    let out = cmd.output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "check_rerun_live failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(&stdout).unwrap()
}

/// What a view of a wuji session with the scene camera, the guava and a
/// policy must hold.
fn assert_whole(v: &serde_json::Value) {
    let kinds = |entity: &str| -> Vec<String> {
        v["entities"][entity]
            .as_array()
            .unwrap_or_else(|| panic!("no entity {entity}: {v}"))
            .iter()
            .map(|k| k.as_str().unwrap().to_string())
            .collect()
    };
    let has = |entity: &str, kind: &str| {
        assert!(
            kinds(entity).iter().any(|k| k == kind),
            "{entity} lacks {kind}: {:?}",
            kinds(entity)
        );
    };
    let (layout, _) = layout();
    has("/world/hand", "Transform3D");
    for link in &layout.links {
        has(&format!("/world/hand/{link}"), "Transform3D");
    }
    let entities = v["entities"].as_object().unwrap();
    let shapes = entities
        .keys()
        .filter(|e| e.starts_with("/world/hand/") && e.contains("/shape/"))
        .count();
    assert!(
        shapes >= layout.links.len() / 2,
        "{shapes} hand shapes: {v}"
    );
    has("/world/hand/forces", "Arrows3D");
    has("/world/hand/tips", "Points3D");
    has("/world/object", "Transform3D");
    assert!(
        entities
            .keys()
            .any(|e| e.starts_with("/world/object/shape/")),
        "no object shape: {v}"
    );
    has("/world/table/boxes", "Boxes3D");
    has("/world/cameras/scene", "Transform3D");
    has("/world/cameras/scene/image", "Pinhole");
    has("/world/cameras/scene/image/rgb", "Image");
    has("/world/cameras/scene/image/depth", "DepthImage");
    has("/world/policy/chunk", "LineStrips3D");
    has("/plots/contact/force", "Scalars");
    has("/plots/contact/target", "Scalars");
    has("/plots/psi", "Scalars");
    has("/plots/torque/tau", "Scalars");
    has("/plots/torque/tau_des", "Scalars");
    has("/log/phase", "TextLog");
    has("/log/faults", "TextLog");
    assert_eq!(v["blueprint"], true, "no blueprint: {v}");
}

#[test]
fn a_saved_view_holds_the_hand_the_world_the_cameras_and_the_plots() {
    let Some(py) = python() else {
        return;
    };
    let dir = tmpdir("rerun-live-save");
    let rrd = dir.join("live.rrd");
    let view =
        LiveView::start(LiveViewConfig::new(LiveTarget::Save(rrd.clone())), scene()).unwrap();
    let queued = log_ticks(&view);
    let stats = view.finish();
    assert_eq!(stats.dropped, 0, "{stats:?}");
    assert_eq!(stats.logged, queued, "{stats:?}");
    assert_eq!(stats.status, LiveStatus::Live, "{stats:?}");
    let v = check(&py, &rrd, false);
    eprintln!("{v}");
    assert_whole(&v);
    let _ = std::fs::remove_dir_all(&dir);
}

/// rerun's binary itself (`rerun_cli/rerun` in the venv), not the venv's
/// `rerun` script: that script runs the binary as its child and exits on
/// Ctrl-C without passing it on, which left the viewer running.
fn viewer_binary(py: &str) -> PathBuf {
    let found = Command::new(py)
        .args([
            "-c",
            "import os, rerun_cli; print(os.path.join(os.path.dirname(rerun_cli.__file__), 'rerun'))",
        ])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| PathBuf::from(String::from_utf8_lossy(&o.stdout).trim()))
        .filter(|p| p.exists());
    found.unwrap_or_else(|| {
        let script = PathBuf::from(py).with_file_name("rerun");
        if script.exists() {
            script
        } else {
            "rerun".into()
        }
    })
}

/// rerun's own binary as a headless viewer that saves what it receives.
struct Viewer {
    child: Child,
    port: u16,
}

impl Viewer {
    fn start(py: &str, rrd: &Path) -> Self {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let child = Command::new(viewer_binary(py))
            .args(["--bind", "127.0.0.1", "--port", &port.to_string(), "--save"])
            .arg(rrd)
            .env("RERUN_ANALYTICS", "0")
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let started = Instant::now();
        while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(
                started.elapsed() < Duration::from_secs(60),
                "rerun did not listen on {port}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        Self { child, port }
    }

    /// Stops it as Ctrl-C would, so that it finishes its file.
    fn stop(mut self) {
        let _ = Command::new("kill")
            .args(["-INT", &self.child.id().to_string()])
            .status();
        let started = Instant::now();
        while self.child.try_wait().unwrap().is_none() {
            if started.elapsed() > Duration::from_secs(20) {
                let _ = self.child.kill();
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

#[test]
fn a_running_viewer_receives_the_stream_whole() {
    let Some(py) = python() else {
        return;
    };
    let dir = tmpdir("rerun-live-grpc");
    let rrd = dir.join("received.rrd");
    let viewer = Viewer::start(&py, &rrd);
    let url = format!("rerun+http://127.0.0.1:{}/proxy", viewer.port);
    let view = LiveView::start(LiveViewConfig::new(LiveTarget::Connect(url)), scene()).unwrap();
    let queued = log_ticks(&view);
    let stats = view.finish();
    assert_eq!(stats.logged, queued, "{stats:?}");
    assert_eq!(stats.status, LiveStatus::Live, "{stats:?}");
    viewer.stop();
    let v = check(&py, &rrd, true);
    eprintln!("{v}");
    assert_whole(&v);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_viewer_that_stops_reading_never_holds_the_caller() {
    // Accepts connections and never answers: rerun's sender stalls.
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    let mut config = LiveViewConfig::new(LiveTarget::Connect(url));
    config.queue_capacity = 16;
    let view = LiveView::start(config, scene()).unwrap();
    let (layout, _) = layout();
    let (n_dof, n_links) = (layout.hand.joint_names.len(), layout.links.len());
    let mut dropped = 0;
    for i in 0..300u64 {
        for r in all_records(i * 10_000_000, n_dof, n_links) {
            if !view.log(r) {
                dropped += 1;
            }
        }
    }
    assert!(dropped > 0, "a stalled viewer dropped nothing");
    // The status says so within a few seconds (polled, not timed).
    let started = Instant::now();
    loop {
        let s = view.stats();
        if matches!(s.status, LiveStatus::Unreachable(_)) {
            assert!(s.dropped >= dropped, "{s:?}");
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "still {:?}",
            s.status
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    drop(listener);
    // Finishing returns (the view gives up on the stalled viewer).
    let _ = view.finish();
}
