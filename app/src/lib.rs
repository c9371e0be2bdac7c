//! dexstudio as a library: the session loop, the GUI, the headless
//! subcommands. The `dexstudio` binary (`main.rs`) parses the command line
//! and calls into these; benchmarks and cross-crate scenarios use them too.

pub mod cli;
pub mod grounding;
pub mod gui;
pub mod hands;
pub mod operator_latent;
pub mod plot;
pub mod policy;
pub mod session;
pub mod task;
