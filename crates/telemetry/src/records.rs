//! What is recorded: one [`VcuStep`] per control step, one [`AvoidGrid`] per step with a
//! threat on the grid, one [`VpuFrame`] per camera frame, and the [`RunSpec`] that tells a
//! replay how to rebuild the controller. Every field is in SI units (m, s, rad, m/s) unless
//! its name says otherwise (`_ms`, `_ns`). The JSON on the channels is these structs as serde
//! writes them; floats are written in their shortest round-trip form, so reading a record
//! back gives the same bits (what `vcu replay` relies on).

use serde::{Deserialize, Serialize, Serializer};

/// `x` to the micrometre (or microradian, or µm/s): what the drawn lines need, in a third of
/// the characters of a full-precision float.
pub fn micro(x: f64) -> f64 {
    if x.is_finite() {
        (x * 1e6).round() / 1e6
    } else {
        x
    }
}

/// Serialise stage vectors with every value to 1e-6 ([`micro`]).
fn micro_stages<S: Serializer>(v: &[[f64; 4]], s: S) -> Result<S::Ok, S::Error> {
    s.collect_seq(v.iter().map(|p| p.map(micro)))
}

/// A car's state as the controller takes it: x, y (m), yaw (rad), v_x, v_y (m/s, body frame),
/// yaw rate (rad/s), steering (rad), duty cycle (-1..1).
pub type State = [f64; 8];

/// The command a step issued.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct CommandRecord {
    /// Command sequence number (1, 2, ...).
    pub seq: u64,
    /// Steering angle, rad.
    pub steering: f64,
    /// Duty cycle, -1..1.
    pub duty_cycle: f64,
    /// The estimate's frame the command answers (0: a stop or a repeat).
    pub estimate_seq: u64,
}

/// An obstacle as the controller was given it.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ObstacleRecord {
    /// The VPU's id.
    pub id: u32,
    /// Centre, m.
    pub x: f64,
    /// Centre, m.
    pub y: f64,
    /// Heading of the body's length axis, rad.
    pub yaw: f64,
    /// World-frame velocity, m/s.
    pub vx: f64,
    /// World-frame velocity, m/s.
    pub vy: f64,
    /// Body length, m.
    pub length: f64,
    /// Body width, m.
    pub width: f64,
}

/// Time of each phase of the step, ms (0 for a phase the step did not run).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PhaseTimes {
    /// Draining the estimate socket and the watchdog.
    pub receive: f64,
    /// Latency compensation.
    pub predict: f64,
    /// Projection and the reference over the horizon (and the replanner).
    pub reference: f64,
    /// Obstacle avoidance's grid and path.
    pub avoid: f64,
    /// The horizon plan in the narrowed borders.
    pub plan: f64,
    /// NMPC preparation (linearisation, condensing).
    pub prepare: f64,
    /// NMPC feedback (the QP).
    pub feedback: f64,
    /// Sending the command.
    pub send: f64,
    /// The whole step.
    pub step: f64,
}

/// One control step of `vcu run` or `vcu simulate`: what came in, what the controller made of
/// it, what went out. Channel `/vcu/step`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct VcuStep {
    /// Step number from 0.
    pub step: u64,
    /// The controller's clock at the step, s (`vcu run`: since start; `vcu simulate`:
    /// simulated time).
    pub t_s: f64,
    /// False for a stop step: no fresh estimate (watchdog) or none yet; the command is D = 0
    /// with the steering held and the controller did not run.
    pub driving: bool,
    /// The car's state as the estimate gave it (steering and duty cycle: the last command).
    /// A stop step has the last estimate's (zeros before the first one).
    pub measured: State,
    /// The latency the step compensated, s (`vcu run`); none when the state was not
    /// predicted (`vcu simulate`: `state` = `measured`).
    pub latency_s: Option<f64>,
    /// The latency-compensated state the controller got.
    pub state: State,
    /// The estimate's frame number (0 in `vcu simulate` on the true state).
    pub frame_seq: u64,
    /// The estimate's capture time, ns on the VPU's clock (0 in `vcu simulate`).
    pub capture_time_ns: u64,
    /// The obstacles the controller was given.
    pub obstacles: Vec<ObstacleRecord>,
    /// The step overran Ts: the previous command was repeated instead of this step's.
    pub overrun: bool,
    /// The command issued.
    pub command: CommandRecord,
    /// The car's arc length on the centre line, m.
    pub s_m: f64,
    /// The car's offset to the right of the centre line, m.
    pub offset_m: f64,
    /// E_rr of the step: distance to the planned position, m.
    pub e_rr_m: f64,
    /// The planned speed now, m/s.
    pub v_ref_mps: f64,
    /// Phase times, ms.
    pub phases_ms: PhaseTimes,
    /// QP iterations of the NMPC.
    pub qp_iterations: u32,
    /// The NMPC was on its fallback (failed QP or refused reference).
    pub fallback: bool,
    /// Avoidance: a threat on the grid, the horizon plan in narrowed borders followed.
    pub avoid_active: bool,
    /// Avoidance: no way past; braking towards the stop point.
    pub avoid_blocked: bool,
    /// Avoidance: stopping.
    pub avoid_stop: bool,
    /// Some corner of the car's body outside the borders (`vcu simulate`: the true state;
    /// `vcu run`: the estimate).
    pub off_track: bool,
    /// The reference over the horizon: x, y (m), phi (rad), v (m/s) per stage, each to 1e-6
    /// (not replay inputs: rounded to keep the file small).
    #[serde(serialize_with = "micro_stages")]
    pub reference: Vec<[f64; 4]>,
    /// The NMPC's predicted trajectory: x, y (m), phi (rad), v_x (m/s) per stage, each to 1e-6.
    #[serde(serialize_with = "micro_stages")]
    pub predicted: Vec<[f64; 4]>,
    /// `vcu simulate`: the simulated car's true state after the step's Ts.
    pub truth: Option<State>,
    /// Every estimate received since the previous step, in arrival order, with what the
    /// VCU's estimator made of it (at most [`MAX_RECEIVED`]; absent in older recordings).
    #[serde(default)]
    pub received: Vec<ReceivedEstimate>,
    /// Estimates received in the step beyond [`MAX_RECEIVED`], not in `received` (such a
    /// step cannot be replayed with the EKF; `vcu replay` says so).
    #[serde(default)]
    pub received_dropped: u32,
    /// The run was over and the controller braked to a standstill along its line (its finish
    /// mode, from the first such step on; false in older recordings, which have none). A replay
    /// asks the controller for finish mode before the first one.
    #[serde(default)]
    pub finishing: bool,
}

/// Estimates a step records at most.
pub const MAX_RECEIVED: usize = 16;

/// An estimate as the VCU received it, and what its estimator made of it.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ReceivedEstimate {
    /// The VPU's frame number.
    pub frame_seq: u64,
    /// Capture time, ns on the VPU's clock.
    pub capture_time_ns: u64,
    /// Capture time on the step clock (`t_s`'s), s: arrival minus the latency then.
    pub t_capture_s: f64,
    /// As the VPU sent it: x, y (m), yaw (rad), v_x, v_y (m/s), yaw rate (rad/s).
    pub vpu: [f64; 6],
    /// The car was seen in the frame (a pose the EKF may fuse; coasting and lost are not).
    pub seen: bool,
    /// The EKF fused it.
    pub fused: bool,
    /// The EKF's posterior at the newest fused capture time after it, same units as `vpu`
    /// (none: no EKF, or not fused).
    pub posterior: Option<[f64; 6]>,
}

impl VcuStep {
    /// Become a copy of `src` without allocating when the vectors have the room (a derived
    /// `clone_from` would allocate anew). Every field is named, so a new field must be added
    /// here too.
    pub fn copy_from(&mut self, src: &VcuStep) {
        let VcuStep {
            step,
            t_s,
            driving,
            measured,
            latency_s,
            state,
            frame_seq,
            capture_time_ns,
            obstacles,
            overrun,
            command,
            s_m,
            offset_m,
            e_rr_m,
            v_ref_mps,
            phases_ms,
            qp_iterations,
            fallback,
            avoid_active,
            avoid_blocked,
            avoid_stop,
            off_track,
            reference,
            predicted,
            truth,
            received,
            received_dropped,
            finishing,
        } = src;
        self.step = *step;
        self.t_s = *t_s;
        self.driving = *driving;
        self.measured = *measured;
        self.latency_s = *latency_s;
        self.state = *state;
        self.frame_seq = *frame_seq;
        self.capture_time_ns = *capture_time_ns;
        self.obstacles.clear();
        self.obstacles.extend_from_slice(obstacles);
        self.overrun = *overrun;
        self.command = *command;
        self.s_m = *s_m;
        self.offset_m = *offset_m;
        self.e_rr_m = *e_rr_m;
        self.v_ref_mps = *v_ref_mps;
        self.phases_ms = *phases_ms;
        self.qp_iterations = *qp_iterations;
        self.fallback = *fallback;
        self.avoid_active = *avoid_active;
        self.avoid_blocked = *avoid_blocked;
        self.avoid_stop = *avoid_stop;
        self.off_track = *off_track;
        self.reference.clear();
        self.reference.extend_from_slice(reference);
        self.predicted.clear();
        self.predicted.extend_from_slice(predicted);
        self.truth = *truth;
        self.received.clear();
        self.received.extend_from_slice(received);
        self.received_dropped = *received_dropped;
        self.finishing = *finishing;
    }
}

impl AvoidGrid {
    /// Become a copy of `src` without allocating when the vectors have the room.
    pub fn copy_from(&mut self, src: &AvoidGrid) {
        let AvoidGrid {
            step,
            t_s,
            nodes_per_line,
            nodes,
            path,
            border_left,
            border_right,
        } = src;
        self.step = *step;
        self.t_s = *t_s;
        self.nodes_per_line = *nodes_per_line;
        self.nodes.clear();
        self.nodes.extend_from_slice(nodes);
        self.path.clear();
        self.path.extend_from_slice(path);
        self.border_left.clear();
        self.border_left.extend_from_slice(border_left);
        self.border_right.clear();
        self.border_right.extend_from_slice(border_right);
    }
}

/// Obstacle avoidance's grid at a step with a threat. Channel `/vcu/avoid`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct AvoidGrid {
    /// The step.
    pub step: u64,
    /// Its time, s.
    pub t_s: f64,
    /// Nodes per line.
    pub nodes_per_line: u32,
    /// Every node, line by line: x, y (m), 1 if free else 0.
    pub nodes: Vec<[f64; 3]>,
    /// The new path through the grid, x, y (m).
    pub path: Vec<[f64; 2]>,
    /// The left border as narrowed at the planner's samples, x, y (m).
    pub border_left: Vec<[f64; 2]>,
    /// The right border as narrowed, x, y (m).
    pub border_right: Vec<[f64; 2]>,
}

/// One target in a frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TargetRecord {
    /// Target index (0 is the controlled car unless the config says otherwise).
    pub index: u32,
    /// The filter: 0 tracking, 1 coasting, 2 lost, 3 not found yet.
    pub status: u8,
    /// Frames coasted (status 1).
    pub coasting_frames: u32,
    /// The measured centre on the track, x, y (m); none when not seen this frame.
    pub measured: Option<[f64; 2]>,
    /// The measured heading after disambiguation, rad.
    pub measured_yaw: Option<f64>,
    /// Apparent size of the blob, length and width (m).
    pub size_m: Option<[f64; 2]>,
    /// Filtered state: x, y (m), yaw (rad), v_x, v_y (m/s, body frame), yaw rate (rad/s).
    pub filtered: [f64; 6],
    /// The tracker's confidence in [0, 1] (the estimate's `confidence` for the car); 0 in
    /// recordings made before it existed.
    #[serde(default)]
    pub confidence: f64,
    /// Tracked but doubted (sent as Suspect for the car).
    #[serde(default)]
    pub suspect: bool,
}

/// The VPU's phase times for one frame, ms (thesis Figure 1.8's split).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct VpuPhases {
    /// Waiting for and reading the frame.
    pub acquire: f64,
    /// Resize and colour conversion.
    pub convert: f64,
    /// inRange, track mask, morphology.
    pub threshold: f64,
    /// Contours, rectangles, moments, mapping.
    pub contours: f64,
    /// Heading disambiguation and Kalman filters.
    pub filter: f64,
    /// Encoding and sending the estimate.
    pub send: f64,
    /// Everything but acquisition.
    pub processing: f64,
}

/// One camera frame of `vpu run`. Channel `/vpu/frame`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct VpuFrame {
    /// Frame number (the estimate's `frame_seq`, from 1).
    pub frame: u64,
    /// Capture time, s since the VPU started.
    pub t_s: f64,
    /// The frame needed a full-frame search.
    pub full_frame: bool,
    /// The estimate's status as sent: 0 tracking, 1 coasting, 2 lost, 3 suspect.
    pub sent_status: u8,
    /// Every target.
    pub targets: Vec<TargetRecord>,
    /// Phase times, ms.
    pub phases_ms: VpuPhases,
}

/// How a recorded VCU run was set up: enough for `vcu replay` to build the same controller.
/// Stored as the MCAP metadata record `racecars.run` (one key, `json`); the files it names are
/// attachments with the role as name (`track`, `car`, `preset`, `planner`, `avoid`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct RunSpec {
    /// `run` or `simulate`.
    pub command: String,
    /// `slip` or `kinematic`.
    pub model: String,
    /// The preset's name.
    pub preset: String,
    /// Replanning every step (`vcu simulate --replan`).
    pub replan: bool,
    /// Obstacle avoidance on.
    pub avoid: bool,
    /// `vcu simulate --speed`: the constant target that replaced the preset's profile, m/s.
    pub constant_speed_mps: Option<f64>,
    /// The files used, role and path as given (their contents are the attachments).
    pub files: Vec<(String, String)>,
    /// The whole command line, for people.
    pub command_line: String,
    /// The VCU's state estimator: none (or absent, in older recordings) for the pass-through
    /// of the VPU's estimate with latency prediction; the EKF's settings as a JSON object
    /// (`racecars_estimation::EkfConfig`) for the EKF.
    #[serde(default)]
    pub estimator: Option<serde_json::Value>,
}
