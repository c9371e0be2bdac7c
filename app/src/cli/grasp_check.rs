//! G_h on grasps: a calibration bundle run over session episodes whose
//! `/hand/torque` is the simulator's true torque (recorded with
//! `dexstudio record --ideal-torque`), against that torque. The rig's
//! held-out trials come from the same excitation as its training trials;
//! grasps load the joints differently (several joints at once, sideways,
//! held for seconds) — what the contact channel meets in use.

use std::path::Path;

use anyhow::{Context, Result, bail};
use recorder::replay::Recording;
use recorder::schema::{topic, v1};
use serde::Serialize;

use crate::session::SIM_TRUE_TORQUE;

/// |τ| above which a joint counts as loaded (in contact), N·m.
pub const CONTACT_NM: f64 = 0.02;

/// How a bundle did on the episodes.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct GraspCheck {
    pub episodes: usize,
    /// Joint samples (ticks × joints) in contact.
    pub contact_samples: usize,
    /// RMS of the torque error over RMS of the true torque, joints in
    /// contact.
    pub contact_rms_rel: f64,
    /// RMS torque error of joints without contact (what G_h reads in free
    /// motion), N·m.
    pub free_rms_nm: f64,
    /// The same in contact, by motor group (Table S3) and joint.
    pub groups: Vec<GroupCheck>,
}

/// The error in contact of one joint of a motor group (e.g. the Inspire
/// thumb's second joint), over all its queries.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct GroupCheck {
    pub group: String,
    /// Which joint of the group's queries (0 = the first).
    pub joint: usize,
    pub contact_samples: usize,
    pub contact_rms_rel: f64,
    /// RMS of the true torque in contact, N·m.
    pub contact_rms_nm: f64,
}

/// One tick of a recorded grasp: what the hand reported and the true τ.
#[derive(Clone, Debug, PartialEq)]
struct Tick {
    q_rad: Vec<f64>,
    q_dot_rad_s: Vec<f64>,
    effort_proxy: Vec<f64>,
    tau_nm: Vec<f64>,
}

/// Recorded grasps with the true torque, read and checked up front (before
/// a long training run starts).
#[derive(Clone, Debug, PartialEq)]
pub struct Grasps {
    episodes: Vec<Vec<Tick>>,
}

impl Grasps {
    /// Reads every episode under `path` (a file or a directory); each must
    /// be of `hand` (by name) and carry the simulator's true torque.
    pub fn load(hand: &retarget::Hand, path: &Path) -> Result<Self> {
        let hand_name = hand.name.as_str();
        let n = hand.model.dof_count();
        let mut episodes = Vec::new();
        for ep in recorder::catalog::mcap_files(path, "an episode")? {
            let mut reader = recorder::EpisodeReader::open(&ep)
                .with_context(|| format!("reading {}", ep.display()))?;
            let meta = reader.meta()?;
            if meta.hand != hand_name {
                bail!(
                    "{} was recorded with hand {:?}, not {hand_name:?}",
                    ep.display(),
                    meta.hand
                );
            }
            let rec = Recording::load(&mut reader)
                .with_context(|| format!("reading {}", ep.display()))?;
            let torque = reader.read_topic::<v1::JointTorque>(topic::TORQUE)?;
            if let Some((_, m)) = torque
                .iter()
                .find(|(_, m)| m.calibration_id != SIM_TRUE_TORQUE)
            {
                bail!(
                    "{}: its torque comes from {:?}, not the simulator's true torque — record \
                     the episodes with `dexstudio record --ideal-torque`",
                    ep.display(),
                    m.calibration_id
                );
            }
            let mut ticks = Vec::with_capacity(rec.hand_frames.len());
            let mut k = 0;
            for frame in rec.hand_frames.iter() {
                let s = &frame.state;
                // The torque record of the same tick (stamped with the hand
                // read).
                while k < torque.len() && torque[k].0 < s.t_ns {
                    k += 1;
                }
                let Some((_, truth)) = torque.get(k) else {
                    break;
                };
                if truth.tau_nm.len() != n {
                    bail!(
                        "{}: torque records have {} joints, the hand {n}",
                        ep.display(),
                        truth.tau_nm.len()
                    );
                }
                ticks.push(Tick {
                    q_rad: s.q_rad.clone(),
                    q_dot_rad_s: s.q_dot_rad_s.clone(),
                    effort_proxy: s.effort_proxy.clone(),
                    tau_nm: truth.tau_nm.clone(),
                });
            }
            episodes.push(ticks);
        }
        Ok(Self { episodes })
    }

    /// Runs the bundle `bytes` (named `file`) over every episode, a fresh
    /// predictor per episode (its history starts empty, as in a new
    /// session).
    pub fn score(&self, bytes: &[u8], file: &str, hand: &retarget::Hand) -> Result<GraspCheck> {
        let n = hand.model.dof_count();
        let mut tau = vec![0.0; n];
        // Each dof's (group, joint within the group's queries) row.
        let mut rows: Vec<(String, usize)> = Vec::new();
        let mut row_of = vec![None; n];
        for (name, queries) in control::predictor::motor_groups(hand) {
            for q in &queries {
                for (joint, &d) in q.iter().enumerate() {
                    let key = (name.to_string(), joint);
                    let r = match rows.iter().position(|k| *k == key) {
                        Some(r) => r,
                        None => {
                            rows.push(key);
                            rows.len() - 1
                        }
                    };
                    if let Some(slot) = row_of.get_mut(d) {
                        *slot = Some(r);
                    }
                }
            }
        }
        // (err², τ², count) per row.
        let mut by_row = vec![(0f64, 0f64, 0usize); rows.len()];
        let (mut err2_c, mut true2_c, mut count_c) = (0f64, 0f64, 0usize);
        let (mut err2_f, mut count_f) = (0f64, 0usize);
        for ticks in &self.episodes {
            let (mut predictor, _) = control::predictor::predictor_from_bundle(bytes, file, hand)?;
            for t in ticks {
                predictor.push(&t.q_rad, &t.q_dot_rad_s, &t.effort_proxy)?;
                predictor.predict(&mut tau);
                for (d, (p, &truth)) in tau.iter().zip(&t.tau_nm).enumerate() {
                    let e = p - truth;
                    if truth.abs() > CONTACT_NM {
                        err2_c += e * e;
                        true2_c += truth * truth;
                        count_c += 1;
                        if let Some(r) = row_of[d] {
                            by_row[r].0 += e * e;
                            by_row[r].1 += truth * truth;
                            by_row[r].2 += 1;
                        }
                    } else {
                        err2_f += e * e;
                        count_f += 1;
                    }
                }
            }
        }
        let groups = rows
            .into_iter()
            .zip(by_row)
            .map(|((group, joint), (e2, t2, c))| GroupCheck {
                group,
                joint,
                contact_samples: c,
                contact_rms_rel: (e2 / t2.max(1e-12)).sqrt(),
                contact_rms_nm: (t2 / c.max(1) as f64).sqrt(),
            })
            .collect();
        Ok(GraspCheck {
            episodes: self.episodes.len(),
            contact_samples: count_c,
            contact_rms_rel: (err2_c / true2_c.max(1e-12)).sqrt(),
            free_rms_nm: (err2_f / count_f.max(1) as f64).sqrt(),
            groups,
        })
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use crate::cli::record::{RecordArgs, run as record};

    /// Two grasps of `hand_name` recorded with the true torque into `dir`
    /// (emptied first), scored with the shipped bundle.
    fn shipped_on_ideal_grasps(hand_name: &str, dir: &Path) -> (retarget::Hand, GraspCheck) {
        let _ = std::fs::remove_dir_all(dir);
        let mut args = RecordArgs::test_args(hand_name, dir.to_path_buf(), 2);
        args.ideal_torque = true;
        record(&args).unwrap();
        let hand = crate::hands::load(&crate::hands::HandSource::Bundled(hand_name)).unwrap();
        let (file, bytes) = control::calibration::shipped_bundle(hand.family).unwrap();
        let c = Grasps::load(&hand, dir)
            .unwrap()
            .score(bytes, file, &hand)
            .unwrap();
        eprintln!("{c:?}");
        (hand, c)
    }

    /// Wuji grasps recorded with the true torque: the shipped G_h reads
    /// them, in contact, with a bounded error and near zero in free motion;
    /// episodes without the true torque are refused.
    #[test]
    fn the_shipped_wuji_model_on_recorded_grasps() {
        let dir = std::env::temp_dir().join(format!("dexstudio-grasp-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let (hand, c) = shipped_on_ideal_grasps("wuji", &dir.join("ideal"));
        assert_eq!(c.episodes, 2);
        assert!(c.contact_samples > 200, "{c:?}");
        assert!(c.contact_rms_rel < 0.8, "{c:?}");
        assert!(c.free_rms_nm < 0.05, "{c:?}");
        // Both Wuji groups, each joint of the pair: the rows add up.
        let names: Vec<(&str, usize)> = c
            .groups
            .iter()
            .map(|g| (g.group.as_str(), g.joint))
            .collect();
        assert_eq!(names, [("j1j2", 0), ("j1j2", 1), ("j3j4", 0)], "{c:?}");
        assert_eq!(
            c.groups.iter().map(|g| g.contact_samples).sum::<usize>(),
            c.contact_samples
        );

        let args = RecordArgs::test_args("wuji", dir.join("gh"), 1);
        record(&args).unwrap();
        let e = format!("{:#}", Grasps::load(&hand, &dir.join("gh")).unwrap_err());
        assert!(e.contains("--ideal-torque"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Inspire grasps: the shipped model reads the thumb's flexion too (the
    /// rig pulls a two-joint thumb from every side; pulled only against
    /// closing, the model read it 142 % off).
    #[test]
    fn the_shipped_inspire_model_on_recorded_grasps() {
        let dir = std::env::temp_dir().join(format!("dexstudio-grasp-i-{}", std::process::id()));
        let (_, c) = shipped_on_ideal_grasps("inspire", &dir);
        assert!(c.contact_samples > 200, "{c:?}");
        assert!(c.contact_rms_rel < 0.3, "{c:?}");
        let flexion = c
            .groups
            .iter()
            .find(|g| g.group == "thumb" && g.joint == 1)
            .expect("thumb flexion");
        assert!(flexion.contact_samples > 50, "{c:?}");
        assert!(flexion.contact_rms_rel < 0.8, "{c:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
