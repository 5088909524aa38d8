//! The five feature channels, as the statistics of a point cloud accumulated in each 1 m cell.
//!
//! For a cell with ground elevation `z`, cover of class `c` standing `h` high, and terrain
//! slope `g`:
//!
//! * **max height** = `z + h − δ·w + ε_h`, `ε_h ~ N(0, height_noise_m²)`: absolute elevation
//!   in metres like the real files (`w` the share of a trail's worn line covering the cell, `δ`
//!   the scene's [`SensorConfig::worn_line_depth_m`]; see `worn_lines`);
//! * **height variance** = `V_c + g²/12 + variance_floor`, clipped at `variance_clip` (5, as in
//!   the real data). `V_c` is log-normal with the class's median and log-sd (the roughness of
//!   the cover: a trail's points lie within centimetres, a tree's spread over metres; the
//!   trail's median is scaled by the scene's [`SensorConfig::trail_roughness`]); a share
//!   [`SensorConfig::variance_coherence`] of its log-noise is spatially coherent (patches of
//!   rougher and smoother grass rather than independent speckle per cell); `g²/12` is the
//!   variance of heights over a 1 m cell tilted by slope `g`; the floor is range noise;
//! * **mean red, green, blue**: the colour of the ground's surface, blurred by the camera's
//!   footprint, under the scene's lighting:
//!   `G_σ ∗ (rgb_c · vegetation · tint · luminance) · brightness · (1 ± temperature) + ε_rgb`,
//!   clamped to 0–255. The surface colour is the class's (the trail's scaled by the scene's
//!   [`SensorConfig::trail_brightness`] and mixed with the dirt class's by its
//!   [`SensorConfig::trail_dirt`]), scaled on vegetation classes by a
//!   per-scene factor (season, vigour), by a spatially coherent `tint` (soil moisture) and by
//!   a per-cell `luminance` texture, and on the ground (not on the tall cover itself)
//!   darkened by the scene's [`SensorConfig::canopy_shade`] times the share of tall cover
//!   around it (the shade of a trail through woodland) and on a worn line by the scene's
//!   [`SensorConfig::worn_line_shade`] times `w`, and the trail's colour (wherever it shows)
//!   by the scene's [`SensorConfig::trail_stains`] under patches of gradient noise (wet or
//!   darker ground, as smooth as the rest); within [`SensorConfig::verge_m`] of a
//!   trail's edge it fades from the trail's colour into the neighbouring class's (the worn
//!   verge; a per-scene share [`SensorConfig::verge_inside`] of it on the trail's surface,
//!   fading into the shoulder's short grass), and on a worn track across a clearing it is
//!   moved towards the trail's by the wear (as is the roughness median, geometrically; see
//!   `crossings`). `G_σ` is a Gaussian of standard deviation σ drawn per scene
//!   ([`SensorConfig::colour_blur_m`]): a cell's mean colour averages camera pixels whose
//!   footprint and registration error span more than the cell, which is why the real maps are
//!   smooth (their colour autocorrelation length is 6–10 cells; see `kinirl dataset-stats
//!   --compare-real`). `brightness` and
//!   `temperature` are drawn per scene (lighting and white balance of the day: red scaled by
//!   `1 + t`, blue by `1 − t`), and `ε_rgb` is independent per-channel noise.
//!
//! The class parameters are calibrated so that the channel statistics of a training split fall
//! near the real training set's `data_mean_std.mat` (see `stats`), and the sensor's against the
//! real samples' texture and cross-trail profiles (see `crate::data::compare`).

use super::config::{ClassTable, SensorConfig};
use super::cover::{Cover, CoverMap};
use super::draw;
use super::noise::Noise2;
use super::terrain::Terrain;
use crate::rng::ChaCha8Rng;
use rand::RngExt;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// Number of feature channels.
pub const CHANNELS: usize = 5;

/// Feature channel indices.
pub mod channel {
    /// Max height, m.
    pub const HEIGHT: usize = 0;
    /// Height variance, m².
    pub const VARIANCE: usize = 1;
    /// Mean red, 0–255.
    pub const RED: usize = 2;
    /// Mean green, 0–255.
    pub const GREEN: usize = 3;
    /// Mean blue, 0–255.
    pub const BLUE: usize = 4;
}

/// A scene's lighting.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Lighting {
    /// Factor on all colours.
    pub brightness: f64,
    /// Colour temperature: red × (1 + t), blue × (1 − t).
    pub temperature: f64,
}

/// The feature channels of a scene, each row-major over the scene's cells.
#[derive(Clone, Debug)]
pub struct FeatureMap {
    /// Side of the grid, cells.
    pub side: usize,
    /// `[height, variance, red, green, blue]`.
    pub channels: [Vec<f32>; CHANNELS],
    /// The drawn lighting.
    pub lighting: Lighting,
    /// The scene's trail surface.
    pub surface: TrailSurface,
}

/// A scene's trail surface, as factors on the trail class's parameters (drawn per scene by the
/// caller, from a stream of its own).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrailSurface {
    /// Factor on the roughness median ([`SensorConfig::trail_roughness`]).
    pub roughness: f64,
    /// Factor on the colour ([`SensorConfig::trail_brightness`]).
    pub brightness: f64,
    /// Share of the dirt class's colour in it ([`SensorConfig::trail_dirt`]).
    pub dirt: f64,
    /// Darkening of the ground (the trail's and every other traversable class's) under full
    /// tall cover ([`SensorConfig::canopy_shade`]).
    pub shade: f64,
    /// Share of the verge inside the trail's edge ([`SensorConfig::verge_inside`]).
    pub verge_inside: f64,
    /// Depth of the worn lines, m ([`SensorConfig::worn_line_depth_m`]).
    pub worn_line_depth: f64,
    /// Darkening of the worn lines ([`SensorConfig::worn_line_shade`]).
    pub worn_line_shade: f64,
    /// Darkening of the trail surface's stains ([`SensorConfig::trail_stains`]).
    pub stains: f64,
}

impl Default for TrailSurface {
    /// The trail class's own surface: no factor, no dirt, no shade, the verge outside.
    fn default() -> Self {
        TrailSurface {
            roughness: 1.0,
            brightness: 1.0,
            dirt: 0.0,
            shade: 0.0,
            verge_inside: 0.0,
            worn_line_depth: 0.0,
            worn_line_shade: 0.0,
            stains: 0.0,
        }
    }
}

impl FeatureMap {
    /// Simulates the sensor over a scene whose trail surface is `surface.roughness` times as
    /// rough as the trail class's median and coloured `surface.brightness` times the trail
    /// class's colour mixed with a share `surface.dirt` of the dirt class's, and whose ground
    /// is darkened by `surface.shade` times the share of tall cover around each cell.
    pub fn measure(
        rng: &mut ChaCha8Rng,
        terrain: &Terrain,
        cover: &CoverMap,
        classes: &ClassTable,
        config: &SensorConfig,
        surface: TrailSurface,
    ) -> Self {
        let side = terrain.side;
        let n = side * side;
        let lighting =
            Lighting { brightness: draw(rng, config.brightness), temperature: draw(rng, config.colour_temperature) };
        let blur_m = draw(rng, config.colour_blur_m);
        let verge_m = draw(rng, config.verge_m);
        let inside = surface.verge_inside * verge_m;
        let vegetation = draw(rng, config.vegetation_brightness);
        let tint = Noise2::new(rng, side as f64, config.tint_wavelength_m);
        let patches = Noise2::new(rng, side as f64, config.variance_wavelength_m);
        let coherent = standardised(
            &(0..n).map(|k| patches.at((k / side) as f64 + 0.5, (k % side) as f64 + 0.5)).collect::<Vec<_>>(),
        );
        let rho = config.variance_coherence;
        let factors = [
            lighting.brightness * (1.0 + lighting.temperature),
            lighting.brightness,
            lighting.brightness * (1.0 - lighting.temperature),
        ];
        let trail_rgb: [f64; 3] = std::array::from_fn(|c| {
            let t = surface.dirt;
            (1.0 - t) * classes.trail.rgb[c] * surface.brightness + t * classes.dirt.rgb[c]
        });
        let trail_median = classes.trail.variance_median * surface.roughness;
        let canopy = if surface.shade > 0.0 { canopy(cover, config.canopy_radius_m) } else { vec![0.0; n] };
        let mut channels: [Vec<f32>; CHANNELS] = std::array::from_fn(|_| Vec::with_capacity(n));
        let mut colours: [Vec<f64>; 3] = std::array::from_fn(|_| Vec::with_capacity(n));
        // Each cell's weight of the trail's colour in its own, for a scene with stains.
        let mut trail_share = (surface.stains > 0.0).then(|| Vec::with_capacity(n));
        for (k, &coherent) in coherent.iter().enumerate() {
            let (i, j) = (k / side, k % side);
            let class = cover.class[k];
            let p = class.params(classes);
            let mut normal = || -> f64 { rng.sample(StandardNormal) };
            // A worn line lies below the ground beside it (`worn_lines`).
            let height = terrain.elevation[k] + cover.height[k] - surface.worn_line_depth * cover.worn_line[k]
                + config.height_noise_m * normal();
            let log_noise = rho * coherent + (1.0 - rho * rho).sqrt() * normal();
            // Worn ground (see `crossings`) is as much smoother as it is worn.
            let wear = cover.wear[k];
            let own_median = if class == Cover::Trail { trail_median } else { p.variance_median };
            let median = own_median.powf(1.0 - wear) * trail_median.powf(wear);
            let roughness = median * (p.variance_log_sd * log_noise).exp();
            let variance =
                (roughness + terrain.slope_sq(i, j) / 12.0 + config.variance_floor).min(config.variance_clip);
            let shade = (1.0 + config.tint_amplitude * tint.at(i as f64 + 0.5, j as f64 + 0.5))
                * (1.0 + config.luminance_noise * normal());
            // Ground in the shade of tall cover (the cover's own colour is its lit canopy's).
            let shade = if class.is_obstacle() { shade } else { shade * (1.0 - surface.shade * canopy[k]) };
            let shade = shade * (1.0 - surface.worn_line_shade * cover.worn_line[k]);
            // The colour the verge fades into: on a trail the shoulder's short grass (the
            // trail's own colour lies at the verge's inner end), the class's elsewhere (scaled
            // by the scene's vegetation on living cover).
            let own = match class {
                Cover::Trail => classes.short_grass.rgb.map(|v| vegetation * v),
                c if c.is_vegetation() => p.rgb.map(|v| vegetation * v),
                _ => p.rgb,
            };
            // How far into the verge the cell lies, 0 at its inner end (inside the trail's
            // edge by `inside`), 1 beyond it; tall cover keeps its own colour. With the verge
            // outside (`inside` = 0) every trail cell gets exactly the trail's colour.
            let d = cover.trail_edge_m[k] + inside;
            let verge = if class.is_obstacle() || d >= verge_m { 1.0 } else { d.max(0.0) / verge_m };
            let verge = verge.min(1.0 - wear);
            channels[0].push(height as f32);
            channels[1].push(variance as f32);
            if let Some(share) = &mut trail_share {
                share.push((1.0 - verge) * shade);
            }
            for c in 0..3 {
                let colour = trail_rgb[c] + verge * (own[c] - trail_rgb[c]);
                colours[c].push(colour * shade);
            }
        }
        if let Some(trail_share) = trail_share {
            // Stains darken the trail's colour wherever it shows (on the trail, its verge and
            // the worn tracks), in full where the noise exceeds one half. Drawn after every
            // height and variance, so that those do not move with them.
            let noise = Noise2::new(rng, side as f64, config.trail_stain_wavelength_m);
            for (k, share) in trail_share.iter().enumerate() {
                let u = (2.0 * noise.at((k / side) as f64 + 0.5, (k % side) as f64 + 0.5)).clamp(0.0, 1.0);
                for (c, plane) in colours.iter_mut().enumerate() {
                    plane[k] -= surface.stains * u * share * trail_rgb[c];
                }
            }
        }
        for (c, plane) in colours.iter().enumerate() {
            for v in gaussian_blur(plane, side, blur_m) {
                let v = v * factors[c] + config.colour_noise * rng.sample::<f64, _>(StandardNormal);
                channels[2 + c].push(v.clamp(0.0, 255.0) as f32);
            }
        }
        FeatureMap { side, channels, lighting, surface }
    }

    /// The `(CHANNELS, g, g)` crop whose cell `(0, 0)` is scene cell `(r0, c0)`, row-major.
    ///
    /// # Panics
    /// If the crop leaves the scene (callers keep crops inside).
    pub fn crop(&self, r0: usize, c0: usize, g: usize) -> Vec<f32> {
        assert!(r0 + g <= self.side && c0 + g <= self.side, "crop outside the scene");
        let mut out = Vec::with_capacity(CHANNELS * g * g);
        for ch in &self.channels {
            for i in r0..r0 + g {
                out.extend_from_slice(&ch[i * self.side + c0..i * self.side + c0 + g]);
            }
        }
        out
    }
}

/// The share of tall cover (trees and bushes) around each cell, row-major: their indicator
/// blurred by a Gaussian of standard deviation `radius_m` (0 in the open, 1 inside a thicket).
fn canopy(cover: &CoverMap, radius_m: f64) -> Vec<f64> {
    let tall: Vec<f64> =
        cover.class.iter().map(|&c| f64::from(u8::from(matches!(c, Cover::Tree | Cover::Bush)))).collect();
    gaussian_blur(&tall, cover.side, radius_m)
}

/// `v` shifted and scaled to zero mean and unit standard deviation (unchanged if constant).
fn standardised(v: &[f64]) -> Vec<f64> {
    let n = v.len().max(1) as f64;
    let mean = v.iter().sum::<f64>() / n;
    let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
    v.iter().map(|x| if sd > 0.0 { (x - mean) / sd } else { x - mean }).collect()
}

/// A `side × side` plane convolved with a normalised Gaussian of standard deviation `sigma`
/// cells (separable, truncated at 3σ, edges replicated); unchanged for `sigma` = 0.
fn gaussian_blur(plane: &[f64], side: usize, sigma: f64) -> Vec<f64> {
    if sigma <= 0.0 {
        return plane.to_vec();
    }
    let r = (3.0 * sigma).ceil() as i64;
    let w: Vec<f64> = (-r..=r).map(|d| (-0.5 * (d as f64 / sigma).powi(2)).exp()).collect();
    let total: f64 = w.iter().sum();
    let w: Vec<f64> = w.iter().map(|x| x / total).collect();
    let last = side as i64 - 1;
    let pass = |src: &[f64], along_rows: bool| -> Vec<f64> {
        (0..side * side)
            .map(|k| {
                let (i, j) = ((k / side) as i64, (k % side) as i64);
                (-r..=r)
                    .zip(&w)
                    .map(|(d, wd)| {
                        let (a, b) = if along_rows { ((i + d).clamp(0, last), j) } else { (i, (j + d).clamp(0, last)) };
                        wd * src[a as usize * side + b as usize]
                    })
                    .sum()
            })
            .collect()
    };
    pass(&pass(plane, true), false)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::synthetic::config::GeneratorConfig;
    use crate::data::synthetic::trails::TrailNetwork;
    use crate::rng::stream;

    /// The default configuration and the terrain and cover of a `side`² scene drawn from
    /// `seed`, its trails at site orientation `site` (rad).
    fn scene(seed: u64, side: usize, site: f64) -> (GeneratorConfig, Terrain, CoverMap) {
        let c = GeneratorConfig::default();
        let terrain = Terrain::generate(&mut stream(seed, "terrain", 0), side, &c.terrain);
        let net = TrailNetwork::generate(&mut stream(seed, "trails", 0), side as f64, site, &c.trails);
        let cover = CoverMap::generate(&mut stream(seed, "cover", 0), side, &net, &c.cover, &c.classes);
        (c, terrain, cover)
    }

    #[test]
    fn channels_are_in_range_and_trails_are_bright_and_smooth() {
        let side = 160;
        let (c, terrain, cover) = scene(2, side, 1.0);
        let f = FeatureMap::measure(
            &mut stream(2, "sensor", 0),
            &terrain,
            &cover,
            &c.classes,
            &c.sensor,
            TrailSurface::default(),
        );
        let mean = |ch: usize, pick: &dyn Fn(Cover) -> bool| {
            let v: Vec<f64> =
                (0..side * side).filter(|&k| pick(cover.class[k])).map(|k| f.channels[ch][k] as f64).collect();
            v.iter().sum::<f64>() / v.len() as f64
        };
        for k in 0..side * side {
            let v = f.channels[1][k];
            assert!(v > 0.0 && v <= c.sensor.variance_clip as f32);
            assert!(f.channels[0][k] >= (terrain.elevation[k] - 0.5) as f32);
            for ch in 2..5 {
                assert!((0.0..=255.0).contains(&f.channels[ch][k]));
            }
        }
        let trail = |c: Cover| c == Cover::Trail;
        let off = |c: Cover| c != Cover::Trail;
        assert!(mean(1, &trail) < 0.1 && mean(1, &off) > 0.4);
        for ch in 2..5 {
            assert!(mean(ch, &trail) > mean(ch, &off) + 40.0);
        }
        let crop = f.crop(10, 20, 8);
        assert_eq!(crop.len(), 5 * 64);
        assert_eq!(crop[(3 * 8 + 2) * 8 + 5], f.channels[3][12 * side + 25]);
    }

    #[test]
    fn trail_roughness_scales_the_trail_surface_alone() {
        let side = 120;
        let (c, terrain, cover) = scene(4, side, 0.4);
        let measure = |roughness| {
            let surface = TrailSurface { roughness, ..Default::default() };
            FeatureMap::measure(&mut stream(4, "sensor", 0), &terrain, &cover, &c.classes, &c.sensor, surface)
        };
        let (smooth, rough) = (measure(0.5), measure(3.0));
        // Every draw is the same: the roughness term of an unworn trail cell is 6× as large,
        // and every other cell (unworn, not trail) and channel is unchanged.
        let floor = |k: usize| (terrain.slope_sq(k / side, k % side) / 12.0 + c.sensor.variance_floor) as f32;
        let mut trail_cells = 0;
        for k in 0..side * side {
            let (a, b) = (smooth.channels[1][k], rough.channels[1][k]);
            if cover.class[k] == Cover::Trail && cover.wear[k] == 0.0 {
                trail_cells += 1;
                let ratio = (b - floor(k)) / (a - floor(k));
                assert!((ratio - 6.0).abs() < 1e-2 * 6.0, "cell {k}: roughness ratio {ratio}");
            } else if cover.class[k] != Cover::Trail && cover.wear[k] == 0.0 {
                assert_eq!(a, b, "cell {k} is not trail");
            }
            for ch in [0, 2, 3, 4] {
                assert_eq!(smooth.channels[ch][k], rough.channels[ch][k]);
            }
        }
        assert!(trail_cells > 200, "{trail_cells} trail cells");
    }

    /// Measures one scene with the trail surface `surface` and with the plain trail class, checks
    /// that only the colours near the trail differ, and returns the per-channel mean ratio
    /// (`surface` / plain) over the trail's cells.
    fn trail_colour_ratios(surface: TrailSurface) -> [f64; 3] {
        let side = 120;
        let (c, terrain, cover) = scene(4, side, 0.4);
        let measure = |surface| {
            FeatureMap::measure(&mut stream(4, "sensor", 0), &terrain, &cover, &c.classes, &c.sensor, surface)
        };
        let (plain, changed) = (measure(TrailSurface::default()), measure(surface));
        assert_eq!(plain.channels[..2], changed.channels[..2], "height and variance do not depend on the colour");
        // Beyond the widest verge and the blur's reach (10 cells from any trail cell) the
        // colours are the same draws.
        let mut near = vec![false; side * side];
        for k in (0..side * side).filter(|&k| cover.class[k] == Cover::Trail) {
            let (i, j) = (k / side, k % side);
            for a in i.saturating_sub(10)..(i + 11).min(side) {
                near[a * side + j.saturating_sub(10)..a * side + (j + 11).min(side)].fill(true);
            }
        }
        let (mut far, mut ratios) = (0, [const { Vec::new() }; 3]);
        for (k, &near) in near.iter().enumerate() {
            for ch in 2..5 {
                let (a, b) = (plain.channels[ch][k], changed.channels[ch][k]);
                if !near {
                    assert_eq!(a, b, "cell {k}, channel {ch}");
                    far += 1;
                } else if cover.class[k] == Cover::Trail {
                    assert!(b <= a, "cell {k}, channel {ch}: {b} > {a}");
                    ratios[ch - 2].push(f64::from(b / a));
                }
            }
        }
        assert!(far > 3000 && ratios[0].len() > 200, "{far} far, {} trail", ratios[0].len());
        ratios.map(|r| r.iter().sum::<f64>() / r.len() as f64)
    }

    #[test]
    fn trail_brightness_scales_the_trail_colour_alone() {
        // Darker by about the factor (less where the blur mixes in the verge), in every channel.
        for (ch, mean) in trail_colour_ratios(TrailSurface { brightness: 0.8, ..Default::default() }).iter().enumerate()
        {
            assert!((0.8..0.9).contains(mean), "channel {ch}: mean dark / pale on the trail {mean}");
        }
    }

    #[test]
    fn trail_dirt_gives_the_trail_the_dirt_class_colour() {
        // Dirt (160, 148, 124) against the trail's (222, 210, 200): darker, and bluer channels
        // more so (0.72, 0.70, 0.62 at full share; less where the blur mixes in the verge).
        let [r, g, b] = trail_colour_ratios(TrailSurface { dirt: 1.0, ..Default::default() });
        assert!((0.7..0.85).contains(&r) && (0.68..0.85).contains(&g), "red {r}, green {g}");
        assert!(b < g - 0.04 && b > 0.6, "blue {b} against green {g}");
    }

    #[test]
    fn verge_inside_fades_the_trail_colour_towards_its_edge_alone() {
        // Only colours near the trail change, and a trail cell never gets brighter (the
        // shoulder's grass is darker than the trail in every channel).
        let inside = TrailSurface { verge_inside: 1.0, ..Default::default() };
        let [r, g, b] = trail_colour_ratios(inside);
        assert!(r < 0.95 && g < 0.95 && b < 0.95, "mean inside / outside on the trail {r}, {g}, {b}");
        // Darker at the edge than in the trail's middle, where the trail's colour remains.
        let side = 120;
        let (c, terrain, cover) = scene(4, side, 0.4);
        let measure = |surface| {
            FeatureMap::measure(&mut stream(4, "sensor", 0), &terrain, &cover, &c.classes, &c.sensor, surface)
        };
        let (plain, faded) = (measure(TrailSurface::default()), measure(inside));
        let ratio = |depth: std::ops::Range<f64>| {
            let ks: Vec<usize> = (0..side * side)
                .filter(|&k| cover.class[k] == Cover::Trail && depth.contains(&-cover.trail_edge_m[k]))
                .collect();
            assert!(ks.len() > 30, "{} trail cells {depth:?} m inside the edge", ks.len());
            ks.iter().map(|&k| f64::from(faded.channels[3][k] / plain.channels[3][k])).sum::<f64>() / ks.len() as f64
        };
        let (edge, middle) = (ratio(0.0..1.0), ratio(2.5..10.0));
        assert!(edge < 0.93 && middle > 0.95 && edge < middle - 0.05, "edge {edge}, middle {middle}");
    }

    #[test]
    fn a_worn_line_lowers_the_max_height_and_darkens_the_colour_along_it() {
        let (side, seed) = (120, 4);
        let (c, terrain, mut cover) = scene(seed, side, 0.4);
        let net = TrailNetwork::generate(&mut stream(seed, "trails", 0), side as f64, 0.4, &c.trails);
        let lines = super::super::worn_lines::lines(&mut stream(seed, "worn-lines", 0), &net, &c.driving);
        cover.worn_line = super::super::worn_lines::profile(&cover, &net, &lines, &c.driving, &c.sensor);
        let measure = |worn_line_depth, worn_line_shade| {
            let surface = TrailSurface { worn_line_depth, worn_line_shade, ..Default::default() };
            FeatureMap::measure(&mut stream(seed, "sensor", 0), &terrain, &cover, &c.classes, &c.sensor, surface)
        };
        let (plain, worn) = (measure(0.0, 0.0), measure(0.2, 0.3));
        assert_eq!(plain.channels[1], worn.channels[1], "the variance does not depend on the worn line");
        for k in 0..side * side {
            let drop = f64::from(plain.channels[0][k] - worn.channels[0][k]);
            assert!(
                (drop - 0.2 * cover.worn_line[k]).abs() < 1e-4,
                "cell {k}: {drop} lower, line {}",
                cover.worn_line[k]
            );
        }
        let ratio = |pick: &dyn Fn(usize) -> bool| {
            let ks: Vec<usize> = (0..side * side).filter(|&k| cover.class[k] == Cover::Trail && pick(k)).collect();
            assert!(ks.len() > 30, "{} trail cells", ks.len());
            ks.iter().map(|&k| f64::from(worn.channels[3][k] / plain.channels[3][k])).sum::<f64>() / ks.len() as f64
        };
        // 1 − 0.3 at the line's centre before the colour blur, which mixes in the ground beside.
        let (on, off) = (ratio(&|k| cover.worn_line[k] > 0.9), ratio(&|k| cover.worn_line[k] == 0.0));
        assert!(on < 0.9 && on < off - 0.05, "on the line {on}, elsewhere on the trail {off}");
    }

    #[test]
    fn canopy_shade_darkens_the_ground_under_tall_cover_alone() {
        let side = 120;
        let (c, terrain, cover) = scene(4, side, 0.4);
        let canopy = canopy(&cover, c.sensor.canopy_radius_m);
        assert!(canopy.iter().all(|v| (0.0..=1.0 + 1e-12).contains(v)));
        let measure = |shade| {
            let surface = TrailSurface { shade, ..Default::default() };
            FeatureMap::measure(&mut stream(4, "sensor", 0), &terrain, &cover, &c.classes, &c.sensor, surface)
        };
        let (plain, shaded) = (measure(0.0), measure(0.6));
        assert_eq!(plain.channels[..2], shaded.channels[..2], "height and variance do not depend on the shade");
        // Mean shaded / plain over the ground cells whose canopy lies in `range`.
        let ratio = |range: std::ops::Range<f64>| {
            let ks: Vec<usize> =
                (0..side * side).filter(|&k| !cover.class[k].is_obstacle() && range.contains(&canopy[k])).collect();
            assert!(ks.len() > 30, "{} cells with canopy in {range:?}", ks.len());
            let r: f64 = ks.iter().map(|&k| f64::from(shaded.channels[3][k] / plain.channels[3][k].max(1.0))).sum();
            r / ks.len() as f64
        };
        // 1 − 0.6 · canopy before the colour blur, which mixes in the unshaded colours of the
        // tall cover beside (and so lifts the ground between trees most).
        let (open, edge, under) = (ratio(0.0..0.02), ratio(0.25..0.45), ratio(0.5..1.1));
        assert!(open > 0.97, "open ground {open}");
        assert!((0.75..0.9).contains(&edge), "beside tall cover {edge}");
        assert!(under < edge - 0.01, "under tall cover {under} against beside it {edge}");
    }

    #[test]
    fn trail_stains_darken_the_trail_colour_alone() {
        let side = 120;
        let (mut c, terrain, cover) = scene(4, side, 0.4);
        // Without the colour noise (drawn after the stains) and the blur, each cell's colour is
        // its own: the stains' effect alone.
        (c.sensor.colour_noise, c.sensor.colour_blur_m) = (0.0, [0.0, 0.0]);
        let measure = |stains| {
            let surface = TrailSurface { stains, ..Default::default() };
            FeatureMap::measure(&mut stream(4, "sensor", 0), &terrain, &cover, &c.classes, &c.sensor, surface)
        };
        let (plain, stained) = (measure(0.0), measure(0.5));
        assert_eq!(plain.channels[..2], stained.channels[..2], "height and variance do not depend on the stains");
        let mut trail = Vec::new();
        for k in 0..side * side {
            for ch in 2..5 {
                let (a, b) = (plain.channels[ch][k], stained.channels[ch][k]);
                assert!(b <= a, "cell {k}, channel {ch}: stained {b} > plain {a}");
                // Beyond the widest verge, off the worn tracks, no cell shows the trail's colour.
                if cover.trail_edge_m[k] >= c.sensor.verge_m[1] && cover.wear[k] == 0.0 {
                    assert_eq!(a, b, "cell {k}, channel {ch}, {} m from a trail", cover.trail_edge_m[k]);
                }
            }
            if cover.trail_edge_m[k] < 0.0 {
                trail.push(f64::from(stained.channels[3][k] / plain.channels[3][k]));
            }
        }
        // On the trail (the verge lies outside it) 1 − 0.5 under a full stain, where the noise
        // exceeds one half, and 1 where it is below zero.
        let (lo, hi) = trail.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &r| (lo.min(r), hi.max(r)));
        let mean = trail.iter().sum::<f64>() / trail.len() as f64;
        assert!(trail.len() > 500, "{} trail cells", trail.len());
        assert!((0.499..0.51).contains(&lo) && hi > 0.999 && mean < 0.9, "trail: {lo}–{hi}, mean {mean}");
    }
}
