//! Excitation for system identification (paper App. S1, Eq. S1): seeded
//! 10 s primitives — linear, sinusoid, random walk, sawtooth, stutter,
//! exponential sweep — at sampled intensities around equilibrium angles
//! every 10° of each joint's range (ten trials each), a 2-D grid over the
//! thumb's first two joints, and no-load trials (string absent): among
//! them free motion of a whole finger — fast primitives on every joint, and
//! point-to-point moves of every joint at once with shared timing, as a
//! free hand opens, closes and pinches in use.

use devices::TetherSetup;
use retarget::rng::Rng;
use retarget::{FingerName, Hand};

/// The six primitive shapes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum PrimitiveKind {
    Linear,
    Sinusoid,
    RandomWalk,
    Sawtooth,
    Stutter,
    ExpSweep,
    /// Point-to-point moves with holds between them (not one of the
    /// paper's six: a free-motion trial's joints share its timing, see
    /// [`Primitive::moves`]).
    Moves,
}

impl PrimitiveKind {
    pub const ALL: [PrimitiveKind; 6] = [
        Self::Linear,
        Self::Sinusoid,
        Self::RandomWalk,
        Self::Sawtooth,
        Self::Stutter,
        Self::ExpSweep,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Self::Linear => "linear",
            Self::Sinusoid => "sinusoid",
            Self::RandomWalk => "random_walk",
            Self::Sawtooth => "sawtooth",
            Self::Stutter => "stutter",
            Self::ExpSweep => "exp_sweep",
            Self::Moves => "moves",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .chain([Self::Moves])
            .find(|k| k.name() == name)
    }
}

/// One primitive: a unit-range shape u(t) ∈ [−1, 1] over `duration_s`,
/// scaled by `amplitude_rad` and shifted by `bias_rad` (toward closing, so
/// that a tethered finger pulls its string).
#[derive(Clone, Debug, PartialEq)]
pub struct Primitive {
    pub kind: PrimitiveKind,
    pub amplitude_rad: f64,
    pub bias_rad: f64,
    pub duration_s: f64,
    /// Shape parameters (meaning depends on the kind).
    a: f64,
    b: f64,
    /// Precomputed knots for random walk and stutter (100 Hz).
    knots: Vec<f64>,
}

const KNOT_HZ: f64 = 100.0;

/// The timing of a moves trial, shared by every joint it moves: moves of
/// 0.25–1 s with holds of 0–0.6 s between them, after a 0.3 s hold, ramped
/// linearly (a velocity step at each end, as a blend between poses moves)
/// or by a smoothstep.
#[derive(Clone, Debug, PartialEq)]
pub struct MoveSchedule {
    /// (start, end) of each move, s.
    pub moves: Vec<(f64, f64)>,
    pub smooth: bool,
}

impl MoveSchedule {
    pub fn sample(rng: &mut Rng, duration_s: f64) -> Self {
        let smooth = rng.uniform() < 0.5;
        let mut moves = Vec::new();
        let mut t = 0.3;
        loop {
            let end = t + 0.25 + 0.75 * rng.uniform();
            if end > duration_s {
                break;
            }
            moves.push((t, end));
            t = end + 0.6 * rng.uniform();
        }
        Self { moves, smooth }
    }
}

impl Primitive {
    /// A random primitive of `kind` with an amplitude in
    /// [`min_amplitude_rad`, `max_amplitude_rad`].
    pub fn sample(
        kind: PrimitiveKind,
        rng: &mut Rng,
        duration_s: f64,
        min_amplitude_rad: f64,
        max_amplitude_rad: f64,
    ) -> Self {
        let amplitude_rad =
            min_amplitude_rad + rng.uniform() * (max_amplitude_rad - min_amplitude_rad);
        let bias_rad = amplitude_rad * (0.2 + 0.6 * rng.uniform());
        let n = (duration_s * KNOT_HZ).ceil() as usize + 2;
        let (a, b, knots) = match kind {
            // u = start + (end − start) t / T
            // (from one side to the other, so that it always moves)
            PrimitiveKind::Linear => {
                let start =
                    (0.3 + 0.7 * rng.uniform()) * if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
                (start, -start * (0.5 + 0.5 * rng.uniform()), vec![])
            }
            // frequency 0.05–1.5 Hz, phase
            PrimitiveKind::Sinusoid => (
                0.05 + 1.45 * rng.uniform(),
                std::f64::consts::TAU * rng.uniform(),
                vec![],
            ),
            PrimitiveKind::RandomWalk => {
                let sigma = 0.01 + 0.06 * rng.uniform();
                let mut u = 2.0 * rng.uniform() - 1.0;
                let knots = (0..n)
                    .map(|_| {
                        u = (u + sigma * rng.normal()).clamp(-1.0, 1.0);
                        u
                    })
                    .collect();
                (sigma, 0.0, knots)
            }
            // frequency 0.1–1 Hz
            PrimitiveKind::Sawtooth => (0.1 + 0.9 * rng.uniform(), rng.uniform(), vec![]),
            PrimitiveKind::Stutter => {
                // Holds of Δ ∈ [0.3, 1.5] s; at each boundary jump with p.
                let p = 0.5 + 0.5 * rng.uniform();
                let mut knots = Vec::with_capacity(n);
                let mut level = 2.0 * rng.uniform() - 1.0;
                while knots.len() < n {
                    let hold = ((0.3 + 1.2 * rng.uniform()) * KNOT_HZ) as usize;
                    for _ in 0..hold.max(1) {
                        knots.push(level);
                    }
                    if rng.uniform() < p {
                        level = 2.0 * rng.uniform() - 1.0;
                    }
                }
                knots.truncate(n);
                (p, 0.0, knots)
            }
            // One joint on its own schedule, with the amplitude as drawn and
            // no bias (the plan's moves trials share one schedule per trial
            // and span each joint's range: `Primitive::moves`).
            PrimitiveKind::Moves => {
                let schedule = MoveSchedule::sample(rng, duration_s);
                return Self::moves(&schedule, rng, duration_s, amplitude_rad);
            }
            // growth rate α ∈ [0.1, 0.8] /s, rising or falling
            PrimitiveKind::ExpSweep => (
                0.1 + 0.7 * rng.uniform(),
                if rng.uniform() < 0.5 { 1.0 } else { -1.0 },
                vec![],
            ),
        };
        Self {
            kind,
            amplitude_rad,
            bias_rad,
            duration_s,
            a,
            b,
            knots,
        }
    }

    /// Moves over the whole range (`amplitude_rad` is half of it, no bias):
    /// at each move of `schedule` the joint heads for a new unit target,
    /// uniform in [−1, 1] and at a limit (±1) one time in four, as a hand in
    /// use reaches its open and closed stops.
    pub fn moves(
        schedule: &MoveSchedule,
        rng: &mut Rng,
        duration_s: f64,
        amplitude_rad: f64,
    ) -> Self {
        let n = (duration_s * KNOT_HZ).ceil() as usize + 2;
        let target = |rng: &mut Rng| {
            let u = 2.0 * rng.uniform() - 1.0;
            if rng.uniform() < 0.25 { u.signum() } else { u }
        };
        let mut from = target(rng);
        let mut knots = vec![from; n];
        for &(t0, t1) in &schedule.moves {
            let to = target(rng);
            let (k0, k1) = ((t0 * KNOT_HZ) as usize, (t1 * KNOT_HZ).ceil() as usize);
            for (k, v) in knots.iter_mut().enumerate().skip(k0.min(n)) {
                let x = ((k as f64 / KNOT_HZ - t0) / (t1 - t0)).clamp(0.0, 1.0);
                let s = if schedule.smooth {
                    x * x * (3.0 - 2.0 * x)
                } else {
                    x
                };
                *v = if k >= k1 { to } else { from + (to - from) * s };
            }
            from = to;
        }
        Self {
            kind: PrimitiveKind::Moves,
            amplitude_rad,
            bias_rad: 0.0,
            duration_s,
            a: 0.0,
            b: 0.0,
            knots,
        }
    }

    /// A sinusoid's or sawtooth's frequency, Hz (others are unchanged).
    pub fn set_frequency_hz(&mut self, hz: f64) {
        if matches!(self.kind, PrimitiveKind::Sinusoid | PrimitiveKind::Sawtooth) {
            self.a = hz;
        }
    }

    /// The unit shape at `t_s` ∈ [0, duration].
    pub fn unit(&self, t_s: f64) -> f64 {
        let t = t_s.clamp(0.0, self.duration_s);
        let knot = |k: &[f64]| {
            let x = t * KNOT_HZ;
            let i = (x.floor() as usize).min(k.len().saturating_sub(2));
            let f = x - i as f64;
            k[i] * (1.0 - f) + k[(i + 1).min(k.len() - 1)] * f
        };
        let u = match self.kind {
            PrimitiveKind::Linear => self.a + (self.b - self.a) * t / self.duration_s,
            PrimitiveKind::Sinusoid => (std::f64::consts::TAU * self.a * t + self.b).sin(),
            PrimitiveKind::RandomWalk | PrimitiveKind::Stutter | PrimitiveKind::Moves => {
                knot(&self.knots)
            }
            PrimitiveKind::Sawtooth => 2.0 * (self.a * t + self.b).fract() - 1.0,
            PrimitiveKind::ExpSweep => {
                let g = ((self.a * t).exp() - 1.0) / ((self.a * self.duration_s).exp() - 1.0);
                self.b * (2.0 * g - 1.0)
            }
        };
        u.clamp(-1.0, 1.0)
    }

    /// Offset from the equilibrium angle, rad.
    pub fn offset_rad(&self, t_s: f64) -> f64 {
        self.bias_rad + self.amplitude_rad * self.unit(t_s)
    }
}

/// One trial: a finger (tethered or not), its excited joint(s) with their
/// primitives around equilibrium angles, the other joints of that finger
/// held still.
#[derive(Clone, Debug, PartialEq)]
pub struct Trial {
    pub index: usize,
    pub finger: FingerName,
    /// Excited dofs with their equilibrium angle and primitive.
    pub excited: Vec<(usize, f64, Primitive)>,
    /// Angles of the finger's other dofs during the trial.
    pub held: Vec<(usize, f64)>,
    /// The string is attached (false: a no-load trial).
    pub loaded: bool,
    /// A no-load trial moving the whole finger at once (see
    /// [`PlanConfig::free_motion_trials_per_finger`]).
    pub free_motion: bool,
    /// How the string is tied: slack, the spring in series, the direction
    /// of the pull.
    pub tether: TetherSetup,
    pub duration_s: f64,
}

impl Trial {
    /// A no-load trial moving every joint of `finger` (`excited`), no string.
    fn free_motion(
        finger: FingerName,
        excited: Vec<(usize, f64, Primitive)>,
        duration_s: f64,
    ) -> Self {
        Self {
            index: 0,
            finger,
            excited,
            held: Vec::new(),
            loaded: false,
            free_motion: true,
            tether: TetherSetup::string(0.0),
            duration_s,
        }
    }

    /// The commanded angles of this trial's dofs at `t_s` (clamped into
    /// [lower, upper] per dof).
    pub fn command(&self, t_s: f64, lower: &[f64], upper: &[f64], q_cmd: &mut [f64]) {
        for &(d, a) in &self.held {
            q_cmd[d] = a.clamp(lower[d], upper[d]);
        }
        for (d, eq, p) in &self.excited {
            q_cmd[*d] = (eq + p.offset_rad(t_s)).clamp(lower[*d], upper[*d]);
        }
    }

    pub fn primitive(&self) -> PrimitiveKind {
        self.excited
            .first()
            .map_or(PrimitiveKind::Linear, |(_, _, p)| p.kind)
    }
}

/// How many trials, how long.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanConfig {
    /// Equilibrium spacing (paper: 10°).
    pub spacing_rad: f64,
    /// Trials per equilibrium angle (paper: 10).
    pub trials_per_angle: usize,
    pub trial_s: f64,
    /// Share of trials run without the string.
    pub no_load_share: f64,
    pub min_amplitude_rad: f64,
    pub max_amplitude_rad: f64,
    /// Range of the spring rates in series with the string, N/m.
    pub spring_n_per_m: (f64, f64),
    /// Largest angle of the pull away from the closing direction, rad.
    pub max_lateral_rad: f64,
    /// The same for the thumb, whose grasps load its sideways swing as much
    /// as its flexion.
    pub max_lateral_thumb_rad: f64,
    /// A two-joint thumb (Inspire: swing and one flexion actuator): grasps
    /// load its flexion both ways (−0.3…+0.6 N·m), so the pull goes all
    /// round (π: with the closing direction too).
    pub max_lateral_thumb_pair_rad: f64,
    /// No-load trials per finger that move every joint of the finger at
    /// once over most of its range at up to full servo speed — the motion a
    /// free hand makes in use (opening, closing, pinching), which the
    /// one-joint trials around equilibria never reach. They teach G_h, and
    /// measure its no-contact deadband on, what a finger touching nothing
    /// reads.
    pub free_motion_trials_per_finger: usize,
    /// No-load trials per finger of point-to-point moves of every joint at
    /// once with shared timing ([`Primitive::moves`]): the coordinated motion
    /// of a teleoperated free hand (the free-motion trials' joints move each
    /// on its own clock).
    pub free_moves_trials_per_finger: usize,
    pub seed: u64,
}

impl PlanConfig {
    /// The paper's protocol.
    pub fn full(seed: u64) -> Self {
        Self {
            spacing_rad: 10f64.to_radians(),
            trials_per_angle: 10,
            trial_s: 10.0,
            no_load_share: 0.1,
            min_amplitude_rad: 2f64.to_radians(),
            max_amplitude_rad: 15f64.to_radians(),
            spring_n_per_m: (250.0, 3_000.0),
            max_lateral_rad: 45f64.to_radians(),
            max_lateral_thumb_rad: 80f64.to_radians(),
            max_lateral_thumb_pair_rad: std::f64::consts::PI,
            free_motion_trials_per_finger: 20,
            free_moves_trials_per_finger: 20,
            seed,
        }
    }

    /// Largest pull angle away from closing for the trials of `finger`,
    /// which has `dofs` joints, rad.
    pub fn max_lateral_for(&self, finger: FingerName, dofs: usize) -> f64 {
        match (finger, dofs) {
            (FingerName::Thumb, 2) => self.max_lateral_thumb_pair_rad,
            (FingerName::Thumb, _) => self.max_lateral_thumb_rad,
            _ => self.max_lateral_rad,
        }
    }

    /// A short protocol (coarser grid, fewer trials) for the shipped models
    /// and for trying the pipeline.
    pub fn quick(seed: u64) -> Self {
        Self {
            spacing_rad: 20f64.to_radians(),
            trials_per_angle: 6,
            free_motion_trials_per_finger: 6,
            free_moves_trials_per_finger: 6,
            ..Self::full(seed)
        }
    }
}

fn angles(lower: f64, upper: f64, spacing: f64) -> Vec<f64> {
    let margin = (0.5 * spacing).min(0.25 * (upper - lower));
    let (a, b) = (lower + margin, upper - margin);
    if b <= a {
        return vec![0.5 * (lower + upper)];
    }
    let n = ((b - a) / spacing).floor() as usize + 1;
    (0..n).map(|k| a + k as f64 * spacing).collect()
}

/// The primitives of the free-motion trials.
const FREE_MOTION_KINDS: [PrimitiveKind; 3] = [
    PrimitiveKind::Sinusoid,
    PrimitiveKind::Sawtooth,
    PrimitiveKind::RandomWalk,
];

/// The trial plan for a hand, shuffled (seeded).
pub fn plan(hand: &Hand, config: &PlanConfig) -> Vec<Trial> {
    let mut rng = Rng::new(config.seed);
    let dofs = &hand.model.dofs;
    let mut trials = Vec::new();
    let mut push =
        |rng: &mut Rng, finger: FingerName, finger_dofs: &[usize], excited: Vec<(usize, f64)>| {
            let kind = PrimitiveKind::ALL[(rng.uniform() * 6.0) as usize % 6];
            let excited: Vec<(usize, f64, Primitive)> = excited
                .into_iter()
                .map(|(d, eq)| {
                    (
                        d,
                        eq,
                        Primitive::sample(
                            kind,
                            rng,
                            config.trial_s,
                            config.min_amplitude_rad,
                            config.max_amplitude_rad,
                        ),
                    )
                })
                .collect();
            let held = finger_dofs
                .iter()
                .filter(|d| !excited.iter().any(|(e, _, _)| e == *d))
                .map(|&d| {
                    let (lo, hi) = (dofs[d].lower, dofs[d].upper);
                    (d, lo + (hi - lo) * 0.4 * rng.uniform())
                })
                .collect();
            trials.push(Trial {
                index: 0,
                finger,
                excited,
                held,
                loaded: rng.uniform() >= config.no_load_share,
                free_motion: false,
                tether: TetherSetup {
                    slack_m: 0.002 * rng.uniform(),
                    // Log-uniform spring rate, so that loads build up at
                    // every speed (a stiff string alone stalls the finger
                    // at once, and then speed would tell the load).
                    spring_n_per_m: config.spring_n_per_m.0
                        * (config.spring_n_per_m.1 / config.spring_n_per_m.0).powf(rng.uniform()),
                    // Pull directions around the closing one, so that the
                    // sideways joints carry loads too (as in grasps).
                    lateral_rad: config.max_lateral_for(finger, finger_dofs.len())
                        * (2.0 * rng.uniform() - 1.0),
                },
                duration_s: config.trial_s,
            });
        };
    for f in &hand.fingers {
        let fd = &f.dofs;
        let grid = f.name == FingerName::Thumb && fd.len() >= 2;
        if grid {
            let (a, b) = (fd[0], fd[1]);
            for x in angles(dofs[a].lower, dofs[a].upper, config.spacing_rad) {
                for y in angles(dofs[b].lower, dofs[b].upper, config.spacing_rad) {
                    for _ in 0..config.trials_per_angle {
                        push(&mut rng, f.name, fd, vec![(a, x), (b, y)]);
                    }
                }
            }
        }
        for (k, &d) in fd.iter().enumerate() {
            if grid && k < 2 {
                continue;
            }
            for eq in angles(dofs[d].lower, dofs[d].upper, config.spacing_rad) {
                for _ in 0..config.trials_per_angle {
                    push(&mut rng, f.name, fd, vec![(d, eq)]);
                }
            }
        }
    }
    // Free motion: every joint of the finger at once, no string, fast
    // primitives over most of the range (their own stream of draws, so
    // the trials above are the same with or without them).
    let mut free_rng = Rng::new(config.seed ^ 0xf4ee_0000_0000_0001);
    for f in &hand.fingers {
        for _ in 0..config.free_motion_trials_per_finger {
            let kind = FREE_MOTION_KINDS[(free_rng.uniform() * 3.0) as usize % 3];
            let excited = f
                .dofs
                .iter()
                .map(|&d| {
                    let (lo, hi) = (dofs[d].lower, dofs[d].upper);
                    let range = hi - lo;
                    let mut p = Primitive::sample(
                        kind,
                        &mut free_rng,
                        config.trial_s,
                        0.3 * range,
                        0.5 * range,
                    );
                    if kind == PrimitiveKind::Sinusoid {
                        // 0.5–2 Hz: a hand opening and closing in use.
                        p.set_frequency_hz(0.5 + 1.5 * free_rng.uniform());
                    }
                    (d, 0.5 * (lo + hi) - p.bias_rad, p)
                })
                .collect();
            trials.push(Trial::free_motion(f.name, excited, config.trial_s));
        }
    }
    // Coordinated moves of the whole finger (their own stream again).
    let mut moves_rng = Rng::new(config.seed ^ 0x6d6f_7665_0000_0001);
    for f in &hand.fingers {
        for _ in 0..config.free_moves_trials_per_finger {
            let schedule = MoveSchedule::sample(&mut moves_rng, config.trial_s);
            let excited = f
                .dofs
                .iter()
                .map(|&d| {
                    let (lo, hi) = (dofs[d].lower, dofs[d].upper);
                    let p = Primitive::moves(
                        &schedule,
                        &mut moves_rng,
                        config.trial_s,
                        0.5 * (hi - lo),
                    );
                    (d, 0.5 * (lo + hi), p)
                })
                .collect();
            trials.push(Trial::free_motion(f.name, excited, config.trial_s));
        }
    }
    // Random order, so that slow drifts (temperature) do not align with
    // joints or angles.
    for i in (1..trials.len()).rev() {
        let j = (rng.uniform() * (i + 1) as f64) as usize % (i + 1);
        trials.swap(i, j);
    }
    for (i, t) in trials.iter_mut().enumerate() {
        t.index = i;
    }
    trials
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_stay_in_range_and_are_seeded() {
        for kind in PrimitiveKind::ALL {
            let p = Primitive::sample(kind, &mut Rng::new(3), 10.0, 0.05, 0.2);
            let q = Primitive::sample(kind, &mut Rng::new(3), 10.0, 0.05, 0.2);
            assert_eq!(p, q);
            let values: Vec<f64> = (0..=200).map(|k| p.unit(k as f64 * 0.05)).collect();
            assert!(values.iter().all(|u| (-1.0..=1.0).contains(u)), "{kind:?}");
            let spread = values.iter().cloned().fold(f64::MIN, f64::max)
                - values.iter().cloned().fold(f64::MAX, f64::min);
            assert!(spread > 0.05, "{kind:?} does not move: {spread}");
            assert_eq!(PrimitiveKind::from_name(kind.name()), Some(kind));
        }
    }

    /// The Inspire thumb (two joints) is pulled from every side, with the
    /// closing direction too; the Wuji thumb within ±80°.
    #[test]
    fn a_two_joint_thumb_is_pulled_all_round() {
        for (name, behind) in [("inspire", true), ("wuji", false)] {
            let hand = retarget::bundled::find(name)
                .and_then(|b| b.load().ok())
                .expect("hand");
            let trials = plan(&hand, &PlanConfig::full(2));
            let thumb: Vec<f64> = trials
                .iter()
                .filter(|t| t.finger == FingerName::Thumb)
                .map(|t| t.tether.lateral_rad)
                .collect();
            let beyond = thumb
                .iter()
                .filter(|a| a.abs() > 0.6 * std::f64::consts::PI)
                .count();
            assert_eq!(
                beyond > thumb.len() / 5,
                behind,
                "{name}: {beyond} of {}",
                thumb.len()
            );
            assert!(thumb.iter().all(|a| a.abs() <= std::f64::consts::PI));
        }
    }

    #[test]
    fn the_plan_covers_every_joint_on_a_grid_and_stays_in_limits() {
        let hand = retarget::bundled::find("wuji")
            .and_then(|b| b.load().ok())
            .expect("wuji");
        let full = plan(&hand, &PlanConfig::full(1));
        let quick = plan(&hand, &PlanConfig::quick(1));
        assert!(
            quick.len() * 3 < full.len(),
            "{} vs {}",
            quick.len(),
            full.len()
        );
        let dofs = &hand.model.dofs;
        for d in 0..dofs.len() {
            assert!(
                full.iter().any(|t| t.excited.iter().any(|e| e.0 == d)),
                "dof {d}"
            );
        }
        // Ten trials per 10° grid point on a non-thumb joint.
        let index = hand.finger(FingerName::Index).expect("index");
        let d = index.dofs[0];
        let n = full
            .iter()
            .filter(|t| t.excited.len() == 1 && t.excited[0].0 == d)
            .count();
        let span = (dofs[d].upper - dofs[d].lower).to_degrees();
        assert!(
            n >= 10 * (span / 10.0).floor() as usize - 10,
            "{n} trials over {span}°"
        );
        // The thumb's first two joints are excited together on a 2-D grid.
        assert!(
            full.iter()
                .any(|t| t.finger == FingerName::Thumb && t.excited.len() == 2)
        );
        // Every trial ties the string with a spring from the configured
        // range, pulling up to the largest angle sideways; both sides and
        // both ends of the spring range occur.
        let c = PlanConfig::full(1);
        for t in full.iter().filter(|t| !t.free_motion) {
            let s = t.tether;
            assert!(
                s.spring_n_per_m >= c.spring_n_per_m.0 && s.spring_n_per_m <= c.spring_n_per_m.1
            );
            let dofs = hand.finger(t.finger).expect("finger").dofs.len();
            assert!(s.lateral_rad.abs() <= c.max_lateral_for(t.finger, dofs) && s.slack_m >= 0.0);
        }
        let share =
            |f: &dyn Fn(&Trial) -> bool| full.iter().filter(|t| f(t)).count() * 10 / full.len();
        assert!(share(&|t| t.tether.lateral_rad > 0.5 * c.max_lateral_rad) >= 1);
        assert!(share(&|t| t.tether.lateral_rad < -0.5 * c.max_lateral_rad) >= 1);
        assert!(share(&|t| t.tether.spring_n_per_m < 500.0) >= 1);
        assert!(share(&|t| t.tether.spring_n_per_m > 1_500.0) >= 1);
        // Some trials are no-load; among them, per finger, the free-motion
        // trials move every joint at once over most of its range.
        let unloaded = full.iter().filter(|t| !t.loaded).count();
        assert!(unloaded > full.len() / 20 && unloaded < full.len() / 5);
        for f in &hand.fingers {
            let free: Vec<_> = full
                .iter()
                .filter(|t| t.free_motion && t.finger == f.name)
                .collect();
            assert_eq!(
                free.len(),
                c.free_motion_trials_per_finger + c.free_moves_trials_per_finger
            );
            for t in &free {
                assert!(!t.loaded && t.excited.len() == f.dofs.len());
                for (d, _, p) in &t.excited {
                    let range = dofs[*d].upper - dofs[*d].lower;
                    assert!(p.amplitude_rad >= 0.3 * range - 1e-12);
                }
            }
            let moves: Vec<_> = free
                .iter()
                .filter(|t| t.primitive() == PrimitiveKind::Moves)
                .collect();
            assert_eq!(moves.len(), c.free_moves_trials_per_finger);
            // A moves trial's joints change at the same knots (one schedule):
            // where one joint moves, most of the others do too (a joint sits
            // a move out only when its old and new targets are the same
            // limit).
            for t in moves {
                let changing: Vec<Vec<bool>> = t
                    .excited
                    .iter()
                    .map(|(_, _, p)| {
                        assert!(p.kind == PrimitiveKind::Moves);
                        (1..1000)
                            .map(|k| {
                                (p.unit(k as f64 * 0.01) - p.unit((k - 1) as f64 * 0.01)).abs()
                                    > 1e-12
                            })
                            .collect()
                    })
                    .collect();
                // The holds are shared: at many knots every joint is still at
                // once (on independent clocks that would be rare: ≈ 1 % for
                // four joints each still a third of the time).
                for mine in &changing {
                    let moving = mine.iter().filter(|m| **m).count();
                    assert!(moving > 100, "a joint barely moves: {moving} knots");
                }
                let all_still = (0..changing[0].len())
                    .filter(|&k| changing.iter().all(|c| !c[k]))
                    .count();
                assert!(
                    all_still * 10 > changing[0].len(),
                    "{all_still} of {} knots still",
                    changing[0].len()
                );
            }
        }
        // Commands stay inside the joint limits.
        let lower: Vec<f64> = dofs.iter().map(|d| d.lower).collect();
        let upper: Vec<f64> = dofs.iter().map(|d| d.upper).collect();
        let mut q = vec![0.0; dofs.len()];
        for t in full.iter().take(200) {
            for k in 0..=100 {
                t.command(k as f64 * 0.1, &lower, &upper, &mut q);
                for i in 0..q.len() {
                    assert!(q[i] >= lower[i] && q[i] <= upper[i]);
                }
            }
        }
        assert_eq!(plan(&hand, &PlanConfig::quick(1)), quick);
    }

    /// A moves trial's joints start and stop together, hold between moves,
    /// reach both limits and cover the range in between.
    #[test]
    fn moves_share_their_timing_and_cover_the_range() {
        let mut rng = Rng::new(5);
        let schedule = MoveSchedule::sample(&mut rng, 10.0);
        assert!(schedule.moves.len() >= 8, "{schedule:?}");
        let joints: Vec<Primitive> = (0..4)
            .map(|_| Primitive::moves(&schedule, &mut rng, 10.0, 0.5))
            .collect();
        let moving = |p: &Primitive, t: f64| (p.unit(t + 0.005) - p.unit(t - 0.005)).abs() > 1e-9;
        for k in 1..1000 {
            let t = k as f64 * 0.01 + 0.002;
            // (Within a knot, 10 ms, of a move's ends the ramp may still be
            // interpolating.)
            let in_move = schedule
                .moves
                .iter()
                .any(|&(a, b)| t > a - 0.02 && t < b + 0.02);
            for p in &joints {
                if !in_move {
                    assert!(!moving(p, t), "moving at {t} s outside every move");
                }
            }
        }
        let mut values = Vec::new();
        for _ in 0..50 {
            let s = MoveSchedule::sample(&mut rng, 10.0);
            let p = Primitive::moves(&s, &mut rng, 10.0, 0.5);
            for &(_, end) in &s.moves {
                values.push(p.unit(end + 0.01));
            }
        }
        let at_limits = values.iter().filter(|u| u.abs() > 0.999).count();
        assert!(at_limits > values.len() / 6 && at_limits < values.len() / 3);
        assert!(values.iter().any(|u| *u > 0.999) && values.iter().any(|u| *u < -0.999));
        // Every joint moves in every move (a new target each time, barring
        // two draws at the same limit).
        for p in &joints {
            let reached: Vec<f64> = schedule
                .moves
                .iter()
                .map(|&(_, e)| p.unit(e + 0.01))
                .collect();
            let changed = reached
                .windows(2)
                .filter(|w| (w[1] - w[0]).abs() > 1e-9)
                .count();
            assert!(changed * 3 >= (reached.len() - 1) * 2, "{reached:?}");
        }
        assert!(values.iter().any(|u| u.abs() < 0.2));
        assert_eq!(
            PrimitiveKind::from_name("moves"),
            Some(PrimitiveKind::Moves)
        );
    }
}
