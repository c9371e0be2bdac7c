//! The egui GUI. `app.rs` implements `eframe::App`; panels live in `ui/`,
//! one file each: they draw from read-only state and return commands. The
//! live session runs on its own thread (`live.rs`).

pub mod app;
pub mod frames;
pub mod latent_fit;
pub mod live;
pub mod playback;
pub mod replay_input;
pub mod rollout;
pub mod scene;
pub mod task;
pub mod ui;

use std::path::PathBuf;

use anyhow::{Context, Result, anyhow, bail};
use clap::Args;

use crate::session::sim::SimTask;

#[derive(Debug, Args, Default)]
pub struct GuiArgs {
    /// Bundled hand (or a URDF file) to open with.
    #[arg(long)]
    pub hand: Option<String>,
    /// The task object.
    #[arg(long)]
    pub object: Option<String>,
    /// Where recorded episodes go.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Start without the simulated RGB-D cameras (lighter on slow machines).
    #[arg(long)]
    pub no_cameras: bool,
    /// Open this episode in playback.
    #[arg(long)]
    pub episode: Option<PathBuf>,
    /// Save a PNG of the window after `--frames` frames, then exit (tests).
    #[arg(long, hide = true)]
    pub screenshot: Option<PathBuf>,
    #[arg(long, hide = true, default_value_t = 60)]
    pub frames: u32,
    /// For a hand with no calibration: run the compliant controller on a
    /// synthetic G_h anyway (shown in red; without it such a hand runs
    /// position control).
    #[arg(long)]
    pub uncalibrated: bool,
    /// Start a rollout series of this policy checkpoint on randomised scenes
    /// of the hand and object (the rollout panel shows it).
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Rollouts in the series started by `--policy`.
    #[arg(long, default_value_t = 10)]
    pub rollouts: usize,
    /// A lab file (`assets/labs/`): the live session runs on its devices —
    /// a simulated lab's swapped into the world, a real lab's drivers
    /// (teleoperation and recording; rollouts and tasks stay on the world).
    #[arg(long)]
    pub lab: Option<PathBuf>,
    #[command(flatten)]
    pub live_view: crate::cli::live_view::LiveViewArgs,
}

/// The default dataset directory: `./dexstudio-data`.
pub fn default_out_dir() -> PathBuf {
    PathBuf::from("dexstudio-data")
}

pub fn run(args: GuiArgs) -> Result<()> {
    let mut task = SimTask {
        object: devices::sim::ObjectKind::Guava,
        uncalibrated: args.uncalibrated,
        ..SimTask::default()
    };
    if let Some(h) = &args.hand {
        task.hand.clone_from(h);
    }
    if let Some(o) = &args.object {
        task.object = devices::sim::ObjectKind::from_name(o)
            .with_context(|| format!("unknown object {o:?}"))?;
    }
    let out = args.out.unwrap_or_else(default_out_dir);
    let rollout = args.policy.map(|policy| rollout::RolloutSettings {
        policy,
        episodes: args.rollouts,
        ..rollout::RolloutSettings::default()
    });
    let lab = match &args.lab {
        Some(path) => {
            if rollout.is_some() {
                bail!(
                    "--policy rolls out on the simulated world, not on the lab {}: \
                     `dexstudio rollout --policy P --lab {}`",
                    path.display(),
                    path.display()
                );
            }
            let lab = crate::session::lab::load(path)?;
            if args.hand.as_ref().is_some_and(|h| *h != lab.hand) {
                bail!(
                    "--hand {} is not the lab's hand {} ({})",
                    args.hand.as_deref().unwrap_or_default(),
                    lab.hand,
                    path.display()
                );
            }
            Some(lab)
        }
        None => None,
    };
    let mut app = app::DexApp::live(task, out, !args.no_cameras, rollout, args.live_view, lab)?;
    if let Some(path) = args.screenshot {
        app.screenshot = Some(app::Screenshot::new(path, args.frames));
    }
    if let Some(e) = args.episode {
        app.apply(ui::UiCommand::Playback(
            ui::playback::PlaybackCommand::Open(e),
        ));
    }
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("dexstudio")
            .with_inner_size([1500.0, 900.0]),
        ..Default::default()
    };
    eframe::run_native("dexstudio", options, Box::new(move |_cc| Ok(Box::new(app))))
        .map_err(|e| anyhow!("{e}"))
        .context(
            "could not open the dexstudio window (is there a display? on a machine without one, \
             run under `xvfb-run`, or use the headless subcommands: `dexstudio --help`)",
        )
}

#[cfg(test)]
mod latent_fit_tests;
#[cfg(test)]
mod rollout_tests;
#[cfg(test)]
mod task_tests;
#[cfg(test)]
mod tests;
