//! The generator's configuration: every parameter of the world, the sensor, the vehicle, the
//! drivers and the sampling, with its default.
//!
//! The JSON form mirrors these structs (`deny_unknown_fields`; every field may be omitted and
//! then takes its default). [`GeneratorConfig::validate`] rejects values outside their domain
//! before anything is generated; the manifest stores the resolved configuration (all fields).
//! Units are in the field names: metres (`_m`), seconds (`_s`), metres per second (`_mps`),
//! degrees (`_deg`). Ranges `[lo, hi]` are drawn uniformly, per scene, per trail or per route
//! as each field says.

use super::cover::Cover;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// A closed interval `[lo, hi]`, drawn uniformly where a random value is needed.
pub type Span = [f64; 2];

/// Everything the generator needs besides the seed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GeneratorConfig {
    /// Number of samples to generate. Default 3000 (84 training scenes of 25) since
    /// 2026-12-24, 1000 before: trained for 1000 steps, models of the 1000-sample benchmark
    /// select their checkpoint at steps 300–600 and overfit after it, and with three times the
    /// samples the transfer check holds its floor on 26 seeds of 32 over four benchmarks
    /// against 11 of 24 over three (`experiments/transfer_check*.json`, docs/REALISM_LOG.md).
    pub samples: usize,
    /// Samples cut from one scene; the number of scenes is `ceil(samples / samples_per_scene)`
    /// and the samples are spread evenly over them. Default 25. Ten (100 scenes, 70 for
    /// training) was probed for issue 12: the transfer check got better on seed 0's
    /// benchmark and worse on seed 33's and seed 7's, and the realism judge's interval came
    /// to include zero on two of seven seeds (docs/REALISM_LOG.md), so it is not the default.
    pub samples_per_scene: usize,
    /// Side of the square sample crop in cells (the paper's 80). The vehicle's cell at t0 is
    /// crop cell `(grid / 2, grid / 2)`. Default 80.
    pub grid: usize,
    /// Fractions of scenes per split (by scene, never by sample).
    pub splits: SplitConfig,
    /// Scene extent and time stamps.
    pub scene: SceneConfig,
    /// Terrain elevation.
    pub terrain: TerrainConfig,
    /// The trail network.
    pub trails: TrailConfig,
    /// Ground cover layout (clearings, woodland, grass, trees, bushes, rocks).
    pub cover: CoverConfig,
    /// Per-class appearance and traversal cost.
    pub classes: ClassTable,
    /// The per-cell point-cloud statistics (the five feature channels).
    pub sensor: SensorConfig,
    /// The kinematic bicycle model and its limits.
    pub vehicle: VehicleConfig,
    /// Route following, speed planning and branch choice, shared by all drivers.
    pub driving: DrivingConfig,
    /// Driver profiles; each route draws one with probability proportional to its weight.
    pub drivers: Vec<DriverProfile>,
    /// How samples are cut from the driven routes.
    pub sampling: SamplingConfig,
    /// Definitions used by `dataset_stats`.
    pub stats: StatsConfig,
    /// What `write_preview` draws.
    pub preview: PreviewConfig,
}

impl Default for GeneratorConfig {
    fn default() -> Self {
        GeneratorConfig {
            samples: 3000,
            samples_per_scene: 25,
            grid: 80,
            splits: SplitConfig::default(),
            scene: SceneConfig::default(),
            terrain: TerrainConfig::default(),
            trails: TrailConfig::default(),
            cover: CoverConfig::default(),
            classes: ClassTable::default(),
            sensor: SensorConfig::default(),
            vehicle: VehicleConfig::default(),
            driving: DrivingConfig::default(),
            drivers: DriverProfile::defaults(),
            sampling: SamplingConfig::default(),
            stats: StatsConfig::default(),
            preview: PreviewConfig::default(),
        }
    }
}

/// Scene fractions of the train, validation and test splits.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SplitConfig {
    /// Fraction of scenes in the training split (the rest after rounding val and test). Default 0.7.
    pub train: f64,
    /// Fraction of scenes in the validation split (rounded, at least one scene). Default 0.15.
    pub val: f64,
    /// Fraction of scenes in the test split (rounded, at least one scene). Default 0.15.
    pub test: f64,
}

impl Default for SplitConfig {
    fn default() -> Self {
        SplitConfig { train: 0.7, val: 0.15, test: 0.15 }
    }
}

/// Scene extent and the time stamps written into the paths.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SceneConfig {
    /// Side of the square scene in cells of 1 m. Default 320.
    pub size: usize,
    /// Unix time of the first scene's first route. Default 1.5e9 (July 2017).
    pub time_base_unix: f64,
    /// Time between the starts of consecutive scenes, s. Default 86400 (one scene a day).
    pub scene_time_offset_s: f64,
    /// Time between the starts of consecutive routes in a scene, s. Default 600.
    pub route_time_offset_s: f64,
}

impl Default for SceneConfig {
    fn default() -> Self {
        SceneConfig { size: 320, time_base_unix: 1.5e9, scene_time_offset_s: 86_400.0, route_time_offset_s: 600.0 }
    }
}

/// One octave of a multi-scale noise field.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Octave {
    /// Lattice spacing of the octave, m.
    pub wavelength_m: f64,
    /// Peak amplitude of the octave (metres for terrain, degrees for trail meander).
    pub amplitude: f64,
}

/// Terrain elevation: base elevation plus multi-scale gradient noise.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TerrainConfig {
    /// Absolute base elevation of a scene, m, drawn per scene. Default [300, 400].
    pub base_elevation_m: Span,
    /// Noise octaves (amplitude in metres). Default 200 m × 12 m, 90 m × 5 m, 40 m × 2 m,
    /// 16 m × 0.6 m, 6 m × 0.15 m: tens of metres of relief over a scene, a few over a crop.
    pub octaves: Vec<Octave>,
}

impl Default for TerrainConfig {
    fn default() -> Self {
        let o = |wavelength_m, amplitude| Octave { wavelength_m, amplitude };
        TerrainConfig {
            base_elevation_m: [300.0, 400.0],
            octaves: vec![o(200.0, 12.0), o(90.0, 5.0), o(40.0, 2.0), o(16.0, 0.6), o(6.0, 0.15)],
        }
    }
}

/// The trail network: long main trails along a scene's dominant orientation, cross trails
/// along its second orientation, and branches that fork off at varied angles.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrailConfig {
    /// Spread of a scene's dominant orientation around the site's orientation (drawn once per
    /// seed, uniform), deg (standard deviation of a normal). Real trails at one site run in a
    /// few dominant directions. Default 12.
    pub orientation_spread_deg: f64,
    /// Angle between a scene's first and second orientation, deg, drawn per scene (the sign
    /// is random). Default [70, 110].
    pub cross_angle_deg: Span,
    /// Number of main trails per scene, drawn uniformly from `[lo, hi]`. Default [2, 3].
    pub main_trails: [usize; 2],
    /// Number of cross trails per scene. Default [1, 2].
    pub cross_trails: [usize; 2],
    /// Number of branch trails per scene (attempts; a branch that finds no valid course is
    /// dropped). Default [3, 6].
    pub branches: [usize; 2],
    /// Trail width, m, drawn per trail (the real crops' trails measure 6–7 m across at half
    /// their brightness). Default [2.5, 8].
    pub width_m: Span,
    /// Relative variation of a trail's width along its length (amplitude of a noise factor).
    /// Default 0.15.
    pub width_variation: f64,
    /// Wavelength of the width variation along a trail, m. Default 40.
    pub width_wavelength_m: f64,
    /// Meander of a trail's heading around its course (amplitude in degrees). Default
    /// 160 m × 30°, 50 m × 14°.
    pub meander: Vec<Octave>,
    /// Main trails (and, separately, cross trails) are spread evenly across this fraction of
    /// the scene's width. Default 0.8.
    pub spread_fraction: f64,
    /// Jitter of a main or cross trail's offset from even spacing, as a fraction of the
    /// spacing. Default 0.25.
    pub spacing_jitter: f64,
    /// Departure angle of a branch from its parent trail, deg (forks at small angles, T
    /// junctions near 90°; the side is random). Default [30, 90].
    pub branch_angle_deg: Span,
    /// Length over which a branch's course relaxes from its departure heading towards the
    /// nearer of the scene's two orientations, m. Default 60.
    pub branch_relax_m: f64,
    /// Probability that a branch which meets another trail crosses it (an X junction) rather
    /// than ending there (a T junction). Default 0.4.
    pub branch_cross_prob: f64,
    /// Shortest branch kept, m. Default 40.
    pub branch_min_length_m: f64,
    /// Branches start at least this far from existing junctions and from a trail's ends, m.
    /// Default 35.
    pub junction_spacing_m: f64,
    /// Crossings closer than this to an existing junction join it, m. Default 8.
    pub junction_merge_m: f64,
}

impl Default for TrailConfig {
    fn default() -> Self {
        TrailConfig {
            orientation_spread_deg: 12.0,
            cross_angle_deg: [70.0, 110.0],
            main_trails: [2, 3],
            cross_trails: [1, 2],
            branches: [3, 6],
            width_m: [2.5, 8.0],
            width_variation: 0.15,
            width_wavelength_m: 40.0,
            meander: vec![
                Octave { wavelength_m: 160.0, amplitude: 30.0 },
                Octave { wavelength_m: 50.0, amplitude: 14.0 },
            ],
            spread_fraction: 0.8,
            spacing_jitter: 0.25,
            branch_angle_deg: [30.0, 90.0],
            branch_relax_m: 60.0,
            branch_cross_prob: 0.4,
            branch_min_length_m: 40.0,
            junction_spacing_m: 35.0,
            junction_merge_m: 8.0,
        }
    }
}

/// Layout of the ground cover.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CoverConfig {
    /// Number of clearings per scene. Each is centred near a trail point. Default [5, 8].
    pub clearings: [usize; 2],
    /// Clearing radius, m (the boundary is perturbed by noise). Default [25, 50].
    pub clearing_radius_m: Span,
    /// A clearing's centre lies up to this fraction of its radius from the trail point it is
    /// drawn at. Default 0.5.
    pub clearing_offset: f64,
    /// Relative perturbation of a clearing's radius (noise over position). Default 0.2.
    pub clearing_roughness: f64,
    /// Wavelength of the rim perturbation, m. Default 12.
    pub clearing_rim_wavelength_m: f64,
    /// Probability that a clearing is bare dirt rather than short grass. Default 0.4.
    pub clearing_dirt_prob: f64,
    /// Fraction of a clearing's cells that are tall grass (noise-thresholded patches,
    /// traversable). Default 0.15.
    pub clearing_tall_grass_fraction: f64,
    /// Width of a worn track across a clearing (see `crossings`), m: about a vehicle's. Default
    /// 2.5.
    pub worn_track_width_m: f64,
    /// Wear at a worn track's centre line, drawn per track (0: none, 1: the trail's surface).
    /// Default [0.3, 0.7].
    pub worn_track_wear: Span,
    /// Fraction of a scene's free area (outside trails, shoulders and clearings) that is
    /// woodland, drawn per scene (with the real training set's height-variance mean of 1.08 m²
    /// as the check). Default [0.5, 0.7].
    pub woodland_fraction: Span,
    /// Fraction of the free area that is tall grass (the next band of the same vegetation
    /// noise below woodland), drawn per scene. Default [0.15, 0.3].
    pub tall_grass_fraction: Span,
    /// Wavelengths of the two octaves of the vegetation noise, m. Default [70, 18].
    pub vegetation_wavelength_m: [f64; 2],
    /// Weight of the second vegetation octave. Default 0.45.
    pub vegetation_detail: f64,
    /// Tree crowns per 100 m² of woodland. Default 3.5.
    pub tree_density: f64,
    /// Bushes per 100 m² of woodland (shrubs of 2–4 m between the crowns: the real crops'
    /// vegetation stands 1–2.6 m above the local ground at the median). Default 8.0.
    pub bush_density: f64,
    /// Scattered trees per 100 m² of open (non-woodland) free area. Default 0.12.
    pub open_tree_density: f64,
    /// Scattered bushes per 100 m² of open free area. Default 1.5.
    pub open_bush_density: f64,
    /// Tree crown radius, m. Default [1.5, 3.5].
    pub tree_radius_m: Span,
    /// Bush radius, m. Default [0.8, 2.2].
    pub bush_radius_m: Span,
    /// Rocks per 100 m² of free area. Default 0.15.
    pub rock_density: f64,
    /// Rock radius, m. Default [0.6, 1.5].
    pub rock_radius_m: Span,
    /// Height profile of a tree crown, bush or rock: the height falls from the drawn height at
    /// the centre by this fraction at the rim (`h(r) = H (1 − f r²/R²)`). Default 0.5.
    pub dome_falloff: f64,
    /// An instance's drawn height is at least this fraction of its class's mean height.
    /// Default 0.5.
    pub min_height_fraction: f64,
    /// Grass shoulder on each side of a trail, m: no obstacle closer to the trail edge (the
    /// real crops' maximum height rises 2–4 m within a few metres of the trail). Default 1.5.
    pub shoulder_m: f64,
    /// Width of the band beyond a trail's shoulder, outside woodland, where shrubs and young
    /// trees line the trail (the real crops' maximum height stands 2–4 m above the trail within
    /// a few metres of it, and their height contrast between path and surroundings is −0.6 to
    /// −1.05 sd), m. Default 4.
    pub edge_band_m: f64,
    /// Bushes per 100 m² of that band. Default 12.
    pub edge_bush_density: f64,
    /// Trees per 100 m² of that band. Default 3.
    pub edge_tree_density: f64,
    /// Obstacle-free radius around every junction, m. Default 12.
    pub junction_clearance_m: f64,
    /// Fraction of a trail shoulder's cells that are tall grass (noise patches). Default 0.5.
    pub shoulder_tall_grass_fraction: f64,
}

impl Default for CoverConfig {
    fn default() -> Self {
        CoverConfig {
            clearings: [5, 8],
            clearing_radius_m: [25.0, 50.0],
            clearing_offset: 0.5,
            clearing_roughness: 0.2,
            clearing_rim_wavelength_m: 12.0,
            clearing_dirt_prob: 0.4,
            clearing_tall_grass_fraction: 0.15,
            worn_track_width_m: 2.5,
            worn_track_wear: [0.3, 0.7],
            woodland_fraction: [0.5, 0.7],
            tall_grass_fraction: [0.15, 0.3],
            vegetation_wavelength_m: [70.0, 18.0],
            vegetation_detail: 0.45,
            tree_density: 3.5,
            bush_density: 8.0,
            open_tree_density: 0.12,
            open_bush_density: 1.5,
            tree_radius_m: [1.5, 3.5],
            bush_radius_m: [0.8, 2.2],
            rock_density: 0.15,
            rock_radius_m: [0.6, 1.5],
            dome_falloff: 0.5,
            min_height_fraction: 0.5,
            shoulder_m: 1.5,
            edge_band_m: 4.0,
            edge_bush_density: 12.0,
            edge_tree_density: 3.0,
            junction_clearance_m: 12.0,
            shoulder_tall_grass_fraction: 0.5,
        }
    }
}

/// Appearance and cost of one cover class.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClassParams {
    /// Traversal cost written to the `cost` map. For the obstacle classes (bush, tree, rock)
    /// it is a large finite sentinel standing for "never" (default 1000), which must exceed
    /// every traversable class's cost.
    pub cost: f64,
    /// Height of the cover above the ground, m: mean and standard deviation per instance
    /// (per tree or bush; per cell for the other classes).
    pub height_m: [f64; 2],
    /// Median of the per-cell height variance, m² (log-normal).
    pub variance_median: f64,
    /// Log-standard deviation of the per-cell height variance.
    pub variance_log_sd: f64,
    /// Mean colour under neutral lighting (red, green, blue, 0–255).
    pub rgb: [f64; 3],
}

/// The cover classes' parameters, one field per class.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClassTable {
    /// Dirt trail: smooth, bright. Default cost 0.
    pub trail: ClassParams,
    /// Bare dirt of a clearing: smooth, brown-grey. Default cost 0.3.
    pub dirt: ClassParams,
    /// Short grass: smooth, green. Default cost 0.5.
    pub short_grass: ClassParams,
    /// Tall grass: rough, light green, traversable. Default cost 2.
    pub tall_grass: ClassParams,
    /// Bush: tall, rough, dark green, not traversable. Default cost 1000 (sentinel).
    pub bush: ClassParams,
    /// Tree: tall, rough, dark green, not traversable. Default cost 1000 (sentinel).
    pub tree: ClassParams,
    /// Rock: rough, grey, not traversable. Default cost 1000 (sentinel).
    pub rock: ClassParams,
}

impl Default for ClassTable {
    fn default() -> Self {
        let c = |cost, height_m, variance_median, variance_log_sd, rgb| ClassParams {
            cost,
            height_m,
            variance_median,
            variance_log_sd,
            rgb,
        };
        ClassTable {
            trail: c(0.0, [0.0, 0.02], 0.008, 0.6, [222.0, 210.0, 200.0]),
            dirt: c(0.3, [0.03, 0.02], 0.035, 0.7, [160.0, 148.0, 124.0]),
            short_grass: c(0.5, [0.15, 0.05], 0.06, 0.8, [104.0, 128.0, 72.0]),
            tall_grass: c(2.0, [0.9, 0.3], 0.8, 0.7, [146.0, 150.0, 98.0]),
            bush: c(1000.0, [2.6, 0.8], 2.2, 0.6, [76.0, 100.0, 60.0]),
            tree: c(1000.0, [9.0, 3.0], 3.6, 0.5, [62.0, 84.0, 52.0]),
            rock: c(1000.0, [0.8, 0.4], 0.9, 0.6, [128.0, 124.0, 118.0]),
        }
    }
}

/// The per-cell point-cloud statistics.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Standard deviation of the max-height measurement noise, m. Default 0.03.
    pub height_noise_m: f64,
    /// Variance of the range noise added to every cell's height variance, m². Default 0.002.
    pub variance_floor: f64,
    /// Height variance is clipped to this value, like the real data. Default 5.
    pub variance_clip: f64,
    /// Per-scene brightness factor applied to all colours. Default [0.78, 1.02].
    pub brightness: Span,
    /// Per-scene colour temperature: red is scaled by `1 + t`, blue by `1 - t`. Default
    /// [-0.06, 0.06].
    pub colour_temperature: Span,
    /// Relative standard deviation of the per-cell brightness noise (common to the three
    /// channels). Default 0.08.
    pub luminance_noise: f64,
    /// Standard deviation of the independent per-channel colour noise added after the blur,
    /// 0–255 units. Default 4.
    pub colour_noise: f64,
    /// Amplitude of the spatially coherent tint (vegetation vigour, soil moisture), relative.
    /// Default 0.1.
    pub tint_amplitude: f64,
    /// Wavelength of the tint noise, m. Default 25.
    pub tint_wavelength_m: f64,
    /// Standard deviation of the Gaussian footprint over which a cell's colour averages the
    /// camera's pixels, m, drawn per scene. The real colour maps' autocorrelation length
    /// (6–10 cells) and cell-scale residual (4–6 units) come from this blur. Default [0.9, 1.5].
    pub colour_blur_m: Span,
    /// Width of a trail's worn verge, over which its colour fades into the neighbouring
    /// class's, m, drawn per scene (by default the whole verge lies outside the trail's edge;
    /// see [`SensorConfig::verge_inside`]). Default [0.5, 2.5].
    pub verge_m: Span,
    /// Per-scene factor on the colours of the vegetation classes (season and vigour; the two
    /// real crops' vegetation differs by ×1.3–1.5 in brightness, their trails by ×1.15).
    /// Default [0.8, 1.2].
    pub vegetation_brightness: Span,
    /// Share of the log-noise of a cell's height variance that is spatially coherent
    /// (correlation with a smooth noise field; 0 gives independent speckle). Default 0.8.
    pub variance_coherence: f64,
    /// Wavelength of the coherent part of the variance noise, m. Default 6.
    pub variance_wavelength_m: f64,
    /// Per-scene factor on the trail surface's roughness (the trail class's variance median
    /// and, through the wear, the worn tracks'), drawn log-uniformly: packed dirt, gravel and
    /// loose sand differ. Default [1, 1] (off). The two real crops' path variance differs by
    /// ×4 (0.0055 and 0.022 m²) while one trail roughness puts every scene's between 0.010
    /// and 0.014 (`kinirl dataset-stats --compare-real`); [0.25, 3] spans the real pair, but
    /// it changed neither the realism judge nor the transfer check beyond their noise (the
    /// difference is under 0.01 sd of the normalised channel), so it is not the default.
    pub trail_roughness: Span,
    /// Per-scene factor on the trail surface's colour (and so on its verges' and the worn
    /// tracks'), drawn log-uniformly: pale sand to darker dirt. Default [1, 1] (off). The two
    /// real crops' trails differ in colour where ours have one (red on the path 203 and 174,
    /// our 66th and 11th percentiles; `kinirl dataset-stats --compare-real`), and every real
    /// trail-to-surroundings contrast is below our median (red, green, blue on both crops: our
    /// 9th–41st percentiles). [0.82, 1.04] was chosen to span the pair (so its comparison is no
    /// evidence; the judge and the transfer check are): the judge was unchanged, the transfer
    /// check split (demo_input better on every seed, the narrow trail worse on two of
    /// three; docs/REALISM_LOG.md), so it is not the default.
    pub trail_brightness: Span,
    /// Per-scene share of the dirt class's colour in the trail surface's (after
    /// `trail_brightness`; and so in its verges' and the worn tracks'), drawn uniformly: 0 is
    /// the trail class's pale sand, 1 the dirt class's darker, yellower dirt — the "pale sand
    /// to dark dirt" range of issue 12, its ends taken from the class table, not from the real
    /// samples. With a dirt-coloured trail a model has to find the trail by its shape, its
    /// smoothness and its corridor rather than by one colour. Default [0, 0] (off): with [0, 1]
    /// the realism judge was unchanged and the authors' model read our blue channel as less
    /// out of its distribution, but the transfer check improved on seed 0's benchmark only
    /// (docs/REALISM_LOG.md).
    pub trail_dirt: Span,
    /// Per-scene darkening of the ground under and beside tall cover (trees and bushes),
    /// drawn uniformly: a cell of bare ground, grass or trail whose surroundings are all tall
    /// cover is this much darker (every colour channel), one in the open not at all, in
    /// proportion to the share of tall cover within about [`SensorConfig::canopy_radius_m`]
    /// (shade, and the under-canopy light a vehicle's camera sees). A trail through woodland
    /// is then darker than one across open ground, as shade makes it, and a model has to
    /// recognise a shaded trail by more than its brightness. Default [0, 0] (off): with
    /// [0, 0.8] the judge and the authors' reading of our blue were unchanged and the transfer
    /// check's narrow trail no better on seed 0's benchmark or on seed 33's (docs/REALISM_LOG.md).
    pub canopy_shade: Span,
    /// Standard deviation of the Gaussian over which the share of tall cover around a cell
    /// is taken for [`SensorConfig::canopy_shade`], m (the reach of a canopy's shadow).
    /// Default 2.
    pub canopy_radius_m: f64,
    /// Per-scene share of the verge ([`SensorConfig::verge_m`]) that lies inside the trail's
    /// edge, drawn uniformly: the colour fades from the trail's, at that depth inside the
    /// edge, into the shoulder's short grass at the edge and the neighbouring class's beyond
    /// it, while the trail's surface stays as smooth as the trail class's to its edge (the
    /// worn, grass-strewn margin of a track, or its shaded sides). With 0 the bright band
    /// includes the verge's grass beside the trail; with more, the smooth ground is wider than
    /// the bright band, as on both real samples (in `kinirl dataset-stats --compare-real`'s
    /// profiles across the path their low variance reaches beyond their luminance band, and
    /// the path runs at half the band's half width from its middle, our 96th percentile).
    /// Default [0, 0] (off): it did not help the transfer check's narrow trail and lowered
    /// the realism judge (docs/REALISM_LOG.md).
    pub verge_inside: Span,
    /// Per-scene depth of every trail's worn line below the ground beside it, m, drawn
    /// uniformly (the lowering of the max height at the line's centre; see `worn_lines`).
    /// Default [0, 0] (off): with [0, 0.2], `worn_line_shade` [0, 0.3] and
    /// `driving.worn_line_follow` 0.8 the transfer check's narrow trail was better on seed 0's
    /// benchmark and worse on seed 33's and seed 7's (docs/REALISM_LOG.md).
    pub worn_line_depth_m: Span,
    /// Per-scene darkening of every trail's worn line (every colour channel, at its centre),
    /// drawn uniformly. Default [0, 0] (off).
    pub worn_line_shade: Span,
    /// Width of a worn line (one vehicle's track), m. Default 2.
    pub worn_line_width_m: f64,
    /// Per-scene darkening of the trail surface's stains (wet ground, darker soil, leaf
    /// litter: every colour channel, in full where the stain noise exceeds one half), drawn
    /// uniformly. The stains are patches of gradient noise of
    /// [`SensorConfig::trail_stain_wavelength_m`] on the trail's colour alone: the ground
    /// under them is as smooth and costs as little as the rest of the trail, and drivers cross
    /// them as they cross the rest, so that a trail's brightness varies where its drivability
    /// does not. Default [0, 0] (off): with [0, 0.5] the judge was unchanged and demo_input's
    /// transfer better on the benchmarks of seeds 0 and 33, but the narrow trail's no better
    /// than the seeds' spread there and worse on seed 7's, and our models still turn towards
    /// its band's bright middle (docs/REALISM_LOG.md).
    pub trail_stains: Span,
    /// Wavelength of the trail stains' noise, m. Default 4.
    pub trail_stain_wavelength_m: f64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        SensorConfig {
            height_noise_m: 0.03,
            variance_floor: 0.002,
            variance_clip: 5.0,
            brightness: [0.78, 1.02],
            colour_temperature: [-0.06, 0.06],
            luminance_noise: 0.08,
            colour_noise: 4.0,
            tint_amplitude: 0.1,
            tint_wavelength_m: 25.0,
            colour_blur_m: [0.9, 1.5],
            verge_m: [0.5, 2.5],
            vegetation_brightness: [0.8, 1.2],
            variance_coherence: 0.8,
            variance_wavelength_m: 6.0,
            trail_roughness: [1.0, 1.0],
            trail_brightness: [1.0, 1.0],
            trail_dirt: [0.0, 0.0],
            canopy_shade: [0.0, 0.0],
            canopy_radius_m: 2.0,
            verge_inside: [0.0, 0.0],
            worn_line_depth_m: [0.0, 0.0],
            worn_line_shade: [0.0, 0.0],
            worn_line_width_m: 2.0,
            trail_stains: [0.0, 0.0],
            trail_stain_wavelength_m: 4.0,
        }
    }
}

/// The kinematic bicycle model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleConfig {
    /// Wheelbase L, m. Default 2.8.
    pub wheelbase_m: f64,
    /// Steering-angle limit |δ| ≤ δ_max, deg. Default 32.
    pub max_steer_deg: f64,
    /// Steering-rate limit, deg/s. Default 35.
    pub max_steer_rate_deg_s: f64,
    /// Lateral-acceleration bound a_max, m/s²: curvature ≤ a_max / v², i.e. a minimum turning
    /// radius v² / a_max. Default 4.
    pub max_lat_accel: f64,
    /// Longitudinal acceleration limit, m/s². Default 2.
    pub max_accel: f64,
    /// Braking limit, m/s². Default 4.
    pub max_brake: f64,
    /// Control and recording rate, Hz. Default 10.
    pub rate_hz: f64,
    /// Integration sub-steps per control period. Default 4.
    pub substeps: usize,
}

impl Default for VehicleConfig {
    fn default() -> Self {
        VehicleConfig {
            wheelbase_m: 2.8,
            max_steer_deg: 32.0,
            max_steer_rate_deg_s: 35.0,
            max_lat_accel: 4.0,
            max_accel: 2.0,
            max_brake: 4.0,
            rate_hz: 10.0,
            substeps: 4,
        }
    }
}

/// Route following and decisions, shared by all drivers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DrivingConfig {
    /// How far ahead the route is planned and the speed planner looks, m. Default 40.
    pub plan_horizon_m: f64,
    /// A driver chooses a branch when the junction comes this close, m (sight distance in the
    /// woods). Branches that would need harder than comfortable braking from the current
    /// speed within the remaining distance are infeasible. Default 25.
    pub decision_distance_m: f64,
    /// Comfortable braking used by the speed planner and by the feasibility test of a branch,
    /// m/s². Default 1.8.
    pub comfort_brake: f64,
    /// Time constant of the speed controller, s. Default 0.8.
    pub speed_time_constant_s: f64,
    /// Pure-pursuit lookahead at standstill, m (plus `DriverProfile::lookahead_time_s` × v).
    /// Default 3.
    pub lookahead_min_m: f64,
    /// A branch is an option only if it continues at least this far, m. Default 30.
    pub min_branch_length_m: f64,
    /// Branches that turn back by more than this are never taken, deg. Default 140.
    pub max_turn_deg: f64,
    /// A branch whose heading differs from the incoming heading by at least this much is a
    /// *turn*; below it, it keeps straight. Default 45.
    pub turn_threshold_deg: f64,
    /// Distance over which a branch's heading is measured from the junction, m. Default 10.
    pub junction_probe_m: f64,
    /// Scale of the Gumbel noise of the branch choice (logit temperature). Default 1.
    pub choice_temperature: f64,
    /// Speed a driver slows to at a junction whose turning branch (see `turn_threshold_deg`)
    /// it takes, m/s, however gentle the branch; the branch choice counts the time this
    /// costs; `null`: only the branch's curvature limits the speed. Without it, fast drivers
    /// took 45–60° branches at 5 of the 18 junctions of a 300-sample set (little braking at
    /// 6 m/s), against the benchmark's turn-vs-speed property. Default 3.5.
    pub junction_turn_speed_mps: Option<f64>,
    /// Longest route, s. Default 40.
    pub route_duration_s: f64,
    /// Routes tried per scene before giving up on its sample quota. Default 400.
    pub max_routes_per_scene: usize,
    /// Relative jitter of a route's cruise speed around the profile's speed. Default 0.06.
    pub speed_jitter: f64,
    /// Wavelength of a driver's lateral wander about the trail centre, m. Default 30.
    pub lane_wander_wavelength_m: f64,
    /// The line a driver holds across the trail, drawn per route, as a share of the room the
    /// trail leaves beside the vehicle (its half width less [`DrivingConfig::lane_margin_m`];
    /// positive: left of the centre line in the direction of travel); the wander is about this
    /// line. Real drivers hold a line of their own — one side, one worn wheel track — not the
    /// centre: on the authors' two samples the path runs half-way between the bright band's
    /// middle and its edge, beyond the 97th percentile of a benchmark whose drivers kept to the
    /// centre (`kinirl dataset-stats --compare-real`, "path's distance from the band's
    /// middle"). Default [−0.69, 0.69] with a `lane_margin_m` of 0.5 since 2026-12-22: wider
    /// than the earlier [−0.6, 0.6] with 1 m, it lowered both real samples' transfer NLL on
    /// all four benchmarks it was trained on (seeds 0, 33, 7, 11;
    /// `experiments/probe_lane_lines*.json`), with the judge a little lower on five of its
    /// seven seeds (docs/REALISM_LOG.md). The earlier drivers are `"lane_line": [-0.6, 0.6],
    /// "lane_margin_m": 1` under `driving`.
    pub lane_line: Span,
    /// How far inside the trail's edge the line keeps the vehicle's centre, m, so a narrow
    /// trail is driven down its middle. Default 0.5 (1 before 2026-12-22; see `lane_line`).
    pub lane_margin_m: f64,
    /// Share of routes, drawn per route, whose driver holds each trail's worn line (drawn per
    /// trail from [`DrivingConfig::lane_line`]; see `worn_lines`) instead of a line of their
    /// own, as drivers keep to the wheel tracks of those before them. Default 0.
    pub worn_line_follow: f64,
    /// A driver considers leaving the trail once the route is this deep inside a clearing, m.
    /// Default 4.
    pub clearing_entry_depth_m: f64,
    /// Largest curvature of a clearing arc, 1/m (also bounded by the comfortable lateral
    /// acceleration at the arc speed). Default 0.06.
    pub arc_max_curvature: f64,
    /// An arc ends where it comes this close to an obstacle or the scene edge, m. Default 2.
    pub arc_clearance_m: f64,
    /// Longest clearing arc, m. Default 120.
    pub arc_max_length_m: f64,
}

impl DrivingConfig {
    /// Whether a branch turning by `angle` (rad) is a turn (`turn_threshold_deg`).
    pub fn is_turn(&self, angle: f64) -> bool {
        angle.abs() >= self.turn_threshold_deg.to_radians()
    }
}

impl Default for DrivingConfig {
    fn default() -> Self {
        DrivingConfig {
            plan_horizon_m: 40.0,
            decision_distance_m: 25.0,
            comfort_brake: 1.8,
            speed_time_constant_s: 0.8,
            lookahead_min_m: 3.0,
            min_branch_length_m: 30.0,
            max_turn_deg: 140.0,
            turn_threshold_deg: 45.0,
            junction_probe_m: 10.0,
            choice_temperature: 1.0,
            junction_turn_speed_mps: Some(3.5),
            route_duration_s: 40.0,
            max_routes_per_scene: 400,
            speed_jitter: 0.06,
            lane_wander_wavelength_m: 30.0,
            lane_line: [-0.69, 0.69],
            lane_margin_m: 0.5,
            worn_line_follow: 0.0,
            clearing_entry_depth_m: 4.0,
            arc_max_curvature: 0.06,
            arc_clearance_m: 2.0,
            arc_max_length_m: 120.0,
        }
    }
}

/// One kind of driver.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriverProfile {
    /// Name recorded with every sample.
    pub name: String,
    /// Relative probability of the profile per route.
    pub weight: f64,
    /// Preferred cruise speed on a trail, m/s.
    pub speed_mps: f64,
    /// Speed factor off the trail (clearing arcs).
    pub offtrail_speed_factor: f64,
    /// Lateral acceleration the driver accepts in curves, m/s² (below the vehicle's bound).
    pub comfort_lat_accel: f64,
    /// Pure-pursuit lookahead per m/s of speed, s: longer lookahead cuts corners more.
    pub lookahead_time_s: f64,
    /// Half-width of the moving average that rounds the route's corners, m (corner cutting).
    pub corner_cutting_m: f64,
    /// Amplitude of the slow lateral wander about the trail centre, as a fraction of the
    /// trail's half width.
    pub lane_wander: f64,
    /// Probability of leaving the trail on an arc at each clearing the route enters.
    pub leave_trail_prob: f64,
    /// Preference for turning branches: log-odds bonus per 90° of turn (negative: prefers
    /// keeping straight).
    pub turn_preference: f64,
    /// Weight of the time lost by braking for a branch, per second (how much the driver
    /// minds slowing down). The time loss grows with the square of the speed excess, so a
    /// fast driver rarely takes a sharp branch.
    pub hurry: f64,
}

impl DriverProfile {
    /// The default profiles: from slow explorers who turn often and leave the trail to fast
    /// drivers who keep straight. Cruise speeds 1.8–6.7 m/s, so that the fastest driver's
    /// whole 6 s future fits in the 80 m crop (`SamplingConfig::whole_paths`); `hurry` is
    /// large enough (its time loss grows with the square of the speed excess, small at these
    /// speeds) that fast drivers still keep straight at junctions.
    pub fn defaults() -> Vec<DriverProfile> {
        #[allow(clippy::too_many_arguments)]
        let p = |name: &str,
                 speed_mps,
                 offtrail_speed_factor,
                 comfort_lat_accel,
                 lookahead_time_s,
                 corner_cutting_m,
                 lane_wander,
                 leave_trail_prob,
                 turn_preference,
                 hurry| DriverProfile {
            name: name.to_string(),
            weight: 1.0,
            speed_mps,
            offtrail_speed_factor,
            comfort_lat_accel,
            lookahead_time_s,
            corner_cutting_m,
            lane_wander,
            leave_trail_prob,
            turn_preference,
            hurry,
        };
        vec![
            p("explorer", 1.82, 0.9, 1.6, 0.6, 3.0, 0.3, 0.8, 1.2, 1.2),
            p("leisurely", 2.38, 0.85, 1.8, 0.6, 4.0, 0.25, 0.7, 0.8, 1.8),
            p("steady", 3.5, 0.8, 2.0, 0.7, 5.0, 0.2, 0.6, 0.2, 3.0),
            p("brisk", 4.55, 0.75, 2.3, 0.7, 6.0, 0.2, 0.5, -0.2, 4.2),
            p("commuter", 5.95, 0.7, 2.5, 0.8, 7.0, 0.15, 0.35, -0.6, 6.0),
            p("racer", 6.72, 0.7, 2.8, 0.9, 8.0, 0.1, 0.35, -0.8, 7.5),
        ]
    }
}

/// How samples are cut from a driven route.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SamplingConfig {
    /// Length of the past path before t0, s, drawn per sample (the real samples' pasts span
    /// 5.9 and 6.0 s from their first to their last cell). Default [5.5, 6.5].
    pub past_s: Span,
    /// Length of the future path after t0, s. Default 6.
    pub future_s: f64,
    /// Time between consecutive candidate t0 of one route, s, drawn per gap. Default [3, 5].
    pub spacing_s: Span,
    /// At most this many candidates of a route become samples (a random subset), so a
    /// scene's samples come from many routes and drivers. Default 3.
    pub max_samples_per_route: usize,
    /// The first t0 of a route is at least this long after the route's start plus the
    /// longest past, s (lets the start transient settle). Default 2.
    pub warmup_s: f64,
    /// Samples with a shorter future (after truncation) are rejected, cells. Default 10.
    pub min_future_cells: usize,
    /// Samples with a shorter past (after truncation) are rejected, cells. Default 5.
    pub min_past_cells: usize,
    /// The future is truncated to at most this many cells. Default 79.
    pub max_future_cells: usize,
    /// Keep only samples whose whole past (`past_s`) and future (`future_s`) lie inside the
    /// crop; `false` also keeps samples whose past or future the crop's edge cuts short.
    /// Cut samples are the fast drivers' (about 40 m / 6 s fits in the 80 m crop); neither of
    /// the real samples is cut, and on cut samples the authors' model did worse with our
    /// environment than without it (`kinirl realism`, `by_edge` and `by_border`; see
    /// docs/REALISM_LOG.md), so the default keeps whole paths only and the default
    /// drivers are slow enough for a whole 6 s future to fit. Default true.
    pub whole_paths: bool,
    /// Absolute heading change over the future below which a sample is `straight`, deg.
    /// Default 15.
    pub straight_max_deg: f64,
    /// Absolute heading change up to which a sample is `small_curve` (above: `large_curve`),
    /// deg. Default 45.
    pub small_curve_max_deg: f64,
}

impl Default for SamplingConfig {
    fn default() -> Self {
        SamplingConfig {
            past_s: [5.5, 6.5],
            future_s: 6.0,
            spacing_s: [3.0, 5.0],
            max_samples_per_route: 3,
            warmup_s: 2.0,
            min_future_cells: 10,
            min_past_cells: 5,
            max_future_cells: 79,
            whole_paths: true,
            straight_max_deg: 15.0,
            small_curve_max_deg: 45.0,
        }
    }
}

/// Definitions used by `dataset_stats`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StatsConfig {
    /// Junction samples at or below this speed at t0 are "slow", m/s. Default 3.5.
    pub slow_speed_mps: f64,
    /// Junction samples at or above this speed at t0 are "fast", m/s. Default 5.5.
    pub fast_speed_mps: f64,
    /// Number of sectors of the heading histogram. Default 12.
    pub heading_sectors: usize,
    /// How many path violations are listed in full. Default 10.
    pub listed_violations: usize,
}

impl Default for StatsConfig {
    fn default() -> Self {
        StatsConfig { slow_speed_mps: 3.5, fast_speed_mps: 5.5, heading_sectors: 12, listed_violations: 10 }
    }
}

impl StatsConfig {
    /// The speed band of a speed at t0: 0 slow (≤ `slow_speed_mps`), 1 in between, 2 fast
    /// (≥ `fast_speed_mps`).
    pub fn speed_band(&self, v: f64) -> usize {
        if v <= self.slow_speed_mps {
            0
        } else if v >= self.fast_speed_mps {
            2
        } else {
            1
        }
    }
}

/// What `write_preview` draws.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PreviewConfig {
    /// Scene overviews drawn (the first scenes). Default 2.
    pub scenes: usize,
    /// Sample crops drawn (the first samples of each situation in turn). Default 9.
    pub samples: usize,
    /// Pixels per cell of the sample crops. Default 3.
    pub crop_scale: usize,
    /// Pixels per cell of the scene overviews. Default 2.
    pub scene_scale: usize,
}

impl Default for PreviewConfig {
    fn default() -> Self {
        PreviewConfig { scenes: 2, samples: 9, crop_scale: 3, scene_scale: 2 }
    }
}

fn check(ok: bool, what: &str, detail: impl Into<String>) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(Error::invalid(format!("generator config `{what}`"), detail))
    }
}

fn span_ok(s: Span, lo: f64, hi: f64) -> bool {
    s[0].is_finite() && s[1].is_finite() && lo <= s[0] && s[0] <= s[1] && s[1] <= hi
}

impl GeneratorConfig {
    /// Number of scenes: `ceil(samples / samples_per_scene)`.
    pub fn scene_count(&self) -> usize {
        self.samples.div_ceil(self.samples_per_scene)
    }

    /// The sample quota of scene `scene`: the samples spread evenly over the scenes.
    pub fn scene_quota(&self, scene: usize) -> usize {
        let n = self.scene_count();
        self.samples / n + usize::from(scene < self.samples % n)
    }

    /// Rejects values outside their domain.
    pub fn validate(&self) -> Result<()> {
        check(self.samples > 0, "samples", "must be positive")?;
        check(self.samples_per_scene > 0, "samples_per_scene", "must be positive")?;
        check(
            self.scene_count() >= 3,
            "samples",
            format!(
                "{} samples at {} per scene give {} scenes; the three splits need at least 3",
                self.samples,
                self.samples_per_scene,
                self.scene_count()
            ),
        )?;
        check(self.grid >= 8 && self.grid.is_multiple_of(2), "grid", "must be even and at least 8")?;
        let s = &self.splits;
        check(
            s.train > 0.0 && s.val > 0.0 && s.test > 0.0 && (s.train + s.val + s.test - 1.0).abs() < 1e-9,
            "splits",
            "fractions must be positive and sum to 1",
        )?;
        check(
            self.scene.size >= 2 * self.grid,
            "scene.size",
            format!("must be at least twice the grid ({})", 2 * self.grid),
        )?;
        check(
            self.scene.time_base_unix.is_finite()
                && self.scene.scene_time_offset_s > 0.0
                && self.scene.route_time_offset_s > self.driving.route_duration_s,
            "scene",
            "time offsets must be positive, a route's longer than a route",
        )?;
        check(
            span_ok(self.terrain.base_elevation_m, -1e4, 1e4),
            "terrain.base_elevation_m",
            "must be an ordered finite range",
        )?;
        for (what, octaves) in [("terrain.octaves", &self.terrain.octaves), ("trails.meander", &self.trails.meander)] {
            check(
                octaves.iter().all(|o| o.wavelength_m > 0.0 && o.amplitude.is_finite()),
                what,
                "wavelengths must be positive and amplitudes finite",
            )?;
        }
        let t = &self.trails;
        check(
            t.main_trails[0] >= 1 && t.main_trails[0] <= t.main_trails[1],
            "trails.main_trails",
            "must be an ordered range starting at 1 or more",
        )?;
        check(
            t.cross_trails[0] <= t.cross_trails[1] && t.branches[0] <= t.branches[1],
            "trails.cross_trails/branches",
            "must be ordered ranges",
        )?;
        check(span_ok(t.width_m, 0.5, 20.0), "trails.width_m", "must lie in [0.5, 20]")?;
        check(
            span_ok(t.cross_angle_deg, 0.0, 180.0) && span_ok(t.branch_angle_deg, 1.0, 179.0),
            "trails.cross_angle_deg/branch_angle_deg",
            "must be ordered angle ranges",
        )?;
        check(
            (0.0..=1.0).contains(&t.branch_cross_prob)
                && (0.0..1.0).contains(&t.width_variation)
                && t.width_wavelength_m > 0.0
                && t.spread_fraction > 0.0
                && t.spread_fraction <= 1.0
                && t.branch_relax_m > 0.0
                && t.junction_merge_m >= 0.0
                && t.junction_spacing_m >= t.junction_merge_m,
            "trails",
            "probabilities in [0, 1], positive lengths, junction_spacing_m ≥ junction_merge_m",
        )?;
        let c = &self.cover;
        check(
            c.clearings[0] <= c.clearings[1] && span_ok(c.clearing_radius_m, 1.0, 1e4),
            "cover.clearings",
            "ordered ranges, radius ≥ 1 m",
        )?;
        check(
            span_ok(c.woodland_fraction, 0.0, 1.0)
                && span_ok(c.tall_grass_fraction, 0.0, 1.0)
                && c.woodland_fraction[1] + c.tall_grass_fraction[1] <= 1.0,
            "cover.woodland_fraction/tall_grass_fraction",
            "fractions in [0, 1] whose maxima sum to at most 1",
        )?;
        check(
            span_ok(c.worn_track_wear, 0.0, 1.0) && (0.0..=20.0).contains(&c.worn_track_width_m),
            "cover.worn_track_wear/worn_track_width_m",
            "wear in [0, 1], width in [0, 20] m",
        )?;
        check(
            [
                c.clearing_roughness,
                c.clearing_dirt_prob,
                c.clearing_tall_grass_fraction,
                c.shoulder_tall_grass_fraction,
                c.clearing_offset,
                c.dome_falloff,
                c.min_height_fraction,
            ]
            .iter()
            .all(|p| (0.0..=1.0).contains(p))
                && c.clearing_roughness < 1.0,
            "cover",
            "roughness in [0, 1) and probabilities in [0, 1]",
        )?;
        check(
            [
                c.tree_density,
                c.bush_density,
                c.open_tree_density,
                c.open_bush_density,
                c.rock_density,
                c.shoulder_m,
                c.edge_band_m,
                c.edge_bush_density,
                c.edge_tree_density,
                c.junction_clearance_m,
                c.vegetation_detail,
            ]
            .iter()
            .all(|v| v.is_finite() && *v >= 0.0)
                && c.vegetation_wavelength_m.iter().all(|w| *w > 0.0)
                && c.clearing_rim_wavelength_m > 0.0
                && span_ok(c.tree_radius_m, 0.3, 50.0)
                && span_ok(c.bush_radius_m, 0.3, 50.0)
                && span_ok(c.rock_radius_m, 0.3, 50.0),
            "cover",
            "densities and lengths must be non-negative, radii in [0.3, 50] m",
        )?;
        let classes = self.classes.iter();
        let max_traversable =
            Cover::ALL.iter().filter(|c| !c.is_obstacle()).map(|&c| c.params(&self.classes).cost).fold(0.0, f64::max);
        for (cover, (name, p)) in Cover::ALL.iter().zip(classes) {
            let cost_ok = if cover.is_obstacle() {
                p.cost.is_finite() && p.cost > max_traversable
            } else {
                p.cost.is_finite() && p.cost >= 0.0
            };
            check(
                cost_ok,
                &format!("classes.{name}.cost"),
                "finite, ≥ 0, and for obstacles above every traversable class's cost",
            )?;
            check(
                p.height_m.iter().all(|v| v.is_finite() && *v >= 0.0)
                    && p.variance_median > 0.0
                    && p.variance_log_sd >= 0.0
                    && p.rgb.iter().all(|v| (0.0..=255.0).contains(v)),
                &format!("classes.{name}"),
                "heights ≥ 0, variance median > 0, colours in [0, 255]",
            )?;
        }
        let e = &self.sensor;
        check(
            e.height_noise_m >= 0.0
                && e.variance_floor >= 0.0
                && e.variance_clip > 0.0
                && span_ok(e.brightness, 0.0, 4.0)
                && span_ok(e.colour_temperature, -1.0, 1.0)
                && e.luminance_noise >= 0.0
                && e.colour_noise >= 0.0
                && e.tint_amplitude >= 0.0
                && e.tint_wavelength_m > 0.0
                && span_ok(e.colour_blur_m, 0.0, 10.0)
                && span_ok(e.verge_m, 0.0, 10.0)
                && e.verge_m[0] > 0.0
                && span_ok(e.vegetation_brightness, 0.0, 4.0)
                && (0.0..=1.0).contains(&e.variance_coherence)
                && e.variance_wavelength_m > 0.0
                && span_ok(e.trail_roughness, 1e-3, 1e3)
                && span_ok(e.trail_brightness, 0.05, 4.0)
                && span_ok(e.trail_dirt, 0.0, 1.0)
                && span_ok(e.canopy_shade, 0.0, 1.0)
                && e.canopy_radius_m > 0.0
                && e.canopy_radius_m <= 10.0
                && span_ok(e.verge_inside, 0.0, 1.0)
                && span_ok(e.worn_line_depth_m, 0.0, 1.0)
                && span_ok(e.worn_line_shade, 0.0, 1.0)
                && e.worn_line_width_m > 0.0
                && e.worn_line_width_m <= 10.0
                && span_ok(e.trail_stains, 0.0, 1.0)
                && e.trail_stain_wavelength_m > 0.0
                && e.trail_stain_wavelength_m <= 100.0,
            "sensor",
            "noise levels ≥ 0, clip > 0, brightness and vegetation_brightness in [0, 4], \
             colour_blur_m and verge_m in [0, 10] m (verge > 0), variance_coherence in [0, 1], \
             trail_roughness in [0.001, 1000], trail_brightness in [0.05, 4], trail_dirt, \
             canopy_shade, verge_inside, worn_line_shade, worn_line_depth_m (m) and trail_stains \
             in [0, 1], canopy_radius_m and worn_line_width_m in (0, 10] m, \
             trail_stain_wavelength_m in (0, 100] m",
        )?;
        check(
            e.verge_m[1] <= self.cover.shoulder_m + 1.0,
            "sensor.verge_m",
            "must not exceed cover.shoulder_m + 1 m (how far the distance to a trail is tracked)",
        )?;
        let v = &self.vehicle;
        check(
            v.wheelbase_m > 0.0
                && v.max_steer_deg > 0.0
                && v.max_steer_deg < 90.0
                && v.max_steer_rate_deg_s > 0.0
                && v.max_lat_accel > 0.0
                && v.max_accel > 0.0
                && v.max_brake > 0.0
                && v.rate_hz > 0.0
                && v.substeps > 0,
            "vehicle",
            "all limits positive, steering below 90°",
        )?;
        let d = &self.driving;
        check(
            d.plan_horizon_m > d.junction_probe_m
                && d.decision_distance_m > 0.0
                && d.decision_distance_m <= d.plan_horizon_m
                && d.lane_wander_wavelength_m > 0.0
                && d.comfort_brake > 0.0
                && d.comfort_brake <= v.max_brake
                && d.speed_time_constant_s > 0.0
                && d.lookahead_min_m > 0.0
                && d.min_branch_length_m > d.junction_probe_m
                && d.max_turn_deg > d.turn_threshold_deg
                && d.turn_threshold_deg > 0.0
                && d.choice_temperature > 0.0
                && d.junction_turn_speed_mps.is_none_or(|v| v > 0.0)
                && d.route_duration_s > 0.0
                && d.max_routes_per_scene > 0
                && (0.0..1.0).contains(&d.speed_jitter)
                && d.clearing_entry_depth_m >= 0.0
                && d.arc_max_curvature > 0.0
                && d.arc_clearance_m >= 0.0
                && d.arc_max_length_m > 0.0
                && span_ok(d.lane_line, -1.0, 1.0)
                && d.lane_margin_m >= 0.0
                && (0.0..=1.0).contains(&d.worn_line_follow),
            "driving",
            "positive lengths and times, plan_horizon_m > junction_probe_m, \
             decision_distance_m ≤ plan_horizon_m, lane_line within [−1, 1], worn_line_follow in [0, 1], \
             min_branch_length_m > junction_probe_m, comfort_brake ≤ vehicle.max_brake, \
             max_turn_deg > turn_threshold_deg, junction_turn_speed_mps positive",
        )?;
        check(!self.drivers.is_empty(), "drivers", "at least one profile")?;
        for (k, p) in self.drivers.iter().enumerate() {
            check(
                !p.name.is_empty()
                    && p.weight >= 0.0
                    && p.speed_mps > 0.0
                    && p.offtrail_speed_factor > 0.0
                    && p.comfort_lat_accel > 0.0
                    && p.comfort_lat_accel <= v.max_lat_accel
                    && p.lookahead_time_s >= 0.0
                    && p.corner_cutting_m >= 0.0
                    && (0.0..1.0).contains(&p.lane_wander)
                    && p.lane_wander + d.lane_line[0].abs().max(d.lane_line[1].abs()) < 1.0
                    && (0.0..=1.0).contains(&p.leave_trail_prob)
                    && p.turn_preference.is_finite()
                    && p.hurry >= 0.0,
                &format!("drivers[{k}]"),
                "a name, weight ≥ 0, positive speeds, comfort_lat_accel ≤ vehicle.max_lat_accel, \
                 lane_wander in [0, 1) and below 1 − |driving.lane_line| (the line and the wander \
                 keep to the trail), leave_trail_prob in [0, 1]",
            )?;
        }
        check(self.drivers.iter().map(|p| p.weight).sum::<f64>() > 0.0, "drivers", "the weights must not all be zero")?;
        let m = &self.sampling;
        check(
            span_ok(m.past_s, 0.1, 1e3)
                && m.future_s > 0.0
                && span_ok(m.spacing_s, 0.1, 1e3)
                && m.max_samples_per_route > 0
                && m.warmup_s >= 0.0
                && m.min_future_cells >= 2
                && m.min_past_cells >= 1
                && m.max_future_cells >= m.min_future_cells
                && 0.0 < m.straight_max_deg
                && m.straight_max_deg < m.small_curve_max_deg,
            "sampling",
            "positive durations, min_future_cells ≥ 2 and ≤ max_future_cells, \
             straight_max_deg < small_curve_max_deg",
        )?;
        check(
            m.warmup_s + m.past_s[1] + m.future_s < d.route_duration_s,
            "sampling",
            "warm-up, past and future must fit in driving.route_duration_s",
        )?;
        check(
            self.stats.slow_speed_mps < self.stats.fast_speed_mps && self.stats.heading_sectors >= 2,
            "stats",
            "slow_speed_mps < fast_speed_mps, at least 2 heading sectors",
        )?;
        check(self.preview.crop_scale > 0 && self.preview.scene_scale > 0, "preview", "scales must be positive")?;
        Ok(())
    }
}

impl ClassTable {
    /// `(JSON name, parameters)` of every class, in class-id order.
    pub fn iter(&self) -> [(&'static str, &ClassParams); 7] {
        [
            ("trail", &self.trail),
            ("dirt", &self.dirt),
            ("short_grass", &self.short_grass),
            ("tall_grass", &self.tall_grass),
            ("bush", &self.bush),
            ("tree", &self.tree),
            ("rock", &self.rock),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_validates_and_round_trips() {
        let c = GeneratorConfig::default();
        c.validate().unwrap();
        let json = serde_json::to_string(&c).unwrap();
        let back: GeneratorConfig = serde_json::from_str(&json).unwrap();
        assert_eq!(back.samples, c.samples);
        assert_eq!(back.drivers, c.drivers);
        assert!(c.drivers.len() >= 6);
    }

    #[test]
    fn partial_json_takes_defaults_and_unknown_fields_are_rejected() {
        let c: GeneratorConfig = serde_json::from_str(r#"{"samples": 40, "trails": {"width_m": [3, 4]}}"#).unwrap();
        assert_eq!(c.samples, 40);
        assert_eq!(c.trails.width_m, [3.0, 4.0]);
        assert_eq!(c.trails.meander, TrailConfig::default().meander);
        assert!(serde_json::from_str::<GeneratorConfig>(r#"{"sampels": 40}"#).is_err());
    }

    #[test]
    fn validation_names_the_bad_field() {
        let mut c = GeneratorConfig { samples: 50, ..GeneratorConfig::default() };
        assert!(c.validate().is_err(), "two scenes cannot make three splits");
        c.samples_per_scene = 10;
        c.validate().unwrap();
        c.sampling.straight_max_deg = 60.0;
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("sampling"), "{e}");
        // A line so far out that the explorers' wander would leave the trail.
        let mut c = GeneratorConfig::default();
        c.driving.lane_line = [-0.8, 0.8];
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("drivers[0]") && e.contains("lane_line"), "{e}");
        c.driving.lane_line = [0.3, 0.2];
        assert!(c.validate().unwrap_err().to_string().contains("driving"));
        // The worn lines' options: a share above 1, a depth below 0, a zero width.
        let mut c = GeneratorConfig::default();
        c.driving.worn_line_follow = 1.5;
        assert!(c.validate().unwrap_err().to_string().contains("worn_line_follow"));
        let mut c = GeneratorConfig::default();
        c.sensor.worn_line_depth_m = [-0.1, 0.2];
        assert!(c.validate().unwrap_err().to_string().contains("worn_line_depth_m"));
        c.sensor.worn_line_depth_m = [0.0, 0.2];
        c.sensor.worn_line_width_m = 0.0;
        assert!(c.validate().unwrap_err().to_string().contains("worn_line_width_m"));
    }

    #[test]
    fn quotas_sum_to_the_sample_count() {
        let c = GeneratorConfig { samples: 103, samples_per_scene: 10, ..GeneratorConfig::default() };
        assert_eq!(c.scene_count(), 11);
        assert_eq!((0..11).map(|s| c.scene_quota(s)).sum::<usize>(), 103);
    }
}
