//! dexstudio — the operator's workbench for dexterous hands.
//!
//! With no arguments it opens the GUI on the default hand; every feature has
//! a headless subcommand as well.

mod cli;
mod gui;
mod hands;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "dexstudio",
    version,
    about = "Teleoperate, record and replay dexterous robot hands"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Open the GUI (the default when no subcommand is given).
    Gui(gui::GuiArgs),
    /// List the bundled hands, or describe any URDF's fingers, chains and limits.
    Hands(cli::hands::HandsArgs),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        None => gui::run(gui::GuiArgs::default()),
        Some(Command::Gui(args)) => gui::run(args),
        Some(Command::Hands(args)) => cli::hands::run(&args, &mut std::io::stdout().lock()),
    }
}
