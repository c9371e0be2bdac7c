//! The egui GUI. `app.rs` implements `eframe::App`; panels live in `ui/`,
//! one file each: they draw from a read-only scene and return commands.

pub mod app;
pub mod scene;
pub mod ui;

use anyhow::{Context, Result, anyhow};
use clap::Args;

#[derive(Debug, Args, Default)]
pub struct GuiArgs {
    /// Bundled hand to open with (default: the default hand).
    #[arg(long)]
    pub hand: Option<String>,
}

pub fn run(args: GuiArgs) -> Result<()> {
    let name = args
        .hand
        .unwrap_or_else(|| retarget::bundled::DEFAULT_HAND.to_owned());
    let scene = scene::HandScene::bundled(&name)?;
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("dexstudio")
            .with_inner_size([1200.0, 800.0]),
        ..Default::default()
    };
    eframe::run_native(
        "dexstudio",
        options,
        Box::new(move |_cc| Ok(Box::new(app::DexApp::new(scene)))),
    )
    .map_err(|e| anyhow!("{e}"))
    .context(
        "could not open the dexstudio window (is there a display? on a machine without one, \
         run under `xvfb-run`, or use the headless subcommands: `dexstudio --help`)",
    )
}
