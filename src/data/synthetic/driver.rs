//! Drivers: route choice on the trail graph, path tracking and speed planning on the bicycle
//! model, and arcs across clearings from trail to trail.
//!
//! **Reference path.** A route is a reference path of points 1 m apart, built ahead of the
//! vehicle as it drives: along the driver's *line* across the trail (the route's
//! [`Driver::line`] × the room beside the vehicle, half the local width less
//! [`DrivingConfig::lane_margin_m`], from the centre line, on the same side of it in the
//! direction of travel; see [`DrivingConfig::lane_line`], or the trail's worn line for a
//! share [`DrivingConfig::worn_line_follow`] of routes; see `worn_lines`) with a slow lateral
//! *wander* of [`DriverProfile::lane_wander`] × half the width about it, through junctions onto
//! the chosen branch, and possibly off the trail onto an arc. The tracker follows the path smoothed by a
//! moving average of half-width [`DriverProfile::corner_cutting_m`], which rounds corners and
//! junction turns inwards (corner cutting); the shoulders and junction surroundings are
//! obstacle-free (see `cover`).
//!
//! **Tracking.** Pure pursuit: the target is the first smoothed point at least
//! `L_d = lookahead_min_m + lookahead_time_s · v` away; the steering target is
//! `atan(L · 2 sin α / L_d)`, α the bearing of the target relative to the heading. The bicycle
//! model (see `vehicle`) enforces the steering, steering-rate, lateral- and longitudinal-
//! acceleration limits.
//!
//! **Speed.** Every point `j` within [`DrivingConfig::plan_horizon_m`] ahead allows
//! `v_j = min(v_des, sqrt(a_comfort / |κ_j|))` (κ the curvature of the smoothed path, `v_des`
//! the route's cruise speed, times [`DriverProfile::offtrail_speed_factor`] off the trail); the
//! target speed is `min_j sqrt(v_j² + 2 · comfort_brake · max(d_j − v τ, 0))`, so drivers slow
//! down before sharp curves as the lateral-acceleration bound requires; a proportional
//! controller with time constant τ = [`DrivingConfig::speed_time_constant_s`] tracks it (the
//! `v τ` anticipates its lag).
//!
//! **Branch choice.** When a junction comes within [`DrivingConfig::decision_distance_m`],
//! each branch (every other direction of every trail meeting there, except turning back by
//! more than [`DrivingConfig::max_turn_deg`] or leading into a stub shorter than
//! [`DrivingConfig::min_branch_length_m`]) is evaluated at the current speed `v`:
//!
//! * its *turn speed* `u = min(v_des, sqrt(a_comfort / κ_max))`, κ_max the largest curvature of
//!   the smoothed path through that branch;
//! * *feasibility*: slowing from `v` to `u` before the curve must not need more than
//!   `comfort_brake` (sharp branches are infeasible at high speed);
//! * *utility* `U = turn_preference · min(|angle| / 90°, 1) − hurry · Δt + T · Gumbel`, where
//!   `Δt = (v − u)² / (2v) · (1 / comfort_brake + 1 / max_accel)` is the time lost braking to
//!   `u` and accelerating back. `Δt` grows with the square of the speed excess, so slow drivers
//!   turn readily and fast drivers keep straight: the paper's Figure 1 follows from the
//!   kinematics and the preferences, not from a label.
//!
//! The feasible branch of highest utility is taken (the least infeasible one if none is
//! feasible). A branch *turns* when its heading differs from the incoming one by at least
//! [`DrivingConfig::turn_threshold_deg`].
//!
//! **Clearings.** At a clearing's *entry* — the first trail point
//! [`DrivingConfig::clearing_entry_depth_m`] inside it, or the first after a junction there
//! (see `crossings`) — the driver leaves the trail with
//! probability [`DriverProfile::leave_trail_prob`] and crosses the clearing on one of the
//! entry's *tracks* (see `crossings`): an arc, the circle tangent to the trail through one of
//! the clearing's exits, where a trail (this one or another) leaves it with at least
//! [`DrivingConfig::min_branch_length_m`] beyond. The track is chosen uniformly among those
//! whose curvature is at most `κ_max`, [`DrivingConfig::arc_max_curvature`] bounded by the
//! comfortable lateral acceleration at the arc speed; at the exit the route continues along the
//! trail, away from the clearing. Real drivers cross open ground towards where the trails go on,
//! on the tracks earlier traffic wore: the vehicle's curvature tells which exit it is heading
//! for, the map where the exits and tracks are. Without a track the driver stays on the trail.
//! A track cut short by an obstacle or the scene edge ends the route there.
//!
//! A route ends when its path does (scene edge, end of an arc) or after
//! [`DrivingConfig::route_duration_s`]; the vehicle is not told, so it does not brake for the
//! end.

use super::config::{DriverProfile, DrivingConfig};
use super::crossings::{bearing, Track};
use super::noise::Noise1;
use super::trails::{TrailNetwork, STEP_M};
use super::vehicle::{Bicycle, State};
use super::worn_lines;
use super::wrap_angle;
use crate::rng::ChaCha8Rng;
use rand::RngExt;

/// How the vehicle is driving at a path point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Following a trail.
    Trail,
    /// On an arc off the trail.
    Arc,
}

/// One point of a reference path.
#[derive(Clone, Copy, Debug)]
pub struct PathPoint {
    /// Position, m.
    pub pos: [f64; 2],
    /// Trail or arc.
    pub mode: Mode,
}

/// A branch available at a junction.
#[derive(Clone, Copy, Debug)]
pub struct BranchOption {
    /// Signed heading change from the incoming direction, rad (positive: towards +y from +x).
    pub angle: f64,
    /// Speed at which the smoothed path through the branch can be driven comfortably, m/s.
    pub turn_speed: f64,
    /// Whether comfortable braking suffices to reach `turn_speed` in time.
    pub feasible: bool,
}

/// A junction the route passed, and the choice made there.
#[derive(Clone, Debug)]
pub struct JunctionPass {
    /// Junction index in the network.
    pub junction: usize,
    /// Index of the reference-path point at the junction.
    pub path_index: usize,
    /// Speed when the choice was made, m/s.
    pub decision_speed: f64,
    /// The branches considered.
    pub options: Vec<BranchOption>,
    /// The chosen one (index into `options`).
    pub chosen: usize,
}

impl JunctionPass {
    /// Heading change of the chosen branch, rad.
    pub fn angle(&self) -> f64 {
        self.options[self.chosen].angle
    }
}

/// One 10 Hz record.
#[derive(Clone, Copy, Debug)]
pub struct Tick {
    /// Time since the route's start, s.
    pub t: f64,
    /// Vehicle state.
    pub state: State,
    /// Index of the reference-path point nearest the vehicle.
    pub progress: usize,
}

/// A driven route.
#[derive(Clone, Debug)]
pub struct Route {
    /// Index of the driver profile.
    pub profile: usize,
    /// Cruise speed of this route, m/s.
    pub cruise_speed: f64,
    /// The reference path.
    pub path: Vec<PathPoint>,
    /// The 10 Hz records.
    pub ticks: Vec<Tick>,
    /// Junctions passed, in order.
    pub junctions: Vec<JunctionPass>,
}

impl Route {
    /// Whether the vehicle was on an arc at tick `k`.
    pub fn mode_at(&self, k: usize) -> Mode {
        self.path[self.ticks[k].progress].mode
    }
}

/// What the driver sees of the scene.
pub struct Ground<'a> {
    /// The trails.
    pub net: &'a TrailNetwork,
    /// The tracks across clearings.
    pub tracks: &'a [Track],
    /// Each trail's worn line (see `worn_lines`).
    pub lines: &'a [f64],
}

/// Where the path is being extended.
#[derive(Clone, Copy, Debug)]
enum Cursor {
    /// Along `trail` from point `index` in direction `dir`.
    Trail { trail: usize, index: usize, dir: i64 },
    /// On `track` across a clearing, at its point `at`.
    Arc { track: usize, at: usize },
    /// The path has ended.
    End,
}

/// Menger curvature of three points (signed: positive turning towards +y from +x), 1/m.
fn curvature(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    let (u, w) = ([b[0] - a[0], b[1] - a[1]], [c[0] - b[0], c[1] - b[1]]);
    let cross = u[0] * w[1] - u[1] * w[0];
    let d = u[0].hypot(u[1]) * w[0].hypot(w[1]) * (c[0] - a[0]).hypot(c[1] - a[1]);
    if d > 1e-12 {
        2.0 * cross / d
    } else {
        0.0
    }
}

/// Moving average of `raw[i - k ..= i + k]` (clamped to the slice).
fn smoothed(raw: &[[f64; 2]], i: usize, k: usize) -> [f64; 2] {
    let (lo, hi) = (i.saturating_sub(k), (i + k).min(raw.len() - 1));
    let n = (hi - lo + 1) as f64;
    let s = raw[lo..=hi].iter().fold([0.0, 0.0], |s, p| [s[0] + p[0], s[1] + p[1]]);
    [s[0] / n, s[1] / n]
}

/// Largest |curvature| of the path `raw` smoothed with half-window `k`, over its middle.
fn max_smoothed_curvature(raw: &[[f64; 2]], k: usize) -> f64 {
    let sm: Vec<[f64; 2]> = (0..raw.len()).map(|i| smoothed(raw, i, k)).collect();
    let span = CURVATURE_SPAN;
    (k + span..raw.len().saturating_sub(k + span))
        .map(|i| curvature(sm[i - span], sm[i], sm[i + span]).abs())
        .fold(0.0, f64::max)
}

/// Points on either side used for the curvature of the smoothed path.
const CURVATURE_SPAN: usize = 2;

/// A branch under evaluation.
struct Candidate {
    option: BranchOption,
    trail: usize,
    index: usize,
    dir: i64,
    /// Deceleration needed to reach the turn speed before the curve, m/s².
    braking: f64,
    utility: f64,
}

/// Who drives a route.
#[derive(Clone, Copy, Debug)]
pub struct Driver {
    /// Index of the driver's profile.
    pub profile: usize,
    /// The line held across the trail, as a share of the room beside the vehicle (positive:
    /// left of the centre line in the direction of travel; see [`DrivingConfig::lane_line`]).
    pub line: f64,
    /// Whether the driver holds each trail's worn line instead
    /// ([`DrivingConfig::worn_line_follow`]).
    pub follows_worn_line: bool,
}

/// The route being built and driven.
struct Planner<'a> {
    ground: &'a Ground<'a>,
    config: &'a DrivingConfig,
    profile: &'a DriverProfile,
    line: f64,
    follows_worn_line: bool,
    bicycle: &'a Bicycle,
    cruise: f64,
    /// Half-window of the corner-cutting average, points.
    cut: usize,
    wander: Noise1,
    cursor: Cursor,
    raw: Vec<[f64; 2]>,
    path: Vec<PathPoint>,
    /// Smoothed points that are final (their whole window exists).
    smooth: Vec<[f64; 2]>,
    kappa: Vec<f64>,
    /// Speed limits over runs of path points `(first, last, limit)`: the corner-cutting
    /// window about each junction where the route turns, at `driving.junction_turn_speed_mps`.
    speed_caps: Vec<(usize, usize, f64)>,
    junctions: Vec<JunctionPass>,
    clearings_seen: Vec<usize>,
}

impl Planner<'_> {
    fn ended(&self) -> bool {
        matches!(self.cursor, Cursor::End)
    }

    fn push(&mut self, pos: [f64; 2], mode: Mode) {
        self.raw.push(pos);
        self.path.push(PathPoint { pos, mode });
    }

    /// The trail point `index` moved onto the driver's line, with its lateral wander.
    /// A driver who follows the worn line holds the trail's (`worn_lines`), which lies on the
    /// same side of the trail for either direction of travel.
    fn trail_point(&self, trail: usize, index: usize, dir: i64) -> [f64; 2] {
        let half = 0.5 * self.ground.net.trails[trail].widths[index];
        let wander = self.profile.lane_wander * self.wander.at(self.raw.len() as f64 * STEP_M) * half;
        let line = if self.follows_worn_line { self.ground.lines[trail] * dir as f64 } else { self.line };
        worn_lines::across(self.ground.net, trail, index, dir, line, self.config.lane_margin_m, wander)
    }

    /// Evaluates the branches at `junction`, reached along `(trail, index, dir)` at speed `v`
    /// with `dist` metres to go.
    #[allow(clippy::too_many_arguments)]
    fn candidates(
        &self,
        rng: &mut ChaCha8Rng,
        v: f64,
        dist: f64,
        trail: usize,
        index: usize,
        dir: i64,
        junction: usize,
    ) -> Vec<Candidate> {
        let net = self.ground.net;
        let c = self.config;
        let probe = c.junction_probe_m;
        let back = (probe / STEP_M).round() as i64;
        let last = net.trails[trail].points.len() as i64 - 1;
        let from = (index as i64 - dir * back).clamp(0, last) as usize;
        let incoming = net.heading_ahead(trail, from, dir, probe);
        let window = 2 * self.cut + 2 * CURVATURE_SPAN + 1;
        // The incoming trail's centre line up to the junction.
        let along = |t: usize, from: usize, d: i64, s: i64| {
            let pts = &net.trails[t].points;
            pts[(from as i64 + d * s).clamp(0, pts.len() as i64 - 1) as usize]
        };
        let approach: Vec<[f64; 2]> = (0..=window as i64).rev().map(|s| along(trail, index, -dir, s)).collect();
        let room = (dist - self.cut as f64 * STEP_M).max(STEP_M);
        let mut out = Vec::new();
        for m in &net.junctions[junction].members {
            for d in [1i64, -1] {
                if (m.trail == trail && d == -dir) || net.remaining_m(m.trail, m.index, d) < c.min_branch_length_m {
                    continue;
                }
                let angle = wrap_angle(net.heading_ahead(m.trail, m.index, d, probe) - incoming);
                if angle.abs() > c.max_turn_deg.to_radians() {
                    continue;
                }
                let mut joined = approach.clone();
                joined.extend((1..=window as i64).map(|s| along(m.trail, m.index, d, s)));
                let kmax = max_smoothed_curvature(&joined, self.cut);
                let u = if kmax > 0.0 {
                    self.cruise.min((self.profile.comfort_lat_accel / kmax).sqrt())
                } else {
                    self.cruise
                };
                let u = match c.junction_turn_speed_mps {
                    Some(cap) if c.is_turn(angle) => u.min(cap),
                    _ => u,
                };
                let braking = if u < v { (v * v - u * u) / (2.0 * room) } else { 0.0 };
                let loss = if u < v {
                    (v - u).powi(2) / (2.0 * v) * (1.0 / c.comfort_brake + 1.0 / self.bicycle.max_accel)
                } else {
                    0.0
                };
                let gumbel = -(-(rng.random_range(f64::EPSILON..1.0)).ln()).ln();
                let turn = (angle.abs() / std::f64::consts::FRAC_PI_2).min(1.0);
                out.push(Candidate {
                    option: BranchOption { angle, turn_speed: u, feasible: braking <= c.comfort_brake },
                    trail: m.trail,
                    index: m.index,
                    dir: d,
                    braking,
                    utility: self.profile.turn_preference * turn - self.profile.hurry * loss
                        + c.choice_temperature * gumbel,
                });
            }
        }
        out
    }

    /// Extends the path by one point, unless it waits for a junction decision.
    fn extend(&mut self, rng: &mut ChaCha8Rng, vehicle: &State, progress: usize) -> bool {
        match self.cursor {
            Cursor::End => false,
            Cursor::Trail { trail, index, dir } => {
                if let Some((jk, junction)) = self.ground.net.next_junction(trail, index, dir) {
                    if jk as i64 == index as i64 + dir {
                        let dist = (self.raw.len() - progress) as f64 * STEP_M;
                        if dist > self.config.decision_distance_m {
                            return false;
                        }
                        self.cross_junction(rng, vehicle.v, dist, trail, jk, dir, junction);
                        return true;
                    }
                }
                let next = index as i64 + dir;
                if next < 0 || next as usize >= self.ground.net.trails[trail].points.len() {
                    self.cursor = Cursor::End;
                    return false;
                }
                let next = next as usize;
                let p = self.trail_point(trail, next, dir);
                self.push(p, Mode::Trail);
                self.cursor = Cursor::Trail { trail, index: next, dir };
                self.consider_clearing(rng, trail, next, dir);
                true
            }
            Cursor::Arc { track, at } => {
                let tr = &self.ground.tracks[track];
                match tr.points.get(at) {
                    Some(&p) => {
                        self.push(p, Mode::Arc);
                        self.cursor = Cursor::Arc { track, at: at + 1 };
                        true
                    }
                    None if tr.reaches_exit => {
                        let e = tr.exit;
                        self.cursor = Cursor::Trail { trail: e.trail, index: e.index, dir: e.dir };
                        true
                    }
                    None => {
                        self.cursor = Cursor::End;
                        false
                    }
                }
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn cross_junction(
        &mut self,
        rng: &mut ChaCha8Rng,
        v: f64,
        dist: f64,
        trail: usize,
        jk: usize,
        dir: i64,
        junction: usize,
    ) {
        // The junction point itself.
        let p = self.trail_point(trail, jk, dir);
        self.push(p, Mode::Trail);
        let path_index = self.raw.len() - 1;
        let cands = self.candidates(rng, v, dist, trail, jk, dir, junction);
        // The feasible branch of highest utility, else the one needing the least braking.
        let feasible = (0..cands.len())
            .filter(|&k| cands[k].option.feasible)
            .max_by(|&a, &b| cands[a].utility.total_cmp(&cands[b].utility));
        let least_braking = || (0..cands.len()).min_by(|&a, &b| cands[a].braking.total_cmp(&cands[b].braking));
        let Some(best) = feasible.or_else(least_braking) else {
            self.cursor = Cursor::End;
            return;
        };
        let chosen = &cands[best];
        self.cursor = Cursor::Trail { trail: chosen.trail, index: chosen.index, dir: chosen.dir };
        if let Some(cap) = self.config.junction_turn_speed_mps {
            if self.config.is_turn(chosen.option.angle) {
                self.speed_caps.push((path_index.saturating_sub(self.cut), path_index + self.cut, cap));
            }
        }
        self.junctions.push(JunctionPass {
            junction,
            path_index,
            decision_speed: v,
            options: cands.iter().map(|c| c.option).collect(),
            chosen: best,
        });
    }

    /// At trail point `index` of `trail`, driven in direction `dir`: if it is a clearing's
    /// entry (see `crossings`) and the clearing is new to this route, the driver leaves the
    /// trail with probability [`DriverProfile::leave_trail_prob`] on one of the entry's tracks
    /// within its comfortable curvature, chosen uniformly.
    fn consider_clearing(&mut self, rng: &mut ChaCha8Rng, trail: usize, index: usize, dir: i64) {
        let here = |t: &Track| t.trail == trail && t.entry == index && t.dir == dir;
        let Some(first) = self.ground.tracks.iter().position(here) else {
            return;
        };
        let c = self.ground.tracks[first].clearing;
        if self.clearings_seen.contains(&c) {
            return;
        }
        self.clearings_seen.push(c);
        if !rng.random_bool(self.profile.leave_trail_prob) {
            return;
        }
        let v_arc = self.cruise * self.profile.offtrail_speed_factor;
        let kappa_max = self.config.arc_max_curvature.min(self.profile.comfort_lat_accel / (v_arc * v_arc));
        let ahead: Vec<usize> = (first..self.ground.tracks.len())
            .take_while(|&k| here(&self.ground.tracks[k]))
            .filter(|&k| self.ground.tracks[k].curvature <= kappa_max)
            .collect();
        if ahead.is_empty() {
            return;
        }
        self.cursor = Cursor::Arc { track: ahead[rng.random_range(0..ahead.len())], at: 0 };
    }

    /// Brings `smooth` and `kappa` up to date with `raw`.
    fn refresh(&mut self) {
        let n = self.raw.len();
        let final_upto = if self.ended() { n } else { n.saturating_sub(self.cut) };
        while self.smooth.len() < final_upto {
            let i = self.smooth.len();
            self.smooth.push(smoothed(&self.raw, i, self.cut));
        }
        let s = CURVATURE_SPAN;
        while self.kappa.len() + s < self.smooth.len() {
            let i = self.kappa.len();
            let k = if i >= s { curvature(self.smooth[i - s], self.smooth[i], self.smooth[i + s]) } else { 0.0 };
            self.kappa.push(k);
        }
    }
}

/// Where a route starts: trail point `index` of `trail`, heading in direction `dir`.
#[derive(Clone, Copy, Debug)]
pub struct Start {
    /// Trail index.
    pub trail: usize,
    /// Point index.
    pub index: usize,
    /// Direction along the trail (±1).
    pub dir: i64,
}

/// Drives one route.
pub fn drive(
    rng: &mut ChaCha8Rng,
    ground: &Ground,
    bicycle: &Bicycle,
    config: &DrivingConfig,
    profiles: &[DriverProfile],
    driver: Driver,
    start: Start,
) -> Route {
    let p = &profiles[driver.profile];
    let cruise = p.speed_mps * (1.0 + config.speed_jitter * rng.random_range(-1.0..1.0));
    let route_len = cruise * config.route_duration_s + config.plan_horizon_m;
    let mut planner = Planner {
        ground,
        config,
        profile: p,
        line: driver.line,
        follows_worn_line: driver.follows_worn_line,
        bicycle,
        cruise,
        cut: (p.corner_cutting_m / STEP_M).round() as usize,
        wander: Noise1::new(rng, route_len, config.lane_wander_wavelength_m),
        cursor: Cursor::Trail { trail: start.trail, index: start.index, dir: start.dir },
        raw: Vec::new(),
        path: Vec::new(),
        smooth: Vec::new(),
        kappa: Vec::new(),
        speed_caps: Vec::new(),
        junctions: Vec::new(),
        clearings_seen: Vec::new(),
    };
    let p0 = planner.trail_point(start.trail, start.index, start.dir);
    planner.push(p0, Mode::Trail);
    let mut state = State {
        x: p0[0],
        y: p0[1],
        theta: ground.net.heading_at(start.trail, start.index, start.dir),
        v: cruise,
        delta: 0.0,
    };
    let horizon = (config.plan_horizon_m / STEP_M).ceil() as usize;
    let mut progress = 0usize;
    let mut ticks = Vec::new();
    let steps = (config.route_duration_s / bicycle.dt).round() as usize;
    for step in 0..=steps {
        while planner.raw.len() < progress + horizon + planner.cut + 2 * CURVATURE_SPAN + 1
            && planner.extend(rng, &state, progress)
        {}
        planner.refresh();
        // Nearest smoothed point, searched forward from the last one.
        let pos = [state.x, state.y];
        let dist = |q: [f64; 2]| (q[0] - pos[0]).hypot(q[1] - pos[1]);
        let window = progress..planner.smooth.len().min(progress + horizon);
        progress =
            window.min_by(|&a, &b| dist(planner.smooth[a]).total_cmp(&dist(planner.smooth[b]))).unwrap_or(progress);
        ticks.push(Tick { t: step as f64 * bicycle.dt, state, progress });
        let lookahead = config.lookahead_min_m + p.lookahead_time_s * state.v;
        let target = (progress..planner.smooth.len()).find(|&j| dist(planner.smooth[j]) >= lookahead);
        let Some(target) = target else {
            if planner.ended() {
                break;
            }
            // Waiting at an undecided junction closer than the lookahead: aim at the last point.
            let t = *planner.smooth.last().expect("the start point is final");
            let v_target = target_speed(&planner, progress, horizon, state.v);
            drive_towards(&mut state, bicycle, t, dist(t).max(STEP_M), v_target, config);
            continue;
        };
        let t = planner.smooth[target];
        let v_target = target_speed(&planner, progress, horizon, state.v);
        drive_towards(&mut state, bicycle, t, lookahead, v_target, config);
    }
    Route { profile: driver.profile, cruise_speed: cruise, path: planner.path, ticks, junctions: planner.junctions }
}

/// Pure-pursuit steering towards `target` and proportional speed control.
fn drive_towards(
    state: &mut State,
    bicycle: &Bicycle,
    target: [f64; 2],
    lookahead: f64,
    v_target: f64,
    config: &DrivingConfig,
) {
    let alpha = bearing([state.x, state.y], state.theta, target);
    let kappa = 2.0 * alpha.sin() / lookahead;
    let steer = (bicycle.wheelbase * kappa).atan();
    let accel = (v_target - state.v) / config.speed_time_constant_s;
    *state = bicycle.step(state, steer, accel);
}

/// The speed that lets the vehicle meet every curvature limit within the horizon.
fn target_speed(planner: &Planner, progress: usize, horizon: usize, v_now: f64) -> f64 {
    let c = planner.config;
    let a_lat = planner.profile.comfort_lat_accel;
    let desired = |j: usize| match planner.path[j].mode {
        Mode::Trail => planner.cruise,
        Mode::Arc => planner.cruise * planner.profile.offtrail_speed_factor,
    };
    // The controller lags by its time constant: plan for where the vehicle will be then.
    let lag = v_now * c.speed_time_constant_s;
    let mut v = desired(progress);
    for j in progress..planner.kappa.len().min(progress + horizon) {
        let k = planner.kappa[j].abs();
        let limit = if k > 0.0 { desired(j).min((a_lat / k).sqrt()) } else { desired(j) };
        let d = ((j - progress) as f64 * STEP_M - lag).max(0.0);
        v = v.min((limit * limit + 2.0 * c.comfort_brake * d).sqrt());
    }
    let end = planner.kappa.len().min(progress + horizon);
    for &(first, last, cap) in &planner.speed_caps {
        // The run's nearest point not yet passed, if it is within the horizon.
        let j = first.max(progress);
        if j <= last && j < end {
            let d = ((j - progress) as f64 * STEP_M - lag).max(0.0);
            v = v.min((cap * cap + 2.0 * c.comfort_brake * d).sqrt());
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::synthetic::config::{GeneratorConfig, VehicleConfig};
    use crate::data::synthetic::cover::{Clearing, Cover, CoverMap};
    use crate::data::synthetic::crossings;
    use crate::data::synthetic::trails::{Junction, Member, Trail, TrailKind};
    use crate::rng::stream;

    #[test]
    fn curvature_of_a_circle_and_a_line() {
        let r = 10.0;
        let p = |a: f64| [r * a.sin(), r * (1.0 - a.cos())];
        assert!((curvature(p(0.0), p(0.1), p(0.2)) - 1.0 / r).abs() < 1e-9);
        assert!((curvature(p(0.2), p(0.1), p(0.0)) + 1.0 / r).abs() < 1e-9);
        assert_eq!(curvature([0.0, 0.0], [1.0, 0.0], [2.0, 0.0]), 0.0);
    }

    #[test]
    fn smoothing_rounds_a_right_angle() {
        // An L of 40 + 40 points with a 90° corner.
        let mut raw: Vec<[f64; 2]> = (0..40).map(|i| [i as f64, 0.0]).collect();
        raw.extend((1..40).map(|j| [39.0, j as f64]));
        let sharp = max_smoothed_curvature(&raw, 0);
        let cut3 = max_smoothed_curvature(&raw, 3);
        let cut8 = max_smoothed_curvature(&raw, 8);
        assert!(sharp > 0.5 && cut3 < sharp && cut8 < cut3, "{sharp} {cut3} {cut8}");
        // The corner is cut inwards by a couple of metres.
        let corner = smoothed(&raw, 39, 8);
        assert!(corner[0] < 39.0 - 1.0 && corner[1] > 1.0);
    }

    const SIDE: usize = 300;

    /// A straight trail along x at y = 100 with a branch leaving at x = 150 towards +y, on
    /// open grass; optionally one clearing of radius 40 around (60, 100), on the trail before
    /// the junction, with a third trail leaving the clearing's centre at 60°.
    fn t_junction(clearing: bool) -> (TrailNetwork, CoverMap) {
        let straight = |n: usize, f: &dyn Fn(f64) -> [f64; 2]| Trail {
            kind: TrailKind::Main,
            points: (0..n).map(|k| f(k as f64)).collect(),
            widths: vec![4.0; n],
        };
        let mut net = TrailNetwork {
            trails: vec![straight(280, &|k| [10.0 + k, 100.0]), straight(180, &|k| [150.0, 100.0 + k])],
            junctions: vec![Junction {
                pos: [150.0, 100.0],
                members: vec![Member { trail: 0, index: 140 }, Member { trail: 1, index: 0 }],
            }],
            orientations: [0.0, std::f64::consts::FRAC_PI_2],
            on_trail: vec![vec![(140, 0)], vec![(0, 0)]],
        };
        if clearing {
            let (c, s) = (60f64.to_radians().cos(), 60f64.to_radians().sin());
            net.trails.push(straight(150, &|k| [60.0 + k * c, 100.0 + k * s]));
            net.on_trail.push(Vec::new());
        }
        let clearings =
            if clearing { vec![Clearing { centre: [60.0, 100.0], radius: 40.0, dirt: false }] } else { Vec::new() };
        let clearing_of = (0..SIDE * SIDE)
            .map(|k| {
                let p = [(k / SIDE) as f64 + 0.5, (k % SIDE) as f64 + 0.5];
                clearings
                    .iter()
                    .position(|c| (p[0] - c.centre[0]).hypot(p[1] - c.centre[1]) < c.radius)
                    .map(|c| c as u16)
            })
            .collect();
        let cover = CoverMap {
            side: SIDE,
            class: vec![Cover::ShortGrass; SIDE * SIDE],
            height: vec![0.1; SIDE * SIDE],
            clearings,
            clearing_of,
            trail_edge_m: vec![10.0; SIDE * SIDE],
            wear: vec![0.0; SIDE * SIDE],
            worn_line: vec![0.0; SIDE * SIDE],
        };
        (net, cover)
    }

    /// Drives `n` routes of profile `p` from trail point `index` (x = 10 + index) towards the
    /// junction at x = 150, on the centre line.
    fn drive_many(p: &DriverProfile, n: usize, clearing: bool, index: usize) -> Vec<Route> {
        drive_on_line(p, n, clearing, index, 0.0)
    }

    /// [`drive_many`] holding `line`.
    fn drive_on_line(p: &DriverProfile, n: usize, clearing: bool, index: usize, line: f64) -> Vec<Route> {
        drive_with(&GeneratorConfig::default(), p, n, clearing, index, line)
    }

    /// [`drive_on_line`] under the settings `c`.
    fn drive_with(
        c: &GeneratorConfig,
        p: &DriverProfile,
        n: usize,
        clearing: bool,
        index: usize,
        line: f64,
    ) -> Vec<Route> {
        let (net, cover) = t_junction(clearing);
        let blocked = vec![false; SIDE * SIDE];
        let tracks = crossings::tracks(&mut stream(1, "test-tracks", 0), &net, &cover, &blocked, &c.driving, &c.cover);
        let ground = Ground { net: &net, tracks: &tracks, lines: &[] };
        let bicycle = Bicycle::new(&c.vehicle);
        let start = Start { trail: 0, index, dir: 1 };
        let profiles = [p.clone()];
        let driver = Driver { profile: 0, line, follows_worn_line: false };
        (0..n)
            .map(|k| {
                drive(&mut stream(1, "test-route", k as u64), &ground, &bicycle, &c.driving, &profiles, driver, start)
            })
            .collect()
    }

    fn profile(name: &str) -> DriverProfile {
        DriverProfile::defaults().into_iter().find(|p| p.name == name).unwrap()
    }

    fn turn_rate(routes: &[Route]) -> f64 {
        let turned = routes.iter().filter(|r| r.junctions[0].angle().abs() > 1.0).count();
        turned as f64 / routes.len() as f64
    }

    #[test]
    fn slow_drivers_turn_and_fast_drivers_keep_straight_at_the_same_junction() {
        let slow = drive_many(&profile("explorer"), 200, false, 80);
        let fast = drive_many(&profile("racer"), 200, false, 80);
        assert!(slow.iter().chain(&fast).all(|r| r.junctions.len() == 1 && r.junctions[0].options.len() == 2));
        let (ps, pf) = (turn_rate(&slow), turn_rate(&fast));
        assert!(ps >= 0.5, "slow drivers turned {ps}");
        assert!(pf <= 0.1, "fast drivers turned {pf}");
        // The mechanism: braking for the right-angle branch and speeding up again costs a
        // racer, who minds the time (`hurry`), several units of utility and an explorer next
        // to nothing.
        let c = GeneratorConfig::default();
        let loss = |r: &Route, p: &DriverProfile| {
            let j = &r.junctions[0];
            let u = j.options.iter().find(|o| o.angle.abs() > 1.0).unwrap().turn_speed;
            let v = j.decision_speed;
            p.hurry * (v - u).max(0.0).powi(2) / (2.0 * v) * (1.0 / c.driving.comfort_brake + 1.0 / c.vehicle.max_accel)
        };
        assert!(fast.iter().all(|r| loss(r, &profile("racer")) > 3.0), "racers lose little");
        assert!(slow.iter().all(|r| loss(r, &profile("explorer")) < 0.1), "explorers lose much");
    }

    #[test]
    fn routes_respect_the_limits_track_the_trail_and_slow_for_the_turn() {
        let b = Bicycle::new(&VehicleConfig::default());
        let mut eager = profile("brisk");
        eager.turn_preference = 50.0;
        for r in drive_many(&eager, 20, false, 80) {
            assert!(r.junctions[0].angle().abs() > 1.0, "an eager driver turns");
            for w in r.ticks.windows(2) {
                let (a, n) = (w[0].state, w[1].state);
                let accel = (n.v - a.v) / b.dt;
                assert!(accel <= b.max_accel + 1e-9 && accel >= -b.max_brake - 1e-9);
                assert!((n.delta - a.delta).abs() <= b.max_steer_rate * b.dt + 1e-9);
                assert!(n.v * n.v * n.delta.tan().abs() / b.wheelbase <= b.max_lat_accel + 1e-6);
            }
            // Never more than a couple of metres from the trail centre lines.
            for t in &r.ticks {
                let d = (t.state.y - 100.0).abs().min((t.state.x - 150.0).abs());
                assert!(d < 2.5, "{d} m off the trail at t = {}", t.t);
            }
            let min_v = r.ticks.iter().map(|t| t.state.v).fold(f64::MAX, f64::min);
            let turn_speed = r.junctions[0].options[r.junctions[0].chosen].turn_speed;
            assert!(min_v < 0.8 * r.cruise_speed && min_v < turn_speed + 0.5, "min {min_v} vs turn {turn_speed}");
            let end = r.ticks.last().unwrap().state;
            assert!(end.y > 130.0, "the route continues along the branch");
        }
    }

    #[test]
    fn a_junction_turn_speed_slows_turning_drivers_only() {
        let mut c = GeneratorConfig::default();
        c.driving.junction_turn_speed_mps = Some(1.5);
        let mut eager = profile("brisk");
        eager.turn_preference = 50.0;
        for r in drive_with(&c, &eager, 10, false, 80, 0.0) {
            let j = &r.junctions[0];
            assert!(j.angle().abs() > 1.0, "an eager driver turns");
            assert_eq!(j.options[j.chosen].turn_speed, 1.5, "the turning branch is taken at the set speed");
            let min_v = r.ticks.iter().map(|t| t.state.v).fold(f64::MAX, f64::min);
            assert!(min_v < 1.5 + 0.3, "slowed to {min_v} m/s only");
        }
        // A driver who keeps straight through the same junction is not slowed.
        let mut straight = profile("brisk");
        straight.turn_preference = -50.0;
        for r in drive_with(&c, &straight, 10, false, 80, 0.0) {
            assert!(r.junctions[0].angle().abs() < 1.0, "keeps straight");
            let past_start = r.ticks.iter().filter(|t| t.t > 5.0).map(|t| t.state.v).fold(f64::MAX, f64::min);
            assert!(past_start > 0.8 * r.cruise_speed, "slowed to {past_start} m/s going straight");
        }
    }

    #[test]
    fn drivers_hold_their_line_across_the_trail() {
        let mut p = profile("steady");
        p.lane_wander = 0.0;
        // Trail 0 runs along +x at y = 100, 4 m wide: left of its centre line is +y, and the
        // room beside the vehicle is its half width less the margin.
        let room = 2.0 - GeneratorConfig::default().driving.lane_margin_m;
        for line in [0.6, 0.0, -0.3] {
            for r in drive_on_line(&p, 3, false, 0, line) {
                let straight: Vec<f64> =
                    r.ticks.iter().filter(|t| (40.0..120.0).contains(&t.state.x)).map(|t| t.state.y - 100.0).collect();
                assert!(straight.len() > 50);
                for y in straight {
                    assert!((y - line * room).abs() < 0.2, "line {line}: {y} m from the centre line");
                }
            }
        }
    }

    #[test]
    fn clearing_arcs_keep_a_bounded_nearly_constant_curvature() {
        let mut p = profile("steady");
        p.leave_trail_prob = 1.0;
        let c = GeneratorConfig::default();
        let mut arcs = 0;
        for r in drive_many(&p, 20, true, 0) {
            let on_arc: Vec<&Tick> = r.ticks.iter().filter(|t| r.path[t.progress].mode == Mode::Arc).collect();
            if on_arc.len() < 40 {
                continue;
            }
            arcs += 1;
            let v_arc = r.cruise_speed * p.offtrail_speed_factor;
            let kmax = c.driving.arc_max_curvature.min(p.comfort_lat_accel / (v_arc * v_arc));
            // Curvature driven, from the steering angle, once settled on the arc.
            let kappas: Vec<f64> = on_arc[20..].iter().map(|t| t.state.delta.tan() / c.vehicle.wheelbase_m).collect();
            assert!(kappas.iter().all(|k| k.abs() <= 1.2 * kmax + 1e-3), "{kappas:?} vs {kmax}");
            let spread =
                kappas.iter().fold(f64::MIN, |a, &b| a.max(b)) - kappas.iter().fold(f64::MAX, |a, &b| a.min(b));
            assert!(spread < 0.5 * kmax + 0.01, "curvature varies by {spread}");
        }
        assert!(arcs >= 10, "only {arcs} routes left the trail");
    }

    #[test]
    fn clearing_crossings_end_on_an_exit_and_continue_along_its_trail() {
        let mut p = profile("steady");
        p.leave_trail_prob = 1.0;
        let (net, _) = t_junction(true);
        let inside = |q: [f64; 2]| (q[0] - 60.0).hypot(q[1] - 100.0) < 40.0;
        // The exits ahead of a vehicle entering along trail 0: where trail 0 and trail 2 leave.
        let exits = [[100.0, 100.0], [60.0 + 40.0 * 0.5, 100.0 + 40.0 * 0.75f64.sqrt()]];
        let mut taken = [0; 2];
        for r in drive_many(&p, 40, true, 0) {
            let last_arc = r.path.iter().rposition(|q| q.mode == Mode::Arc).expect("every route leaves the trail");
            let first_arc = r.path.iter().position(|q| q.mode == Mode::Arc).unwrap();
            assert!(r.path[first_arc..=last_arc].iter().all(|q| q.mode == Mode::Arc), "one crossing per clearing");
            let end = r.path[last_arc].pos;
            let dist = |e: [f64; 2]| (e[0] - end[0]).hypot(e[1] - end[1]);
            let k = if dist(exits[0]) <= dist(exits[1]) { 0 } else { 1 };
            let gap = dist(exits[k]);
            assert!(gap < 2.5, "the crossing ends {gap} m from the nearest exit");
            taken[k] += 1;
            // After the exit the route follows that exit's trail out of the clearing.
            let after = &r.path[last_arc + 1..];
            assert!(after.len() > 20 && after.iter().all(|q| q.mode == Mode::Trail));
            let far = after[20].pos;
            let on = |t: &Trail| t.points.iter().any(|q| (q[0] - far[0]).hypot(q[1] - far[1]) < 2.5);
            assert!(!inside(far) && on(&net.trails[if k == 0 { 0 } else { 2 }]), "{far:?} after exit {k}");
        }
        assert!(taken.iter().all(|&n| n >= 5), "exits taken {taken:?}");
    }
}
