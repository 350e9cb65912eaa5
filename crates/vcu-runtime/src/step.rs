//! The control step: the one piece of code between a state (estimated or true) and a command,
//! which every way of driving calls: `vcu run`'s service, `vcu simulate` and the lab's
//! lock-step tools, `vcu race`, and `vcu replay`, so that a replay checks the very code that
//! drove.
//!
//! A [`Driver`] owns the controller, the state estimator and the obstacle buffer. Per step:
//! 1. the obstacles of the step are copied into the buffer (sized at start: no allocation);
//! 2. the state the controller gets: as it is ([`StateInput::Exact`]: the simulator's truth,
//!    or a recorded state), or through the estimator ([`StateInput::Estimated`]: the EKF at the
//!    step's time once it has a pose, else the estimate predicted over its latency with the
//!    slip model, [`crate::predict`]);
//! 3. after a stop ([`Driver::hold`]: the watchdog, an e-stop, the start of `vcu run`) the
//!    controller is reset, so that nothing is warm-started from before the stop;
//! 4. [`racecars_control::Controller::step`];
//! 5. the command sent goes back to the estimator ([`Driver::on_command`]).
//!
//! When a run ends (its laps, its duration, a stop asked for), [`Driver::finish`] puts the
//! controller in finish mode ([`racecars_control::finish`]): the following steps brake the car
//! to a standstill along its line, and [`Driver::finish_phase`] says when it is stopped (or
//! overdue); the caller then sends D = 0 and ends. The watchdog's and the e-stop's stops do
//! not: they are [`Driver::hold`] steps, D = 0 at once.

use crate::estimator::StateFilter;
use racecars_avoid::ObstacleState;
use racecars_control::{CarMeasurement, Controller, FinishPhase, StepOutcome, Tracker};
use racecars_model::DynamicModel;
use racecars_protocol::ObstacleList;
use racecars_telemetry::ObstacleRecord;
use racecars_track::Track;

/// Where a step's state comes from.
#[derive(Debug, Clone, Copy)]
pub enum StateInput<'a> {
    /// This state, as it is (the simulator's true state, a recorded state).
    Exact(&'a CarMeasurement),
    /// An estimate's state (with the actuators of the last command), through the estimator:
    /// the EKF's state at the step's time once it has a pose, else `measured` predicted over
    /// `latency_s` (0: none).
    Estimated {
        /// The estimate's state.
        measured: &'a CarMeasurement,
        /// Its latency to compensate, s.
        latency_s: f64,
    },
}

/// The controller, the estimator and the obstacles of one car: see the module docs.
pub struct Driver<T: Tracker> {
    ctl: Controller<T>,
    filter: StateFilter,
    model: DynamicModel,
    obstacles: Vec<ObstacleState>,
    /// A stop since the last driving step: the controller is reset before the next one.
    held: bool,
}

impl<T: Tracker> Driver<T> {
    /// A driver of `ctl` with `filter` for the car `car`; it drives its first step without a
    /// reset (call [`Driver::hold`] first for one).
    pub fn new(ctl: Controller<T>, filter: StateFilter, car: &racecars_model::CarParams) -> Self {
        Driver {
            ctl,
            filter,
            model: DynamicModel::new(car),
            obstacles: Vec::with_capacity(racecars_avoid::MAX_OBSTACLES),
            held: false,
        }
    }

    /// The controller.
    pub fn controller(&self) -> &Controller<T> {
        &self.ctl
    }

    /// The estimator.
    pub fn filter(&self) -> &StateFilter {
        &self.filter
    }

    /// The estimator, to feed it estimates and take its received list.
    pub fn filter_mut(&mut self) -> &mut StateFilter {
        &mut self.filter
    }

    /// The step's obstacles (as the last `obstacles_*` call set them).
    pub fn obstacles(&self) -> &[ObstacleState] {
        &self.obstacles
    }

    /// This step's obstacles: those of an estimate (or of the simulator's world).
    pub fn obstacles_from_list(&mut self, list: &ObstacleList) {
        racecars_control::obstacles_into(list, &mut self.obstacles);
    }

    /// This step's obstacles: as a recording has them.
    pub fn obstacles_from_records(&mut self, recorded: &[ObstacleRecord]) {
        crate::record::obstacles_from(recorded, &mut self.obstacles);
    }

    /// A step without driving (D = 0 sent by the caller): the controller is reset before it
    /// drives again.
    pub fn hold(&mut self) {
        self.held = true;
    }

    /// The run is over: the next driving steps brake to a standstill along the line (see the
    /// module docs). A second call changes nothing.
    pub fn finish(&mut self) {
        self.ctl.finish();
    }

    /// Finish mode's phase (off until [`Driver::finish`]).
    pub fn finish_phase(&self) -> FinishPhase {
        self.ctl.finish_phase()
    }

    /// The state the controller gets for `input` at `t`.
    pub fn state(&self, t: f64, input: StateInput<'_>) -> CarMeasurement {
        match input {
            StateInput::Exact(m) => *m,
            StateInput::Estimated {
                measured,
                latency_s,
            } => self
                .filter
                .controller_state(t, measured, &self.model, latency_s),
        }
    }

    /// One control step at `t` on `track` with this step's obstacles: the state the controller
    /// got and its outcome.
    pub fn drive(
        &mut self,
        t: f64,
        input: StateInput<'_>,
        track: &Track,
    ) -> (CarMeasurement, StepOutcome) {
        if std::mem::take(&mut self.held) {
            self.ctl.reset();
        }
        // The estimator's uncertainty, for the borders' margin: the EKF's once it has a
        // pose (the lock-step loop hands its state in as it is); none for the pass-through
        // or a state without an EKF (the preset's `state_std` then). An estimate's state and
        // its uncertainty come from one prediction of the EKF.
        let (m, std) = match input {
            StateInput::Exact(m) => (*m, self.filter.state_std(t)),
            StateInput::Estimated {
                measured,
                latency_s,
            } => self
                .filter
                .controller_state_and_std(t, measured, &self.model, latency_s),
        };
        self.ctl.set_state_std(std);
        let out = self.ctl.step(t, &m, track, &self.obstacles);
        (m, out)
    }

    /// The command sent at `t` (to the estimator: the EKF integrates the commands).
    pub fn on_command(&mut self, t: f64, steering: f64, duty_cycle: f64) {
        self.filter.on_command(t, steering, duty_cycle);
    }
}
