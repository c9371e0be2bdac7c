//! The MARC policy's app side: recorded episodes in, demonstrations out
//! ([`dataset`]); a trained policy as the session's source, on its own
//! inference thread, and a judged reach-and-lift rollout ([`rollout`]). The
//! network, its trainer and inference live in `control::policy`.

pub mod dataset;
pub mod rollout;
