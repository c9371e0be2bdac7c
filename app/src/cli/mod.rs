//! Headless subcommands.

pub mod hands;
