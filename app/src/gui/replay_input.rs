//! A replayed recording as the session's input: a teleoperation source
//! over the recorder's replay glove, tracker and pedal, their playhead
//! driven by the session's clock (the recording restarts at the session's
//! start), sample stamps moved into the session's time base.

use std::path::Path;

use anyhow::{Context, Result};
use devices::sim::Sim;
use devices::{GloveSample, PedalSample, TrackerSample};
use recorder::EpisodeReader;
use recorder::replay::{PlaybackClock, Recording};

use crate::session::SessionDevices;

/// Maps session time onto the recording's time.
#[derive(Clone, Debug)]
struct Sync {
    sim: Sim,
    clock: PlaybackClock,
    session_t0_ns: u64,
    recording_t0_ns: u64,
}

impl Sync {
    fn update(&self) {
        let dt = self.sim.time_ns().saturating_sub(self.session_t0_ns);
        self.clock.set(self.recording_t0_ns + dt);
    }

    fn to_session(&self, t_ns: u64) -> u64 {
        t_ns.saturating_sub(self.recording_t0_ns) + self.session_t0_ns
    }
}

struct Glove(recorder::replay::ReplayGlove, Sync);
struct Tracker(recorder::replay::ReplayTracker, Sync);
struct Pedal(recorder::replay::ReplayPedal, Sync);

impl devices::Glove for Glove {
    fn name(&self) -> &str {
        "replayed glove"
    }
    fn poll(&mut self) -> devices::Result<Option<GloveSample>> {
        self.1.update();
        Ok(self.0.poll()?.map(|mut s| {
            s.t_ns = self.1.to_session(s.t_ns);
            s
        }))
    }
}

impl devices::Tracker for Tracker {
    fn name(&self) -> &str {
        "replayed tracker"
    }
    fn poll(&mut self) -> devices::Result<Option<TrackerSample>> {
        self.1.update();
        Ok(self.0.poll()?.map(|mut s| {
            s.t_ns = self.1.to_session(s.t_ns);
            s
        }))
    }
}

impl devices::Pedal for Pedal {
    fn name(&self) -> &str {
        "replayed pedal"
    }
    fn poll(&mut self) -> devices::Result<Option<PedalSample>> {
        self.1.update();
        Ok(self.0.poll()?.map(|mut s| {
            s.t_ns = self.1.to_session(s.t_ns);
            s
        }))
    }
}

/// The replayed glove, tracker and pedal of `path`, and the operator scale
/// its glove stream was retargeted with (`None`: not recorded).
type Inputs = (
    Box<dyn devices::Glove>,
    Box<dyn devices::Tracker>,
    Box<dyn devices::Pedal>,
    Option<f64>,
);

fn open(path: &Path, sim: &Sim) -> Result<Inputs> {
    let mut reader =
        EpisodeReader::open(path).with_context(|| format!("opening {}", path.display()))?;
    let operator_scale = reader
        .meta()
        .with_context(|| format!("reading the metadata of {}", path.display()))?
        .operator_scale;
    let rec =
        Recording::load(&mut reader).with_context(|| format!("loading {}", path.display()))?;
    let clock = PlaybackClock::new(rec.start_ns);
    let sync = Sync {
        sim: sim.clone(),
        clock: clock.clone(),
        session_t0_ns: sim.time_ns(),
        recording_t0_ns: rec.start_ns,
    };
    Ok((
        Box::new(Glove(rec.glove_device(&clock), sync.clone())),
        Box::new(Tracker(rec.tracker_device(&clock), sync.clone())),
        Box::new(Pedal(rec.pedal_device(&clock), sync)),
        operator_scale,
    ))
}

/// Replaces the glove, tracker and pedal of `devices` with `path`'s (the
/// session runs them as its teleoperation source); returns the operator
/// scale the glove stream was recorded with, for the session to replay it
/// through (`None`: not recorded).
pub fn attach(devices: &mut SessionDevices, path: &Path, sim: &Sim) -> Result<Option<f64>> {
    let (glove, tracker, pedal, operator_scale) = open(path, sim)?;
    devices.glove = glove;
    devices.tracker = tracker;
    devices.pedal = Some(pedal);
    devices.phase = None;
    Ok(operator_scale)
}
