//! The source a task episode's session runs while the task holds: before
//! the grounding has answered, and for good once it has failed.

use recorder::record::Record;

use super::machine::{START, Transition};
use crate::session::source::{
    ArmIntent, InputStatus, Intent, PollContext, RecordContext, Source, SourceFault,
};

/// The pseudo-phase of a task that holds (its grounding failed).
pub const HELD: &str = "held";

/// Holds everything where it is (the arm held, q_ref held): before the
/// grounding has answered, and for good once it has failed, when the hold
/// is recorded once as a transition to [`HELD`] with the reason.
pub(super) struct Holding {
    cause: Option<&'static str>,
    announced: bool,
    this_tick: Option<Transition>,
}

impl Holding {
    pub(super) fn new(cause: Option<&'static str>) -> Self {
        Self {
            cause,
            announced: false,
            this_tick: None,
        }
    }
}

impl Source for Holding {
    fn poll(
        &mut self,
        cx: &PollContext<'_>,
        status: &mut InputStatus<'_>,
        out: &mut Intent,
    ) -> Result<(), SourceFault> {
        self.this_tick = None;
        if let (Some(cause), false) = (self.cause, self.announced) {
            self.announced = true;
            self.this_tick = Some(Transition {
                t_ns: cx.now_ns,
                from: START,
                to: HELD,
                primitive: "",
                cause,
                beta: 0.0,
            });
        }
        *out = Intent {
            arm: Some(ArmIntent::Hold),
            clutch: cx.clutch_key,
            ..Intent::default()
        };
        status.glove.sample(cx.now_ns);
        status.tracker.sample(cx.now_ns);
        Ok(())
    }

    fn record(&self, cx: &RecordContext<'_>, log: &mut dyn FnMut(Record)) {
        if let Some(psi) = cx.psi {
            log(crate::session::source::latent_record(cx.now_ns, psi));
        }
        if let Some(t) = self.this_tick {
            log(t.record());
        }
    }

    fn device_names(&self, out: &mut Vec<(&'static str, String)>) {
        out.push(("source", "task machine (holding)".to_owned()));
    }
}
