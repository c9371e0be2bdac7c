//! The layer stack retarget ← devices ← control ← recorder ← app, read from
//! `cargo metadata`: no crate may depend on one at or above its own layer,
//! and the libraries stay free of GUI crates and anyhow.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Command;

const LAYERS: &[&str] = &["retarget", "devices", "control", "recorder", "dexstudio"];
const LIBRARY_FORBIDDEN: &[&str] = &[
    "eframe",
    "egui",
    "egui_plot",
    "egui-wgpu",
    "winit",
    "anyhow",
];

fn metadata() -> serde_json::Value {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run cargo metadata");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("metadata json")
}

fn layer(name: &str) -> Option<usize> {
    LAYERS.iter().position(|l| *l == name)
}

#[test]
fn every_layer_exists() {
    let meta = metadata();
    let names: Vec<&str> = meta["packages"]
        .as_array()
        .expect("packages")
        .iter()
        .filter_map(|p| p["name"].as_str())
        .collect();
    for l in LAYERS {
        assert!(names.contains(l), "crate {l} is missing from the workspace");
    }
}

#[test]
fn no_crate_depends_on_its_own_layer_or_above() {
    let meta = metadata();
    let mut violations = Vec::new();
    for p in meta["packages"].as_array().expect("packages") {
        let name = p["name"].as_str().unwrap_or_default();
        let Some(own) = layer(name) else { continue };
        for d in p["dependencies"].as_array().expect("deps") {
            let dep = d["name"].as_str().unwrap_or_default();
            let kind = d["kind"].as_str().unwrap_or("normal");
            if let Some(l) = layer(dep)
                && l >= own
            {
                violations.push(format!(
                    "{name} ({kind}) depends on {dep}: layer {l} is not below {own}"
                ));
            }
            if own < LAYERS.len() - 1 && kind != "dev" && LIBRARY_FORBIDDEN.contains(&dep) {
                violations.push(format!(
                    "library {name} depends on {dep}: GUI and anyhow belong in app"
                ));
            }
        }
    }
    assert!(
        violations.is_empty(),
        "layer violations:\n{}",
        violations.join("\n")
    );
}
