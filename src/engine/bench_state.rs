//! The bench's state as the console's header shows it: one state machine over what the worker
//! does (runs, pauses, drives an assay, stops everything), so the header never says RUNNING
//! before anything started or after an assay ended.

/// Where the bench stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum BenchState {
    /// Cycles would run, but there is nothing to do (no task, no frame, no assay).
    #[default]
    Idle,
    /// Cycles run: droplets are routed or a manual frame repeats.
    Running,
    /// The operator paused the cycles.
    Paused,
    /// The loaded assay is running.
    AssayRunning,
    /// The loaded assay finished every step.
    AssayDone,
    /// The loaded assay stopped on a failed step (board all-off).
    AssayFailed,
    /// The operator aborted the assay (board all-off).
    Aborted,
    /// ALL OFF: the board de-energised, tasks cancelled (by the operator or after an error).
    AllOff,
}

/// What happened that may change the state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Happening {
    /// The operator asked for work (run, step, dispense, route, fire, a task, the assay):
    /// a latched end (ALL OFF, aborted, done) is left.
    Asked,
    /// The worker's flags after a command or a cycle.
    Settled {
        /// Whether cycles run continuously.
        running: bool,
        /// Whether a cycle has work (droplets routed, a frame to repeat).
        busy: bool,
        /// Whether the assay drives the cycles.
        driving: bool,
    },
    /// The assay ended by itself; `failed` when a step failed.
    AssayEnded {
        /// Whether a step failed.
        failed: bool,
    },
    /// The operator aborted the assay.
    AssayAborted,
    /// The board went all-off by the operator's stop or after an error.
    AllOff,
}

impl BenchState {
    /// The state after `h`.
    pub fn next(self, h: Happening) -> Self {
        match h {
            Happening::AllOff => BenchState::AllOff,
            Happening::AssayAborted => BenchState::Aborted,
            Happening::AssayEnded { failed: true } => BenchState::AssayFailed,
            Happening::AssayEnded { failed: false } => BenchState::AssayDone,
            Happening::Asked => BenchState::Idle,
            Happening::Settled { .. } if self.is_latched() => self,
            Happening::Settled { running, busy, driving } => match (running, driving, busy) {
                (false, _, _) => BenchState::Paused,
                (true, true, _) => BenchState::AssayRunning,
                (true, false, true) => BenchState::Running,
                (true, false, false) => BenchState::Idle,
            },
        }
    }

    /// Whether the state holds until the operator asks for work (an end, not a condition).
    pub fn is_latched(self) -> bool {
        matches!(
            self,
            BenchState::AssayDone | BenchState::AssayFailed | BenchState::Aborted | BenchState::AllOff
        )
    }

    /// The header's word for it.
    pub fn label(self) -> &'static str {
        match self {
            BenchState::Idle => "IDLE",
            BenchState::Running => "RUNNING",
            BenchState::Paused => "PAUSED",
            BenchState::AssayRunning => "ASSAY RUNNING",
            BenchState::AssayDone => "ASSAY DONE",
            BenchState::AssayFailed => "ASSAY FAILED",
            BenchState::Aborted => "ABORTED",
            BenchState::AllOff => "ALL OFF",
        }
    }
}

impl std::fmt::Display for BenchState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.label())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settled(running: bool, busy: bool, driving: bool) -> Happening {
        Happening::Settled { running, busy, driving }
    }

    #[test]
    fn a_fresh_bench_is_idle_until_work_runs() {
        let s = BenchState::default().next(settled(true, false, false));
        assert_eq!(s, BenchState::Idle);
        assert_eq!(s.next(settled(true, true, false)), BenchState::Running);
        assert_eq!(s.next(settled(false, true, false)), BenchState::Paused);
    }

    #[test]
    fn an_assay_runs_then_ends_and_the_end_holds_until_asked() {
        let s = BenchState::Idle.next(Happening::Asked).next(settled(true, true, true));
        assert_eq!(s, BenchState::AssayRunning);
        let done = s.next(Happening::AssayEnded { failed: false });
        assert_eq!(done, BenchState::AssayDone);
        assert_eq!(done.next(settled(true, false, false)), BenchState::AssayDone);
        assert_eq!(s.next(Happening::AssayEnded { failed: true }), BenchState::AssayFailed);
        let aborted = s.next(Happening::AssayAborted);
        assert_eq!(aborted.next(settled(false, false, false)), BenchState::Aborted);
        assert_eq!(
            aborted.next(Happening::Asked).next(settled(true, false, false)),
            BenchState::Idle
        );
    }

    #[test]
    fn all_off_holds_until_the_operator_asks_for_work() {
        let off = BenchState::Running.next(Happening::AllOff);
        assert_eq!(off.next(settled(false, false, false)), BenchState::AllOff);
        assert_eq!(
            off.next(Happening::Asked).next(settled(false, false, false)),
            BenchState::Paused
        );
    }
}
