//! The MARC policy's app side: recorded episodes in, demonstrations out
//! ([`dataset`]); the network, its trainer and inference live in
//! `control::policy`.

pub mod dataset;
