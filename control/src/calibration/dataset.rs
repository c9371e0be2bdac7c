//! Training sets from rig samples, by motor group (paper Table S3): every
//! query of a group (e.g. each j3/j4 joint of every Wuji finger) becomes a
//! series of per-step features [q, q̇, τ̃] for its joints and targets τ for
//! them, in the layout the predictor feeds its models (oldest step first,
//! joint-major within a step). Split 80/10/10 by trial (seeded).

use std::collections::{BTreeMap, BTreeSet};

use retarget::Hand;
use retarget::rng::Rng;

use super::{CalibrationError, RigSample};
use crate::predictor::motor_groups;

/// One query's time series within one trial.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    pub trial: u32,
    pub loaded: bool,
    /// [steps × features]
    pub x: Vec<f32>,
    /// [steps × outputs]
    pub y: Vec<f32>,
    pub steps: usize,
}

/// Which split a trial belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Split {
    Train,
    Validation,
    Test,
}

/// The data of one motor group.
#[derive(Clone, Debug, PartialEq)]
pub struct GroupData {
    pub name: String,
    /// Dof sets the group's model answers for (the predictor's queries).
    pub queries: Vec<Vec<usize>>,
    pub features: usize,
    pub outputs: usize,
    pub series: Vec<Series>,
}

/// All groups of a hand, with the trial split.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibrationSet {
    pub hand_name: String,
    pub groups: Vec<GroupData>,
    pub split: BTreeMap<u32, Split>,
}

impl CalibrationSet {
    /// Minimum trials needed to train and test (so that 10 % of them make a
    /// test set of at least a few trials).
    pub const MIN_TRIALS: usize = 20;
    /// Minimum trials per finger the logs hold trials of: 10 % of them
    /// make one test and one validation trial, and the rest a training set
    /// (with 5, a 25-trial log trained models 135 %–11 000 % off).
    pub const MIN_TRIALS_PER_FINGER: usize = 10;

    /// Builds the set; errors (before any training) when the samples do not
    /// match the hand or are too few.
    pub fn build(hand: &Hand, samples: &[RigSample], seed: u64) -> Result<Self, CalibrationError> {
        let hand_name = hand.name.as_str();
        let n = hand.model.dof_count();
        for s in samples.iter().take(1) {
            for (what, v) in [
                ("q", &s.q_rad),
                ("q̇", &s.q_dot_rad_s),
                ("τ̃", &s.effort_proxy),
                ("τ", &s.tau_nm),
            ] {
                if v.len() != n {
                    return Err(CalibrationError::Mismatch(format!(
                        "the log has {} values of {what} per sample; hand {hand_name} has {n} joints — recorded with another hand?",
                        v.len()
                    )));
                }
            }
        }
        let mut by_trial: BTreeMap<u32, Vec<&RigSample>> = BTreeMap::new();
        for s in samples {
            if s.q_rad.len() != n
                || s.q_dot_rad_s.len() != n
                || s.effort_proxy.len() != n
                || s.tau_nm.len() != n
            {
                return Err(CalibrationError::Mismatch(format!(
                    "sample at {} ns of trial {} has the wrong number of joints for {hand_name}",
                    s.t_ns, s.trial
                )));
            }
            if let Some((what, v)) = [
                ("q", &s.q_rad),
                ("q̇", &s.q_dot_rad_s),
                ("τ̃", &s.effort_proxy),
                ("τ", &s.tau_nm),
            ]
            .into_iter()
            .find_map(|(what, v)| v.iter().find(|x| !x.is_finite()).map(|x| (what, *x)))
            {
                return Err(CalibrationError::Data(format!(
                    "sample at {} ns of trial {} has {what} = {v}: a corrupt log?",
                    s.t_ns, s.trial
                )));
            }
            if hand.finger(s.finger).is_none() {
                return Err(CalibrationError::Mismatch(format!(
                    "the log tethers a {} finger; hand {hand_name} has none",
                    s.finger.as_str()
                )));
            }
            by_trial.entry(s.trial).or_default().push(s);
        }
        let loaded = by_trial.values().filter(|t| t[0].loaded).count();
        if by_trial.len() < Self::MIN_TRIALS || loaded < Self::MIN_TRIALS / 2 {
            return Err(CalibrationError::Data(format!(
                "{} trials ({loaded} with the string attached): at least {} (half of them loaded) are needed for an 80/10/10 split",
                by_trial.len(),
                Self::MIN_TRIALS
            )));
        }
        // Split by trial, stratified by finger so that every motor group
        // (the thumb has its own) has validation and test trials.
        let mut by_finger: BTreeMap<usize, Vec<u32>> = BTreeMap::new();
        for (&id, rows) in &by_trial {
            by_finger
                .entry(rows[0].finger.index())
                .or_default()
                .push(id);
        }
        if let Some((finger, ids)) = by_finger
            .iter()
            .find(|(_, ids)| ids.len() < Self::MIN_TRIALS_PER_FINGER)
        {
            return Err(CalibrationError::Data(format!(
                "the {} finger has {} trials: at least {} per finger are needed (one test and \
                 one validation trial, the rest to train on)",
                retarget::FingerName::ALL
                    .get(*finger)
                    .map_or("?", |f| f.as_str()),
                ids.len(),
                Self::MIN_TRIALS_PER_FINGER
            )));
        }
        let mut rng = Rng::new(seed ^ 0x5eed);
        let mut split = BTreeMap::new();
        for ids in by_finger.values_mut() {
            for i in (1..ids.len()).rev() {
                let j = (rng.uniform() * (i + 1) as f64) as usize % (i + 1);
                ids.swap(i, j);
            }
            let n_test = (ids.len() / 10).max(1);
            let n_val = (ids.len() / 10).max(1);
            for (k, id) in ids.iter().enumerate() {
                let s = if k < n_test {
                    Split::Test
                } else if k < n_test + n_val {
                    Split::Validation
                } else {
                    Split::Train
                };
                split.insert(*id, s);
            }
        }
        let mut groups = Vec::new();
        for (name, queries) in motor_groups(hand) {
            if queries.is_empty() {
                continue;
            }
            let joints = queries[0].len();
            let features = 3 * joints;
            let mut series = Vec::new();
            for (&trial, rows) in &by_trial {
                let finger = match hand.finger(rows[0].finger) {
                    Some(f) => f,
                    None => continue,
                };
                let fd: BTreeSet<usize> = finger.dofs.iter().copied().collect();
                for q in queries.iter().filter(|q| q.iter().all(|d| fd.contains(d))) {
                    let steps = rows.len();
                    let mut x = Vec::with_capacity(steps * features);
                    let mut y = Vec::with_capacity(steps * joints);
                    for r in rows {
                        for &d in q {
                            x.extend([
                                r.q_rad[d] as f32,
                                r.q_dot_rad_s[d] as f32,
                                r.effort_proxy[d] as f32,
                            ]);
                        }
                        for &d in q {
                            y.push(r.tau_nm[d] as f32);
                        }
                    }
                    series.push(Series {
                        trial,
                        loaded: rows[0].loaded,
                        x,
                        y,
                        steps,
                    });
                }
            }
            groups.push(GroupData {
                name: name.to_string(),
                queries,
                features,
                outputs: joints,
                series,
            });
        }
        Ok(Self {
            hand_name: hand_name.to_string(),
            groups,
            split,
        })
    }
}

/// Windows of `history` steps (padded at a trial's start with its first
/// step: the finger was still before the trial), flattened oldest first,
/// for the series of one split.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Windows {
    pub history: usize,
    pub features: usize,
    pub outputs: usize,
    /// [count × history × features]
    pub x: Vec<f32>,
    /// [count × outputs]
    pub y: Vec<f32>,
    /// The target of every step of each window, [count × history ×
    /// outputs] (filled only when asked for: recurrent models learn from
    /// the output after every step, not only the last).
    pub y_steps: Vec<f32>,
    pub count: usize,
}

impl Windows {
    pub fn build(
        group: &GroupData,
        split: &BTreeMap<u32, Split>,
        which: Split,
        history: usize,
    ) -> Self {
        Self::build_with(group, split, which, history, false)
    }

    /// As [`Self::build`], with the per-step targets when `steps`.
    pub fn build_with(
        group: &GroupData,
        split: &BTreeMap<u32, Split>,
        which: Split,
        history: usize,
        steps: bool,
    ) -> Self {
        let f = group.features;
        let o = group.outputs;
        let mut w = Windows {
            history,
            features: f,
            outputs: o,
            ..Default::default()
        };
        for s in group
            .series
            .iter()
            .filter(|s| split.get(&s.trial) == Some(&which))
        {
            for t in 0..s.steps {
                for k in 0..history {
                    let src = (t + k + 1).saturating_sub(history);
                    w.x.extend_from_slice(&s.x[src * f..(src + 1) * f]);
                    if steps {
                        w.y_steps.extend_from_slice(&s.y[src * o..(src + 1) * o]);
                    }
                }
                w.y.extend_from_slice(&s.y[t * o..(t + 1) * o]);
                w.count += 1;
            }
        }
        w
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use retarget::FingerName;

    /// `per_finger[i]` trials of two samples each on finger i, every other
    /// one loaded.
    fn samples(hand: &Hand, per_finger: &[usize]) -> Vec<RigSample> {
        let n = hand.model.dof_count();
        let mut out = Vec::new();
        let mut trial = 0;
        for (f, &count) in per_finger.iter().enumerate() {
            for k in 0..count {
                for t in 0..2u64 {
                    out.push(RigSample {
                        t_ns: t,
                        trial,
                        finger: FingerName::ALL[f],
                        excited: vec![],
                        primitive: super::super::PrimitiveKind::Linear,
                        loaded: k % 2 == 0,
                        q_rad: vec![0.1; n],
                        q_dot_rad_s: vec![0.0; n],
                        effort_proxy: vec![0.0; n],
                        q_cmd_rad: vec![0.1; n],
                        force_in_root_n: nalgebra::Vector3::zeros(),
                        tau_nm: vec![0.0; n],
                        tether: devices::TetherSetup::string(0.0),
                    });
                }
                trial += 1;
            }
        }
        out
    }

    /// D17: a 25-trial log (five per finger) passed the 20-trial minimum and
    /// trained bundles 135 %–11 000 % off; each finger needs its own ten.
    /// A non-finite value (a corrupt log) is named, not trained on.
    #[test]
    fn too_few_trials_per_finger_and_non_finite_samples_are_refused() {
        let hand = retarget::bundled::find("inspire").unwrap().load().unwrap();
        let e = CalibrationSet::build(&hand, &samples(&hand, &[5; 5]), 0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("has 5 trials: at least 10 per finger"), "{e}");
        let e = CalibrationSet::build(&hand, &samples(&hand, &[12, 12, 12, 12, 4]), 0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("the pinky finger has 4 trials"), "{e}");
        let good = samples(&hand, &[10; 5]);
        let set = CalibrationSet::build(&hand, &good, 0).unwrap();
        assert_eq!(set.split.len(), 50);
        for bad in [f64::NAN, f64::INFINITY] {
            let mut s = good.clone();
            s[17].tau_nm[1] = bad;
            let e = CalibrationSet::build(&hand, &s, 0).unwrap_err().to_string();
            assert!(
                e.contains("of trial 8 has τ = ") && e.contains("corrupt"),
                "{e}"
            );
        }
    }

    #[test]
    fn windows_pad_at_the_start_and_are_oldest_first() {
        let g = GroupData {
            name: "g".into(),
            queries: vec![vec![0]],
            features: 3,
            outputs: 1,
            series: vec![Series {
                trial: 7,
                loaded: true,
                x: (0..12).map(|v| v as f32).collect(),
                y: vec![10.0, 11.0, 12.0, 13.0],
                steps: 4,
            }],
        };
        let split = BTreeMap::from([(7, Split::Train)]);
        let w = Windows::build(&g, &split, Split::Train, 2);
        assert_eq!(w.count, 4);
        // t = 0: [step0, step0]; t = 3: [step2, step3].
        assert_eq!(&w.x[..6], &[0., 1., 2., 0., 1., 2.]);
        assert_eq!(&w.x[18..24], &[6., 7., 8., 9., 10., 11.]);
        assert_eq!(w.y, vec![10.0, 11.0, 12.0, 13.0]);
        assert!(w.y_steps.is_empty());
        let s = Windows::build_with(&g, &split, Split::Train, 2, true);
        assert_eq!((s.x.clone(), s.y.clone()), (w.x.clone(), w.y.clone()));
        // t = 0: [y0, y0]; t = 3: [y2, y3].
        assert_eq!(s.y_steps, vec![10., 10., 10., 11., 11., 12., 12., 13.]);
        assert_eq!(Windows::build(&g, &split, Split::Test, 2).count, 0);
    }
}
