//! # devices — one trait per device kind, and their backends
//!
//! Will hold the glove, tracker, pedal, hand, F/T, load-cell, camera and arm
//! traits with their plain timestamped sample types, the simulated world (the
//! embedded default) and the real drivers. Empty until the simulated-world
//! issue lands; it exists now so the layer stack is enforced from day one.
//!
//! Feature flags: none yet.
