//! The neighbour estimator: tracking accuracy, the claim that it beats finite differences for
//! acceleration, robustness to bad input, and the per-neighbour bookkeeping.

use agent::estimator::{KalmanConfig, KalmanTrack, NeighborEstimator, Rejected};
use glam::Vec2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A standard normal sample by Box-Muller (no `rand_distr` here).
fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    // 1 - [0, 1) lies in (0, 1], so the logarithm is finite.
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn noisy(rng: &mut ChaCha8Rng, truth: [f64; 2], sigma: f64) -> Vec2 {
    Vec2::new(
        (truth[0] + sigma * gaussian(rng)) as f32,
        (truth[1] + sigma * gaussian(rng)) as f32,
    )
}

const DT: f64 = 0.1;
const WARM_UP: usize = 50;
const SCORED: usize = 2000;

/// The truth at one tick: position, velocity, acceleration at the tick, and the acceleration
/// at the instants the two finite differences are centred on (half a tick and one tick
/// earlier), so that those are scored in the reading most favourable to them.
#[derive(Clone, Copy)]
struct Truth {
    p: [f64; 2],
    v: [f64; 2],
    a: [f64; 2],
    a_half_tick_ago: [f64; 2],
    a_one_tick_ago: [f64; 2],
}

/// A smoothly accelerating neighbour, integrated in closed form per axis:
/// `a(t) = amp * sin(w t + phase)`, `v(t) = v0 - amp / w * cos(w t + phase)`,
/// `p(t) = v0 t - amp / w² * sin(w t + phase)` (up to constants).
fn smooth(x: (f64, f64, f64, f64), y: (f64, f64, f64, f64), ticks: usize) -> Vec<Truth> {
    let axis = |(amp, w, phase, v0): (f64, f64, f64, f64), t: f64| {
        let theta = w * t + phase;
        (
            v0 * t - amp / (w * w) * theta.sin(),
            v0 - amp / w * theta.cos(),
            amp * theta.sin(),
        )
    };
    let at = |t: f64| {
        let (px, vx, ax) = axis(x, t);
        let (py, vy, ay) = axis(y, t);
        ([px, py], [vx, vy], [ax, ay])
    };
    (0..=ticks)
        .map(|k| {
            let t = k as f64 * DT;
            let (p, v, a) = at(t);
            Truth {
                p,
                v,
                a,
                a_half_tick_ago: at(t - 0.5 * DT).2,
                a_one_tick_ago: at(t - DT).2,
            }
        })
        .collect()
}

/// The claim's trajectory: a_x = 3 sin(0.5 t) m/s² and a_y = 2 sin(0.3 t + 1.9) m/s².
fn claim_trajectory() -> Vec<Truth> {
    smooth((3.0, 0.5, 0.0, 1.0), (2.0, 0.3, 1.9, -0.5), WARM_UP + SCORED)
}

/// Like the claim's, but with a faster y manoeuvre: a_y = 2 sin(0.8 t + 1.9) m/s².
fn faster_trajectory() -> Vec<Truth> {
    smooth((3.0, 0.5, 0.0, 1.0), (2.0, 0.8, 1.9, -0.5), WARM_UP + SCORED)
}

/// A neighbour manoeuvring like the paper's robots (acceleration limit 20 m/s²): bursts of
/// ±16 m/s² lasting 0.5 s between stretches of constant velocity, x and y out of phase; the
/// acceleration is constant within a tick, as in `world::physics`.
fn manoeuvre_trajectory() -> Vec<Truth> {
    let ticks = WARM_UP + SCORED;
    // A 4 s cycle (40 ticks): burst, coast, opposite burst, rest.
    let schedule = |k: usize, amp: f64, shift: usize| match (k + shift) % 40 {
        0..5 => amp,
        20..25 => -amp,
        _ => 0.0,
    };
    let mut out = Vec::with_capacity(ticks + 1);
    let (mut p, mut v) = ([0.0f64; 2], [0.0f64; 2]);
    let mut previous = [0.0f64; 2];
    for k in 0..=ticks {
        // The acceleration over the tick ending at k.
        let a = if k == 0 {
            [0.0; 2]
        } else {
            [schedule(k - 1, 16.0, 0), schedule(k - 1, -10.0, 10)]
        };
        if k > 0 {
            for i in 0..2 {
                p[i] += v[i] * DT + 0.5 * a[i] * DT * DT;
                v[i] += a[i] * DT;
            }
        }
        let mid = [0.5 * (a[0] + previous[0]), 0.5 * (a[1] + previous[1])];
        out.push(Truth {
            p,
            v,
            a,
            a_half_tick_ago: a,
            a_one_tick_ago: mid,
        });
        previous = a;
    }
    out
}

fn squared_error(estimate: Vec2, truth: [f64; 2]) -> f64 {
    let dx = f64::from(estimate.x) - truth[0];
    let dy = f64::from(estimate.y) - truth[1];
    dx * dx + dy * dy
}

/// RMS (over the 2-D error vector) acceleration errors of the filter, of the difference of
/// consecutive measured velocities, and of the second difference of measured positions, over
/// the ticks after the warm-up.
fn rms_errors(
    config: &KalmanConfig,
    truth: &[Truth],
    position_noise: f64,
    velocity_noise: f64,
    seed: u64,
) -> (f64, f64, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut positions = Vec::with_capacity(truth.len());
    let mut velocities = Vec::with_capacity(truth.len());
    let mut track: Option<KalmanTrack> = None;
    let (mut filter, mut vel_diff, mut pos_diff) = (0.0, 0.0, 0.0);
    for (k, t) in truth.iter().enumerate() {
        let p = noisy(&mut rng, t.p, position_noise);
        let v = noisy(&mut rng, t.v, velocity_noise);
        positions.push(p);
        velocities.push(v);
        let track = match track.as_mut() {
            None => {
                track = Some(KalmanTrack::new(p, v, config));
                continue;
            }
            Some(track) => track,
        };
        assert!(track.predict(DT as f32));
        track.update(p, Some(v)).unwrap();
        if k <= WARM_UP {
            continue;
        }
        filter += squared_error(track.acceleration(), t.a);
        let dv = (velocities[k] - velocities[k - 1]) / DT as f32;
        vel_diff += squared_error(dv, t.a_half_tick_ago);
        let ddp = (positions[k] - 2.0 * positions[k - 1] + positions[k - 2]) / (DT * DT) as f32;
        pos_diff += squared_error(ddp, t.a_one_tick_ago);
    }
    let n = (truth.len() - 1 - WARM_UP) as f64;
    ((filter / n).sqrt(), (vel_diff / n).sqrt(), (pos_diff / n).sqrt())
}

/// The claim's configuration: measurement sigmas equal to the simulated noise, and a jerk
/// sigma of 0.5 m/s³, the order of this trajectory's jerk (|j| <= 1.5 m/s³).
fn smooth_config() -> KalmanConfig {
    KalmanConfig {
        position_sigma: 0.05,
        velocity_sigma: 0.05,
        jerk_sigma: 0.5,
    }
}

#[test]
fn noiseless_constant_acceleration_is_tracked() {
    let dt = 0.1f32;
    let (p0, v0, a) = (Vec2::new(1.0, -2.0), Vec2::new(0.5, 1.5), Vec2::new(0.8, -1.2));
    let at = |t: f32| (p0 + v0 * t + 0.5 * a * t * t, v0 + a * t);
    let mut track = KalmanTrack::new(p0, v0, &KalmanConfig::default());
    for k in 1..=50 {
        let (p, v) = at(k as f32 * dt);
        assert!(track.predict(dt));
        track.update(p, Some(v)).unwrap();
    }
    let (p, v) = at(50.0 * dt);
    let estimate = track.acceleration();
    eprintln!("constant acceleration: truth {a}, estimate {estimate}");
    assert!((estimate - a).length() <= 0.01 * a.length(), "{estimate} vs {a}");
    assert!((track.position() - p).length() < 1e-3);
    assert!((track.velocity() - v).length() < 1e-3);

    // Position alone suffices too, only more slowly.
    let mut track = KalmanTrack::from_position(p0, &KalmanConfig::default());
    for k in 1..=100 {
        assert!(track.predict(dt));
        track.update(at(k as f32 * dt).0, None).unwrap();
    }
    assert!(
        (track.acceleration() - a).length() <= 0.01 * a.length(),
        "{}",
        track.acceleration()
    );
}

#[test]
fn filter_beats_finite_differences_on_a_smoothly_accelerating_neighbour() {
    let (filter, vel_diff, pos_diff) = rms_errors(&smooth_config(), &claim_trajectory(), 0.05, 0.05, 0x5eed);
    eprintln!(
        "a = (3 sin 0.5t, 2 sin(0.3t+1.9)) m/s², dt 0.1 s, noise 0.05 m and 0.05 m/s, {SCORED} ticks \
         after {WARM_UP}, jerk_sigma 0.5; RMS acceleration error: Kalman {filter:.3}, velocity \
         difference {vel_diff:.3}, position second difference {pos_diff:.3} m/s² (ratios {:.2}, {:.1})",
        vel_diff / filter,
        pos_diff / filter
    );
    assert!(
        filter * 3.0 <= vel_diff,
        "filter {filter} vs velocity difference {vel_diff}"
    );
    assert!(
        filter * 20.0 <= pos_diff,
        "filter {filter} vs position second difference {pos_diff}"
    );

    // Other seeds tell the same story.
    for seed in 1..=4 {
        let (filter, vel_diff, pos_diff) = rms_errors(&smooth_config(), &claim_trajectory(), 0.05, 0.05, seed);
        assert!(
            filter * 3.0 <= vel_diff && filter * 20.0 <= pos_diff,
            "seed {seed}: {filter} {vel_diff} {pos_diff}"
        );
    }

    // A faster y manoeuvre (0.8 rad/s) costs the constant-acceleration model lag: the margin
    // shrinks below 3x. Recorded here, and held to a weaker bound.
    let (filter, vel_diff, _) = rms_errors(&smooth_config(), &faster_trajectory(), 0.05, 0.05, 0x5eed);
    eprintln!(
        "with a_y = 2 sin(0.8t+1.9): Kalman {filter:.3}, velocity difference {vel_diff:.3} ({:.2}x)",
        vel_diff / filter
    );
    assert!(
        filter * 2.5 <= vel_diff,
        "filter {filter} vs velocity difference {vel_diff}"
    );

    // The default, manoeuvre-ready tuning is still better than differencing, but by less.
    let (default_filter, vel_diff, _) = rms_errors(&KalmanConfig::default(), &claim_trajectory(), 0.05, 0.05, 0x5eed);
    eprintln!("claim trajectory with the default jerk_sigma 5: Kalman {default_filter:.3} m/s²");
    assert!(default_filter < vel_diff);
}

/// The jerk-sigma trade-off, on the smooth trajectories and on abrupt manoeuvres
/// (run with `--ignored --nocapture`).
#[test]
#[ignore]
fn jerk_sigma_sweep() {
    let cases = [
        ("claim", claim_trajectory()),
        ("faster", faster_trajectory()),
        ("manoeuvre", manoeuvre_trajectory()),
    ];
    for (name, truth) in &cases {
        for jerk_sigma in [0.3, 0.5, 0.7, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0] {
            let config = KalmanConfig {
                jerk_sigma,
                ..smooth_config()
            };
            let (filter, vel_diff, pos_diff) = rms_errors(&config, truth, 0.05, 0.05, 0x5eed);
            eprintln!("{name:9} jerk_sigma {jerk_sigma:5.1}: Kalman {filter:.3}, dv {vel_diff:.3}, ddp {pos_diff:.3}");
        }
    }
}

/// On a trajectory drawn from the filter's own model (white jerk), the errors match the
/// covariance the filter reports: the discretised process noise and the updates are right.
#[test]
fn errors_match_the_reported_covariance_on_the_model() {
    let (q, dt) = (4.0f64, DT); // jerk_sigma 2
    let config = KalmanConfig {
        position_sigma: 0.05,
        velocity_sigma: 0.05,
        jerk_sigma: 2.0,
    };
    // Cholesky factor of q * Q(dt), the exact white-jerk covariance of one step.
    let qm = [
        [dt.powi(5) / 20.0, dt.powi(4) / 8.0, dt.powi(3) / 6.0],
        [dt.powi(4) / 8.0, dt.powi(3) / 3.0, dt.powi(2) / 2.0],
        [dt.powi(3) / 6.0, dt.powi(2) / 2.0, dt],
    ]
    .map(|row| row.map(|v| q * v));
    let mut l = [[0.0f64; 3]; 3];
    for i in 0..3 {
        for j in 0..=i {
            let sum: f64 = (0..j).map(|k| l[i][k] * l[j][k]).sum();
            l[i][j] = if i == j {
                (qm[i][i] - sum).sqrt()
            } else {
                (qm[i][j] - sum) / l[j][j]
            };
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let mut state = [[0.0, 1.0, 0.0], [0.0, -0.5, 0.0]];
    let measure = |rng: &mut ChaCha8Rng, s: &[[f64; 3]; 2]| {
        (
            noisy(rng, [s[0][0], s[1][0]], 0.05),
            noisy(rng, [s[0][1], s[1][1]], 0.05),
        )
    };
    let (p, v) = measure(&mut rng, &state);
    let mut track = KalmanTrack::new(p, v, &config);
    let (mut err, mut var) = ([0.0f64; 3], [0.0f64; 3]);
    for k in 1..=WARM_UP + SCORED {
        for axis in &mut state {
            let z = [gaussian(&mut rng), gaussian(&mut rng), gaussian(&mut rng)];
            let [p, v, a] = *axis;
            let mut next = [p + v * dt + 0.5 * a * dt * dt, v + a * dt, a];
            for (i, value) in next.iter_mut().enumerate() {
                *value += (0..=i).map(|j| l[i][j] * z[j]).sum::<f64>();
            }
            *axis = next;
        }
        let (p, v) = measure(&mut rng, &state);
        assert!(track.predict(dt as f32));
        track.update(p, Some(v)).unwrap();
        if k <= WARM_UP {
            continue;
        }
        let estimates = [track.position(), track.velocity(), track.acceleration()];
        let stds = [track.position_std(), track.velocity_std(), track.acceleration_std()];
        for i in 0..3 {
            err[i] += squared_error(estimates[i], [state[0][i], state[1][i]]);
            var[i] += f64::from(stds[i].length_squared());
        }
    }
    for (i, name) in ["position", "velocity", "acceleration"].iter().enumerate() {
        let ratio = err[i] / var[i];
        eprintln!("{name}: empirical / reported variance {ratio:.3}");
        assert!((0.75..1.3).contains(&ratio), "{name}: {ratio}");
    }
}

#[test]
fn bad_input_is_ignored() {
    let config = KalmanConfig::default();
    let mut track = KalmanTrack::new(Vec2::new(1.0, 2.0), Vec2::new(0.3, 0.0), &config);
    for k in 1..=10 {
        assert!(track.predict(0.1));
        track
            .update(Vec2::new(1.0 + 0.03 * k as f32, 2.0), Some(Vec2::new(0.3, 0.0)))
            .unwrap();
    }
    let before = track.clone();

    assert_eq!(
        track.update(Vec2::new(f32::NAN, 0.0), Some(Vec2::ZERO)),
        Err(Rejected::NonFinitePosition)
    );
    assert_eq!(
        track.update(Vec2::new(0.0, f32::INFINITY), None),
        Err(Rejected::NonFinitePosition)
    );
    assert_eq!(
        track.update(Vec2::ONE, Some(Vec2::new(0.0, f32::NAN))),
        Err(Rejected::NonFiniteVelocity)
    );
    assert_eq!(track, before);

    for dt in [0.0, -0.1, f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        assert!(!track.predict(dt), "dt {dt} accepted");
    }
    // A prediction that would overflow is refused as well.
    assert!(!track.predict(f32::MAX));
    assert_eq!(track, before);
    assert!(track.position().is_finite() && track.velocity().is_finite() && track.acceleration().is_finite());
    assert_eq!(track.predictions_since_update(), 0);

    // The track still works afterwards.
    assert!(track.predict(0.1));
    assert_eq!(track.predictions_since_update(), 1);
    assert!((track.time_since_update() - 0.1).abs() < 1e-6);
    track.update(Vec2::new(1.33, 2.0), Some(Vec2::new(0.3, 0.0))).unwrap();
    assert_eq!(track.predictions_since_update(), 0);

    // Construction from garbage yields a finite track that the first good measurement fixes.
    let mut track = KalmanTrack::new(Vec2::new(f32::NAN, 5.0), Vec2::new(0.0, f32::INFINITY), &config);
    assert!(track.position().is_finite() && track.velocity().is_finite());
    track.update(Vec2::new(3.0, 5.0), Some(Vec2::ZERO)).unwrap();
    assert!(
        (track.position() - Vec2::new(3.0, 5.0)).length() < 0.01,
        "{}",
        track.position()
    );

    // Huge but finite measurements never produce NaN.
    let mut track = KalmanTrack::new(Vec2::ZERO, Vec2::ZERO, &config);
    for _ in 0..20 {
        track.predict(0.1);
        let _ = track.update(Vec2::splat(f32::MAX), Some(Vec2::splat(-f32::MAX)));
        assert!(track.position().is_finite() && track.velocity().is_finite() && track.acceleration().is_finite());
    }
}

#[test]
fn neighbor_estimator_bookkeeping() {
    let dt = 0.1f32;
    let mut estimator = NeighborEstimator::new(KalmanConfig::default());
    assert!(estimator.is_empty());

    // Neighbour 7 moves along +x at 1 m/s, neighbour 3 along -y at 2 m/s.
    let seven = |tick: u64| (Vec2::new(tick as f32 * dt, 0.0), Vec2::new(1.0, 0.0));
    let three = |tick: u64| (Vec2::new(5.0, 10.0 - 2.0 * tick as f32 * dt), Vec2::new(0.0, -2.0));
    for tick in 0..=20 {
        let (p, v) = seven(tick);
        estimator.observe(7, tick, dt, p, Some(v)).unwrap();
        let (p, v) = three(tick);
        estimator.observe(3, tick, dt, p, Some(v)).unwrap();
    }
    assert_eq!(estimator.len(), 2);
    assert_eq!(estimator.iter().map(|(id, _)| id).collect::<Vec<_>>(), [3, 7]);
    let (s, t) = (estimator.get(7).unwrap(), estimator.get(3).unwrap());
    assert!((s.position() - seven(20).0).length() < 1e-3 && (s.velocity() - seven(20).1).length() < 1e-3);
    assert!((t.position() - three(20).0).length() < 1e-3 && (t.velocity() - three(20).1).length() < 1e-3);
    assert!(estimator.get(1).is_none());

    // A gap of 5 ticks: the track is predicted forward before the update, so a measurement
    // exactly on the extrapolated path leaves the estimate on it.
    let gap_tick = 25;
    let extrapolated = estimator.predicted(7, gap_tick, dt).unwrap();
    assert!(
        (extrapolated.position() - seven(gap_tick).0).length() < 1e-3,
        "{}",
        extrapolated.position()
    );
    assert!((extrapolated.time_since_update() - 5.0 * dt).abs() < 1e-5);
    assert_eq!(
        estimator.get(7).unwrap().time_since_update(),
        0.0,
        "predicted() must not mutate"
    );
    let (p, v) = seven(gap_tick);
    estimator.observe(7, gap_tick, dt, p, Some(v)).unwrap();
    let s = estimator.get(7).unwrap();
    assert_eq!(estimator.last_seen(7), Some(gap_tick));
    assert!((s.position() - p).length() < 1e-3 && (s.velocity() - v).length() < 1e-3);
    // Position-only observations work too.
    let (p, _) = seven(26);
    estimator.observe(7, 26, dt, p, None).unwrap();
    assert!((estimator.get(7).unwrap().position() - p).length() < 1e-3);
    // Neighbour 3 was not touched by any of this.
    assert_eq!(estimator.last_seen(3), Some(20));
    assert!((estimator.get(3).unwrap().position() - three(20).0).length() < 1e-3);

    // Rejections change nothing.
    let snapshot = estimator.clone();
    assert_eq!(
        estimator.observe(7, 30, dt, Vec2::NAN, None),
        Err(Rejected::NonFinitePosition)
    );
    assert_eq!(
        estimator.observe(7, 30, dt, Vec2::ZERO, Some(Vec2::INFINITY)),
        Err(Rejected::NonFiniteVelocity)
    );
    assert_eq!(
        estimator.observe(7, 10, dt, Vec2::ZERO, None),
        Err(Rejected::OutOfOrder)
    );
    assert_eq!(estimator.observe(7, 30, 0.0, p, None), Err(Rejected::InvalidDt));
    assert_eq!(
        estimator.observe(9, 30, dt, Vec2::NAN, None),
        Err(Rejected::NonFinitePosition)
    );
    assert_eq!(estimator, snapshot);

    // A newcomer, then forgetting: at tick 30 with a 5-tick horizon, 3 (last seen 20) goes,
    // 7 (26) and 9 (30) stay.
    estimator.observe(9, 30, dt, Vec2::new(-1.0, -1.0), None).unwrap();
    assert_eq!(estimator.forget_older_than(30, 5), 1);
    assert!(estimator.get(3).is_none());
    assert!(estimator.get(7).is_some() && estimator.get(9).is_some());
    assert_eq!(estimator.forget_older_than(40, 10), 1);
    assert_eq!(estimator.iter().map(|(id, _)| id).collect::<Vec<_>>(), [9]);
    // A forgotten neighbour that reappears starts a fresh track.
    estimator
        .observe(3, 41, dt, Vec2::new(5.0, 0.0), Some(Vec2::ZERO))
        .unwrap();
    assert_eq!(estimator.get(3).unwrap().updates(), 1);
}
