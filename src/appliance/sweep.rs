//! The sweep as a pure state machine: events in, actions out, no I/O, no clock of its own.
//!
//! ```text
//!   Idle ──start──► Capturing ◄──resume── Paused
//!                      │  └──pause──────────┘
//!                      ├─ n captures stored / stop ─► Done   (stored captures are kept)
//!                      └─ capture failed ─► Failed
//! ```
//!
//! Continuous mode asks for a capture every `interval_ms` (on [`Event::Tick`]) while the operator
//! keeps moving the light; step mode asks for one per [`Event::Trigger`] (a button press or the
//! `capture` command). At most one capture is in flight; its result arrives as
//! [`Event::Stored`] or [`Event::CaptureFailed`], also while paused or stopping.

use crate::hw::Signal;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    Continuous { interval_ms: u64 },
    Step,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum State {
    Idle,
    Capturing,
    Paused,
    Done,
    Failed,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    Start { now_ms: u64 },
    Tick { now_ms: u64 },
    Trigger,
    Pause,
    Resume { now_ms: u64 },
    Stop,
    Stored { now_ms: u64 },
    CaptureFailed,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Take and store one capture.
    Capture,
    Signal(Signal),
    /// The sweep ended (done or failed); the driver may train.
    Finished(State),
}

/// Whether the machine took an event.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    Accepted(Vec<Action>),
    /// Not valid in this state (the console answers `err`).
    Rejected {
        state: State,
        event: Event,
    },
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Sweep {
    pub mode: Mode,
    pub target: usize,
    pub state: State,
    pub taken: usize,
    in_flight: bool,
    next_due_ms: u64,
}

impl Sweep {
    /// A sweep of `target` captures; `already` were stored before (a resumed session).
    pub fn new(mode: Mode, target: usize, already: usize) -> Self {
        Sweep { mode, target, state: State::Idle, taken: already, in_flight: false, next_due_ms: 0 }
    }

    pub fn in_flight(&self) -> bool {
        self.in_flight
    }

    /// When continuous mode next wants a capture (None: step mode, in flight, or not capturing).
    pub fn next_due_ms(&self) -> Option<u64> {
        match (self.state, self.mode, self.in_flight) {
            (State::Capturing, Mode::Continuous { .. }, false) => Some(self.next_due_ms),
            _ => None,
        }
    }

    /// Whether the sweep has ended.
    pub fn finished(&self) -> bool {
        matches!(self.state, State::Done | State::Failed)
    }

    pub fn handle(&mut self, event: Event) -> Outcome {
        use Action::*;
        use State::*;
        let reject = Outcome::Rejected { state: self.state, event };
        let actions = match (self.state, event) {
            // A session that already holds the captures asked for is done: nothing more is stored.
            (Idle, Event::Start { .. }) if self.taken >= self.target => {
                self.state = Done;
                vec![Signal(crate::hw::Signal::Done), Finished(Done)]
            }
            (Idle, Event::Start { now_ms }) => {
                self.state = Capturing;
                self.next_due_ms = now_ms;
                let mut a = vec![Signal(crate::hw::Signal::MoveOn)];
                a.extend(self.due(now_ms));
                a
            }
            (Capturing, Event::Tick { now_ms }) => self.due(now_ms),
            (Capturing, Event::Trigger) if self.mode == Mode::Step => {
                if self.in_flight {
                    return reject;
                }
                self.begin()
            }
            (Capturing, Event::Pause) => {
                self.state = Paused;
                vec![Signal(crate::hw::Signal::Paused)]
            }
            (Paused, Event::Resume { now_ms }) => {
                self.state = Capturing;
                self.next_due_ms = now_ms;
                let mut a = vec![Signal(crate::hw::Signal::MoveOn)];
                a.extend(self.due(now_ms));
                a
            }
            (Capturing | Paused, Event::Stored { now_ms }) if self.in_flight => {
                self.in_flight = false;
                self.taken += 1;
                if self.taken >= self.target {
                    self.state = Done;
                    vec![Signal(crate::hw::Signal::Done), Finished(Done)]
                } else if self.state == Paused {
                    vec![Signal(crate::hw::Signal::Paused)]
                } else {
                    if let Mode::Continuous { interval_ms } = self.mode {
                        self.next_due_ms = now_ms + interval_ms;
                    }
                    vec![Signal(crate::hw::Signal::MoveOn)]
                }
            }
            (Capturing | Paused, Event::CaptureFailed) if self.in_flight => {
                self.in_flight = false;
                self.state = Failed;
                vec![Signal(crate::hw::Signal::Error), Finished(Failed)]
            }
            (Capturing | Paused, Event::Stop) => {
                self.state = Done;
                vec![Signal(crate::hw::Signal::Done), Finished(Done)]
            }
            // A capture still in flight after stop completes; nothing more to do.
            (Done, Event::Stored { .. } | Event::CaptureFailed) if self.in_flight => {
                self.in_flight = false;
                vec![]
            }
            _ => return reject,
        };
        Outcome::Accepted(actions)
    }

    fn due(&mut self, now_ms: u64) -> Vec<Action> {
        match self.mode {
            Mode::Continuous { .. } if !self.in_flight && now_ms >= self.next_due_ms => self.begin(),
            _ => vec![],
        }
    }

    fn begin(&mut self) -> Vec<Action> {
        self.in_flight = true;
        vec![Action::Signal(Signal::HoldStill), Action::Capture]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use Action::*;

    fn accepted(o: Outcome) -> Vec<Action> {
        match o {
            Outcome::Accepted(a) => a,
            r => panic!("rejected: {r:?}"),
        }
    }

    #[test]
    fn continuous_sweep_paces_captures_and_finishes() {
        let mut s = Sweep::new(Mode::Continuous { interval_ms: 100 }, 3, 0);
        assert_eq!(
            accepted(s.handle(Event::Start { now_ms: 0 })),
            vec![Signal(crate::hw::Signal::MoveOn), Signal(crate::hw::Signal::HoldStill), Capture]
        );
        // While a capture is in flight, ticks ask for nothing.
        assert_eq!(accepted(s.handle(Event::Tick { now_ms: 500 })), vec![]);
        assert_eq!(accepted(s.handle(Event::Stored { now_ms: 10 })), vec![Signal(crate::hw::Signal::MoveOn)]);
        assert_eq!(accepted(s.handle(Event::Tick { now_ms: 50 })), vec![], "not due before 110 ms");
        assert_eq!(
            accepted(s.handle(Event::Tick { now_ms: 110 })),
            vec![Signal(crate::hw::Signal::HoldStill), Capture]
        );
        accepted(s.handle(Event::Stored { now_ms: 120 }));
        accepted(s.handle(Event::Tick { now_ms: 220 }));
        assert_eq!(
            accepted(s.handle(Event::Stored { now_ms: 230 })),
            vec![Signal(crate::hw::Signal::Done), Finished(State::Done)]
        );
        assert_eq!(s.taken, 3);
        assert!(matches!(s.handle(Event::Tick { now_ms: 999 }), Outcome::Rejected { state: State::Done, .. }));
    }

    #[test]
    fn a_session_already_full_stores_nothing_more() {
        for mode in [Mode::Continuous { interval_ms: 100 }, Mode::Step] {
            let mut s = Sweep::new(mode, 3, 3);
            assert_eq!(
                accepted(s.handle(Event::Start { now_ms: 0 })),
                vec![Signal(crate::hw::Signal::Done), Finished(State::Done)]
            );
            assert!(s.finished() && s.taken == 3);
            assert!(matches!(s.handle(Event::Trigger), Outcome::Rejected { .. }));
        }
    }

    #[test]
    fn step_mode_captures_per_trigger_only() {
        let mut s = Sweep::new(Mode::Step, 2, 0);
        assert_eq!(accepted(s.handle(Event::Start { now_ms: 0 })), vec![Signal(crate::hw::Signal::MoveOn)]);
        assert_eq!(accepted(s.handle(Event::Tick { now_ms: 10_000 })), vec![]);
        assert_eq!(accepted(s.handle(Event::Trigger)), vec![Signal(crate::hw::Signal::HoldStill), Capture]);
        assert!(matches!(s.handle(Event::Trigger), Outcome::Rejected { .. }), "one capture at a time");
        accepted(s.handle(Event::Stored { now_ms: 1 }));
        accepted(s.handle(Event::Trigger));
        assert_eq!(accepted(s.handle(Event::Stored { now_ms: 2 })).last(), Some(&Finished(State::Done)));
    }

    #[test]
    fn pause_resume_stop_and_failure() {
        let mut s = Sweep::new(Mode::Continuous { interval_ms: 100 }, 10, 4);
        accepted(s.handle(Event::Start { now_ms: 0 }));
        assert_eq!(accepted(s.handle(Event::Pause)), vec![Signal(crate::hw::Signal::Paused)]);
        // The capture in flight when pausing still lands and counts.
        assert_eq!(accepted(s.handle(Event::Stored { now_ms: 5 })), vec![Signal(crate::hw::Signal::Paused)]);
        assert_eq!(s.taken, 5);
        assert!(matches!(s.handle(Event::Tick { now_ms: 1000 }), Outcome::Rejected { state: State::Paused, .. }));
        let resumed = accepted(s.handle(Event::Resume { now_ms: 2000 }));
        assert_eq!(resumed, vec![Signal(crate::hw::Signal::MoveOn), Signal(crate::hw::Signal::HoldStill), Capture]);
        assert_eq!(accepted(s.handle(Event::Stop)), vec![Signal(crate::hw::Signal::Done), Finished(State::Done)]);
        assert_eq!(accepted(s.handle(Event::Stored { now_ms: 2100 })), vec![], "the capture in flight still lands");
    }

    #[test]
    fn rejections_and_terminal_states() {
        let mut s = Sweep::new(Mode::Step, 5, 0);
        assert!(matches!(s.handle(Event::Pause), Outcome::Rejected { state: State::Idle, .. }));
        assert!(matches!(s.handle(Event::Stop), Outcome::Rejected { state: State::Idle, .. }), "nothing to stop");
        accepted(s.handle(Event::Start { now_ms: 0 }));
        accepted(s.handle(Event::Trigger));
        assert_eq!(
            accepted(s.handle(Event::CaptureFailed)),
            vec![Signal(crate::hw::Signal::Error), Finished(State::Failed)]
        );
        assert!(matches!(s.handle(Event::Resume { now_ms: 1 }), Outcome::Rejected { state: State::Failed, .. }));
        let mut a = Sweep::new(Mode::Step, 5, 0);
        accepted(a.handle(Event::Start { now_ms: 0 }));
        accepted(a.handle(Event::Trigger));
        assert_eq!(accepted(a.handle(Event::Stop)), vec![Signal(crate::hw::Signal::Done), Finished(State::Done)]);
        assert_eq!(accepted(a.handle(Event::Stored { now_ms: 3 })), vec![], "a late capture after stop is absorbed");
        assert!(matches!(a.handle(Event::Stored { now_ms: 4 }), Outcome::Rejected { .. }), "only the one in flight");
    }
}
