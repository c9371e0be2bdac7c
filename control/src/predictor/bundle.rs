//! Calibration bundles: one hand's G_h — every motor group's model — in
//! one safetensors file with what it was calibrated on ([`BundleInfo`]),
//! written, read, re-packed and turned into a [`TorquePredictor`] for a hand.

use std::collections::HashMap;

use safetensors::{Dtype, SafeTensors, tensor::TensorView};

use super::groups::motor_groups;
use super::infer::{Group, TorquePredictor};
use super::model::{FORMAT_VERSION, TorqueModel, model_err};
use crate::error::{Error, Result};

/// Format tag of a calibration bundle: one hand's G_h, every motor group's
/// model (each itself a `dexstudio-torque-model` safetensors file, stored as
/// a U8 tensor named after its group), with what it was calibrated on in the
/// metadata: `hand`, `calibration_id`, `groups`, `sample_rate_hz` (the rig's
/// rate: the history spacing the models were trained on), `joints` (the
/// calibrated hand's independent dofs, comma-separated) and, when the
/// calibration measured it, `no_load_deadband_nm` (per dof, the held-out
/// no-load error G_h reads as torque on a free finger).
pub const BUNDLE_FORMAT: &str = "dexstudio-torque-bundle";

/// A calibration's id with its version: `calibration_id` plus the FNV-1a 64
/// hash of the bundle file, so that recordings made through two trainings
/// of the same calibration (the same `calibration_id`) tell them apart.
pub fn versioned_calibration_id(calibration_id: &str, bundle_bytes: &[u8]) -> String {
    format!(
        "{calibration_id}-{:016x}",
        retarget::tensor_file::content_hash(bundle_bytes)
    )
}

/// What a bundle was calibrated on.
#[derive(Clone, Debug, PartialEq)]
pub struct BundleInfo {
    /// The hand the rig ran on.
    pub hand: String,
    pub calibration_id: String,
    /// The rate the rig logged at: the models' history spacing.
    pub sample_rate_hz: f64,
    /// The calibrated hand's independent dofs, in order.
    pub joint_names: Vec<String>,
    /// Per dof: torque below which G_h cannot tell a load from a free
    /// finger (N·m), empty when not measured.
    pub no_load_deadband_nm: Vec<f64>,
}

impl BundleInfo {
    /// The no-load deadband for each dof of `hand` (N·m): a dof's own entry
    /// where the bundle names its joint, else the largest entry (a hand of
    /// the same family with joints of other names); zeros when the bundle
    /// measured none.
    pub fn deadband_for(&self, hand: &retarget::Hand) -> Vec<f64> {
        let m = &hand.model;
        if self.no_load_deadband_nm.is_empty() {
            return vec![0.0; m.dof_count()];
        }
        let widest = self.no_load_deadband_nm.iter().copied().fold(0.0, f64::max);
        m.dofs
            .iter()
            .map(|d| {
                let name = &m.joints[d.joint].name;
                self.joint_names
                    .iter()
                    .position(|j| j == name)
                    .map_or(widest, |k| self.no_load_deadband_nm[k])
            })
            .collect()
    }
}

/// A bundle's contents.
#[derive(Clone, Debug)]
pub struct Bundle {
    pub info: BundleInfo,
    pub models: Vec<(String, TorqueModel)>,
}

/// The hand family a calibration transfers within: pooled per-joint models
/// of one make of servo and finger (`wuji`, `wuji12`, `wuji15` share one);
/// a hand of no known family only its own.
fn calibration_family(family: retarget::HandFamily, hand_name: &str) -> &str {
    match family {
        retarget::HandFamily::Other => hand_name,
        f => f.as_str(),
    }
}

/// Packs per-group model files into one bundle.
pub fn write_bundle(info: &BundleInfo, groups: &[(String, Vec<u8>)]) -> Result<Vec<u8>> {
    if !(info.sample_rate_hz.is_finite() && info.sample_rate_hz > 0.0) {
        return Err(model_err(
            "<bundle>",
            format!("sample rate {} Hz must be positive", info.sample_rate_hz),
        ));
    }
    let mut meta = HashMap::new();
    meta.insert("format".to_string(), BUNDLE_FORMAT.to_string());
    meta.insert("version".to_string(), FORMAT_VERSION.to_string());
    meta.insert("hand".to_string(), info.hand.clone());
    meta.insert("calibration_id".to_string(), info.calibration_id.clone());
    meta.insert(
        "sample_rate_hz".to_string(),
        info.sample_rate_hz.to_string(),
    );
    meta.insert("joints".to_string(), info.joint_names.join(","));
    if !info.no_load_deadband_nm.is_empty() {
        let d: Vec<String> = info
            .no_load_deadband_nm
            .iter()
            .map(|v| format!("{v:.6}"))
            .collect();
        meta.insert("no_load_deadband_nm".to_string(), d.join(","));
    }
    let names: Vec<&str> = groups.iter().map(|(n, _)| n.as_str()).collect();
    meta.insert("groups".to_string(), names.join(","));
    let mut views = Vec::new();
    for (name, bytes) in groups {
        let v = TensorView::new(Dtype::U8, vec![bytes.len()], bytes)
            .map_err(|e| model_err(name, e.to_string()))?;
        views.push((name.clone(), v));
    }
    retarget::tensor_file::serialize(views, meta).map_err(|e| model_err("<bundle>", e))
}

/// Reads a bundle; `file` names it in errors.
pub fn read_bundle(bytes: &[u8], file: &str) -> Result<Bundle> {
    let st = SafeTensors::deserialize(bytes)
        .map_err(|e| model_err(file, format!("not a safetensors file: {e}")))?;
    let meta = bundle_metadata(bytes, file)?;
    let get = |k: &str| meta.get(k).cloned().unwrap_or_default();
    let sample_rate_hz: f64 = match meta.get("sample_rate_hz").map(|v| v.parse::<f64>()) {
        Some(Ok(r)) if r.is_finite() && r > 0.0 => r,
        Some(_) => {
            return Err(model_err(
                file,
                format!(
                    "sample_rate_hz {:?} is not a positive rate",
                    get("sample_rate_hz")
                ),
            ));
        }
        None => {
            return Err(model_err(
                file,
                "the bundle does not say which rate it was calibrated at (no sample_rate_hz: \
                 written before bundles carried it; retrain it with `dexstudio train torque`)"
                    .to_string(),
            ));
        }
    };
    let joint_names: Vec<String> = get("joints")
        .split(',')
        .filter(|j| !j.is_empty())
        .map(String::from)
        .collect();
    if joint_names.is_empty() {
        return Err(model_err(
            file,
            "the bundle does not name the joints it was calibrated on (no joints)".to_string(),
        ));
    }
    let mut no_load_deadband_nm = Vec::new();
    for v in get("no_load_deadband_nm")
        .split(',')
        .filter(|v| !v.is_empty())
    {
        match v.parse::<f64>() {
            Ok(d) if d.is_finite() && d >= 0.0 => no_load_deadband_nm.push(d),
            _ => {
                return Err(model_err(
                    file,
                    format!("no_load_deadband_nm entry {v:?} is not a non-negative torque"),
                ));
            }
        }
    }
    if !no_load_deadband_nm.is_empty() && no_load_deadband_nm.len() != joint_names.len() {
        return Err(model_err(
            file,
            format!(
                "no_load_deadband_nm has {} entries for {} joints",
                no_load_deadband_nm.len(),
                joint_names.len()
            ),
        ));
    }
    let models = group_models(&st, &meta, file)?
        .into_iter()
        .map(|(g, model, _)| (g, model))
        .collect();
    Ok(Bundle {
        info: BundleInfo {
            hand: get("hand"),
            calibration_id: get("calibration_id"),
            sample_rate_hz,
            joint_names,
            no_load_deadband_nm,
        },
        models,
    })
}

/// A bundle's hand and calibration id, from any version of the format.
pub fn bundle_hand_and_id(bytes: &[u8], file: &str) -> Result<(String, String)> {
    let meta = bundle_metadata(bytes, file)?;
    let get = |k: &str| meta.get(k).cloned().unwrap_or_default();
    Ok((get("hand"), get("calibration_id")))
}

/// A bundle's per-group model files as stored (group, safetensors bytes),
/// for re-packing them with new metadata. Reads no metadata but the groups.
pub fn bundle_files(bytes: &[u8], file: &str) -> Result<Vec<(String, Vec<u8>)>> {
    let st = SafeTensors::deserialize(bytes)
        .map_err(|e| model_err(file, format!("not a safetensors file: {e}")))?;
    let meta = bundle_metadata(bytes, file)?;
    Ok(group_models(&st, &meta, file)?
        .into_iter()
        .map(|(g, _, stored)| (g, stored.to_vec()))
        .collect())
}

/// A bundle's metadata, once its format tag says it is a bundle.
fn bundle_metadata(bytes: &[u8], file: &str) -> Result<HashMap<String, String>> {
    let (_, meta) =
        SafeTensors::read_metadata(bytes).map_err(|e| model_err(file, e.to_string()))?;
    let meta = meta.metadata().clone().unwrap_or_default();
    if meta.get("format").map(String::as_str) != Some(BUNDLE_FORMAT) {
        return Err(model_err(file, format!("not a {BUNDLE_FORMAT} file")));
    }
    Ok(meta)
}

/// Every group the metadata lists: its name, its model (checked) and the
/// model file as stored.
fn group_models<'a>(
    st: &SafeTensors<'a>,
    meta: &HashMap<String, String>,
    file: &str,
) -> Result<Vec<(String, TorqueModel, &'a [u8])>> {
    meta.get("groups")
        .map_or("", String::as_str)
        .split(',')
        .filter(|g| !g.is_empty())
        .map(|g| {
            let t = st
                .tensor(g)
                .map_err(|_| model_err(file, format!("group {g} is missing")))?;
            let model = TorqueModel::from_safetensors(t.data(), &format!("{file}:{g}"))?;
            Ok((g.to_string(), model, t.data()))
        })
        .collect()
}

/// G_h from a bundle for `hand` (its motor groups and queries), and what
/// the bundle says it was calibrated on. A bundle of another hand family is
/// refused; a bundle of the same hand must name the same joints (a URDF
/// that changed since the calibration is refused). Another hand of the same
/// family runs the family's pooled per-joint models (the deadband then
/// comes from the calibrated hand's joints of the same motor group).
pub fn predictor_from_bundle(
    bytes: &[u8],
    file: &str,
    hand: &retarget::Hand,
) -> Result<(TorquePredictor, BundleInfo)> {
    let Bundle { info, models } = read_bundle(bytes, file)?;
    let hand_name = hand.name.as_str();
    let bundle_family =
        calibration_family(retarget::HandFamily::from_hand_name(&info.hand), &info.hand);
    if bundle_family != calibration_family(hand.family, hand_name) {
        return Err(Error::WrongHand {
            file: file.to_owned(),
            bundle: info.hand.clone(),
            hand: hand_name.to_owned(),
            reason: format!("another hand family ({bundle_family})"),
        });
    }
    let names: Vec<&str> = hand
        .model
        .dofs
        .iter()
        .map(|d| hand.model.joints[d.joint].name.as_str())
        .collect();
    if info.hand == hand_name && names != info.joint_names {
        return Err(Error::WrongHand {
            file: file.to_owned(),
            bundle: info.hand.clone(),
            hand: hand_name.to_owned(),
            reason: format!(
                "its joints are {} but the bundle was calibrated on {}",
                names.join(","),
                info.joint_names.join(",")
            ),
        });
    }
    let mut groups = Vec::new();
    for (name, queries) in motor_groups(hand) {
        if queries.is_empty() {
            continue;
        }
        let model = models
            .iter()
            .find(|(g, _)| g == name)
            .map(|(_, m)| m.clone())
            .ok_or_else(|| model_err(file, format!("no model for motor group {name}")))?;
        groups.push(Group::new(name, model, queries)?);
    }
    Ok((TorquePredictor::new(groups, hand.model.dof_count())?, info))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tick::synthetic_lstm;

    #[test]
    fn bundles_round_trip_and_refuse_another_hand_family() {
        let hand = retarget::bundled::find("wuji")
            .and_then(|b| b.load().ok())
            .expect("wuji");
        let mut rng = retarget::rng::Rng::new(2);
        let files = vec![
            (
                "j1j2".to_string(),
                synthetic_lstm(&mut rng, 25, 6, 2, 8, 2).expect("lstm"),
            ),
            (
                "j3j4".to_string(),
                synthetic_lstm(&mut rng, 25, 3, 1, 8, 2).expect("lstm"),
            ),
        ];
        let info = BundleInfo {
            hand: "wuji".into(),
            calibration_id: "wuji-test".into(),
            sample_rate_hz: 20.0,
            joint_names: hand
                .model
                .dofs
                .iter()
                .map(|d| hand.model.joints[d.joint].name.clone())
                .collect(),
            no_load_deadband_nm: Vec::new(),
        };
        let bytes = write_bundle(&info, &files).expect("bundle");
        let (p, read) = predictor_from_bundle(&bytes, "b", &hand).expect("load");
        assert_eq!(read, info);
        assert_eq!(p.groups.len(), 2);
        let inspire = retarget::bundled::find("inspire")
            .and_then(|b| b.load().ok())
            .expect("inspire");
        let e = predictor_from_bundle(&bytes, "b", &inspire).expect_err("family");
        assert!(e.to_string().contains("calibrated for wuji"), "{e}");
        // The same hand name with other joints: a URDF changed since.
        let renamed = BundleInfo {
            joint_names: vec!["a".into(); info.joint_names.len()],
            ..info.clone()
        };
        let bytes = write_bundle(&renamed, &files).expect("bundle");
        let e = predictor_from_bundle(&bytes, "b", &hand).expect_err("joints");
        assert!(e.to_string().contains("calibrated on a,a"), "{e}");
        // Another hand of the family runs the pooled models.
        let wuji12 = retarget::bundled::find("wuji12")
            .and_then(|b| b.load().ok())
            .expect("wuji12");
        predictor_from_bundle(&bytes, "b", &wuji12).expect("family member");
        let e = read_bundle(&files[0].1, "plain").expect_err("not a bundle");
        assert!(e.to_string().contains("dexstudio-torque-bundle"), "{e}");
        let short = write_bundle(&info, &files[..1]).expect("bundle");
        let e = predictor_from_bundle(&short, "b", &hand).expect_err("missing group");
        assert!(e.to_string().contains("j3j4"), "{e}");
    }

    /// A bundle without its sample rate or joints (written before bundles
    /// carried them) is refused with what is missing.
    #[test]
    fn bundles_without_rate_or_joints_are_refused() {
        let mut rng = retarget::rng::Rng::new(3);
        let files = [(
            "j3j4".to_string(),
            synthetic_lstm(&mut rng, 5, 3, 1, 8, 2).expect("lstm"),
        )];
        let mut meta = HashMap::new();
        meta.insert("format".to_string(), BUNDLE_FORMAT.to_string());
        meta.insert("hand".to_string(), "wuji".to_string());
        meta.insert("groups".to_string(), "j3j4".to_string());
        let view = TensorView::new(Dtype::U8, vec![files[0].1.len()], &files[0].1).expect("view");
        let old = safetensors::serialize(vec![("j3j4".to_string(), view)], Some(meta.clone()))
            .expect("old bundle");
        let e = read_bundle(&old, "old").expect_err("no rate");
        assert!(e.to_string().contains("sample_rate_hz"), "{e}");
        meta.insert("sample_rate_hz".to_string(), "20".to_string());
        let view = TensorView::new(Dtype::U8, vec![files[0].1.len()], &files[0].1).expect("view");
        let old = safetensors::serialize(vec![("j3j4".to_string(), view)], Some(meta))
            .expect("old bundle");
        let e = read_bundle(&old, "old").expect_err("no joints");
        assert!(e.to_string().contains("joints"), "{e}");
    }
}
