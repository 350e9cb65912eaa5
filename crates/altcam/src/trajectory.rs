//! The scripted drive: laps along a line offset from the centre line, at a speed limited by a
//! lateral acceleration in the bends and by an acceleration/braking limit between them, with
//! the heading the path's tangent plus a slip angle that grows with the lateral acceleration.

use racecars_track::Track;

use crate::scene::CarConfig;

/// The car at one instant, at the centre of its body, on the track plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Position, track metres.
    pub x: f64,
    /// Position, track metres.
    pub y: f64,
    /// Heading of the body (nose direction) from the track x axis, radians in (-pi, pi].
    pub yaw: f64,
    /// Speed along the path, m/s.
    pub speed: f64,
    /// Curvature of the path, 1/m (positive turning left).
    pub curvature: f64,
    /// Slip angle: yaw minus the path's direction, radians.
    pub slip: f64,
}

/// One lap of the driven line, sampled, with the time at each sample; later laps repeat it.
#[derive(Debug, Clone)]
pub struct Trajectory {
    x: Vec<f64>,
    y: Vec<f64>,
    /// Path direction, unwrapped along the lap.
    heading: Vec<f64>,
    kappa: Vec<f64>,
    v: Vec<f64>,
    /// Time at each sample; `t[n]` closes the lap.
    t: Vec<f64>,
    lap_length: f64,
    alat: f64,
    max_slip: f64,
}

fn wrap_angle(a: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    let mut r = a.rem_euclid(tau);
    if r > std::f64::consts::PI {
        r -= tau;
    }
    r
}

impl Trajectory {
    /// The driven line of `car` on `track` (samples every 5 mm of the centre line).
    pub fn new(track: &Track, car: &CarConfig) -> Self {
        let len = track.length();
        let n = ((len / 0.005).ceil() as usize).max(16);
        let mut x = Vec::with_capacity(n);
        let mut y = Vec::with_capacity(n);
        for i in 0..n {
            let s = car.start_s_m + len * i as f64 / n as f64;
            let smp = track.sample(s);
            let p = smp.position + car.lateral_offset_m * smp.normal;
            x.push(p.x);
            y.push(p.y);
        }
        let seg: Vec<f64> = (0..n)
            .map(|i| {
                let j = (i + 1) % n;
                (x[j] - x[i]).hypot(y[j] - y[i])
            })
            .collect();
        // Direction by central differences, unwrapped.
        let mut heading = Vec::with_capacity(n);
        for i in 0..n {
            let (a, b) = ((i + n - 1) % n, (i + 1) % n);
            let h = (y[b] - y[a]).atan2(x[b] - x[a]);
            let h = match heading.last() {
                Some(&prev) => prev + wrap_angle(h - prev),
                None => h,
            };
            heading.push(h);
        }
        // Curvature from the turn between neighbours, then a 7-sample moving average.
        let mut raw = vec![0.0; n];
        for i in 0..n {
            let (a, b) = ((i + n - 1) % n, (i + 1) % n);
            let dh = wrap_angle(heading[b] - heading[a]);
            raw[i] = dh / (seg[a] + seg[i]).max(1e-9);
        }
        let kappa: Vec<f64> = (0..n)
            .map(|i| (0..7).map(|k| raw[(i + n + k - 3) % n]).sum::<f64>() / 7.0)
            .collect();
        // Speed: curvature limit, then acceleration and braking limits, around the loop.
        let mut v: Vec<f64> = kappa
            .iter()
            .map(|k| {
                let lim = (car.lateral_accel_mps2 / k.abs().max(1e-9)).sqrt();
                lim.min(car.max_speed_mps)
            })
            .collect();
        let a = car.longitudinal_accel_mps2;
        for _ in 0..3 {
            for i in 0..n {
                let j = (i + 1) % n;
                v[j] = v[j].min((v[i] * v[i] + 2.0 * a * seg[i]).sqrt());
            }
            for i in (0..n).rev() {
                let j = (i + 1) % n;
                v[i] = v[i].min((v[j] * v[j] + 2.0 * a * seg[i]).sqrt());
            }
        }
        let mut t = Vec::with_capacity(n + 1);
        t.push(0.0);
        for i in 0..n {
            let j = (i + 1) % n;
            let dt = 2.0 * seg[i] / (v[i] + v[j]).max(1e-9);
            t.push(t[i] + dt);
        }
        Self {
            x,
            y,
            heading,
            kappa,
            v,
            t,
            lap_length: seg.iter().sum(),
            alat: car.lateral_accel_mps2,
            max_slip: car.max_slip_deg.to_radians(),
        }
    }

    /// Time of one lap, seconds.
    pub fn lap_time(&self) -> f64 {
        *self.t.last().unwrap_or(&0.0)
    }

    /// Length of the driven line, metres.
    pub fn lap_length(&self) -> f64 {
        self.lap_length
    }

    /// The pose at time `t` (seconds from the start; laps repeat).
    pub fn pose(&self, t: f64) -> Pose {
        let n = self.x.len();
        let lap_t = self.lap_time();
        let tau = t.rem_euclid(lap_t);
        let i = match self.t.partition_point(|&ti| ti <= tau) {
            0 => 0,
            k => (k - 1).min(n - 1),
        };
        let j = (i + 1) % n;
        let dt = (self.t[i + 1] - self.t[i]).max(1e-12);
        let u = ((tau - self.t[i]) / dt).clamp(0.0, 1.0);
        let mix = |a: f64, b: f64| a + u * (b - a);
        let hj = self.heading[i] + wrap_angle(self.heading[j] - self.heading[i]);
        let speed = mix(self.v[i], self.v[j]);
        let curvature = mix(self.kappa[i], self.kappa[j]);
        let slip = self.max_slip * (speed * speed * curvature / self.alat).clamp(-1.0, 1.0);
        Pose {
            x: mix(self.x[i], self.x[j]),
            y: mix(self.y[i], self.y[j]),
            yaw: wrap_angle(mix(self.heading[i], hj) + slip),
            speed,
            curvature,
            slip,
        }
    }
}
