//! What a held grasp is: the one definition the physics audit, the behaviour classes and the
//! docs use.
//!
//! The scene's grasp test at a control step (`{arm}_grasp` in the diagnostics,
//! [`crate::PotReading::grasp`]): both finger pads touch the arm's handle bar and the grip point
//! is within `grasp_distance` of the handle. A pad can leave the bar for a moment while the
//! handle stays in the gripper: on three arms, a lone lifter's pad lost contact for one control
//! step at 22-29 deg of tilt with its grip point 1.1-1.6 cm from the handle, and touched again
//! the next step (`cargo run -p qvec-scene --example lone_lift -- 3 0.35 2`, seeds 3 and 5).
//! So the grasp **slipped** (is lost) when its test fails for more than [`TOLERATED_STEPS`]
//! consecutive control steps, or at the episode's last step (where nothing shows it recovers).

/// Consecutive control steps (0.25 s each) a grasp test may fail while the grasp still counts
/// as held.
pub const TOLERATED_STEPS: usize = 1;

/// Follows one arm's grasp test through an episode.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GraspWatch {
    failing: usize,
    slipped_at: Option<usize>,
    steps: usize,
}

impl GraspWatch {
    /// The test's result at the next control step (the first call: the reset state).
    pub fn observe(&mut self, test: bool) {
        self.failing = if test { 0 } else { self.failing + 1 };
        if self.failing > TOLERATED_STEPS && self.slipped_at.is_none() {
            self.slipped_at = Some(self.steps + 1 - self.failing);
        }
        self.steps += 1;
    }

    /// The step the grasp slipped at (the first failing step of the run of failures that
    /// became too long), if it did.
    pub fn slipped_at(&self) -> Option<usize> {
        self.slipped_at
    }

    /// Whether the grasp held through the episode so far, taking the last observed step as the
    /// episode's end (a failing last step is a lost grasp).
    pub fn held_to_end(&self) -> bool {
        self.slipped_at.is_none() && self.failing == 0
    }
}

/// [`GraspWatch::held_to_end`] over a whole series of test results (1 = passes).
pub fn held(series: &[f64]) -> bool {
    let mut w = GraspWatch::default();
    for &x in series {
        w.observe(x > 0.5);
    }
    w.held_to_end()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_failing_step_is_tolerated_two_or_a_failing_end_are_not() {
        assert!(held(&[1.0, 1.0, 0.0, 1.0, 1.0]));
        assert!(!held(&[1.0, 0.0, 0.0, 1.0, 1.0]));
        assert!(!held(&[1.0, 1.0, 1.0, 1.0, 0.0]));
        let mut w = GraspWatch::default();
        for x in [true, true, false, false, false, true] {
            w.observe(x);
        }
        assert_eq!(w.slipped_at(), Some(2));
        assert!(!w.held_to_end());
    }
}
