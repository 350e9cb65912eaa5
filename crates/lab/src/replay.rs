//! Replaying a recorded run through the VCU's own control step: see `vcu replay`.
//!
//! `vcu replay FILE.mcap` feeds a recorded run's inputs through the VCU again, in lock-step,
//! and checks that every command is bit-identical to the recorded one.
//!
//! The controller is rebuilt from the recording alone: its `racecars.run` metadata (command,
//! model, preset, replanner, avoidance) and the configuration files attached to it (track,
//! car, preset, planner, avoidance settings), written to a temporary folder; nothing in the
//! working directory is read. Each recorded step then runs as the VCU ran it:
//! - a stop step (`driving` false) is D = 0 with the steering held, the controller idle;
//! - the first driving step after a stop resets the controller (as `vcu run` does, and
//!   `vcu simulate` after a web view's e-stop);
//! - `vcu run`: the estimate's state, with the steering and duty cycle of the last command,
//!   is predicted over the recorded latency (the same latency compensation), then the
//!   controller steps at the recorded time with the recorded obstacles; an overrun step
//!   repeats the previous command; the command goes through the same bounds check as the
//!   car link's;
//! - `vcu simulate`: the recorded state goes to the controller as it is.
//! - the first step recorded as `finishing` (the run was over and the car braked to a
//!   standstill on its line) puts the controller in finish mode first, as the run did.
//! - with the EKF (`racecars.run`'s `estimator`): every estimate the step received goes to a
//!   filter built with the recorded settings, at its recorded capture time, and each one's
//!   fused flag and posterior must come out as recorded; the controller's state is the
//!   filter's at the step's time (as `vcu run` computes it), and each command sent goes back
//!   to the filter at the step's time.
//!
//! What the VCU's wall clock decided (the time of each step, the latency, an overrun) is an
//! input and is taken from the recording. The first difference is reported with its step and
//! field, and the command fails.

use anyhow::{Context, Result, bail};
use racecars_control::{CarMeasurement, NmpcTracker, Tracker};
use racecars_nmpc::{KinematicNmpc, SlipNmpc};
use racecars_protocol::{Command, Timestamp};
use racecars_telemetry::{Recording, RunSpec, TOPIC_STEP, VcuStep};
use racecars_vcu_runtime::link::sanitize;
use racecars_vcu_runtime::{Driver, Setup, SetupOptions, StateInput};
use std::path::{Path, PathBuf};

/// The result of a replay.
#[derive(Debug, serde::Serialize)]
pub struct ReplayReport {
    /// The file.
    pub file: String,
    /// `run` or `simulate`.
    pub command: String,
    /// Steps replayed.
    pub steps: usize,
    /// Steps whose command was compared (every one).
    pub identical: usize,
    /// The first difference: step, field, recorded and replayed values.
    pub first_difference: Option<Difference>,
    /// Set when the file was cut short (a killed process): the steps replayed are those
    /// before the cut.
    pub truncated: Option<String>,
}

/// Where a replay first differed.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Difference {
    /// Step number.
    pub step: u64,
    /// The field (`command.steering`, `command.duty_cycle`, `command.estimate_seq`,
    /// `measured.steering`, ...).
    pub field: String,
    /// Recorded value.
    pub recorded: f64,
    /// Replayed value.
    pub replayed: f64,
}

/// The run's settings, and its attached files written into `dir`.
pub fn restore(rec: &Recording, dir: &Path) -> Result<(RunSpec, Setup)> {
    let meta = rec
        .metadata(racecars_telemetry::RUN_METADATA)
        .context("the recording has no racecars.run metadata: not a VCU run's recording")?;
    let spec: RunSpec = serde_json::from_str(meta.get("json").map_or("", String::as_str))
        .context("racecars.run metadata")?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path_of = |role: &str, ext: &str| -> Result<Option<PathBuf>> {
        let Some(data) = rec.attachment(role) else {
            return Ok(None);
        };
        let p = dir.join(format!("{role}.{ext}"));
        std::fs::write(&p, data).with_context(|| format!("writing {}", p.display()))?;
        Ok(Some(p))
    };
    let ext = |role: &str| {
        spec.files
            .iter()
            .find(|(r, _)| r == role)
            .and_then(|(_, p)| Path::new(p).extension())
            .and_then(|e| e.to_str())
            .unwrap_or("toml")
            .to_string()
    };
    let track = path_of("track", &ext("track"))?.context("no track attached")?;
    let car = path_of("car", "toml")?.context("no car file attached")?;
    let preset = path_of("preset", "toml")?.context("no preset attached")?;
    let planner = path_of("planner", "toml")?;
    let avoid = path_of("avoid", "toml")?;
    let setup = Setup::load(
        &track,
        &car,
        preset.to_str().context("temporary path")?,
        planner.as_deref(),
        &SetupOptions {
            constant_speed: spec.constant_speed_mps,
            avoid_config: avoid,
            avoid: spec.avoid,
            exact_files: true,
            pace: None,
        },
    )
    .context("rebuilding the recorded run's setup")?;
    Ok((spec, setup))
}

/// Replay `steps` through a controller built like the recorded one.
pub fn replay<T: Tracker>(
    spec: &RunSpec,
    setup: &Setup,
    tracker: T,
    steps: &[VcuStep],
) -> Result<(usize, Option<Difference>)> {
    let ctl = setup.controller(tracker, spec.replan)?;
    let ekf_cfg: Option<racecars_estimation::EkfConfig> = spec
        .estimator
        .clone()
        .map(serde_json::from_value)
        .transpose()
        .context("the recording's estimator settings")?;
    let filter = racecars_vcu_runtime::estimator::StateFilter::new(&setup.car, ekf_cfg);
    let mut driver = Driver::new(ctl, filter, &setup.car);
    let limits = setup.car.limits;
    let is_run = spec.command == "run";
    // `vcu run` resets its controller on every start of driving, its first step included;
    // `vcu simulate` after an e-stop.
    if is_run {
        driver.hold();
    }
    let mut last = Command {
        seq: 0,
        steering: limits.steering_rad.clamp(0.0),
        duty_cycle: limits.duty_cycle.clamp(0.0),
        estimate_seq: 0,
        issue_time: Timestamp(0),
    };
    let differ = |step: u64, field: &str, a: f64, b: f64| -> Option<Difference> {
        (a.to_bits() != b.to_bits()).then(|| Difference {
            step,
            field: field.to_string(),
            recorded: a,
            replayed: b,
        })
    };
    for (i, st) in steps.iter().enumerate() {
        if driver.filter().ekf().is_some() {
            if st.received_dropped > 0 {
                bail!(
                    "step {}: {} estimates were not recorded (more than {} in one step): the \
                     EKF's inputs are incomplete, so the run cannot be replayed",
                    st.step,
                    st.received_dropped,
                    racecars_telemetry::MAX_RECEIVED
                );
            }
            for (k, rec) in st.received.iter().enumerate() {
                let again = driver
                    .filter_mut()
                    .on_received(racecars_telemetry::ReceivedEstimate {
                        fused: false,
                        posterior: None,
                        ..*rec
                    });
                if again.fused != rec.fused {
                    return Ok((
                        i,
                        Some(Difference {
                            step: st.step,
                            field: format!("received[{k}].fused"),
                            recorded: f64::from(u8::from(rec.fused)),
                            replayed: f64::from(u8::from(again.fused)),
                        }),
                    ));
                }
                let (a, b) = (
                    rec.posterior.unwrap_or_default(),
                    again.posterior.unwrap_or_default(),
                );
                for j in 0..6 {
                    if let Some(d) = differ(
                        st.step,
                        &format!("received[{k}].posterior[{j}]"),
                        a[j],
                        b[j],
                    ) {
                        return Ok((i, Some(d)));
                    }
                }
            }
            driver.filter_mut().clear_received();
        }
        let (steering, duty, estimate_seq) = if !st.driving {
            driver.hold();
            (last.steering, limits.duty_cycle.clamp(0.0), 0)
        } else {
            let m = if is_run {
                // The estimate's state, with the actuators of the command last sent.
                if let Some(d) = differ(st.step, "measured.steering", st.measured[6], last.steering)
                    .or_else(|| {
                        differ(
                            st.step,
                            "measured.duty_cycle",
                            st.measured[7],
                            last.duty_cycle,
                        )
                    })
                {
                    return Ok((i, Some(d)));
                }
                let measured = CarMeasurement::from_array(&st.measured);
                let lat = st
                    .latency_s
                    .context("a `vcu run` step without its latency")?;
                driver.state(
                    st.t_s,
                    StateInput::Estimated {
                        measured: &measured,
                        latency_s: lat,
                    },
                )
            } else {
                CarMeasurement::from_array(&st.measured)
            };
            let replayed_state = m.to_array();
            for (k, name) in [
                "x",
                "y",
                "yaw",
                "vx",
                "vy",
                "yaw_rate",
                "steering",
                "duty_cycle",
            ]
            .iter()
            .enumerate()
            {
                if let Some(d) = differ(
                    st.step,
                    &format!("state.{name}"),
                    st.state[k],
                    replayed_state[k],
                ) {
                    return Ok((i, Some(d)));
                }
            }
            driver.obstacles_from_records(&st.obstacles);
            if st.finishing {
                // The run was over: it braked in the controller's finish mode from here on.
                driver.finish();
            }
            let (_, out) = driver.drive(st.t_s, StateInput::Exact(&m), &setup.track);
            if st.overrun {
                (last.steering, last.duty_cycle, last.estimate_seq)
            } else {
                (out.answer.steering, out.answer.duty_cycle, st.frame_seq)
            }
        };
        let cmd = Command {
            seq: st.command.seq,
            steering,
            duty_cycle: duty,
            estimate_seq,
            issue_time: Timestamp(0),
        };
        let sent = if is_run {
            sanitize(&cmd, &limits).0
        } else {
            cmd
        };
        let c = &st.command;
        let d = differ(st.step, "command.steering", c.steering, sent.steering)
            .or_else(|| differ(st.step, "command.duty_cycle", c.duty_cycle, sent.duty_cycle))
            .or_else(|| {
                (is_run && c.estimate_seq != sent.estimate_seq).then(|| Difference {
                    step: st.step,
                    field: "command.estimate_seq".into(),
                    recorded: c.estimate_seq as f64,
                    replayed: sent.estimate_seq as f64,
                })
            });
        if d.is_some() {
            return Ok((i, d));
        }
        driver.on_command(st.t_s, sent.steering, sent.duty_cycle);
        last = sent;
    }
    Ok((steps.len(), None))
}

/// Replay a recording; the report (a difference is not an error here: [`run`] makes it one).
pub fn replay_file(file: &Path) -> Result<ReplayReport> {
    let rec = Recording::read_topics(file, |t| t == TOPIC_STEP)?;
    let steps: Vec<VcuStep> = rec.parse(TOPIC_STEP)?;
    if steps.is_empty() {
        bail!("{}: no /vcu/step message to replay", file.display());
    }
    let dir = std::env::temp_dir().join(format!(
        "racecars-replay-{}-{}",
        std::process::id(),
        file.file_stem().and_then(|s| s.to_str()).unwrap_or("run")
    ));
    let (spec, setup) = restore(&rec, &dir)?;
    let r = match spec.model.as_str() {
        "slip" => {
            let t = NmpcTracker::new(SlipNmpc::new(&setup.car, &setup.preset)?);
            replay(&spec, &setup, t, &steps)
        }
        "kinematic" => {
            let t = NmpcTracker::new(KinematicNmpc::new(&setup.car, &setup.preset)?);
            replay(&spec, &setup, t, &steps)
        }
        m => bail!("{}: racecars.run: unknown model {m:?}", file.display()),
    };
    let _ = std::fs::remove_dir_all(&dir);
    let (identical, first_difference) = r?;
    Ok(ReplayReport {
        file: file.display().to_string(),
        command: spec.command,
        steps: steps.len(),
        identical,
        first_difference,
        truncated: rec.truncated,
    })
}
