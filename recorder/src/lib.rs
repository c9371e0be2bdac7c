//! # recorder — the MCAP dataset
//!
//! Will hold the schemas, the writer thread, the reader, replay devices, the
//! episode catalog and annotations. Empty until its issue lands.
//!
//! Feature flags: none yet.
