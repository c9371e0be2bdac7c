//! Calibration logs: the rig's samples on `/calibration/sample`, read back
//! as `control::calibration::RigSample`s for training.

use std::path::Path;

use control::calibration::{PrimitiveKind, RigSample};
use nalgebra::Vector3;
use retarget::FingerName;

use crate::error::{RecorderError, Result};
use crate::reader::EpisodeReader;
use crate::schema::{topic, v1};

/// Every rig sample of a calibration log, with the log's hand name.
pub fn read_samples(path: &Path) -> Result<(String, Vec<RigSample>)> {
    let mut r = EpisodeReader::open(path)?;
    let hand = r.meta()?.hand;
    let bad = |reason: String| RecorderError::Format {
        path: path.to_path_buf(),
        reason,
    };
    let has = r
        .channels()
        .iter()
        .any(|c| c.topic == topic::CALIBRATION && c.messages > 0);
    if !has {
        return Err(bad(format!(
            "no {} messages: not a calibration log (record one with `dexstudio calibrate`)",
            topic::CALIBRATION
        )));
    }
    let mut out = Vec::new();
    for (t, m) in r.read_topic::<v1::CalibrationSample>(topic::CALIBRATION)? {
        let finger = FingerName::ALL
            .into_iter()
            .find(|f| f.as_str() == m.finger)
            .ok_or_else(|| bad(format!("sample at {t} ns names finger {:?}", m.finger)))?;
        let primitive = PrimitiveKind::from_name(&m.primitive).ok_or_else(|| {
            bad(format!(
                "sample at {t} ns names primitive {:?}",
                m.primitive
            ))
        })?;
        let f = m.force_in_root_n.unwrap_or_default();
        out.push(RigSample {
            t_ns: t,
            trial: m.trial,
            finger,
            excited: m.excited_dofs.iter().map(|&d| d as usize).collect(),
            primitive,
            loaded: m.loaded,
            q_rad: m.q_rad,
            q_dot_rad_s: m.q_dot_rad_s,
            effort_proxy: m.effort_proxy,
            q_cmd_rad: m.q_cmd_rad,
            force_in_root_n: Vector3::new(f.x, f.y, f.z),
            tau_nm: m.tau_nm,
            // Logs from before the spring was logged: a string only.
            tether: devices::TetherSetup {
                slack_m: m.slack_m,
                spring_n_per_m: if m.spring_n_per_m > 0.0 {
                    m.spring_n_per_m
                } else {
                    f64::INFINITY
                },
                lateral_rad: m.pull_lateral_rad,
            },
        });
    }
    Ok((hand, out))
}
