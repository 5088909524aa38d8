//! Crossings of clearings: where a trail leaves a clearing (its *exits*), the *tracks* from
//! where a trail enters a clearing to its exits, and the wear that earlier traffic left along
//! them.
//!
//! **Tracks.** A driver decides whether to cross a clearing at its *entry*: the first point of
//! a trail, in either direction, [`DrivingConfig::clearing_entry_depth_m`] inside it, or the
//! first point after a junction there (where a vehicle may have joined the trail). From the
//! entry, heading along the trail, a track leads to every exit that one arc reaches turning by
//! at most [`DrivingConfig::max_turn_deg`] (twice the exit's bearing, the bound on a
//! junction's branches) with curvature at most [`DrivingConfig::arc_max_curvature`] (the
//! largest any driver allows; a driver takes only the tracks within its own comfortable
//! curvature, see `driver`). The arc is the circle tangent to the heading through the exit —
//! pure pursuit's curvature `2 sin α / d`, α the exit's bearing and d its distance — re-aimed at
//! every step of [`STEP_M`]; it ends early within [`DrivingConfig::arc_clearance_m`] of an
//! obstacle or the scene edge, or after [`DrivingConfig::arc_max_length_m`].
//!
//! **Wear.** Vehicles that crossed a clearing before flattened and wore the grass or dirt along
//! these tracks, so a clearing that is driven across shows faint tracks from where the trails
//! enter it to where they leave: the map, not only the vehicle's curvature, tells a forecaster
//! where a crossing goes. Each track carries a wear drawn from [`CoverConfig::worn_track_wear`]
//! (how much traffic it had) over [`CoverConfig::worn_track_width_m`], falling off
//! quadratically from its centre line ([`wear`]); the cover uses it to press vegetation down,
//! the sensor to move the surface towards the trail's colour and smoothness, the cost map
//! towards the trail's cost. The tracks are the world's, laid before any route is driven, so a
//! sample's own future leaves no trace in its map (that would leak the answer into the input).

use super::config::{CoverConfig, DrivingConfig};
use super::cover::{raise_near, Cover, CoverMap};
use super::draw;
use super::trails::{TrailNetwork, STEP_M};
use super::wrap_angle;
use crate::rng::ChaCha8Rng;

/// Where a trail leaves a clearing: point `index` of `trail` lies inside, the next one in
/// direction `dir` outside.
#[derive(Clone, Copy, Debug)]
pub struct Exit {
    /// Trail index.
    pub trail: usize,
    /// Point index (inside the clearing).
    pub index: usize,
    /// Direction along the trail out of the clearing (±1).
    pub dir: i64,
    /// The point, m.
    pub pos: [f64; 2],
}

/// Bearing of `target` seen from `pos` relative to `heading`, rad in (−π, π].
pub fn bearing(pos: [f64; 2], heading: f64, target: [f64; 2]) -> f64 {
    wrap_angle((target[1] - pos[1]).atan2(target[0] - pos[0]) - heading)
}

/// Curvature of the circle tangent to `heading` at `pos` that passes through `target`, 1/m:
/// pure pursuit's `2 sin α / d`.
pub fn pursuit_curvature(pos: [f64; 2], heading: f64, target: [f64; 2]) -> f64 {
    let d = (target[0] - pos[0]).hypot(target[1] - pos[1]);
    2.0 * bearing(pos, heading, target).sin() / d.max(STEP_M)
}

/// Every exit of clearing `c` with at least `min_branch_length_m` of trail beyond it.
fn exits(net: &TrailNetwork, cover: &CoverMap, c: usize, min_branch_length_m: f64) -> Vec<Exit> {
    let mut out = Vec::new();
    for (trail, t) in net.trails.iter().enumerate() {
        for (index, &pos) in t.points.iter().enumerate() {
            if cover.clearing_at(pos) != Some(c) {
                continue;
            }
            for dir in [1i64, -1] {
                let next = index as i64 + dir;
                let outside = next >= 0
                    && (next as usize) < t.points.len()
                    && cover.clearing_at(t.points[next as usize]) != Some(c);
                if outside && net.remaining_m(trail, index, dir) >= min_branch_length_m {
                    out.push(Exit { trail, index, dir, pos });
                }
            }
        }
    }
    out
}

/// A track across a clearing, from the entry (point `entry` of `trail`, driven in direction
/// `dir`) towards `exit`.
#[derive(Clone, Debug)]
pub struct Track {
    /// The clearing.
    pub clearing: usize,
    /// The entry's trail.
    pub trail: usize,
    /// The entry's point index.
    pub entry: usize,
    /// Direction of travel along the trail at the entry (±1).
    pub dir: i64,
    /// Where the track meets the trail again.
    pub exit: Exit,
    /// |Curvature| of the arc at the entry, 1/m.
    pub curvature: f64,
    /// The arc's points after the entry, one per [`STEP_M`].
    pub points: Vec<[f64; 2]>,
    /// Whether the points end at the exit (else the arc was cut short by an obstacle, the
    /// scene edge or the length limit).
    pub reaches_exit: bool,
    /// Wear at the centre line (0–1).
    pub wear: f64,
}

/// One step of [`STEP_M`] along the arc towards `target`: the new position and heading.
fn arc_step(pos: [f64; 2], heading: f64, target: [f64; 2], kappa_max: f64) -> ([f64; 2], f64) {
    let kappa = pursuit_curvature(pos, heading, target).clamp(-kappa_max, kappa_max);
    let heading = heading + kappa * STEP_M;
    ([pos[0] + STEP_M * heading.cos(), pos[1] + STEP_M * heading.sin()], heading)
}

/// Whether an arc may pass `p`: inside the scene by `clearance` and off the cells `blocked`
/// marks (within the arc clearance of an obstacle).
fn arc_free(side: usize, blocked: &[bool], p: [f64; 2], clearance: f64) -> bool {
    let s = side as f64;
    if p[0] < clearance || p[1] < clearance || p[0] >= s - clearance || p[1] >= s - clearance {
        return false;
    }
    !blocked[p[0] as usize * side + p[1] as usize]
}

/// Every track across `cover`'s clearings (see the module documentation), ordered by trail,
/// direction and entry; `blocked` marks the cells within the arc clearance of an obstacle.
pub fn tracks(
    rng: &mut ChaCha8Rng,
    net: &TrailNetwork,
    cover: &CoverMap,
    blocked: &[bool],
    driving: &DrivingConfig,
    config: &CoverConfig,
) -> Vec<Track> {
    let exits: Vec<Vec<Exit>> =
        (0..cover.clearings.len()).map(|c| exits(net, cover, c, driving.min_branch_length_m)).collect();
    let max_turn = driving.max_turn_deg.to_radians();
    let kappa_max = driving.arc_max_curvature;
    // A vehicle can also join a trail inside a clearing, at a junction.
    let joins: std::collections::HashSet<(usize, usize)> =
        net.junctions.iter().flat_map(|j| j.members.iter().map(|m| (m.trail, m.index))).collect();
    let mut out = Vec::new();
    for (trail, t) in net.trails.iter().enumerate() {
        for dir in [1i64, -1] {
            let order: Vec<usize> =
                if dir > 0 { (0..t.points.len()).collect() } else { (0..t.points.len()).rev().collect() };
            let mut deep_before = None;
            for entry in order {
                let p = t.points[entry];
                let deep =
                    cover.clearing_at(p).filter(|&c| cover.clearing_depth(c, p) >= driving.clearing_entry_depth_m);
                let joined = entry.checked_add_signed(-dir as isize).is_some_and(|j| joins.contains(&(trail, j)));
                if let Some(clearing) = deep.filter(|&c| deep_before != Some(c) || joined) {
                    let heading = net.heading_at(trail, entry, dir);
                    for &exit in &exits[clearing] {
                        let curvature = pursuit_curvature(p, heading, exit.pos).abs();
                        if 2.0 * bearing(p, heading, exit.pos).abs() > max_turn || curvature > kappa_max {
                            continue;
                        }
                        let (mut pos, mut heading) = (p, heading);
                        let (mut points, mut reaches_exit) = (Vec::new(), true);
                        while (exit.pos[0] - pos[0]).hypot(exit.pos[1] - pos[1]) > STEP_M {
                            (pos, heading) = arc_step(pos, heading, exit.pos, kappa_max);
                            if points.len() as f64 * STEP_M >= driving.arc_max_length_m
                                || !arc_free(cover.side, blocked, pos, driving.arc_clearance_m)
                            {
                                reaches_exit = false;
                                break;
                            }
                            points.push(pos);
                        }
                        let wear = draw(rng, config.worn_track_wear);
                        out.push(Track { clearing, trail, entry, dir, exit, curvature, points, reaches_exit, wear });
                    }
                }
                deep_before = deep;
            }
        }
    }
    out
}

/// The wear of every cell (0–1, row-major): each track raises it to
/// `wear · (1 − (d / half)²)` within `half` = half of [`CoverConfig::worn_track_width_m`] of
/// its points; trail cells and obstacles stay at 0.
pub fn wear(cover: &CoverMap, tracks: &[Track], config: &CoverConfig) -> Vec<f64> {
    let half = 0.5 * config.worn_track_width_m;
    let mut wear = vec![0.0; cover.class.len()];
    let keep = |k: usize| cover.class[k] != Cover::Trail && !cover.class[k].is_obstacle();
    for track in tracks {
        for &p in &track.points {
            let dist = |c: [f64; 2]| (c[0] - p[0]).hypot(c[1] - p[1]);
            raise_near(&mut wear, cover.side, [p, p], half, track.wear, dist, keep);
        }
    }
    wear
}
