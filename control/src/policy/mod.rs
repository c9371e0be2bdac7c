//! MARC, the mask-aware flow-matching policy (paper Sec. 4.3, App. S3), and
//! its baseline sDiT (the same network with masking off).
//!
//! [`spec`] is the observation and action layout every part agrees on,
//! [`config`] the network and training settings (`paper`, `cpu`, a TOML
//! file), [`data`] the in-memory demonstrations the trainer reads (the app
//! fills them from recorded episodes), [`net`] the candle network (ResNet-18
//! with GroupNorm and SpatialSoftmax per image stream, a DiT with adaLN-Zero
//! over the action chunk, cross-attention to the visual tokens), [`flow`] the
//! flow-matching loss and the Euler sampler, [`sampler`] the same sampler's
//! DiT in plain Rust for one observation (what inference runs), [`train`] the trainer,
//! [`checkpoint`] the safetensors file and its metadata, [`backbone`]
//! pretrained torchvision ResNet-18 weights for the encoders, [`infer`] a loaded
//! policy answering one observation with one action chunk. The layout and
//! every choice the paper leaves open are in `docs/policy.md`.

pub mod backbone;
pub mod checkpoint;
pub mod config;
pub mod conv;
pub mod data;
pub mod error;
pub mod flow;
pub mod infer;
pub mod net;
pub mod sampler;
pub mod spec;
pub mod train;

pub use checkpoint::{Checkpoint, CheckpointMeta};
pub use config::{PolicyConfig, Variant};
pub use data::{Demo, Image, PolicyDataset};
pub use error::PolicyError;
pub use infer::{Chunk, Observation, ObservationStep, Policy};
pub use spec::{ACTION_DIM, N_STREAMS, STATE_DIM, STEP_DIM, Stream};
