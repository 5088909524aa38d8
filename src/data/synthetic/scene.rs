//! One scene: its world (terrain, trails, cover, features), the routes driven in it, and the
//! samples cut from them.
//!
//! Everything in scene `s` is drawn from streams labelled by purpose and indexed by `s` (and
//! by the route within the scene), so a scene is the same whichever thread builds it and
//! whichever other scenes exist.
//!
//! **Routes.** Each route draws a driver profile (by weight), a start on a trail (trails by
//! length, a point away from the ends, a random direction) and, from a stream of its own, the
//! line its driver holds across the trails, and is driven (see `driver`). Its
//! continuous path is rasterised in scene cells; if it ever enters an obstacle cell or leaves
//! the scene, the route is truncated just before (never observed with the default
//! configuration, but checked; the count is recorded).
//!
//! **Samples.** Candidate times t0 are spaced by [`SamplingConfig::spacing_s`] from the end of
//! the warm-up and the longest past; a candidate is kept if the whole future fits before the
//! route's end, the crop lies inside the scene and the clipped past and future are long
//! enough; at most [`SamplingConfig::max_samples_per_route`] candidates (a random subset)
//! become samples. A sample is labelled by
//!
//! * *situation*: `clearing` when the vehicle is on an arc off the trail at t0; `junction` when
//!   the future passes a junction (the first one counts: its branch, its turn angle, whether
//!   it turned and whether a straight and a turning branch were both on offer); else `trail`;
//! * *trajectory type*: the absolute heading change from t0 to the last future cell, against
//!   [`SamplingConfig::straight_max_deg`] and [`SamplingConfig::small_curve_max_deg`].

use super::config::{GeneratorConfig, SamplingConfig};
use super::cover::CoverMap;
use super::crossings;
use super::driver::{self, Ground, Mode, Route, Start};
use super::raster::{self, Cut, Visit};
use super::sensor::{FeatureMap, TrailSurface};
use super::terrain::Terrain;
use super::trails::{TrailNetwork, STEP_M};
use super::vehicle::Bicycle;
use super::worn_lines;
use super::{draw, draw_log, wrap_angle};
use crate::data::schema::{JunctionLabel, SceneInfo, Situation, TrajectoryType};
use crate::error::{Error, Result};
use crate::rng::{stream, ChaCha8Rng};
use rand::RngExt;

/// A sample before it is written.
#[derive(Clone, Debug)]
pub struct Sample {
    /// Index of the sample within its scene.
    pub index: usize,
    /// Route within the scene.
    pub route: usize,
    /// Driver profile index.
    pub profile: usize,
    /// Speed at t0, m/s.
    pub speed_mps: f64,
    /// Heading at t0, deg in [0, 360) (`atan2(dy, dx)`, x along rows).
    pub heading_deg: f64,
    /// Absolute heading change over the future, deg.
    pub heading_change_deg: f64,
    /// Shape of the future.
    pub trajectory: TrajectoryType,
    /// What the vehicle is doing.
    pub situation: Situation,
    /// The junction ahead, for junction samples.
    pub junction: Option<JunctionLabel>,
    /// Unix time of t0.
    pub t0_unix: f64,
    /// Paths in crop coordinates with unix entry times.
    pub cut: Cut,
    /// `(5, g, g)` features.
    pub feat: Vec<f32>,
    /// `(g, g)` cover class ids.
    pub cover: Vec<f32>,
    /// `(g, g)` traversal costs.
    pub cost: Vec<f32>,
}

/// A scene's world.
pub struct World {
    /// Side, cells.
    pub side: usize,
    /// Ground elevation.
    pub terrain: Terrain,
    /// Trails.
    pub net: TrailNetwork,
    /// Cover.
    pub cover: CoverMap,
    /// Feature channels.
    pub features: FeatureMap,
    /// Cost per cell.
    pub cost: Vec<f64>,
    /// The tracks across clearings.
    pub tracks: Vec<crossings::Track>,
    /// Each trail's worn line (see `worn_lines`).
    pub lines: Vec<f64>,
}

/// A scene with its routes and samples.
pub struct SceneRun {
    /// The world.
    pub world: World,
    /// The routes driven (all of them, including those that gave no sample).
    pub routes: Vec<Route>,
    /// The samples.
    pub samples: Vec<Sample>,
    /// Facts for the manifest (split left empty).
    pub info: SceneInfo,
}

/// The site's dominant trail orientation, rad: one per seed.
pub fn site_orientation(seed: u64) -> f64 {
    stream(seed, "site", 0).random_range(0.0..std::f64::consts::PI)
}

impl World {
    /// Builds scene `scene` of the dataset with seed `seed`.
    pub fn generate(config: &GeneratorConfig, seed: u64, scene: usize) -> World {
        let side = config.scene.size;
        let s = scene as u64;
        let terrain = Terrain::generate(&mut stream(seed, "terrain", s), side, &config.terrain);
        let net =
            TrailNetwork::generate(&mut stream(seed, "trails", s), side as f64, site_orientation(seed), &config.trails);
        let mut cover = CoverMap::generate(&mut stream(seed, "cover", s), side, &net, &config.cover, &config.classes);
        let arc_blocked = cover.near_obstacle(config.driving.arc_clearance_m);
        let tracks = crossings::tracks(
            &mut stream(seed, "tracks", s),
            &net,
            &cover,
            &arc_blocked,
            &config.driving,
            &config.cover,
        );
        cover.wear_down(crossings::wear(&cover, &tracks, &config.cover));
        let lines = worn_lines::lines(&mut stream(seed, "worn-lines", s), &net, &config.driving);
        cover.worn_line = worn_lines::profile(&cover, &net, &lines, &config.driving, &config.sensor);
        // The trail surface has its own stream, so that drawing it moved no other draw.
        let mut rng = stream(seed, "surface", s);
        let roughness = draw_log(&mut rng, config.sensor.trail_roughness);
        let brightness = draw_log(&mut rng, config.sensor.trail_brightness);
        let dirt = draw(&mut rng, config.sensor.trail_dirt);
        let shade = draw(&mut rng, config.sensor.canopy_shade);
        let surface = TrailSurface {
            roughness,
            brightness,
            dirt,
            shade,
            verge_inside: draw(&mut rng, config.sensor.verge_inside),
            worn_line_depth: draw(&mut rng, config.sensor.worn_line_depth_m),
            worn_line_shade: draw(&mut rng, config.sensor.worn_line_shade),
            stains: draw(&mut rng, config.sensor.trail_stains),
        };
        let features = FeatureMap::measure(
            &mut stream(seed, "sensor", s),
            &terrain,
            &cover,
            &config.classes,
            &config.sensor,
            surface,
        );
        let cost = cover.cost(&config.classes);
        World { side, terrain, net, cover, features, cost, tracks, lines }
    }

    /// Whether a scene cell is inside the scene and not an obstacle.
    pub fn enterable(&self, cell: [i64; 2]) -> bool {
        let n = self.side as i64;
        (0..n).contains(&cell[0])
            && (0..n).contains(&cell[1])
            && !self.cover.class[(cell[0] * n + cell[1]) as usize].is_obstacle()
    }

    /// A `(g, g)` crop of a per-cell map.
    pub fn crop_map<T: Copy>(&self, map: &[T], r0: usize, c0: usize, g: usize, f: impl Fn(T) -> f32) -> Vec<f32> {
        (r0..r0 + g).flat_map(|i| (c0..c0 + g).map(move |j| (i, j))).map(|(i, j)| f(map[i * self.side + j])).collect()
    }
}

/// Picks a profile by weight.
fn pick_profile(rng: &mut ChaCha8Rng, config: &GeneratorConfig) -> usize {
    let total: f64 = config.drivers.iter().map(|p| p.weight).sum();
    let mut u = rng.random_range(0.0..total);
    for (k, p) in config.drivers.iter().enumerate() {
        if u < p.weight {
            return k;
        }
        u -= p.weight;
    }
    config.drivers.len() - 1
}

/// Picks a start on a trail (trails by length), at least `margin` points from the trail's
/// ends and from any junction on it, so that no decision is due before the driver can see it.
fn pick_start(rng: &mut ChaCha8Rng, net: &TrailNetwork, margin: usize) -> Option<Start> {
    let ok = |trail: usize, index: usize| net.on_trail[trail].iter().all(|&(k, _)| k.abs_diff(index) >= margin);
    let usable: Vec<(usize, usize)> = net
        .trails
        .iter()
        .enumerate()
        .filter(|(_, t)| t.points.len() > 2 * margin + 1)
        .map(|(k, t)| (k, t.points.len() - 2 * margin))
        .collect();
    let total: usize = usable.iter().map(|u| u.1).sum();
    for _ in 0..START_ATTEMPTS {
        if total == 0 {
            return None;
        }
        let mut u = rng.random_range(0..total);
        for &(trail, n) in &usable {
            if u < n {
                let dir = if rng.random_bool(0.5) { 1 } else { -1 };
                let index = margin + u;
                if ok(trail, index) {
                    return Some(Start { trail, index, dir });
                }
                break;
            }
            u -= n;
        }
    }
    None
}

/// Draws per route start before giving up.
const START_ATTEMPTS: usize = 100;

/// The trajectory type for a heading change of `deg`, by the configured thresholds.
fn trajectory_type(deg: f64, s: &SamplingConfig) -> TrajectoryType {
    TrajectoryType::of_heading_change(deg, s.straight_max_deg, s.small_curve_max_deg)
}

/// Builds scene `scene`, drives routes until its quota of samples is met.
pub fn run(config: &GeneratorConfig, seed: u64, scene: usize) -> Result<SceneRun> {
    let world = World::generate(config, seed, scene);
    let quota = config.scene_quota(scene);
    let bicycle = Bicycle::new(&config.vehicle);
    let ground = Ground { net: &world.net, tracks: &world.tracks, lines: &world.lines };
    let m = &config.sampling;
    let g = config.grid;
    let half = (g / 2) as i64;
    let start_margin = (config.driving.plan_horizon_m / STEP_M).ceil() as usize;
    let mut routes = Vec::new();
    let mut samples = Vec::new();
    let mut truncated = 0;
    for r in 0..config.driving.max_routes_per_scene {
        if samples.len() >= quota {
            break;
        }
        let id = ((scene as u64) << 32) | r as u64;
        let mut rng = stream(seed, "route", id);
        let profile = pick_profile(&mut rng, config);
        let Some(start) = pick_start(&mut rng, &world.net, start_margin) else {
            break;
        };
        // The line has its own stream: drawing it leaves every other draw of the route as it was.
        let mut line_rng = stream(seed, "line", id);
        let line = draw(&mut line_rng, config.driving.lane_line);
        let follows_worn_line = line_rng.random_bool(config.driving.worn_line_follow);
        let driver = driver::Driver { profile, line, follows_worn_line };
        let route = driver::drive(&mut rng, &ground, &bicycle, &config.driving, &config.drivers, driver, start);
        let times: Vec<f64> = route.ticks.iter().map(|t| t.t).collect();
        let points: Vec<[f64; 2]> = route.ticks.iter().map(|t| [t.state.x, t.state.y]).collect();
        let visits = raster::rasterize(&times, &points);
        // The route ends where it would enter an obstacle or leave the scene.
        let t_end = match visits.iter().find(|v| !world.enterable(v.cell)) {
            Some(v) => {
                truncated += 1;
                v.t
            }
            None => times.last().copied().unwrap_or(0.0),
        };
        let dt = bicycle.dt;
        let mut candidates = Vec::new();
        let mut t0 = m.warmup_s + m.past_s[1];
        while t0 + m.future_s < t_end {
            let k = (t0 / dt).round() as usize;
            let past_s = draw(&mut rng, m.past_s);
            if let Some(c) = raster::cut(&visits, times[k], past_s, m.future_s, g, m.max_future_cells) {
                let inside = c.centre.iter().all(|&x| x - half >= 0 && x + half <= world.side as i64);
                let whole = !(m.whole_paths && c.cropped);
                if inside && whole && c.future.len() >= m.min_future_cells && c.past.len() >= m.min_past_cells {
                    candidates.push((k, c));
                }
            }
            t0 += draw(&mut rng, m.spacing_s);
        }
        // A random subset, in time order.
        while candidates.len() > m.max_samples_per_route {
            let drop = rng.random_range(0..candidates.len());
            candidates.remove(drop);
        }
        for (k, c) in candidates {
            if samples.len() >= quota {
                break;
            }
            let base = config.scene.time_base_unix
                + scene as f64 * config.scene.scene_time_offset_s
                + r as f64 * config.scene.route_time_offset_s;
            samples.push(label(config, &world, &route, r, samples.len(), k, c, base));
        }
        routes.push(route);
    }
    if samples.len() < quota {
        return Err(Error::invalid(
            format!("scene {scene}"),
            format!(
                "only {} of {quota} samples after {} routes (driving.max_routes_per_scene); \
                 the scene or sampling configuration leaves too few valid samples",
                samples.len(),
                routes.len()
            ),
        ));
    }
    let info = SceneInfo {
        scene,
        split: String::new(),
        base_elevation_m: world.terrain.base_m,
        orientations_deg: world.net.orientations.map(f64::to_degrees),
        trails: world.net.trails.len(),
        junctions: world.net.junctions.len(),
        clearings: world.cover.clearings.len(),
        brightness: world.features.lighting.brightness,
        colour_temperature: world.features.lighting.temperature,
        trail_roughness: world.features.surface.roughness,
        trail_brightness: world.features.surface.brightness,
        trail_dirt: world.features.surface.dirt,
        canopy_shade: world.features.surface.shade,
        verge_inside: world.features.surface.verge_inside,
        worn_line_depth_m: world.features.surface.worn_line_depth,
        worn_line_shade: world.features.surface.worn_line_shade,
        trail_stains: world.features.surface.stains,
        routes: routes.len(),
        truncated_routes: truncated,
        samples: samples.len(),
    };
    Ok(SceneRun { world, routes, samples, info })
}

/// Labels and crops one sample at tick `k` of `route`.
#[allow(clippy::too_many_arguments)]
fn label(
    config: &GeneratorConfig,
    world: &World,
    route: &Route,
    r: usize,
    index: usize,
    k: usize,
    c: Cut,
    base_unix: f64,
) -> Sample {
    let dt = 1.0 / config.vehicle.rate_hz;
    let tick = route.ticks[k];
    let last_t = c.future.last().map_or(tick.t, |v| v.t.max(tick.t));
    let k_last = ((last_t / dt).round() as usize).min(route.ticks.len() - 1);
    let heading_change_deg = (route.ticks[k_last].state.theta - tick.state.theta).abs().to_degrees();
    let turn = |angle: f64| config.driving.is_turn(angle);
    let pass_tick = |path_index: usize| route.ticks.iter().position(|t| t.progress >= path_index);
    let junction = route
        .junctions
        .iter()
        .find(|j| pass_tick(j.path_index).is_some_and(|p| p > k && route.ticks[p].t <= last_t))
        .map(|j| JunctionLabel {
            turned: turn(j.angle()),
            turn_angle_deg: j.angle().to_degrees(),
            straight_available: j.options.iter().any(|o| !turn(o.angle)),
            turn_available: j.options.iter().any(|o| turn(o.angle)),
            options_deg: j.options.iter().map(|o| o.angle.to_degrees()).collect(),
            decision_speed_mps: j.decision_speed,
        });
    let situation = if route.mode_at(k) == Mode::Arc {
        Situation::Clearing
    } else if junction.is_some() {
        Situation::Junction
    } else {
        Situation::Trail
    };
    let g = config.grid;
    let half = (g / 2) as i64;
    let (r0, c0) = ((c.centre[0] - half) as usize, (c.centre[1] - half) as usize);
    let to_unix = |v: &Visit| Visit { cell: v.cell, t: base_unix + v.t };
    let cut = Cut {
        past: c.past.iter().map(to_unix).collect(),
        future: c.future.iter().map(to_unix).collect(),
        centre: c.centre,
        cropped: c.cropped,
    };
    Sample {
        index,
        route: r,
        profile: route.profile,
        speed_mps: tick.state.v,
        heading_deg: wrap_angle(tick.state.theta).to_degrees().rem_euclid(360.0),
        heading_change_deg,
        trajectory: trajectory_type(heading_change_deg, &config.sampling),
        situation,
        junction: if situation == Situation::Junction { junction } else { None },
        t0_unix: base_unix + tick.t,
        cut,
        feat: world.features.crop(r0, c0, g),
        cover: world.crop_map(&world.cover.class, r0, c0, g, |c| c as u8 as f32),
        cost: world.crop_map(&world.cost, r0, c0, g, |c| c as f32),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::synthetic::cover::Cover;

    fn scene(seed: u64) -> SceneRun {
        run(&GeneratorConfig::default(), seed, 1).unwrap()
    }

    #[test]
    fn the_same_seed_gives_the_same_scene_and_another_seed_another() {
        let (a, b, c) = (scene(3), scene(3), scene(4));
        assert_eq!(a.samples.len(), GeneratorConfig::default().scene_quota(1));
        for (x, y) in a.samples.iter().zip(&b.samples) {
            assert_eq!(x.feat, y.feat);
            assert_eq!(x.cut, y.cut);
            assert_eq!(x.cover, y.cover);
        }
        assert_ne!(a.samples[0].feat, c.samples[0].feat);
        assert_ne!(a.world.terrain.base_m, c.world.terrain.base_m);
    }

    #[test]
    fn samples_are_labelled_by_what_happens() {
        let config = GeneratorConfig::default();
        let run = scene(5);
        let g = config.grid as i64;
        for s in &run.samples {
            assert_eq!(s.cut.future[0].cell, [g / 2, g / 2]);
            assert_eq!(s.trajectory, trajectory_type(s.heading_change_deg, &config.sampling));
            assert_eq!(s.junction.is_some(), s.situation == Situation::Junction);
            if let Some(j) = &s.junction {
                assert_eq!(j.turned, j.turn_angle_deg.abs() >= config.driving.turn_threshold_deg);
                assert!(j.options_deg.contains(&j.turn_angle_deg));
            }
            assert!(s.t0_unix >= s.cut.future[0].t && s.cut.future[0].t > config.scene.time_base_unix);
            assert!((0.0..360.0).contains(&s.heading_deg));
            assert_eq!(s.feat.len(), 5 * (g * g) as usize);
            // The cost map follows the cover map (worn tracks lie between their class's cost
            // and the trail's).
            let trail = Cover::Trail.params(&config.classes).cost as f32;
            for (&cl, &cost) in s.cover.iter().zip(&s.cost) {
                let own = Cover::from_id(cl as usize).unwrap().params(&config.classes).cost as f32;
                assert!(cost == own || (trail.min(own) <= cost && cost <= trail.max(own)), "{cost} vs {own}");
            }
        }
        assert!(run.routes.len() >= run.samples.len().div_ceil(config.sampling.max_samples_per_route));
    }

    /// Earlier traffic wore tracks where drivers cross clearings: the vehicle, on an arc, drives
    /// over worn ground (or the trail it is leaving) almost everywhere — near the track's
    /// middle, not at its faint edge: the wear under it is most of the wear within 3 cells —
    /// and the tracks cover a small share of the clearings' area.
    #[test]
    fn clearing_crossings_drive_on_worn_tracks() {
        let config = GeneratorConfig::default();
        let (mut on, mut arc, mut worn, mut clearing) = (0usize, 0usize, 0usize, 0usize);
        let mut relative = Vec::new();
        for seed in 0..4 {
            let run = run(&config, seed, 0).unwrap();
            let side = run.world.side;
            let cover = &run.world.cover;
            worn += cover.wear.iter().zip(&cover.clearing_of).filter(|(&w, c)| w > 0.0 && c.is_some()).count();
            clearing += cover.clearing_of.iter().filter(|c| c.is_some()).count();
            for r in &run.routes {
                for t in &r.ticks {
                    if r.path[t.progress].mode == Mode::Arc {
                        arc += 1;
                        let (x, y) = (t.state.x as usize, t.state.y as usize);
                        let k = x * side + y;
                        // Tracks start on the trail (which wear does not mark).
                        on += usize::from(cover.wear[k] > 0.0 || cover.class[k] == Cover::Trail);
                        if cover.class[k] != Cover::Trail {
                            let near = |v: usize| v.saturating_sub(3)..=(v + 3).min(side - 1);
                            let most = near(x).flat_map(|i| near(y).map(move |j| i * side + j)).map(|j| cover.wear[j]);
                            relative.push(cover.wear[k] / most.fold(f64::MIN_POSITIVE, f64::max));
                        }
                    }
                }
            }
        }
        let (share, area) = (on as f64 / arc as f64, worn as f64 / clearing as f64);
        relative.sort_by(f64::total_cmp);
        let median = relative[relative.len() / 2];
        eprintln!(
            "{arc} ticks on arcs, {share:.3} on worn ground or trail, median wear {median:.2} of the most nearby; \
             tracks cover {area:.3} of the clearings"
        );
        assert!(arc > 100 && share > 0.9, "{share}");
        assert!(median > 0.7, "{median}");
        assert!(area < 0.5, "{area}");
    }

    /// Drivers who follow the worn line (`driving.worn_line_follow`) drive on it: the worn
    /// line's profile under the vehicle on trails is higher than under drivers who hold lines of
    /// their own, and the line itself is the world's, the same whoever drives.
    #[test]
    fn followers_drive_in_the_worn_line() {
        let mean_under = |follow: f64| {
            let mut config = GeneratorConfig::default();
            config.driving.worn_line_follow = follow;
            let (mut sum, mut n) = (0.0, 0usize);
            let mut profiles = Vec::new();
            for seed in 0..3 {
                let run = run(&config, seed, 0).unwrap();
                let (side, cover) = (run.world.side, &run.world.cover);
                for r in &run.routes {
                    for t in r.ticks.iter().filter(|t| r.path[t.progress].mode == Mode::Trail) {
                        let (x, y) = (t.state.x as usize, t.state.y as usize);
                        if cover.class[x * side + y] == Cover::Trail {
                            sum += cover.worn_line[x * side + y];
                            n += 1;
                        }
                    }
                }
                profiles.push(cover.worn_line.clone());
            }
            (sum / n as f64, profiles)
        };
        let ((own, own_lines), (follow, follow_lines)) = (mean_under(0.0), mean_under(1.0));
        eprintln!("worn line under the vehicle on trails: own lines {own:.3}, followers {follow:.3}");
        assert_eq!(own_lines, follow_lines);
        assert!(follow > 0.5 && follow > own + 0.2, "followers {follow}, own lines {own}");
    }
}
