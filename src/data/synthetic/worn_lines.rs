//! Worn lines: the line that earlier traffic wore along each trail.
//!
//! Vehicles on a track drive in each other's wheel tracks, so a trail wider than one vehicle
//! carries a worn line of its own: packed lower than the loose ground beside it and darker
//! (compacted, damper soil), not necessarily down the middle. Each trail's line is drawn once
//! per trail from [`DrivingConfig::lane_line`] (the same distribution as a driver's own line:
//! a share of the room the trail leaves beside a vehicle, half its width less
//! [`DrivingConfig::lane_margin_m`]), on the side of the trail's own direction of points, so
//! that drivers in either direction share it. [`profile`] rasterises it over
//! [`SensorConfig::worn_line_width_m`] (one vehicle's track), falling off quadratically from
//! its centre as the clearings' worn tracks do (`crossings`); the sensor lowers the max height
//! by the scene's [`SensorConfig::worn_line_depth_m`] and darkens the colour by its
//! [`SensorConfig::worn_line_shade`] in proportion, and a share
//! [`DrivingConfig::worn_line_follow`] of routes hold the line instead of one of their own
//! (`driver`). The lines are the world's, laid before any route is driven, so a sample's own
//! future leaves no trace in its map: a forecaster can learn that drivers keep to a worn
//! line, not read the answer off it.
//!
//! Both real samples' paths run below the luminance band's median height and darker than a
//! quarter to a third of its cells, where the benchmark's ran on its brighter part
//! (`kinirl dataset-stats --compare-real`, "path's height minus the band's median height" and
//! "share of the band's cells brighter than the path") — the evidence for this option, whose
//! ranges are a rut's (centimetres to a couple of decimetres, a darkening of tens of per cent),
//! not fitted to those samples.

use super::config::{DrivingConfig, SensorConfig};
use super::cover::{raise_near, segment_distance, CoverMap};
use super::draw;
use super::trails::TrailNetwork;
use crate::rng::ChaCha8Rng;

/// Each trail's worn line, as a share of the room beside a vehicle (positive: left of the
/// trail's direction from its first point to its last), drawn from `config.lane_line`.
pub fn lines(rng: &mut ChaCha8Rng, net: &TrailNetwork, config: &DrivingConfig) -> Vec<f64> {
    net.trails.iter().map(|_| draw(rng, config.lane_line)).collect()
}

/// The point of trail `trail`'s point `index` moved across the trail by `line` × the room beside
/// a vehicle (`margin` inside the edge) plus `extra` m, to the left of direction `dir` (±1): a
/// driver's line (with its wander as `extra`) and a worn line are placed by this one rule.
pub fn across(
    net: &TrailNetwork,
    trail: usize,
    index: usize,
    dir: i64,
    line: f64,
    margin: f64,
    extra: f64,
) -> [f64; 2] {
    let t = &net.trails[trail];
    let h = net.heading_at(trail, index, dir);
    let offset = line * (0.5 * t.widths[index] - margin).max(0.0) + extra;
    let p = t.points[index];
    [p[0] - offset * h.sin(), p[1] + offset * h.cos()]
}

/// Per cell (row-major), how much of a worn line covers it: `1 − (d / half)²` within `half` =
/// half of `sensor.worn_line_width_m` of a line's centre, the largest over the lines, on trail
/// cells only (0 elsewhere).
pub fn profile(
    cover: &CoverMap,
    net: &TrailNetwork,
    lines: &[f64],
    driving: &DrivingConfig,
    sensor: &SensorConfig,
) -> Vec<f64> {
    let side = cover.side;
    let mut out = vec![0.0; side * side];
    let half = 0.5 * sensor.worn_line_width_m;
    for (t, &line) in lines.iter().enumerate() {
        let centre: Vec<[f64; 2]> =
            (0..net.trails[t].points.len()).map(|k| across(net, t, k, 1, line, driving.lane_margin_m, 0.0)).collect();
        for w in centre.windows(2) {
            let bbox = [[w[0][0].min(w[1][0]), w[0][1].min(w[1][1])], [w[0][0].max(w[1][0]), w[0][1].max(w[1][1])]];
            let dist = |c: [f64; 2]| segment_distance(c, w[0], w[1]);
            raise_near(&mut out, side, bbox, half, 1.0, dist, |k| cover.trail_edge_m[k] <= 0.0);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::synthetic::config::GeneratorConfig;
    use crate::data::synthetic::scene::World;

    /// The worn line lies on the trail, at the drawn share of the room from the centre line,
    /// and nowhere else; both directions of travel place a line at the same point.
    #[test]
    fn a_worn_line_lies_on_its_trail_at_its_share_of_the_room() {
        let mut c = GeneratorConfig::default();
        c.sensor.worn_line_depth_m = [0.2, 0.2];
        let world = World::generate(&c, 3, 0);
        let (net, cover) = (&world.net, &world.cover);
        assert_eq!(world.lines.len(), net.trails.len());
        assert!(world.lines.iter().all(|l| (c.driving.lane_line[0]..=c.driving.lane_line[1]).contains(l)));
        let side = cover.side;
        let worn = cover.worn_line.iter().filter(|&&v| v > 0.0).count();
        assert!(worn > 0);
        for (k, &v) in cover.worn_line.iter().enumerate() {
            assert!((0.0..=1.0).contains(&v));
            if v > 0.0 {
                assert!(cover.trail_edge_m[k] <= 0.0, "worn line off the trail at cell {k}");
            }
        }
        // Mid-trail, the line's point is on a fully worn cell's doorstep (within half a cell
        // diagonal of its centre lies a value near 1), and the same point both ways.
        let t = 0;
        let k = net.trails[t].points.len() / 2;
        let p = across(net, t, k, 1, world.lines[t], c.driving.lane_margin_m, 0.0);
        let q = across(net, t, k, -1, -world.lines[t], c.driving.lane_margin_m, 0.0);
        assert!((p[0] - q[0]).abs() < 1e-9 && (p[1] - q[1]).abs() < 1e-9);
        let centre = net.trails[t].points[k];
        let off = (p[0] - centre[0]).hypot(p[1] - centre[1]);
        let room = (0.5 * net.trails[t].widths[k] - c.driving.lane_margin_m).max(0.0);
        assert!((off - world.lines[t].abs() * room).abs() < 1e-9);
        let (i, j) = (p[0].floor() as usize, p[1].floor() as usize);
        if (0..side).contains(&i) && (0..side).contains(&j) && cover.trail_edge_m[i * side + j] <= 0.0 {
            assert!(cover.worn_line[i * side + j] > 0.4, "{}", cover.worn_line[i * side + j]);
        }
    }
}
