//! Loud failures while `vcu run` runs: each cause is warned about at most once a second (with
//! how many times it happened since the last warning), counted, and named in the exit report
//! (`alarms` in `--json`), so a link that drops every command, a key mismatch or a VPU that
//! never sends is seen while the car should be driving, not only at exit.
//!
//! The causes:
//! - `link_dropped`: commands the car link did not hand on (no port, peer refused);
//! - `rejected_key`: datagrams refused for their tag (wrong key, no key where one is needed,
//!   a keyed datagram at a VCU without a key);
//! - `rejected_version`: datagrams of another protocol version;
//! - `rejected_session`: keyed datagrams, authentic, for another session than this VCU's: a
//!   recording of an earlier run replayed at it, or a VPU still on the session of a VCU that
//!   restarted (a few datagrams, until it takes the new challenge). A sender's first,
//!   unchallenged datagram is the normal handshake and raises nothing;
//! - `no_estimate`: no estimate for a second since the start (counted once per second of
//!   waiting);
//! - `watchdog_stop`: the car was stopped because its estimates went stale or lost.

use racecars_protocol::ReceiveCounters;
use std::time::{Duration, Instant};

/// Warnings of one cause: at most one a second.
#[derive(Debug, Clone, Copy, Default)]
pub struct Alarm {
    count: u64,
    since_warned: u64,
    last_warned: Option<Instant>,
    first_s: Option<f64>,
}

impl Alarm {
    /// `n` more events at `now` (`t` s into the run); `Some(events since the last warning)`
    /// when a warning is due.
    pub fn raise(&mut self, now: Instant, t: f64, n: u64) -> Option<u64> {
        if n == 0 {
            return None;
        }
        self.count += n;
        self.since_warned += n;
        self.first_s.get_or_insert(t);
        let due = self
            .last_warned
            .is_none_or(|w| now.saturating_duration_since(w) >= Duration::from_secs(1));
        if due {
            self.last_warned = Some(now);
            Some(std::mem::take(&mut self.since_warned))
        } else {
            None
        }
    }

    /// Events so far.
    pub fn count(&self) -> u64 {
        self.count
    }
}

/// One cause in the exit report.
#[derive(Debug, Clone, serde::Serialize, PartialEq)]
pub struct AlarmReport {
    /// The cause's name (see the module docs).
    pub cause: &'static str,
    /// Events.
    pub count: u64,
    /// When the first happened, s after the start.
    pub first_s: f64,
}

/// Every cause of a run.
#[derive(Debug, Clone, Default)]
pub struct Alarms {
    link_dropped: Alarm,
    rejected_key: Alarm,
    rejected_version: Alarm,
    rejected_session: Alarm,
    no_estimate: Alarm,
    watchdog_stop: Alarm,
    seen_dropped: u64,
    seen_key: u64,
    seen_version: u64,
    seen_session: u64,
    waited_s: u64,
}

fn key_rejections(c: &ReceiveCounters) -> u64 {
    c.bad_tag + c.missing_tag + c.no_key
}

impl Alarms {
    /// After a step: the link's drop counter, the receive counters, whether an estimate has
    /// ever arrived, `t` s into the run.
    pub fn check(
        &mut self,
        now: Instant,
        t: f64,
        link_dropped: u64,
        rx: &ReceiveCounters,
        any_estimate: bool,
    ) {
        let n = link_dropped.saturating_sub(self.seen_dropped);
        self.seen_dropped = link_dropped;
        if let Some(k) = self.link_dropped.raise(now, t, n) {
            tracing::warn!(
                dropped = k,
                total = self.link_dropped.count(),
                "car link: commands dropped (the car does not get them)"
            );
        }
        let key = key_rejections(rx);
        let n = key.saturating_sub(self.seen_key);
        self.seen_key = key;
        if let Some(k) = self.rejected_key.raise(now, t, n) {
            tracing::warn!(
                rejected = k,
                total = self.rejected_key.count(),
                bad_tag = rx.bad_tag,
                missing_tag = rx.missing_tag,
                no_key = rx.no_key,
                "estimates rejected for their tag: the sender's key and this VCU's differ"
            );
        }
        let n = rx.unsupported_version.saturating_sub(self.seen_version);
        self.seen_version = rx.unsupported_version;
        if let Some(k) = self.rejected_version.raise(now, t, n) {
            tracing::warn!(
                rejected = k,
                total = self.rejected_version.count(),
                "datagrams of another protocol version rejected"
            );
        }
        let n = rx.wrong_session.saturating_sub(self.seen_session);
        self.seen_session = rx.wrong_session;
        if let Some(k) = self.rejected_session.raise(now, t, n) {
            tracing::warn!(
                rejected = k,
                total = self.rejected_session.count(),
                "keyed datagrams of another session rejected: a replayed recording, or a VPU \
                 still on a restarted VCU's session (then only a few)"
            );
        }
        if !any_estimate {
            let waited = t.floor().max(0.0) as u64;
            let n = waited.saturating_sub(self.waited_s);
            self.waited_s = self.waited_s.max(waited);
            if let Some(k) = self.no_estimate.raise(now, t, n) {
                tracing::warn!(
                    seconds = self.waited_s,
                    more = k,
                    "no estimate yet: is the VPU (or racecars-sim) running and sending here?"
                );
            }
        }
    }

    /// The watchdog stopped the car.
    pub fn watchdog_stop(&mut self, now: Instant, t: f64, health: &str) {
        if let Some(k) = self.watchdog_stop.raise(now, t, 1) {
            tracing::warn!(
                health,
                stops = k,
                total = self.watchdog_stop.count(),
                "watchdog: stopping the car"
            );
        }
    }

    /// The causes that happened, for the report.
    pub fn report(&self) -> Vec<AlarmReport> {
        [
            ("link_dropped", &self.link_dropped),
            ("rejected_key", &self.rejected_key),
            ("rejected_version", &self.rejected_version),
            ("rejected_session", &self.rejected_session),
            ("no_estimate", &self.no_estimate),
            ("watchdog_stop", &self.watchdog_stop),
        ]
        .into_iter()
        .filter(|(_, a)| a.count > 0)
        .map(|(cause, a)| AlarmReport {
            cause,
            count: a.count,
            first_s: a.first_s.unwrap_or(0.0),
        })
        .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn at_most_one_warning_a_second_and_every_event_counted() {
        let mut a = Alarm::default();
        let t0 = Instant::now();
        assert_eq!(a.raise(t0, 0.0, 1), Some(1));
        let mut warned = 0;
        // 100 Hz for 2.5 s: warnings at 1 s and 2 s after the first.
        for i in 1..=250u64 {
            let now = t0 + Duration::from_millis(10 * i);
            if let Some(k) = a.raise(now, i as f64 * 0.01, 1) {
                warned += 1;
                assert_eq!(k, 100, "events since the last warning");
            }
        }
        assert_eq!(warned, 2);
        assert_eq!(a.count(), 251);
        assert_eq!(a.raise(t0, 9.0, 0), None, "nothing happened: no warning");
    }

    #[test]
    fn the_report_names_each_cause() {
        let mut al = Alarms::default();
        let t0 = Instant::now();
        let mut rx = ReceiveCounters::default();
        al.check(t0, 0.5, 0, &rx, false);
        assert!(
            al.report().is_empty(),
            "half a second without estimates is no alarm"
        );
        rx.bad_tag = 3;
        rx.unchallenged = 1;
        rx.wrong_session = 40;
        al.check(t0, 1.2, 7, &rx, false);
        al.watchdog_stop(t0, 1.3, "stale");
        let r = al.report();
        let names: Vec<_> = r.iter().map(|a| (a.cause, a.count)).collect();
        assert_eq!(
            names,
            [
                ("link_dropped", 7),
                ("rejected_key", 3),
                ("rejected_session", 40),
                ("no_estimate", 1),
                ("watchdog_stop", 1)
            ]
        );
    }
}
