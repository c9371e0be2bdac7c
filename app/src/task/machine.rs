//! The deterministic task state machine: phases in the task file's order,
//! each dispatched to its primitive; a phase ends when its primitive's
//! gates say so (done → the next phase, failed → the failure state), or at
//! its timeout (→ the failure state). The machine is the session's
//! [`Source`]: every poll goes to the active primitive.
//!
//! Every transition and its cause is recorded on `/task/phase`
//! (`Record::Transition`, logged at the tick it happens) and published,
//! with the active phase, its primitive and β, to a [`TaskStatus`] behind a
//! mutex taken with `try_lock` (what the GUI and the episode runner read);
//! a tick never waits for it and allocates nothing.
//!
//! A phase's primitive can be replaced after it was entered and before it
//! has acted ([`Refit`]): the episode re-plans a later reach from where the
//! world stands when its phase begins, outside the tick, and the machine
//! swaps it in at its next poll (a try-lock and a pointer swap; the old
//! primitive is handed back to be dropped outside the tick).

use std::collections::HashSet;
use std::sync::{Arc, Mutex, OnceLock};

use nalgebra::Isometry3;
use recorder::record::Record;

use super::primitives::{Carry, Primitive, Progress, since_s};
use crate::session::source::{
    ArmIntent, InputStatus, Intent, PollContext, RecordContext, Source, SourceFault,
};

/// The most transitions a status keeps (an episode has a handful).
pub const MAX_TRANSITIONS: usize = 64;

/// The machine's pseudo-phases.
pub const START: &str = "start";
pub const DONE: &str = "done";
pub const FAILED: &str = "failed";

/// A name as a `&'static str` (records carry static names); each distinct
/// name is leaked once for the process.
pub fn intern(name: &str) -> &'static str {
    static NAMES: OnceLock<Mutex<HashSet<&'static str>>> = OnceLock::new();
    let mut names = NAMES
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    if let Some(n) = names.get(name) {
        return n;
    }
    let leaked: &'static str = Box::leak(name.to_owned().into_boxed_str());
    names.insert(leaked);
    leaked
}

/// One transition.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition {
    pub t_ns: u64,
    pub from: &'static str,
    pub to: &'static str,
    /// The primitive now active ("" after the last phase or a failure).
    pub primitive: &'static str,
    pub cause: &'static str,
    pub beta: f64,
}

impl Transition {
    /// As recorded on `/task/phase`.
    pub fn record(&self) -> Record {
        Record::Transition {
            t_ns: self.t_ns,
            from: self.from,
            phase: self.to,
            primitive: self.primitive,
            cause: self.cause,
            beta: self.beta,
        }
    }
}

/// Where the machine stands.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MachineState {
    /// Before the first poll.
    Idle,
    Running(usize),
    Done,
    Failed {
        phase: &'static str,
        cause: &'static str,
    },
}

/// What the machine publishes after each poll.
#[derive(Clone, Debug)]
pub struct TaskStatus {
    pub state: MachineState,
    pub phase: &'static str,
    pub primitive: &'static str,
    pub beta: f64,
    pub phase_elapsed_s: f64,
    /// The active primitive's end-effector target.
    pub target: Option<Isometry3<f64>>,
    /// Every transition so far (up to [`MAX_TRANSITIONS`]).
    pub transitions: Vec<Transition>,
}

impl Default for TaskStatus {
    fn default() -> Self {
        Self {
            state: MachineState::Idle,
            phase: START,
            primitive: "",
            beta: 0.0,
            phase_elapsed_s: 0.0,
            target: None,
            transitions: Vec::with_capacity(MAX_TRANSITIONS),
        }
    }
}

/// A shared, try-locked [`TaskStatus`].
pub type SharedStatus = Arc<Mutex<TaskStatus>>;

/// One phase: its name, primitive and timeout.
pub struct PhaseSlot {
    pub name: &'static str,
    pub primitive: Box<dyn Primitive>,
    pub timeout_s: f64,
}

impl std::fmt::Debug for PhaseSlot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PhaseSlot")
            .field("name", &self.name)
            .field("primitive", &self.primitive.name())
            .field("timeout_s", &self.timeout_s)
            .finish()
    }
}

/// A replacement primitive for one phase, waiting for the machine's next
/// poll: `(phase index, primitive)`. After the swap the slot holds the old
/// primitive under [`REFITTED`], for the episode to drop.
pub type Refit = Arc<Mutex<Option<(usize, Box<dyn Primitive>)>>>;

/// The phase index a [`Refit`] slot carries once the machine has swapped.
pub const REFITTED: usize = usize::MAX;

/// See the module docs.
pub struct Machine {
    slots: Vec<PhaseSlot>,
    refit: Refit,
    state: MachineState,
    carry: Carry,
    phase_t0_ns: u64,
    /// This tick's transitions, for the recorder.
    this_tick: [Option<Transition>; 2],
    /// Transitions not yet published (the status was busy).
    unpublished: [Option<Transition>; 8],
    status: SharedStatus,
}

impl std::fmt::Debug for Machine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Machine")
            .field(
                "phases",
                &self.slots.iter().map(|s| s.name).collect::<Vec<_>>(),
            )
            .field("state", &self.state)
            .finish()
    }
}

impl Machine {
    pub fn new(slots: Vec<PhaseSlot>) -> Self {
        Self {
            slots,
            refit: Arc::new(Mutex::new(None)),
            state: MachineState::Idle,
            carry: Carry::default(),
            phase_t0_ns: 0,
            this_tick: [None; 2],
            unpublished: [None; 8],
            status: Arc::new(Mutex::new(TaskStatus::default())),
        }
    }

    /// The status it publishes.
    pub fn status(&self) -> SharedStatus {
        self.status.clone()
    }

    pub fn state(&self) -> MachineState {
        self.state
    }

    /// The slot a replacement primitive is handed through.
    pub fn refit(&self) -> Refit {
        self.refit.clone()
    }

    /// Swaps in a replacement for phase `i` if one waits (it is started
    /// with the carry the phase was entered with; the phase's clock runs
    /// on). Never waits for the slot, allocates nothing.
    fn take_refit(&mut self, i: usize, cx: &PollContext<'_>) {
        let Ok(mut slot) = self.refit.try_lock() else {
            return;
        };
        if let Some((j, primitive)) = slot.as_mut()
            && *j == i
        {
            std::mem::swap(&mut self.slots[i].primitive, primitive);
            *j = REFITTED;
            self.slots[i].primitive.start(cx, &self.carry);
        }
    }

    fn beta(&self) -> f64 {
        match self.state {
            MachineState::Running(i) => self.slots[i].primitive.beta(),
            _ => 0.0,
        }
    }

    fn push(&mut self, t: Transition) {
        if let Some(slot) = self.this_tick.iter_mut().find(|s| s.is_none()) {
            *slot = Some(t);
        }
        if let Some(slot) = self.unpublished.iter_mut().find(|s| s.is_none()) {
            *slot = Some(t);
        }
    }

    fn enter(&mut self, i: usize, from: &'static str, cause: &'static str, cx: &PollContext<'_>) {
        let beta = self.beta();
        if let Some(slot) = self.slots.get_mut(i) {
            slot.primitive.start(cx, &self.carry);
            self.state = MachineState::Running(i);
            self.phase_t0_ns = cx.now_ns;
            let t = Transition {
                t_ns: cx.now_ns,
                from,
                to: slot.name,
                primitive: slot.primitive.name(),
                cause,
                beta,
            };
            self.push(t);
        } else {
            self.state = MachineState::Done;
            self.push(Transition {
                t_ns: cx.now_ns,
                from,
                to: DONE,
                primitive: "",
                cause,
                beta,
            });
        }
    }

    fn fail(&mut self, i: usize, cause: &'static str, now_ns: u64) {
        let phase = self.slots[i].name;
        let beta = self.beta();
        self.state = MachineState::Failed { phase, cause };
        self.push(Transition {
            t_ns: now_ns,
            from: phase,
            to: FAILED,
            primitive: "",
            cause,
            beta,
        });
    }

    fn publish(&mut self, now_ns: u64) {
        let Ok(mut s) = self.status.try_lock() else {
            return;
        };
        s.state = self.state;
        match self.state {
            MachineState::Running(i) => {
                let slot = &self.slots[i];
                s.phase = slot.name;
                s.primitive = slot.primitive.name();
                s.beta = slot.primitive.beta();
                s.target = slot.primitive.target();
                s.phase_elapsed_s = since_s(now_ns, self.phase_t0_ns);
            }
            MachineState::Done => {
                s.phase = DONE;
                s.primitive = "";
            }
            MachineState::Failed { .. } => {
                s.phase = FAILED;
                s.primitive = "";
            }
            MachineState::Idle => {}
        }
        for t in self.unpublished.iter_mut() {
            if let Some(t) = t.take()
                && s.transitions.len() < s.transitions.capacity()
            {
                s.transitions.push(t);
            }
        }
    }
}

impl Source for Machine {
    fn poll(
        &mut self,
        cx: &PollContext<'_>,
        status: &mut InputStatus<'_>,
        out: &mut Intent,
    ) -> Result<(), SourceFault> {
        self.this_tick = [None; 2];
        if self.state == MachineState::Idle {
            self.enter(0, START, "task started", cx);
        }
        let result = match self.state {
            MachineState::Running(i) => {
                self.take_refit(i, cx);
                let polled = self.slots[i].primitive.poll(cx, status, out);
                match (polled, self.slots[i].primitive.progress()) {
                    (Err(e), _) => Err(e),
                    (Ok(()), Progress::Done(cause)) => {
                        self.slots[i].primitive.carry(cx, &mut self.carry);
                        let from = self.slots[i].name;
                        self.enter(i + 1, from, cause, cx);
                        Ok(())
                    }
                    (Ok(()), Progress::Failed(cause)) => {
                        self.fail(i, cause, cx.now_ns);
                        Ok(())
                    }
                    (Ok(()), Progress::Running) => {
                        if since_s(cx.now_ns, self.phase_t0_ns) > self.slots[i].timeout_s {
                            self.fail(i, "timeout", cx.now_ns);
                        }
                        Ok(())
                    }
                }
            }
            // Finished either way: hold where it is, q_ref held.
            _ => {
                *out = Intent {
                    arm: Some(ArmIntent::Hold),
                    clutch: cx.clutch_key,
                    ..Intent::default()
                };
                status.glove.sample(cx.now_ns);
                status.tracker.sample(cx.now_ns);
                Ok(())
            }
        };
        self.publish(cx.now_ns);
        result
    }

    fn record(&self, cx: &RecordContext<'_>, log: &mut dyn FnMut(Record)) {
        match self.state {
            MachineState::Running(i) => self.slots[i].primitive.record(cx, log),
            _ => {
                if let Some(psi) = cx.psi {
                    log(crate::session::source::latent_record(cx.now_ns, psi));
                }
            }
        }
        for t in self.this_tick.iter().flatten() {
            log(t.record());
        }
    }

    fn device_names(&self, out: &mut Vec<(&'static str, String)>) {
        out.push(("source", "task machine".to_owned()));
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use crate::session::stats::DeviceStatus;
    use devices::HandState;

    /// A primitive that is done (or fails) after a number of polls.
    struct Counted {
        polls: usize,
        after: usize,
        outcome: Progress,
        started: usize,
    }

    impl Source for Counted {
        fn poll(
            &mut self,
            _cx: &PollContext<'_>,
            _status: &mut InputStatus<'_>,
            out: &mut Intent,
        ) -> Result<(), SourceFault> {
            *out = Intent::default();
            self.polls += 1;
            Ok(())
        }
        fn device_names(&self, _out: &mut Vec<(&'static str, String)>) {}
    }

    impl Primitive for Counted {
        fn name(&self) -> &'static str {
            "counted"
        }
        fn start(&mut self, _cx: &PollContext<'_>, _carry: &Carry) {
            self.started += 1;
        }
        fn progress(&self) -> Progress {
            if self.polls >= self.after {
                self.outcome
            } else {
                Progress::Running
            }
        }
    }

    fn slot(name: &str, after: usize, outcome: Progress, timeout_s: f64) -> PhaseSlot {
        PhaseSlot {
            name: intern(name),
            primitive: Box::new(Counted {
                polls: 0,
                after,
                outcome,
                started: 0,
            }),
            timeout_s,
        }
    }

    fn run(m: &mut Machine, ticks: u64) -> Vec<Record> {
        let hand = HandState::zeros(0);
        let mut st = [
            DeviceStatus::default(),
            DeviceStatus::default(),
            DeviceStatus::default(),
        ];
        let mut records = Vec::new();
        for k in 0..ticks {
            let cx = PollContext::idle(k * 50_000_000, &hand);
            let [g, t, p] = &mut st;
            let mut status = InputStatus {
                glove: g,
                tracker: t,
                pedal: p,
            };
            let mut out = Intent::default();
            m.poll(&cx, &mut status, &mut out).unwrap();
            let rcx = RecordContext {
                now_ns: cx.now_ns,
                hand_valid: true,
                psi: None,
            };
            m.record(&rcx, &mut |r| records.push(r));
        }
        records
    }

    fn causes(records: &[Record]) -> Vec<(&'static str, &'static str, &'static str)> {
        records
            .iter()
            .filter_map(|r| match r {
                Record::Transition {
                    from, phase, cause, ..
                } => Some((*from, *phase, *cause)),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn phases_run_in_order_and_every_transition_is_recorded_with_its_cause() {
        let mut m = Machine::new(vec![
            slot("a", 3, Progress::Done("gate a"), 10.0),
            slot("b", 2, Progress::Done("gate b"), 10.0),
        ]);
        let records = run(&mut m, 10);
        assert_eq!(m.state(), MachineState::Done);
        assert_eq!(
            causes(&records),
            vec![
                (START, "a", "task started"),
                ("a", "b", "gate a"),
                ("b", DONE, "gate b")
            ]
        );
        let s = m.status();
        let s = s.lock().unwrap();
        assert_eq!(s.transitions.len(), 3);
        assert_eq!(s.phase, DONE);
    }

    #[test]
    fn a_failed_gate_or_a_timeout_ends_in_the_failure_state() {
        let mut m = Machine::new(vec![
            slot("a", 2, Progress::Failed("grasp lost"), 10.0),
            slot("b", 1, Progress::Done("never"), 10.0),
        ]);
        let records = run(&mut m, 5);
        assert_eq!(
            m.state(),
            MachineState::Failed {
                phase: "a",
                cause: "grasp lost"
            }
        );
        assert_eq!(causes(&records).last(), Some(&("a", FAILED, "grasp lost")));
        // 0.2 s timeout at 20 Hz: fails on the 6th poll (0.25 s in).
        let mut m = Machine::new(vec![slot("slow", 1000, Progress::Done("x"), 0.2)]);
        let records = run(&mut m, 10);
        assert_eq!(
            m.state(),
            MachineState::Failed {
                phase: "slow",
                cause: "timeout"
            }
        );
        let failed_at = records
            .iter()
            .find_map(|r| match r {
                Record::Transition { t_ns, phase, .. } if *phase == FAILED => Some(*t_ns),
                _ => None,
            })
            .unwrap();
        assert_eq!(failed_at, 250_000_000);
    }

    #[test]
    fn a_refit_replaces_the_active_phase_before_its_next_poll_and_hands_the_old_one_back() {
        let mut m = Machine::new(vec![
            slot("a", 1, Progress::Done("gate a"), 10.0),
            slot("b", 1000, Progress::Done("never"), 10.0),
        ]);
        // Tick 0: a starts and is done; b is entered.
        run(&mut m, 1);
        assert_eq!(m.state(), MachineState::Running(1));
        let refit = m.refit();
        // A refit for another phase is left alone.
        *refit.lock().unwrap() = Some((0, slot("x", 1, Progress::Done("x"), 1.0).primitive));
        run(&mut m, 1);
        assert_eq!(m.state(), MachineState::Running(1));
        assert_eq!(refit.lock().unwrap().as_ref().map(|r| r.0), Some(0));
        *refit.lock().unwrap() = Some((1, slot("b2", 1, Progress::Done("b2 done"), 1.0).primitive));
        let records = run(&mut m, 1);
        assert_eq!(m.state(), MachineState::Done);
        assert_eq!(causes(&records), vec![("b", DONE, "b2 done")]);
        let back = refit.lock().unwrap().take().unwrap();
        assert_eq!(back.0, REFITTED);
        assert_eq!(back.1.name(), "counted");
    }

    #[test]
    fn interned_names_are_shared() {
        let a = intern("reach_lift_top");
        let b = intern(&String::from("reach_lift_top"));
        assert!(std::ptr::eq(a, b));
    }
}
