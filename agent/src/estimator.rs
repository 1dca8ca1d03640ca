//! Neighbour state estimation ("sensor fusion"): a constant-acceleration Kalman filter per
//! neighbour turns the noisy broadcast positions and velocities into smooth estimates of
//! position, velocity and, above all, acceleration, which the fuzzy controllers need.
//!
//! Why a filter: at `dt = 0.1 s` the finite difference of two velocities with 0.05 m/s noise has
//! an acceleration noise of `0.05 * sqrt(2) / 0.1 ≈ 0.7 m/s²`, and the second difference of
//! positions with 0.05 m noise is worse still (`0.05 * sqrt(6) / 0.01 ≈ 12 m/s²`). The filter
//! averages over many ticks, weighted by how fast the acceleration is allowed to change.
//!
//! The model, per axis and independently for x and y: state `[p, v, a]`, `p' = v`, `v' = a`,
//! `a' = w` with `w` white jerk noise. Everything is computed in `f64` and exposed as `f32`
//! [`Vec2`]. The code is pure: no IO, no clock, no randomness.

use std::collections::BTreeMap;
use std::fmt;

use glam::Vec2;

/// Smallest standard deviation a configuration may use; keeps every innovation variance
/// strictly positive even when a caller asks for a "perfect" sensor.
const MIN_SIGMA: f64 = 1e-6;
/// Standard deviation of the initial acceleration (m/s²): a neighbour first seen could be
/// doing anything a robot can, including an instantaneous velocity change.
const INITIAL_ACCELERATION_SIGMA: f64 = 10.0;
/// Standard deviation of a velocity not yet measured (m/s).
const UNKNOWN_VELOCITY_SIGMA: f64 = 10.0;
/// Standard deviation of a position not yet measured (m), used only when [`KalmanTrack::new`]
/// is handed a non-finite position; the first good measurement then takes over.
const UNKNOWN_POSITION_SIGMA: f64 = 1e3;

/// Noise parameters of the filter.
///
/// The measurement sigmas describe the sensors; `jerk_sigma` describes how the neighbours
/// move, and is the filter's one real tuning knob: larger values follow sudden manoeuvres
/// faster but pass more measurement noise into the acceleration estimate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KalmanConfig {
    /// Standard deviation of a position measurement (m).
    pub position_sigma: f32,
    /// Standard deviation of a velocity measurement (m/s).
    pub velocity_sigma: f32,
    /// Intensity of the white jerk driving the model, as a standard deviation (m/s³): its
    /// square is the power spectral density `q`, so over a step `dt` the acceleration
    /// diffuses by a variance of `q * dt`.
    pub jerk_sigma: f32,
}

impl Default for KalmanConfig {
    /// 0.05 m and 0.05 m/s match the default sensing noise of a scenario
    /// (`world::scenario::Sensing`); a neighbour broadcasts its own noisy estimate.
    ///
    /// `jerk_sigma = 5 m/s³` is chosen for the paper's robots (acceleration limit 20 m/s²,
    /// dt 0.1 s), whose acceleration can jump by many m/s² from one tick to the next. On
    /// bursts of ±16 m/s² lasting 0.5 s it gave the smallest RMS acceleration error of the
    /// values tried (0.3 to 50): about 1.1 m/s², where 0.5 m/s³ lags by about 6 m/s². The
    /// price is noise on smooth motion: with jerk of order 1 m/s³ it leaves about 0.8 m/s²
    /// of error where 0.5 m/s³ leaves 0.3. Use a value near 0.5 for neighbours known to move
    /// smoothly. The measurements are in `agent/tests/estimator.rs` (`jerk_sigma_sweep`).
    fn default() -> Self {
        KalmanConfig {
            position_sigma: 0.05,
            velocity_sigma: 0.05,
            jerk_sigma: 5.0,
        }
    }
}

/// Why a measurement or prediction was not applied. The filter state is unchanged whenever
/// one of these is returned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rejected {
    /// The measured position had a NaN or infinite component.
    NonFinitePosition,
    /// The measured velocity had a NaN or infinite component.
    NonFiniteVelocity,
    /// The time step was zero, negative or not finite.
    InvalidDt,
    /// The observation's tick is older than the last one accepted for that neighbour.
    OutOfOrder,
    /// The arithmetic would have overflowed (absurd magnitudes or time gaps).
    Numerical,
}

impl fmt::Display for Rejected {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Rejected::NonFinitePosition => write!(f, "measured position is not finite"),
            Rejected::NonFiniteVelocity => write!(f, "measured velocity is not finite"),
            Rejected::InvalidDt => write!(f, "time step must be a positive finite number"),
            Rejected::OutOfOrder => write!(f, "observation is older than the track"),
            Rejected::Numerical => write!(f, "the filter would overflow"),
        }
    }
}

impl std::error::Error for Rejected {}

/// The configuration as variances in `f64`, sanitised once at construction.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Noise {
    /// Position measurement variance (m²).
    r_position: f64,
    /// Velocity measurement variance (m²/s²).
    r_velocity: f64,
    /// Jerk power spectral density (m²/s⁵).
    q: f64,
}

impl Noise {
    fn from_config(config: &KalmanConfig) -> Self {
        let fallback = KalmanConfig::default();
        // A non-finite sigma falls back to the default; a negative one is read as its
        // magnitude; zero is floored so that no division by zero can occur.
        let sigma = |value: f32, default: f32| -> f64 {
            let v = if value.is_finite() { value.abs() } else { default };
            f64::from(v).max(MIN_SIGMA)
        };
        let sp = sigma(config.position_sigma, fallback.position_sigma);
        let sv = sigma(config.velocity_sigma, fallback.velocity_sigma);
        let sj = sigma(config.jerk_sigma, fallback.jerk_sigma);
        Noise {
            r_position: sp * sp,
            r_velocity: sv * sv,
            q: sj * sj,
        }
    }
}

type Mat3 = [[f64; 3]; 3];

/// One axis of the constant-acceleration model: state `[p, v, a]` and its covariance.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Axis {
    x: [f64; 3],
    p: Mat3,
}

impl Axis {
    fn new(position: f32, position_var: f64, velocity: Option<f32>, noise: &Noise) -> Self {
        let (p0, p0_var) = if position.is_finite() {
            (f64::from(position), position_var)
        } else {
            (0.0, UNKNOWN_POSITION_SIGMA * UNKNOWN_POSITION_SIGMA)
        };
        let (v0, v0_var) = match velocity {
            Some(v) if v.is_finite() => (f64::from(v), noise.r_velocity),
            _ => (0.0, UNKNOWN_VELOCITY_SIGMA * UNKNOWN_VELOCITY_SIGMA),
        };
        let a0_var = INITIAL_ACCELERATION_SIGMA * INITIAL_ACCELERATION_SIGMA;
        Axis {
            x: [p0, v0, 0.0],
            p: [[p0_var, 0.0, 0.0], [0.0, v0_var, 0.0], [0.0, 0.0, a0_var]],
        }
    }

    /// `x <- F x`, `P <- F P Fᵀ + Q` with the exact discretisation of white jerk of density
    /// `q` over `dt` (Bar-Shalom's continuous white-noise jerk model).
    fn predicted(&self, dt: f64, q: f64) -> Axis {
        Axis {
            x: predicted_state(&self.x, dt),
            p: predicted_covariance(&self.p, dt, q),
        }
    }

    /// A scalar measurement `z` of state component `i` with variance `r`. Joseph form, so the
    /// covariance stays symmetric positive semi-definite despite rounding. Because `R` is
    /// diagonal, a position and a velocity applied one after the other equal the joint update.
    fn updated(&self, i: usize, z: f64, r: f64) -> Axis {
        let k = gain(&self.p, i, r);
        Axis {
            x: updated_state(&self.x, i, z, &k),
            p: updated_covariance(&self.p, i, &k, r),
        }
    }

    /// Finite in `f64` and, for the state, still finite once narrowed to the `f32` we expose.
    fn is_sound(&self) -> bool {
        self.x.iter().all(|v| (*v as f32).is_finite())
            && self.p.iter().flatten().all(|v| v.is_finite())
            && (0..3).all(|i| self.p[i][i] >= 0.0)
    }
}

/// The state predicted `dt` ahead: `F x`.
fn predicted_state(x: &[f64; 3], dt: f64) -> [f64; 3] {
    mat_vec(&transition(dt), x)
}

/// The constant-acceleration transition over `dt`.
fn transition(dt: f64) -> Mat3 {
    [[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]]
}

/// The covariance predicted `dt` ahead: `F P Fᵀ + Q`.
fn predicted_covariance(p: &Mat3, dt: f64, q: f64) -> Mat3 {
    let f = transition(dt);
    let dt2 = dt * dt;
    let dt3 = dt2 * dt;
    let dt4 = dt3 * dt;
    let dt5 = dt4 * dt;
    let noise: Mat3 = [
        [dt5 / 20.0, dt4 / 8.0, dt3 / 6.0],
        [dt4 / 8.0, dt3 / 3.0, dt2 / 2.0],
        [dt3 / 6.0, dt2 / 2.0, dt],
    ];
    let mut p = mat_mul(&mat_mul(&f, p), &transpose(&f));
    for (row, noise_row) in p.iter_mut().zip(noise.iter()) {
        for (value, n) in row.iter_mut().zip(noise_row.iter()) {
            *value += q * n;
        }
    }
    symmetrised(&p)
}

/// The Kalman gain of a measurement of component `i` with variance `r`.
fn gain(p: &Mat3, i: usize, r: f64) -> [f64; 3] {
    let s = p[i][i] + r;
    [p[0][i] / s, p[1][i] / s, p[2][i] / s]
}

/// The state corrected by a measurement `z` of component `i` with gain `k`.
fn updated_state(x: &[f64; 3], i: usize, z: f64, k: &[f64; 3]) -> [f64; 3] {
    let innovation = z - x[i];
    [
        x[0] + k[0] * innovation,
        x[1] + k[1] * innovation,
        x[2] + k[2] * innovation,
    ]
}

/// The covariance after a measurement of component `i` with gain `k` and variance `r`, in
/// Joseph form: `A P Aᵀ + r k kᵀ` with `A = I - k eᵢᵀ`.
fn updated_covariance(p0: &Mat3, i: usize, k: &[f64; 3], r: f64) -> Mat3 {
    // A differs from I in column i alone. A P Aᵀ is computed from that column: the terms of
    // the full products that are left out are multiplications by zero and one, so the result
    // is the full products' to the bit (but for the sign of a zero sum). It is a third of
    // what the neighbour estimator costs otherwise.
    let a_i: [f64; 3] = std::array::from_fn(|row| if row == i { 1.0 - k[row] } else { 0.0 - k[row] });
    // (A P)[row]: P's row, plus a_i[row] times P's row i (row i: a_i[i] times P's row i).
    let ap: Mat3 = std::array::from_fn(|row| {
        std::array::from_fn(|col| {
            if row == i {
                a_i[i] * p0[i][col]
            } else {
                p0[row][col] + a_i[row] * p0[i][col]
            }
        })
    });
    // (A P) Aᵀ[.][col]: (A P)'s column, plus a_i[col] times its column i (column i: a_i[i]
    // times it).
    let mut p: Mat3 = std::array::from_fn(|row| {
        std::array::from_fn(|col| {
            if col == i {
                ap[row][i] * a_i[i]
            } else {
                ap[row][col] + ap[row][i] * a_i[col]
            }
        })
    });
    for (row, k_row) in p.iter_mut().zip(k.iter()) {
        for (value, k_col) in row.iter_mut().zip(k.iter()) {
            *value += r * k_row * k_col;
        }
    }
    symmetrised(&p)
}

/// Whether two covariances are the same to the bit: the x and y axes of a track see the
/// same steps (one `dt`, the same kinds of measurement with the same variances), so their
/// covariances stay equal from equal starts, and one computation serves both.
fn same_bits(a: &Mat3, b: &Mat3) -> bool {
    a.iter()
        .flatten()
        .zip(b.iter().flatten())
        .all(|(a, b)| a.to_bits() == b.to_bits())
}

fn mat_vec(m: &Mat3, v: &[f64; 3]) -> [f64; 3] {
    std::array::from_fn(|r| (0..3).map(|c| m[r][c] * v[c]).sum())
}

fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    std::array::from_fn(|r| std::array::from_fn(|c| (0..3).map(|k| a[r][k] * b[k][c]).sum()))
}

fn transpose(m: &Mat3) -> Mat3 {
    std::array::from_fn(|r| std::array::from_fn(|c| m[c][r]))
}

fn symmetrised(m: &Mat3) -> Mat3 {
    std::array::from_fn(|r| std::array::from_fn(|c| 0.5 * (m[r][c] + m[c][r])))
}

/// A constant-acceleration Kalman filter on a 2-D point: x and y are independent three-state
/// filters `[p, v, a]`, each with its own 3×3 covariance.
///
/// Every method is transactional: a rejected input leaves the track exactly as it was, and
/// the state never becomes NaN or infinite.
#[derive(Clone, Debug, PartialEq)]
pub struct KalmanTrack {
    axes: [Axis; 2],
    noise: Noise,
    /// Seconds predicted since the last accepted measurement.
    time_since_update: f64,
    /// Number of predictions since the last accepted measurement.
    predictions_since_update: u32,
    /// Accepted measurements, including the one the track was created from.
    updates: u64,
}

impl KalmanTrack {
    /// A track starting at a measured position and velocity, with zero acceleration of large
    /// variance (10 m/s² standard deviation) so the first few measurements determine it.
    ///
    /// A non-finite component is treated as unknown (zero with a huge variance) rather than
    /// poisoning the state; callers that can should reject such measurements beforehand, as
    /// [`NeighborEstimator::observe`] does.
    pub fn new(position: Vec2, velocity: Vec2, config: &KalmanConfig) -> Self {
        Self::build(position, Some(velocity), config)
    }

    /// A track from a position alone: the velocity starts at zero with a large variance
    /// (10 m/s standard deviation).
    pub fn from_position(position: Vec2, config: &KalmanConfig) -> Self {
        Self::build(position, None, config)
    }

    fn build(position: Vec2, velocity: Option<Vec2>, config: &KalmanConfig) -> Self {
        let noise = Noise::from_config(config);
        let axes = [
            Axis::new(position.x, noise.r_position, velocity.map(|v| v.x), &noise),
            Axis::new(position.y, noise.r_position, velocity.map(|v| v.y), &noise),
        ];
        KalmanTrack {
            axes,
            noise,
            time_since_update: 0.0,
            predictions_since_update: 0,
            updates: 1,
        }
    }

    /// Propagates the state `dt` seconds ahead. Returns `false`, changing nothing, when `dt`
    /// is zero, negative or not finite, or when the result would overflow.
    pub fn predict(&mut self, dt: f32) -> bool {
        self.predict_f64(f64::from(dt))
    }

    fn predict_f64(&mut self, dt: f64) -> bool {
        if !(dt.is_finite() && dt > 0.0) {
            return false;
        }
        let [x, y] = &self.axes;
        let q = self.noise.q;
        let axes = if same_bits(&x.p, &y.p) {
            let p = predicted_covariance(&x.p, dt, q);
            [x, y].map(|axis| Axis {
                x: predicted_state(&axis.x, dt),
                p,
            })
        } else {
            [x.predicted(dt, q), y.predicted(dt, q)]
        };
        if !axes.iter().all(Axis::is_sound) {
            return false;
        }
        self.axes = axes;
        self.time_since_update += dt;
        self.predictions_since_update = self.predictions_since_update.saturating_add(1);
        true
    }

    /// Corrects the state with a measured position and, when available, a measured velocity
    /// (at the time the track was last predicted to).
    ///
    /// A measurement with any NaN or infinite component is rejected as a whole: a corrupt
    /// velocity suggests a corrupt packet, so its position is not trusted either.
    pub fn update(&mut self, measured_position: Vec2, measured_velocity: Option<Vec2>) -> Result<(), Rejected> {
        if !measured_position.is_finite() {
            return Err(Rejected::NonFinitePosition);
        }
        if measured_velocity.is_some_and(|v| !v.is_finite()) {
            return Err(Rejected::NonFiniteVelocity);
        }
        let noise = self.noise;
        let mut axes = self.axes;
        let mut measure = |component: usize, z: [f32; 2], r: f64| {
            let shared = same_bits(&axes[0].p, &axes[1].p);
            let k = gain(&axes[0].p, component, r);
            let p = updated_covariance(&axes[0].p, component, &k, r);
            axes[0] = Axis {
                x: updated_state(&axes[0].x, component, f64::from(z[0]), &k),
                p,
            };
            axes[1] = if shared {
                Axis {
                    x: updated_state(&axes[1].x, component, f64::from(z[1]), &k),
                    p,
                }
            } else {
                axes[1].updated(component, f64::from(z[1]), r)
            };
        };
        measure(0, measured_position.to_array(), noise.r_position);
        if let Some(v) = measured_velocity {
            measure(1, v.to_array(), noise.r_velocity);
        }
        if !axes.iter().all(Axis::is_sound) {
            return Err(Rejected::Numerical);
        }
        self.axes = axes;
        self.time_since_update = 0.0;
        self.predictions_since_update = 0;
        self.updates = self.updates.saturating_add(1);
        Ok(())
    }

    fn component(&self, i: usize) -> Vec2 {
        Vec2::new(self.axes[0].x[i] as f32, self.axes[1].x[i] as f32)
    }

    fn std_dev(&self, i: usize) -> Vec2 {
        Vec2::new(self.axes[0].p[i][i].sqrt() as f32, self.axes[1].p[i][i].sqrt() as f32)
    }

    /// Estimated position (m).
    pub fn position(&self) -> Vec2 {
        self.component(0)
    }

    /// Estimated velocity (m/s); its length is the neighbour's speed.
    pub fn velocity(&self) -> Vec2 {
        self.component(1)
    }

    /// Estimated acceleration (m/s²).
    pub fn acceleration(&self) -> Vec2 {
        self.component(2)
    }

    /// Standard deviation of the position estimate, per axis (m).
    pub fn position_std(&self) -> Vec2 {
        self.std_dev(0)
    }

    /// Standard deviation of the velocity estimate, per axis (m/s).
    pub fn velocity_std(&self) -> Vec2 {
        self.std_dev(1)
    }

    /// Standard deviation of the acceleration estimate, per axis (m/s²): lets a controller
    /// discount a track that is new or has not been heard from for a while.
    pub fn acceleration_std(&self) -> Vec2 {
        self.std_dev(2)
    }

    /// Seconds predicted since the last accepted measurement (0 right after an update).
    pub fn time_since_update(&self) -> f32 {
        self.time_since_update as f32
    }

    /// Number of [`predict`](Self::predict) calls applied since the last accepted measurement.
    pub fn predictions_since_update(&self) -> u32 {
        self.predictions_since_update
    }

    /// Number of measurements accepted, counting the one the track was created from.
    pub fn updates(&self) -> u64 {
        self.updates
    }
}

/// One neighbour's track and the tick its state refers to.
#[derive(Clone, Debug, PartialEq)]
struct Entry {
    track: KalmanTrack,
    last_tick: u64,
}

/// Kalman tracks of all neighbours heard from, keyed by neighbour id.
///
/// A `BTreeMap` keeps iteration in id order, so runs are reproducible.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NeighborEstimator {
    config: KalmanConfig,
    tracks: BTreeMap<u32, Entry>,
}

impl NeighborEstimator {
    /// An estimator with no neighbours; new tracks use `config`.
    pub fn new(config: KalmanConfig) -> Self {
        NeighborEstimator {
            config,
            tracks: BTreeMap::new(),
        }
    }

    /// The configuration new tracks are created with.
    pub fn config(&self) -> &KalmanConfig {
        &self.config
    }

    /// Feeds neighbour `id`'s broadcast, received at `tick` with a tick length of `dt` seconds.
    ///
    /// On first sight the track is created from the measurement. Otherwise it is predicted
    /// forward by `(tick - last_tick) * dt` (one exact step; the discretisation composes) and
    /// updated; a second observation in the same tick is an update without prediction.
    ///
    /// Rejected, changing nothing: non-finite measurements, a tick older than the track's, and
    /// an invalid `dt` when a prediction is needed. If the gap is so long that the prediction
    /// would overflow, the old state is meaningless and the track restarts from the measurement.
    pub fn observe(
        &mut self,
        id: u32,
        tick: u64,
        dt: f32,
        position: Vec2,
        velocity: Option<Vec2>,
    ) -> Result<(), Rejected> {
        // Validate first, so a bad packet never advances the track in time.
        if !position.is_finite() {
            return Err(Rejected::NonFinitePosition);
        }
        if velocity.is_some_and(|v| !v.is_finite()) {
            return Err(Rejected::NonFiniteVelocity);
        }
        let fresh = |config: &KalmanConfig| match velocity {
            Some(v) => KalmanTrack::new(position, v, config),
            None => KalmanTrack::from_position(position, config),
        };
        let Some(entry) = self.tracks.get_mut(&id) else {
            self.tracks.insert(
                id,
                Entry {
                    track: fresh(&self.config),
                    last_tick: tick,
                },
            );
            return Ok(());
        };
        if tick < entry.last_tick {
            return Err(Rejected::OutOfOrder);
        }
        let elapsed = tick - entry.last_tick;
        let mut track = entry.track.clone();
        if elapsed > 0 {
            let dt = f64::from(dt);
            if !(dt.is_finite() && dt > 0.0) {
                return Err(Rejected::InvalidDt);
            }
            if !track.predict_f64(dt * elapsed as f64) {
                entry.track = fresh(&self.config);
                entry.last_tick = tick;
                return Ok(());
            }
        }
        if track.update(position, velocity).is_err() {
            // Inputs were validated, so only an overflow gets here: restart as above.
            track = fresh(&self.config);
        }
        entry.track = track;
        entry.last_tick = tick;
        Ok(())
    }

    /// The track of neighbour `id`, as of the tick it was last observed.
    pub fn get(&self, id: u32) -> Option<&KalmanTrack> {
        self.tracks.get(&id).map(|e| &e.track)
    }

    /// The tick neighbour `id` was last observed at.
    pub fn last_seen(&self, id: u32) -> Option<u64> {
        self.tracks.get(&id).map(|e| e.last_tick)
    }

    /// A copy of neighbour `id`'s track extrapolated to `tick` (for a neighbour whose latest
    /// broadcast was lost); the stored track is unchanged. `None` if unknown; the unextrapolated
    /// copy if `tick` is not later than its last observation or `dt` is invalid.
    pub fn predicted(&self, id: u32, tick: u64, dt: f32) -> Option<KalmanTrack> {
        let entry = self.tracks.get(&id)?;
        let mut track = entry.track.clone();
        let elapsed = tick.saturating_sub(entry.last_tick);
        if elapsed > 0 {
            track.predict_f64(f64::from(dt) * elapsed as f64);
        }
        Some(track)
    }

    /// Drops every neighbour last observed more than `max_age_ticks` before `tick`; returns
    /// how many were dropped. Stale tracks would otherwise keep extrapolating a neighbour
    /// that has left or failed.
    pub fn forget_older_than(&mut self, tick: u64, max_age_ticks: u64) -> usize {
        let before = self.tracks.len();
        self.tracks
            .retain(|_, e| tick.saturating_sub(e.last_tick) <= max_age_ticks);
        before - self.tracks.len()
    }

    /// Removes neighbour `id`'s track, returning it if there was one.
    pub fn remove(&mut self, id: u32) -> Option<KalmanTrack> {
        self.tracks.remove(&id).map(|e| e.track)
    }

    /// All tracks in increasing id order.
    pub fn iter(&self) -> impl Iterator<Item = (u32, &KalmanTrack)> + '_ {
        self.tracks.iter().map(|(id, e)| (*id, &e.track))
    }

    /// Number of neighbours tracked.
    pub fn len(&self) -> usize {
        self.tracks.len()
    }

    /// Whether no neighbour is tracked.
    pub fn is_empty(&self) -> bool {
        self.tracks.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Joseph update with the full matrix products, as `Axis::updated` was first written.
    fn updated_by_full_products(axis: &Axis, i: usize, z: f64, r: f64) -> Axis {
        let s = axis.p[i][i] + r;
        let k = [axis.p[0][i] / s, axis.p[1][i] / s, axis.p[2][i] / s];
        let innovation = z - axis.x[i];
        let x = [
            axis.x[0] + k[0] * innovation,
            axis.x[1] + k[1] * innovation,
            axis.x[2] + k[2] * innovation,
        ];
        let mut a: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        for (row, k_row) in a.iter_mut().zip(k.iter()) {
            row[i] -= k_row;
        }
        let mut p = mat_mul(&mat_mul(&a, &axis.p), &transpose(&a));
        for (row, k_row) in p.iter_mut().zip(k.iter()) {
            for (value, k_col) in row.iter_mut().zip(k.iter()) {
                *value += r * k_row * k_col;
            }
        }
        Axis { x, p: symmetrised(&p) }
    }

    #[test]
    fn the_update_equals_the_full_joseph_products_to_the_bit() {
        let noise = Noise {
            r_position: 0.04,
            r_velocity: 0.25,
            q: 4.0,
        };
        // A walk of predictions and updates from a fresh axis, with awkward numbers mixed in.
        let mut axis = Axis::new(3.0, 0.04, Some(1.5), &noise);
        let mut seed = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for step in 0..2000 {
            let i = step % 2;
            let z = (next() - 0.5) * 10f64.powi((step % 7) as i32 - 3);
            let r = [noise.r_position, noise.r_velocity, 1e-12, 1e6][step % 4];
            let want = updated_by_full_products(&axis, i, z, r);
            let got = axis.updated(i, z, r);
            assert_eq!(got, want, "step {step}");
            let bits = |axis: &Axis| axis.p.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert!(
                bits(&got)
                    .iter()
                    .zip(bits(&want))
                    .all(|(a, b)| *a == b || (f64::from_bits(*a) == 0.0 && f64::from_bits(b) == 0.0)),
                "step {step}"
            );
            axis = got.predicted(0.1 * (1.0 + next()), noise.q);
        }
    }

    #[test]
    fn a_track_equals_its_axes_filtered_alone_to_the_bit() {
        // The track computes a covariance once for both axes while they are equal; each axis
        // filtered on its own must give the same bits, also once they differ (an axis whose
        // position was not finite at the start).
        let config = KalmanConfig::default();
        let starts = [
            KalmanTrack::new(Vec2::new(1.0, -2.0), Vec2::new(0.5, 0.25), &config),
            KalmanTrack::from_position(Vec2::new(f32::NAN, 4.0), &config),
        ];
        for mut track in starts {
            let mut alone = track.axes;
            let noise = track.noise;
            for step in 0..500u32 {
                let dt = 0.05 + f64::from(step % 5) * 0.01;
                assert!(track.predict_f64(dt));
                alone = alone.map(|axis| axis.predicted(dt, noise.q));
                let position = Vec2::new((step as f32 * 0.37).sin() * 3.0, (step as f32 * 0.11).cos());
                let velocity = (step % 3 != 0).then(|| Vec2::new(0.2 * step as f32 % 1.7, -0.4));
                track.update(position, velocity).unwrap();
                for (i, axis) in alone.iter_mut().enumerate() {
                    *axis = axis.updated(0, f64::from(position[i]), noise.r_position);
                    if let Some(v) = velocity {
                        *axis = axis.updated(1, f64::from(v[i]), noise.r_velocity);
                    }
                }
                let bits = |axes: &[Axis; 2]| {
                    axes.iter()
                        .flat_map(|axis| axis.x.iter().chain(axis.p.iter().flatten()))
                        .map(|v| v.to_bits())
                        .collect::<Vec<_>>()
                };
                assert_eq!(bits(&track.axes), bits(&alone), "step {step}");
            }
        }
    }

    #[test]
    fn process_noise_is_the_white_jerk_integral() {
        // From zero covariance, one step's covariance is exactly q * Q(dt).
        let axis = Axis {
            x: [0.0; 3],
            p: [[0.0; 3]; 3],
        };
        let p = axis.predicted(2.0, 3.0).p;
        assert!((p[0][0] - 3.0 * 32.0 / 20.0).abs() < 1e-12);
        assert!((p[0][1] - 3.0 * 16.0 / 8.0).abs() < 1e-12);
        assert!((p[0][2] - 3.0 * 8.0 / 6.0).abs() < 1e-12);
        assert!((p[1][1] - 3.0 * 8.0 / 3.0).abs() < 1e-12);
        assert!((p[1][2] - 3.0 * 4.0 / 2.0).abs() < 1e-12);
        assert!((p[2][2] - 3.0 * 2.0).abs() < 1e-12);
    }

    #[test]
    fn two_predictions_equal_one_of_the_summed_length() {
        let track = KalmanTrack::new(Vec2::new(1.0, 2.0), Vec2::new(0.5, -0.5), &KalmanConfig::default());
        let mut twice = track.clone();
        assert!(twice.predict(0.1) && twice.predict(0.1));
        let mut once = track;
        assert!(once.predict(0.2));
        for (a, b) in once.axes.iter().zip(twice.axes.iter()) {
            for (x, y) in a.p.iter().flatten().zip(b.p.iter().flatten()) {
                assert!((x - y).abs() < 1e-9 * (1.0 + x.abs()), "{x} vs {y}");
            }
        }
        assert!((once.position() - twice.position()).length() < 1e-6);
    }

    #[test]
    fn bad_config_is_sanitised() {
        let config = KalmanConfig {
            position_sigma: f32::NAN,
            velocity_sigma: -0.1,
            jerk_sigma: 0.0,
        };
        let noise = Noise::from_config(&config);
        assert!((noise.r_position - 0.05f64.powi(2)).abs() < 1e-9);
        assert!((noise.r_velocity - 0.01).abs() < 1e-9);
        assert!(noise.q > 0.0);
        let mut track = KalmanTrack::new(Vec2::ZERO, Vec2::ZERO, &config);
        for _ in 0..100 {
            assert!(track.predict(0.1));
            assert!(track.update(Vec2::ONE, Some(Vec2::ZERO)).is_ok());
        }
        assert!(track.position().is_finite() && track.acceleration().is_finite());
    }

    #[test]
    fn update_shrinks_the_position_variance() {
        let mut track = KalmanTrack::from_position(Vec2::ZERO, &KalmanConfig::default());
        assert!(track.velocity_std().x > 9.0);
        assert!(track.predict(0.1));
        let before = track.position_std();
        track.update(Vec2::ZERO, None).unwrap();
        assert!(track.position_std().x < before.x);
        assert!(track.position_std().x <= 0.05 + 1e-6);
    }
}
