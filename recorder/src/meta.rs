//! Episode metadata and annotations, stored as MCAP metadata records (string
//! key/value maps) so that any MCAP tool lists them.

use std::collections::BTreeMap;

use crate::error::{RecorderError, Result};

/// Name of the metadata record describing the episode.
pub const EPISODE_RECORD: &str = "dexstudio.episode";
/// Name of the metadata record describing the hand (joint names and limits).
pub const HAND_RECORD: &str = "dexstudio.hand";
/// Name of the metadata record holding the annotations.
pub const ANNOTATIONS_RECORD: &str = "dexstudio.annotations";
/// Version of the file layout (channels, records); bumped on a breaking change.
pub const DATASET_VERSION: &str = "1";

/// How an episode ended, as labelled by the operator.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Outcome {
    Success,
    Failure,
    #[default]
    Unlabelled,
}

impl Outcome {
    pub const ALL: [Outcome; 3] = [Outcome::Success, Outcome::Failure, Outcome::Unlabelled];

    pub fn name(self) -> &'static str {
        match self {
            Self::Success => "success",
            Self::Failure => "failure",
            Self::Unlabelled => "unlabelled",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|o| o.name() == name)
    }
}

/// What an episode is: written at the start of the recording and again,
/// with its end time and outcome, when it is finished.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EpisodeMeta {
    pub hand: String,
    pub task: String,
    pub object: String,
    pub operator: String,
    pub outcome: Outcome,
    /// Session-clock time of the first and last sample, ns.
    pub start_ns: u64,
    pub end_ns: Option<u64>,
    /// Wall-clock start, Unix ns (when the operator pressed record).
    pub wall_start_unix_ns: u64,
    /// Unix ns of session time 0: every MCAP log and publish time (and the
    /// Foxglove messages' `timestamp`s) is this plus the session time, so
    /// viewers show the wall-clock time. `None` when writing: the writer
    /// anchors the session clock to the wall clock as it starts. Read back
    /// `None` from files written before the anchor (log time was session
    /// time): [`Self::anchor_ns`] is then 0.
    pub clock_anchor_unix_ns: Option<u64>,
    pub software_version: String,
    /// Identifier of the torque calibration (G_h models) in use.
    pub calibration_id: String,
    /// The hand-pose latent its `/latent` ψ belong to
    /// (`retarget::latent::latent_id`); empty in files from before latents
    /// had ids.
    pub latent_id: String,
    /// The operator's hand scale the retargeter applied (calibrated from
    /// an open hand: `retarget::solver::Retargeter::calibrate_open_hand`);
    /// a replay of the glove stream needs it to give the same q_ref.
    /// `None` in files from before it was recorded (1: uncalibrated).
    pub operator_scale: Option<f64>,
    pub seed: Option<u64>,
    /// Where the episode put the object and started the hand (simulated
    /// scenes); `None` in files from before scenes, and for real episodes.
    pub scene: Option<SceneMeta>,
    /// What the judge saw in the world's truth (simulated episodes);
    /// written when the episode is finished.
    pub verdict: Option<VerdictMeta>,
}

/// A simulated episode's scene (keys `scene_*`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SceneMeta {
    /// The scene seed it was drawn from; `None` for the nominal scene.
    pub seed: Option<u64>,
    /// The object frame's x, y on the table (world), m.
    pub object_xy_m: [f64; 2],
    /// The object's turn about world z from its rest orientation, rad.
    pub object_yaw_rad: f64,
    /// The hand root's start position (world), m.
    pub start_root_xyz_m: [f64; 3],
    /// The hand root's start yaw about world z from the nominal start, rad.
    pub start_yaw_rad: f64,
}

/// The judge's verdict on an episode and why (keys `verdict`,
/// `verdict_reason`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct VerdictMeta {
    pub success: bool,
    pub reason: String,
}

fn floats(text: &str) -> Option<Vec<f64>> {
    text.split(',')
        .map(|v| v.trim().parse::<f64>().ok().filter(|x| x.is_finite()))
        .collect()
}

fn join(values: &[f64]) -> String {
    values
        .iter()
        .map(|v| format!("{v}"))
        .collect::<Vec<_>>()
        .join(",")
}

/// Now, as Unix nanoseconds (for `EpisodeMeta::wall_start_unix_ns`).
pub fn unix_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

impl EpisodeMeta {
    /// The anchor to subtract from a log time for the session time (0 for
    /// files from before the anchor).
    pub fn anchor_ns(&self) -> u64 {
        self.clock_anchor_unix_ns.unwrap_or(0)
    }

    pub fn to_map(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        let mut put = |k: &str, v: String| {
            m.insert(k.to_string(), v);
        };
        put("dataset_version", DATASET_VERSION.into());
        put("hand", self.hand.clone());
        put("task", self.task.clone());
        put("object", self.object.clone());
        put("operator", self.operator.clone());
        put("outcome", self.outcome.name().into());
        put("start_ns", self.start_ns.to_string());
        if let Some(end) = self.end_ns {
            put("end_ns", end.to_string());
        }
        put("wall_start_unix_ns", self.wall_start_unix_ns.to_string());
        if let Some(anchor) = self.clock_anchor_unix_ns {
            put("clock_anchor_unix_ns", anchor.to_string());
        }
        put("software_version", self.software_version.clone());
        put("calibration_id", self.calibration_id.clone());
        if !self.latent_id.is_empty() {
            put("latent_id", self.latent_id.clone());
        }
        if let Some(s) = self.operator_scale {
            put("operator_scale", format!("{s:?}"));
        }
        if let Some(seed) = self.seed {
            put("seed", seed.to_string());
        }
        if let Some(sc) = &self.scene {
            if let Some(seed) = sc.seed {
                put("scene_seed", seed.to_string());
            }
            put("scene_object_xy_m", join(&sc.object_xy_m));
            put("scene_object_yaw_rad", join(&[sc.object_yaw_rad]));
            put("scene_start_root_xyz_m", join(&sc.start_root_xyz_m));
            put("scene_start_yaw_rad", join(&[sc.start_yaw_rad]));
        }
        if let Some(v) = &self.verdict {
            put(
                "verdict",
                if v.success { "success" } else { "failure" }.into(),
            );
            put("verdict_reason", v.reason.clone());
        }
        m
    }

    pub fn from_map(m: &BTreeMap<String, String>) -> Result<Self> {
        let text = |k: &str| m.get(k).cloned().unwrap_or_default();
        let number = |k: &str| -> Result<Option<u64>> {
            m.get(k)
                .map(|v| {
                    v.parse::<u64>().map_err(|_| RecorderError::Invalid {
                        what: format!("episode metadata `{k}`"),
                        reason: format!("{v:?} is not an integer"),
                    })
                })
                .transpose()
        };
        let outcome = match m.get("outcome") {
            None => Outcome::Unlabelled,
            Some(o) => Outcome::from_name(o).ok_or_else(|| RecorderError::Invalid {
                what: "episode metadata `outcome`".into(),
                reason: format!("{o:?} is not success, failure or unlabelled"),
            })?,
        };
        let vector = |k: &str, n: usize| -> Result<Option<Vec<f64>>> {
            m.get(k)
                .map(|v| {
                    floats(v)
                        .filter(|x| x.len() == n)
                        .ok_or_else(|| RecorderError::Invalid {
                            what: format!("episode metadata `{k}`"),
                            reason: format!("{v:?} is not {n} finite comma-separated numbers"),
                        })
                })
                .transpose()
        };
        let scene = match vector("scene_object_xy_m", 2)? {
            None => None,
            Some(xy) => {
                let one = |k: &str| -> Result<f64> { Ok(vector(k, 1)?.map_or(0.0, |v| v[0])) };
                let start = vector("scene_start_root_xyz_m", 3)?.unwrap_or_else(|| vec![0.0; 3]);
                Some(SceneMeta {
                    seed: number("scene_seed")?,
                    object_xy_m: [xy[0], xy[1]],
                    object_yaw_rad: one("scene_object_yaw_rad")?,
                    start_root_xyz_m: [start[0], start[1], start[2]],
                    start_yaw_rad: one("scene_start_yaw_rad")?,
                })
            }
        };
        let verdict = match m.get("verdict").map(String::as_str) {
            None => None,
            Some(v @ ("success" | "failure")) => Some(VerdictMeta {
                success: v == "success",
                reason: text("verdict_reason"),
            }),
            Some(v) => {
                return Err(RecorderError::Invalid {
                    what: "episode metadata `verdict`".into(),
                    reason: format!("{v:?} is not success or failure"),
                });
            }
        };
        Ok(Self {
            scene,
            verdict,
            hand: text("hand"),
            task: text("task"),
            object: text("object"),
            operator: text("operator"),
            outcome,
            start_ns: number("start_ns")?.unwrap_or(0),
            end_ns: number("end_ns")?,
            wall_start_unix_ns: number("wall_start_unix_ns")?.unwrap_or(0),
            clock_anchor_unix_ns: number("clock_anchor_unix_ns")?,
            software_version: text("software_version"),
            calibration_id: text("calibration_id"),
            latent_id: text("latent_id"),
            operator_scale: match vector("operator_scale", 1)? {
                Some(v) if v[0] > 0.0 => Some(v[0]),
                Some(v) => {
                    return Err(RecorderError::Invalid {
                        what: "episode metadata `operator_scale`".into(),
                        reason: format!("{} is not a positive scale", v[0]),
                    });
                }
                None => None,
            },
            seed: number("seed")?,
        })
    }
}

/// A labelled time span of an episode (a task phase as the annotator sees it).
#[derive(Clone, Debug, PartialEq)]
pub struct Segment {
    pub label: String,
    pub start_ns: u64,
    pub end_ns: u64,
}

/// What an annotator adds after recording. Written back into the episode
/// (metadata + `foxglove.Event`s on `/annotations`) without touching the
/// recorded messages.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Annotations {
    pub outcome: Outcome,
    pub segments: Vec<Segment>,
    /// Keep only [trim_in, trim_out] when training.
    pub trim_in_ns: Option<u64>,
    pub trim_out_ns: Option<u64>,
    pub note: String,
}

impl Annotations {
    pub fn validate(&self) -> Result<()> {
        let bad = |reason: String| {
            Err(RecorderError::Invalid {
                what: "annotations".into(),
                reason,
            })
        };
        for s in &self.segments {
            if s.end_ns < s.start_ns {
                return bad(format!("segment {:?} ends before it starts", s.label));
            }
            if s.label.is_empty() || s.label.contains(['\n', ';', '=']) {
                return bad(format!(
                    "segment label {:?} must be non-empty without `;`, `=` or newlines",
                    s.label
                ));
            }
        }
        if let (Some(a), Some(b)) = (self.trim_in_ns, self.trim_out_ns)
            && b < a
        {
            return bad("trim out is before trim in".into());
        }
        Ok(())
    }

    pub fn to_map(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        m.insert("outcome".into(), self.outcome.name().into());
        let segs: Vec<String> = self
            .segments
            .iter()
            .map(|s| format!("{}={}..{}", s.label, s.start_ns, s.end_ns))
            .collect();
        m.insert("segments".into(), segs.join(";"));
        if let Some(t) = self.trim_in_ns {
            m.insert("trim_in_ns".into(), t.to_string());
        }
        if let Some(t) = self.trim_out_ns {
            m.insert("trim_out_ns".into(), t.to_string());
        }
        if !self.note.is_empty() {
            m.insert("note".into(), self.note.clone());
        }
        m
    }

    pub fn from_map(m: &BTreeMap<String, String>) -> Result<Self> {
        let bad = |reason: String| RecorderError::Invalid {
            what: "annotations metadata".into(),
            reason,
        };
        let num = |k: &str| -> Result<Option<u64>> {
            m.get(k)
                .map(|v| v.parse().map_err(|_| bad(format!("{k} = {v:?}"))))
                .transpose()
        };
        let mut segments = Vec::new();
        for s in m
            .get("segments")
            .map(String::as_str)
            .unwrap_or("")
            .split(';')
            .filter(|s| !s.is_empty())
        {
            let parse = || -> Option<Segment> {
                let (label, span) = s.rsplit_once('=')?;
                let (a, b) = span.split_once("..")?;
                Some(Segment {
                    label: label.to_string(),
                    start_ns: a.parse().ok()?,
                    end_ns: b.parse().ok()?,
                })
            };
            segments.push(parse().ok_or_else(|| bad(format!("segment {s:?}")))?);
        }
        let outcome = m
            .get("outcome")
            .map(|o| Outcome::from_name(o).ok_or_else(|| bad(format!("outcome {o:?}"))))
            .transpose()?
            .unwrap_or_default();
        Ok(Self {
            outcome,
            segments,
            trim_in_ns: num("trim_in_ns")?,
            trim_out_ns: num("trim_out_ns")?,
            note: m.get("note").cloned().unwrap_or_default(),
        })
    }
}

/// The hand as recorded: what a replay hand reports as its `HandInfo`.
pub fn hand_info_to_map(info: &devices::HandInfo) -> BTreeMap<String, String> {
    let join = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:?}"))
            .collect::<Vec<_>>()
            .join(",")
    };
    let mut m = BTreeMap::new();
    m.insert("name".into(), info.name.clone());
    m.insert("family".into(), info.family.as_str().into());
    m.insert("joint_names".into(), info.joint_names.join(","));
    m.insert("lower_rad".into(), join(&info.lower_rad));
    m.insert("upper_rad".into(), join(&info.upper_rad));
    m.insert(
        "velocity_limit_rad_s".into(),
        join(&info.velocity_limit_rad_s),
    );
    m.insert("torque_limit_nm".into(), join(&info.torque_limit_nm));
    m
}

pub fn hand_info_from_map(m: &BTreeMap<String, String>) -> Result<devices::HandInfo> {
    let bad = |reason: String| RecorderError::Invalid {
        what: "hand metadata".into(),
        reason,
    };
    let get = |k: &str| m.get(k).ok_or_else(|| bad(format!("`{k}` missing")));
    let joint_names: Vec<String> = get("joint_names")?
        .split(',')
        .filter(|s| !s.is_empty())
        .map(str::to_string)
        .collect();
    let n = joint_names.len();
    let floats = |k: &str| -> Result<Vec<f64>> {
        let v: Vec<f64> = get(k)?
            .split(',')
            .filter(|s| !s.is_empty())
            .map(|x| x.parse::<f64>().map_err(|_| bad(format!("`{k}`: {x:?}"))))
            .collect::<Result<_>>()?;
        if v.len() != n {
            return Err(bad(format!("`{k}` has {} values for {n} joints", v.len())));
        }
        Ok(v)
    };
    let family = match get("family")?.as_str() {
        "wuji" => devices::HandFamily::Wuji,
        "inspire" => devices::HandFamily::Inspire,
        "other" => devices::HandFamily::Other,
        f => return Err(bad(format!("family {f:?}"))),
    };
    Ok(devices::HandInfo {
        name: get("name")?.clone(),
        family,
        lower_rad: floats("lower_rad")?,
        upper_rad: floats("upper_rad")?,
        velocity_limit_rad_s: floats("velocity_limit_rad_s")?,
        torque_limit_nm: floats("torque_limit_nm")?,
        joint_names,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn episode_meta_round_trips() {
        let m = EpisodeMeta {
            hand: "wuji".into(),
            task: "pick_place".into(),
            object: "mango".into(),
            operator: "scripted".into(),
            outcome: Outcome::Failure,
            start_ns: 5,
            end_ns: Some(900),
            wall_start_unix_ns: 1_700_000_000_000_000_000,
            clock_anchor_unix_ns: Some(1_699_999_999_000_000_000),
            software_version: "0.1.0".into(),
            calibration_id: "wuji-default".into(),
            latent_id: "ae15-0123456789abcdef".into(),
            operator_scale: Some(1.0836),
            seed: Some(3),
            scene: None,
            verdict: None,
        };
        assert_eq!(EpisodeMeta::from_map(&m.to_map()).unwrap(), m);
        // No scale recorded (older files): None; a non-positive one refused.
        let mut unscaled = m.to_map();
        unscaled.remove("operator_scale");
        assert_eq!(
            EpisodeMeta::from_map(&unscaled).unwrap().operator_scale,
            None
        );
        let mut bad = m.to_map();
        bad.insert("operator_scale".into(), "-1.0".into());
        let e = EpisodeMeta::from_map(&bad).unwrap_err().to_string();
        assert!(e.contains("operator_scale"), "{e}");
        // A file from before the clock anchor: log time was session time.
        let mut old = m.to_map();
        old.remove("clock_anchor_unix_ns");
        let old = EpisodeMeta::from_map(&old).unwrap();
        assert_eq!((old.clock_anchor_unix_ns, old.anchor_ns()), (None, 0));
        let mut bad = m.to_map();
        bad.insert("outcome".into(), "maybe".into());
        assert!(EpisodeMeta::from_map(&bad).is_err());
        // A scene and a verdict round-trip; files without them still read.
        let judged = EpisodeMeta {
            scene: Some(SceneMeta {
                seed: Some(7),
                object_xy_m: [0.031, -0.0425],
                object_yaw_rad: -0.3,
                start_root_xyz_m: [-0.26, 0.01, 0.27],
                start_yaw_rad: 0.05,
            }),
            verdict: Some(VerdictMeta {
                success: false,
                reason: "dropped at 5.2 s during transport".into(),
            }),
            ..m.clone()
        };
        assert_eq!(EpisodeMeta::from_map(&judged.to_map()).unwrap(), judged);
        let mut bad = judged.to_map();
        bad.insert("scene_object_xy_m".into(), "1,nan".into());
        assert!(EpisodeMeta::from_map(&bad).is_err());
        let mut bad = judged.to_map();
        bad.insert("verdict".into(), "maybe".into());
        assert!(EpisodeMeta::from_map(&bad).is_err());
    }

    #[test]
    fn annotations_round_trip_and_validate() {
        let a = Annotations {
            outcome: Outcome::Success,
            segments: vec![
                Segment {
                    label: "grasp".into(),
                    start_ns: 10,
                    end_ns: 20,
                },
                Segment {
                    label: "lift high".into(),
                    start_ns: 20,
                    end_ns: 40,
                },
            ],
            trim_in_ns: Some(5),
            trim_out_ns: Some(50),
            note: "slipped once".into(),
        };
        a.validate().unwrap();
        assert_eq!(Annotations::from_map(&a.to_map()).unwrap(), a);
        let mut b = a.clone();
        b.segments[0].end_ns = 1;
        assert!(b.validate().is_err());
        b = a.clone();
        b.segments[0].label = "a;b".into();
        assert!(b.validate().is_err());
    }
}
