//! Pretrained backbone weights: a torchvision ResNet-18 state dict
//! (`conv1.weight`, `bn1.weight`, `layer1.0.conv1.weight`, …, as
//! safetensors) loaded by name into every stream's encoder. The network's
//! GroupNorm takes the BatchNorm's affine weight and bias (its running
//! statistics have no GroupNorm counterpart and are ignored, as are `fc.*`
//! and the keypoint and projection layers the state dict does not have);
//! a one-channel (depth) stream takes the mean of `conv1`'s RGB filters.
//! Every backbone parameter the config needs must be in the file with its
//! shape: the widths of `paper` are torchvision's, those of `cpu` are not.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor, Var};

use super::error::{PolicyError, Result};
use super::spec::Stream;

/// What a backbone file filled: parameters per stream.
#[derive(Clone, Debug, PartialEq)]
pub struct BackboneLoad {
    pub per_stream: usize,
    pub streams: usize,
}

/// The torchvision name of one of our parameters: `encoders.<stream>.<name>`
/// for a backbone parameter, None for the keypoint and projection layers.
fn torchvision_name(ours: &str, stream: Stream) -> Option<&str> {
    let rest = ours
        .strip_prefix("encoders.")?
        .strip_prefix(stream.name())?;
    let name = rest.strip_prefix('.')?;
    (name.starts_with("conv1.") || name.starts_with("bn1.") || name.starts_with("layer"))
        .then_some(name)
}

/// Reads `path` and sets every encoder's backbone parameters in `vars`.
pub fn load_backbone(vars: &HashMap<String, Var>, path: &Path) -> Result<BackboneLoad> {
    let bad = |reason: String| PolicyError::Checkpoint {
        path: path.into(),
        reason,
    };
    let file = candle_core::safetensors::load(path, &Device::Cpu)
        .map_err(|e| bad(format!("not a readable safetensors file: {e}")))?;
    let mut names: Vec<&String> = vars.keys().collect();
    names.sort();
    let mut missing = Vec::new();
    let mut filled = 0usize;
    for s in Stream::ALL {
        for ours in &names {
            let Some(tv) = torchvision_name(ours, s) else {
                continue;
            };
            let var = &vars[*ours];
            let want = var.as_tensor().dims().to_vec();
            let Some(t) = file.get(tv) else {
                missing.push(tv.to_owned());
                continue;
            };
            let mut t = t.to_dtype(DType::F32)?;
            if tv == "conv1.weight" && want.get(1) == Some(&1) && t.dims().get(1) == Some(&3) {
                t = t.mean_keepdim(1)?;
            }
            if t.dims() != want.as_slice() {
                return Err(bad(format!(
                    "{tv}: shape {:?} in the file, {want:?} in the {} encoder (a torchvision \
                     ResNet-18 fits the `paper` widths 64, 128, 256, 512 only)",
                    t.dims(),
                    s.name()
                )));
            }
            var.set(&t.contiguous()?)?;
            filled += 1;
        }
    }
    if !missing.is_empty() {
        missing.sort();
        missing.dedup();
        let n = missing.len();
        missing.truncate(5);
        return Err(bad(format!(
            "{n} backbone parameters are not in the file, e.g. {} (expected torchvision \
             ResNet-18 names)",
            missing.join(", ")
        )));
    }
    Ok(BackboneLoad {
        per_stream: filled / Stream::ALL.len(),
        streams: Stream::ALL.len(),
    })
}

/// The torchvision state dict of a network's scene-RGB backbone, as a
/// file `load_backbone` reads (tests and tools).
pub fn save_as_torchvision(vars: &HashMap<String, Var>, path: &Path) -> Result<()> {
    let mut out: HashMap<String, Tensor> = HashMap::new();
    for (ours, var) in vars {
        if let Some(tv) = torchvision_name(ours, Stream::SceneRgb) {
            out.insert(tv.to_owned(), var.as_tensor().copy()?);
        }
    }
    candle_core::safetensors::save(&out, path).map_err(|e| PolicyError::Checkpoint {
        path: path.into(),
        reason: format!("writing: {e}"),
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::policy::config::{PolicyConfig, Variant};
    use crate::policy::data::{Demo, PolicyDataset};
    use crate::policy::train::Trainer;

    fn trainer(seed: u64) -> Trainer {
        let cfg = PolicyConfig::tiny();
        let demo = Demo::synthetic(&cfg, "d", 12, 1);
        Trainer::new(
            cfg,
            Variant::Marc,
            PolicyDataset::new(vec![demo]).unwrap(),
            vec![],
            seed,
        )
        .unwrap()
    }

    fn values(vars: &HashMap<String, Var>, name: &str) -> Vec<f32> {
        vars[name]
            .as_tensor()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap()
    }

    #[test]
    fn a_torchvision_state_dict_fills_every_streams_backbone() {
        let dir = std::env::temp_dir().join(format!("dexstudio-backbone-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("resnet18.safetensors");
        // The source network's scene-RGB backbone, under torchvision names.
        let source = trainer(1);
        save_as_torchvision(&source.vars(), &file).unwrap();
        let mut t = trainer(2);
        let got = t.load_backbone(&file).unwrap();
        assert_eq!(got.streams, 5);
        assert!(got.per_stream > 10, "{got:?}");
        let (src, dst) = (source.vars(), t.vars());
        for s in ["scene_rgb", "wrist_rgb", "template"] {
            for p in ["conv1.weight", "layer1.0.conv2.weight", "bn1.bias"] {
                let name = format!("encoders.{s}.{p}");
                assert_eq!(
                    values(&dst, &name),
                    values(&src, &format!("encoders.scene_rgb.{p}"))
                );
            }
        }
        // Depth: conv1 is the mean of the RGB filters.
        let rgb = values(&src, "encoders.scene_rgb.conv1.weight");
        let depth = values(&dst, "encoders.scene_depth.conv1.weight");
        let k = 7 * 7;
        assert_eq!(depth.len() * 3, rgb.len());
        let (o, i) = (1, 5);
        let mean = (rgb[o * 3 * k + i] + rgb[o * 3 * k + k + i] + rgb[o * 3 * k + 2 * k + i]) / 3.0;
        assert!((depth[o * k + i] - mean).abs() < 1e-6);
        // The keypoints and projections are not the backbone's: untouched.
        let kp = "encoders.scene_rgb.keypoints.weight";
        assert_ne!(values(&dst, kp), values(&src, kp));
        // The checkpoint's average starts at the loaded weights.
        let tensors = t.tensors().unwrap();
        assert_eq!(
            tensors["encoders.wrist_rgb.conv1.weight"].1,
            values(&src, "encoders.scene_rgb.conv1.weight")
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_file_with_other_names_or_shapes_is_refused_with_the_name() {
        let dir =
            std::env::temp_dir().join(format!("dexstudio-backbone-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let dev = Device::Cpu;
        let missing = dir.join("missing.safetensors");
        let mut m: HashMap<String, Tensor> = HashMap::new();
        m.insert(
            "conv1.weight".into(),
            Tensor::zeros((4, 3, 7, 7), DType::F32, &dev).unwrap(),
        );
        candle_core::safetensors::save(&m, &missing).unwrap();
        let e = trainer(1).load_backbone(&missing).unwrap_err().to_string();
        assert!(
            e.contains("not in the file") && e.contains("bn1.weight"),
            "{e}"
        );
        let wide = dir.join("wide.safetensors");
        m.insert(
            "conv1.weight".into(),
            Tensor::zeros((64, 3, 7, 7), DType::F32, &dev).unwrap(),
        );
        candle_core::safetensors::save(&m, &wide).unwrap();
        let e = trainer(1).load_backbone(&wide).unwrap_err().to_string();
        assert!(e.contains("conv1.weight: shape [64, 3, 7, 7]"), "{e}");
        std::fs::write(dir.join("junk.safetensors"), b"not a file").unwrap();
        let e = trainer(1)
            .load_backbone(&dir.join("junk.safetensors"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a readable safetensors file"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
