//! Ground cover: which class covers each cell, and how tall it stands.
//!
//! The layout is built in layers, each spatially coherent:
//!
//! 1. **Trails.** A cell is `Trail` when its centre is within half the local width of a trail's
//!    centre line; the next [`CoverConfig::shoulder_m`] form a grass *shoulder* (short grass
//!    with noise patches of tall grass). Obstacles never go on trails, shoulders, or within
//!    [`CoverConfig::junction_clearance_m`] of a junction, so a driver who cuts a corner stays on
//!    traversable ground.
//! 2. **Clearings.** Discs with a noise-perturbed rim, centred near a trail point so the trail
//!    passes through or beside them, of bare `Dirt` or `ShortGrass` with a few tall-grass
//!    patches, and free of obstacles. Drivers cross them on arcs from trail to trail (see `driver`).
//! 3. **Vegetation bands.** On the remaining free area a two-octave vegetation noise is
//!    thresholded at its per-scene quantiles: the highest [`CoverConfig::woodland_fraction`] is
//!    woodland, the next [`CoverConfig::tall_grass_fraction`] tall grass, the rest short grass.
//!    The woodland floor is tall grass (rough but traversable, the paper's example of geometry
//!    misleading).
//! 4. **Instances.** Tree crowns and bushes (discs) are scattered densely in woodland and
//!    sparsely in the open and densely again along the trails' edges outside the woods (within
//!    [`CoverConfig::edge_band_m`] of a shoulder), rocks everywhere free; each instance has one drawn height and a
//!    dome-shaped profile. Bushes, trees and rocks are the obstacle classes.
//!
//! The cost map (ground truth for reward recovery) takes each class's
//! [`ClassParams::cost`]: by default 0 on trail, 0.3 on dirt, 0.5 on short grass, 2 on tall
//! grass and the sentinel 1000 ("never") on obstacles.

use super::config::{ClassParams, ClassTable, CoverConfig, Octave};
use super::draw;
use super::noise::{Fbm2, Noise2};
use super::trails::TrailNetwork;
use crate::rng::ChaCha8Rng;
use rand::RngExt;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// A cover class; its id is what the `cover` map of a sample stores.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Cover {
    /// Dirt trail: smooth and bright (id 0).
    Trail = 0,
    /// Bare dirt of a clearing (id 1).
    Dirt = 1,
    /// Short grass (id 2).
    ShortGrass = 2,
    /// Tall grass: rough but traversable (id 3).
    TallGrass = 3,
    /// Bush: obstacle (id 4).
    Bush = 4,
    /// Tree: obstacle (id 5).
    Tree = 5,
    /// Rock: obstacle (id 6).
    Rock = 6,
}

impl Cover {
    /// Every class in id order.
    pub const ALL: [Cover; 7] =
        [Cover::Trail, Cover::Dirt, Cover::ShortGrass, Cover::TallGrass, Cover::Bush, Cover::Tree, Cover::Rock];

    /// The class with id `id`.
    pub fn from_id(id: usize) -> Option<Cover> {
        Cover::ALL.get(id).copied()
    }

    /// Whether the class is living vegetation (its colour follows the scene's vegetation).
    pub fn is_vegetation(self) -> bool {
        matches!(self, Cover::ShortGrass | Cover::TallGrass | Cover::Bush | Cover::Tree)
    }

    /// Whether no driver may enter the class.
    pub fn is_obstacle(self) -> bool {
        matches!(self, Cover::Bush | Cover::Tree | Cover::Rock)
    }

    /// The class's name (as in the configuration's `classes` table).
    pub fn name(self) -> &'static str {
        match self {
            Cover::Trail => "trail",
            Cover::Dirt => "dirt",
            Cover::ShortGrass => "short_grass",
            Cover::TallGrass => "tall_grass",
            Cover::Bush => "bush",
            Cover::Tree => "tree",
            Cover::Rock => "rock",
        }
    }

    /// The class's parameters in `table`.
    pub fn params(self, table: &ClassTable) -> &ClassParams {
        table.iter()[self as usize].1
    }
}

/// A clearing: a disc with a noise-perturbed rim.
#[derive(Clone, Debug)]
pub struct Clearing {
    /// Centre, m.
    pub centre: [f64; 2],
    /// Mean radius, m.
    pub radius: f64,
    /// Bare dirt (else short grass).
    pub dirt: bool,
}

/// The cover of a scene.
#[derive(Clone, Debug)]
pub struct CoverMap {
    /// Side of the grid, cells.
    pub side: usize,
    /// Class of each cell, row-major.
    pub class: Vec<Cover>,
    /// Height of the cover above the ground at each cell, m.
    pub height: Vec<f64>,
    /// The clearings.
    pub clearings: Vec<Clearing>,
    /// Per cell, the index of the clearing containing it.
    pub clearing_of: Vec<Option<u16>>,
    /// Per cell, the distance from the cell centre to the nearest trail edge, m (negative on
    /// the trail; capped at the shoulder and edge band plus one metre).
    pub trail_edge_m: Vec<f64>,
    /// Per cell, how worn the ground is by earlier crossings of a clearing (0–1; see
    /// `crossings`).
    pub wear: Vec<f64>,
    /// Per cell, how much of a trail's worn line covers it (0–1; see `worn_lines`).
    pub worn_line: Vec<f64>,
}

/// Distance from `p` to segment `a b`.
pub(super) fn segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let ap = [p[0] - a[0], p[1] - a[1]];
    let len2 = ab[0] * ab[0] + ab[1] * ab[1];
    let t = if len2 > 0.0 { ((ap[0] * ab[0] + ap[1] * ab[1]) / len2).clamp(0.0, 1.0) } else { 0.0 };
    (ap[0] - t * ab[0]).hypot(ap[1] - t * ab[1])
}

/// Raises every cell `k` that `keep` accepts and whose centre lies within `half` of a shape to
/// `peak · (1 − (d / half)²)`, `d` the distance `dist` gives from the cell's centre to the shape;
/// the shape lies inside the box `lo`–`hi`, so only the cells within `half` of it are visited.
/// The worn tracks across clearings (`crossings`) and the trails' worn lines (`worn_lines`)
/// are laid by it.
pub(super) fn raise_near(
    out: &mut [f64],
    side: usize,
    [lo, hi]: [[f64; 2]; 2],
    half: f64,
    peak: f64,
    dist: impl Fn([f64; 2]) -> f64,
    keep: impl Fn(usize) -> bool,
) {
    let clamp = |v: f64| (v.floor().max(0.0) as usize).min(side - 1);
    for i in clamp(lo[0] - half)..=clamp(hi[0] + half) {
        for j in clamp(lo[1] - half)..=clamp(hi[1] + half) {
            let (k, d) = (i * side + j, dist([i as f64 + 0.5, j as f64 + 0.5]));
            if d < half && keep(k) {
                out[k] = f64::max(out[k], peak * (1.0 - (d / half).powi(2)));
            }
        }
    }
}

/// The value below which `fraction` of `values` lie.
fn quantile(values: &mut [f64], fraction: f64) -> f64 {
    if values.is_empty() {
        return f64::INFINITY;
    }
    values.sort_unstable_by(f64::total_cmp);
    let k = ((values.len() as f64 * fraction) as usize).min(values.len() - 1);
    values[k]
}

/// Where an instance (tree, bush, rock) may be placed.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Zone {
    /// Trail, shoulder, clearing or junction surroundings: no obstacles.
    Kept,
    /// Woodland.
    Wood,
    /// Open free ground.
    Open,
    /// Free ground within [`CoverConfig::edge_band_m`] of a shoulder's outer edge, outside
    /// woodland: shrubs and young trees line the trail where the light reaches.
    Edge,
}

/// An obstacle drawn as a dome of `height` over a disc of `radius`.
struct Instance {
    class: Cover,
    centre: [f64; 2],
    radius: f64,
    height: f64,
}

impl CoverMap {
    /// Lays out the cover of a `side × side` scene around `net`.
    pub fn generate(
        rng: &mut ChaCha8Rng,
        side: usize,
        net: &TrailNetwork,
        config: &CoverConfig,
        classes: &ClassTable,
    ) -> Self {
        let n = side * side;
        let extent = side as f64;
        let centre_of = |k: usize| [(k / side) as f64 + 0.5, (k % side) as f64 + 0.5];

        // 1. Distance to the nearest trail edge.
        let reach = config.shoulder_m + config.edge_band_m + 1.0;
        let mut trail_edge_m = vec![reach; n];
        for t in &net.trails {
            for (k, w) in t.points.windows(2).enumerate() {
                let half = 0.5 * t.widths[k].max(t.widths[k + 1]);
                let r = half + reach;
                let (i0, i1) = (w[0][0].min(w[1][0]) - r, w[0][0].max(w[1][0]) + r);
                let (j0, j1) = (w[0][1].min(w[1][1]) - r, w[0][1].max(w[1][1]) + r);
                let clamp = |v: f64| (v.floor().max(0.0) as usize).min(side - 1);
                for i in clamp(i0)..=clamp(i1) {
                    for j in clamp(j0)..=clamp(j1) {
                        let c = i * side + j;
                        let d = segment_distance(centre_of(c), w[0], w[1]) - 0.5 * t.widths[k];
                        if d < trail_edge_m[c] {
                            trail_edge_m[c] = d;
                        }
                    }
                }
            }
        }

        // 2. Clearings near trail points.
        let rim = Noise2::new(rng, extent, config.clearing_rim_wavelength_m);
        let n_clear = super::draw_count(rng, config.clearings);
        let mut clearings = Vec::with_capacity(n_clear);
        for _ in 0..n_clear {
            let t = &net.trails[rng.random_range(0..net.trails.len())];
            let p = t.points[rng.random_range(0..t.points.len())];
            let radius = draw(rng, config.clearing_radius_m);
            let a = rng.random_range(0.0..std::f64::consts::TAU);
            let off = config.clearing_offset * radius * rng.random_range(-1.0..1.0);
            clearings.push(Clearing {
                centre: [p[0] + off * a.cos(), p[1] + off * a.sin()],
                radius,
                dirt: rng.random_bool(config.clearing_dirt_prob),
            });
        }
        let mut clearing_of = vec![None; n];
        for (k, slot) in clearing_of.iter_mut().enumerate() {
            let p = centre_of(k);
            *slot = clearings
                .iter()
                .position(|c| {
                    let r = c.radius * (1.0 + config.clearing_roughness * rim.at(p[0], p[1]));
                    (p[0] - c.centre[0]).hypot(p[1] - c.centre[1]) < r
                })
                .map(|c| c as u16);
        }

        // 3. Vegetation bands on the free area; shoulder and clearing patches.
        let octave = |wavelength_m, amplitude| Octave { wavelength_m, amplitude };
        let vegetation = Fbm2::new(
            rng,
            extent,
            &[
                octave(config.vegetation_wavelength_m[0], 1.0),
                octave(config.vegetation_wavelength_m[1], config.vegetation_detail),
            ],
        );
        let patches = Noise2::new(rng, extent, config.vegetation_wavelength_m[1]);
        let veg: Vec<f64> = (0..n).map(|k| vegetation.at(centre_of(k)[0], centre_of(k)[1])).collect();
        let patch: Vec<f64> = (0..n).map(|k| patches.at(centre_of(k)[0], centre_of(k)[1])).collect();
        let junction_kept = |p: [f64; 2]| {
            net.junctions.iter().any(|j| (j.pos[0] - p[0]).hypot(j.pos[1] - p[1]) < config.junction_clearance_m)
        };
        let on_trail = |k: usize| trail_edge_m[k] <= 0.0;
        let shoulder = |k: usize| !on_trail(k) && trail_edge_m[k] <= config.shoulder_m;
        let free = |k: usize| trail_edge_m[k] > config.shoulder_m && clearing_of[k].is_none();
        let woodland = draw(rng, config.woodland_fraction);
        let tall = draw(rng, config.tall_grass_fraction);
        let mut free_veg: Vec<f64> = (0..n).filter(|&k| free(k)).map(|k| veg[k]).collect();
        let wood_at = quantile(&mut free_veg, 1.0 - woodland);
        let tall_at = quantile(&mut free_veg, 1.0 - woodland - tall);
        let mut shoulder_patch: Vec<f64> = (0..n).filter(|&k| shoulder(k)).map(|k| patch[k]).collect();
        let shoulder_tall_at = quantile(&mut shoulder_patch, 1.0 - config.shoulder_tall_grass_fraction);
        let mut clearing_patch: Vec<f64> = (0..n).filter(|&k| clearing_of[k].is_some()).map(|k| patch[k]).collect();
        let clearing_tall_at = quantile(&mut clearing_patch, 1.0 - config.clearing_tall_grass_fraction);

        let mut class = vec![Cover::ShortGrass; n];
        let mut zone = vec![Zone::Kept; n];
        for k in 0..n {
            class[k] = if on_trail(k) {
                Cover::Trail
            } else if let Some(c) = clearing_of[k] {
                if patch[k] >= clearing_tall_at {
                    Cover::TallGrass
                } else if clearings[c as usize].dirt {
                    Cover::Dirt
                } else {
                    Cover::ShortGrass
                }
            } else if shoulder(k) {
                if patch[k] >= shoulder_tall_at {
                    Cover::TallGrass
                } else {
                    Cover::ShortGrass
                }
            } else if veg[k] >= tall_at {
                Cover::TallGrass
            } else {
                Cover::ShortGrass
            };
            if free(k) && !junction_kept(centre_of(k)) {
                zone[k] = if veg[k] >= wood_at {
                    Zone::Wood
                } else if trail_edge_m[k] <= config.shoulder_m + config.edge_band_m {
                    Zone::Edge
                } else {
                    Zone::Open
                };
            }
        }

        // Per-cell cover heights of the ground classes.
        let mut height: Vec<f64> = class
            .iter()
            .map(|c| {
                let [mean, sd] = c.params(classes).height_m;
                let z: f64 = rng.sample(StandardNormal);
                (mean + sd * z).max(0.0)
            })
            .collect();

        // 4. Instances, drawn by zone.
        let cells_of = |z: Zone| -> Vec<usize> { (0..n).filter(|&k| zone[k] == z).collect() };
        let wood_cells = cells_of(Zone::Wood);
        let open_cells = cells_of(Zone::Open);
        let edge_cells = cells_of(Zone::Edge);
        let free_cells: Vec<usize> = (0..n).filter(|&k| zone[k] != Zone::Kept).collect();
        let mut instances = Vec::new();
        for (cells, class, density, radius) in [
            (&wood_cells, Cover::Tree, config.tree_density, config.tree_radius_m),
            (&wood_cells, Cover::Bush, config.bush_density, config.bush_radius_m),
            (&open_cells, Cover::Tree, config.open_tree_density, config.tree_radius_m),
            (&open_cells, Cover::Bush, config.open_bush_density, config.bush_radius_m),
            (&edge_cells, Cover::Tree, config.edge_tree_density, config.tree_radius_m),
            (&edge_cells, Cover::Bush, config.edge_bush_density, config.bush_radius_m),
            (&free_cells, Cover::Rock, config.rock_density, config.rock_radius_m),
        ] {
            if cells.is_empty() {
                continue;
            }
            let count = (density * cells.len() as f64 / 100.0).round() as usize;
            let [mean, sd] = class.params(classes).height_m;
            for _ in 0..count {
                let k = cells[rng.random_range(0..cells.len())];
                let c = centre_of(k);
                let z: f64 = rng.sample(StandardNormal);
                instances.push(Instance {
                    class,
                    centre: [c[0] + rng.random_range(-0.5..0.5), c[1] + rng.random_range(-0.5..0.5)],
                    radius: draw(rng, radius),
                    height: (mean + sd * z).max(config.min_height_fraction * mean),
                });
            }
        }
        for inst in &instances {
            let r = inst.radius;
            let lo = |v: f64| ((v - r).floor().max(0.0) as usize).min(side - 1);
            let hi = |v: f64| ((v + r).floor().max(0.0) as usize).min(side - 1);
            for i in lo(inst.centre[0])..=hi(inst.centre[0]) {
                for j in lo(inst.centre[1])..=hi(inst.centre[1]) {
                    let k = i * side + j;
                    let p = centre_of(k);
                    let d = (p[0] - inst.centre[0]).hypot(p[1] - inst.centre[1]) / r;
                    if d >= 1.0 || zone[k] == Zone::Kept {
                        continue;
                    }
                    let h = inst.height * (1.0 - config.dome_falloff * d * d);
                    // Overlaps keep the taller instance.
                    if !class[k].is_obstacle() || h > height[k] {
                        class[k] = inst.class;
                        height[k] = h;
                    }
                }
            }
        }
        CoverMap {
            side,
            class,
            height,
            clearings,
            clearing_of,
            trail_edge_m,
            wear: vec![0.0; n],
            worn_line: vec![0.0; n],
        }
    }

    /// The cost map: each class's configured cost, on worn tracks moved towards the trail's
    /// by the wear.
    pub fn cost(&self, classes: &ClassTable) -> Vec<f64> {
        let trail = Cover::Trail.params(classes).cost;
        self.class.iter().zip(&self.wear).map(|(c, w)| c.params(classes).cost * (1.0 - w) + trail * w).collect()
    }

    /// The clearing containing `p` (m), if any.
    pub fn clearing_at(&self, p: [f64; 2]) -> Option<usize> {
        let (i, j) = (p[0].floor(), p[1].floor());
        if i < 0.0 || j < 0.0 || i as usize >= self.side || j as usize >= self.side {
            return None;
        }
        self.clearing_of[i as usize * self.side + j as usize].map(usize::from)
    }

    /// How deep `p` lies inside clearing `c` (negative outside), m.
    pub fn clearing_depth(&self, c: usize, p: [f64; 2]) -> f64 {
        let cl = &self.clearings[c];
        cl.radius - (p[0] - cl.centre[0]).hypot(p[1] - cl.centre[1])
    }

    /// Wears the ground down along the tracks `wear` (0–1 per cell, see `crossings`): the
    /// cover's height shrinks by that share.
    pub fn wear_down(&mut self, wear: Vec<f64>) {
        for (h, w) in self.height.iter_mut().zip(&wear) {
            *h *= 1.0 - w;
        }
        self.wear = wear;
    }

    /// Cells within `radius` m of an obstacle cell (including obstacles), row-major.
    pub fn near_obstacle(&self, radius: f64) -> Vec<bool> {
        let side = self.side as i64;
        let r = radius.ceil() as i64;
        let mut out = vec![false; self.class.len()];
        for (k, c) in self.class.iter().enumerate() {
            if !c.is_obstacle() {
                continue;
            }
            let (i, j) = ((k as i64) / side, (k as i64) % side);
            for di in -r..=r {
                for dj in -r..=r {
                    let (a, b) = (i + di, j + dj);
                    if (0..side).contains(&a)
                        && (0..side).contains(&b)
                        && ((di * di + dj * dj) as f64) <= radius * radius
                    {
                        out[(a * side + b) as usize] = true;
                    }
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::synthetic::config::{GeneratorConfig, TrailConfig};
    use crate::rng::stream;

    #[test]
    fn obstacles_stay_off_trails_shoulders_and_clearings() {
        let c = GeneratorConfig::default();
        let side = 200;
        let net = TrailNetwork::generate(&mut stream(5, "trails", 0), side as f64, 0.0, &TrailConfig::default());
        let map = CoverMap::generate(&mut stream(5, "cover", 0), side, &net, &c.cover, &c.classes);
        let mut counts = [0usize; 7];
        for k in 0..side * side {
            counts[map.class[k] as usize] += 1;
            if map.class[k].is_obstacle() {
                assert!(map.trail_edge_m[k] > c.cover.shoulder_m);
                assert!(map.clearing_of[k].is_none());
                assert!(map.height[k] > 0.0);
            }
            if map.trail_edge_m[k] <= 0.0 {
                assert_eq!(map.class[k], Cover::Trail);
            }
        }
        for (id, &n) in counts.iter().enumerate() {
            assert!(n > 0, "class {:?} missing: {counts:?}", Cover::from_id(id));
        }
        let obstacles: usize = counts[4..].iter().sum();
        let frac = obstacles as f64 / (side * side) as f64;
        assert!((0.05..0.6).contains(&frac), "obstacle fraction {frac}");
        // Dilation grows the obstacle set and keeps every obstacle.
        let near = map.near_obstacle(2.0);
        assert!(near.iter().filter(|&&b| b).count() > obstacles);
        assert!((0..side * side).all(|k| !map.class[k].is_obstacle() || near[k]));
        let costs = map.cost(&c.classes);
        assert!((0..side * side).all(|k| (costs[k] >= 1000.0) == map.class[k].is_obstacle()));
    }
}
