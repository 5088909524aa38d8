//! The dataset schema: splits, the labels of a sample (trajectory type, situation, junction),
//! and the manifest of a synthetic dataset directory. Real and synthetic data share it; the
//! synthetic generator ([`super::synthetic`]) writes the manifest, [`super::dataset`] reads it.
//!
//! **Trajectory types** (the paper's §4.1 breakdown) are classified in one place,
//! [`TrajectoryType::of_heading_change`]: the absolute heading change of the future path is
//! *straight* below the first threshold, a *small curve* up to **and including** the second,
//! a *large curve* beyond. The thresholds are the generator's `sampling.straight_max_deg` and
//! `sampling.small_curve_max_deg`, by default [`TRAJECTORY_THRESHOLDS_DEG`], which also
//! classify paths read without a manifest ([`TrajectoryType::of_cells`]).

use super::synthetic::GeneratorConfig;
use crate::error::{Error, Result};
use crate::mdp::grid::Cell;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A split.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// Training.
    Train,
    /// Validation (model selection).
    Val,
    /// Test (reported once).
    Test,
}

impl Split {
    /// All splits in order.
    pub const ALL: [Split; 3] = [Split::Train, Split::Val, Split::Test];

    /// Directory name.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

impl std::str::FromStr for Split {
    type Err = Error;

    fn from_str(name: &str) -> Result<Split> {
        Split::ALL
            .into_iter()
            .find(|s| s.name() == name)
            .ok_or_else(|| Error::invalid("split", format!("unknown split `{name}` (train, val or test)")))
    }
}

/// What the vehicle is doing at t0.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Situation {
    /// Following a trail, no junction ahead within the future.
    Trail,
    /// A junction lies on the future path.
    Junction,
    /// Off the trail on an arc through open ground.
    Clearing,
}

impl Situation {
    /// The label in reports and the manifest.
    pub fn name(self) -> &'static str {
        match self {
            Situation::Trail => "trail",
            Situation::Junction => "junction",
            Situation::Clearing => "clearing",
        }
    }
}

/// The shape of the future path.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrajectoryType {
    /// Heading change below the straight threshold.
    Straight,
    /// Heading change up to and including the small-curve threshold.
    SmallCurve,
    /// Larger heading change.
    LargeCurve,
}

/// Heading-change thresholds (degrees) between straight, small and large curves: the synthetic
/// generator's defaults, and what paths without a manifest are classified with.
pub const TRAJECTORY_THRESHOLDS_DEG: (f64, f64) = (15.0, 45.0);

impl TrajectoryType {
    /// The type of a future path whose heading changes by `change_deg` (absolute, degrees):
    /// straight below `straight_max_deg`, small curve up to and including
    /// `small_curve_max_deg`, large curve beyond.
    pub fn of_heading_change(change_deg: f64, straight_max_deg: f64, small_curve_max_deg: f64) -> TrajectoryType {
        if change_deg < straight_max_deg {
            TrajectoryType::Straight
        } else if change_deg <= small_curve_max_deg {
            TrajectoryType::SmallCurve
        } else {
            TrajectoryType::LargeCurve
        }
    }

    /// The type of a future cell path (no manifest), by the absolute change between its initial
    /// and final headings (each taken over up to four cells), with [`TRAJECTORY_THRESHOLDS_DEG`].
    pub fn of_cells(path: &[Cell]) -> TrajectoryType {
        let n = path.len();
        if n < 3 {
            return TrajectoryType::Straight;
        }
        let k = 4.min(n - 1);
        let heading = |a: Cell, b: Cell| ((b.1 - a.1) as f64).atan2((b.0 - a.0) as f64);
        let start = heading(path[0], path[k]);
        let end = heading(path[n - 1 - k], path[n - 1]);
        let mut change = (end - start).to_degrees().abs() % 360.0;
        if change > 180.0 {
            change = 360.0 - change;
        }
        let (straight, small) = TRAJECTORY_THRESHOLDS_DEG;
        TrajectoryType::of_heading_change(change, straight, small)
    }

    /// The label in reports and the manifest.
    pub fn name(self) -> &'static str {
        match self {
            TrajectoryType::Straight => "straight",
            TrajectoryType::SmallCurve => "small_curve",
            TrajectoryType::LargeCurve => "large_curve",
        }
    }
}

/// The junction on a sample's future.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JunctionLabel {
    /// Whether the chosen branch turns (|angle| ≥ `driving.turn_threshold_deg`).
    pub turned: bool,
    /// Signed heading change of the chosen branch, deg.
    pub turn_angle_deg: f64,
    /// Whether a branch keeping straight was on offer.
    pub straight_available: bool,
    /// Whether a turning branch was on offer.
    pub turn_available: bool,
    /// Heading changes of all branches on offer, deg.
    pub options_deg: Vec<f64>,
    /// Speed when the branch was chosen, m/s.
    pub decision_speed_mps: f64,
}

/// Identifies the directory layout and manifest schema.
pub const FORMAT: &str = "kinirl-synthetic/1";

/// A cover class as recorded in the manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClassInfo {
    /// The id stored in `cover`.
    pub id: usize,
    /// Name.
    pub name: String,
    /// Whether drivers never enter it.
    pub obstacle: bool,
    /// The cost stored in `cost`.
    pub cost: f64,
}

/// One sample of the manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SampleInfo {
    /// Identifier (`s<scene>_<index>`).
    pub id: String,
    /// Path of the MAT file relative to the dataset directory.
    pub file: String,
    /// Split.
    pub split: Split,
    /// Scene index.
    pub scene: usize,
    /// Route index within the scene.
    pub route: usize,
    /// Driver profile name.
    pub driver: String,
    /// Speed at t0, m/s.
    pub speed_mps: f64,
    /// Heading at t0, deg in [0, 360): `atan2(dy, dx)` with x the row index, y the column.
    pub heading_deg: f64,
    /// Absolute heading change from t0 to the last future cell, deg.
    pub heading_change_deg: f64,
    /// straight / small_curve / large_curve by `heading_change_deg`.
    pub trajectory_type: TrajectoryType,
    /// trail / junction / clearing.
    pub situation: Situation,
    /// For junction samples: the branch taken (`turned`, `turn_angle_deg`, ...).
    pub junction: Option<JunctionLabel>,
    /// Unix time of t0.
    pub t0_unix: f64,
    /// Number of past cells.
    pub past_len: usize,
    /// Number of future cells.
    pub future_len: usize,
}

/// The factor a manifest field defaults to when it predates the option.
fn unit_factor() -> f64 {
    1.0
}

/// Facts about one scene recorded in the manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneInfo {
    /// Scene index.
    pub scene: usize,
    /// Split name.
    pub split: String,
    /// Base elevation, m.
    pub base_elevation_m: f64,
    /// The two trail orientations, deg.
    pub orientations_deg: [f64; 2],
    /// Number of trails and junctions.
    pub trails: usize,
    /// Number of junctions.
    pub junctions: usize,
    /// Number of clearings.
    pub clearings: usize,
    /// Lighting brightness factor.
    pub brightness: f64,
    /// Lighting colour temperature.
    pub colour_temperature: f64,
    /// Factor on the trail surface's roughness (`sensor.trail_roughness`).
    pub trail_roughness: f64,
    /// Factor on the trail surface's colour (`sensor.trail_brightness`); 1 in manifests written
    /// before the option existed, which is what they generated.
    #[serde(default = "unit_factor")]
    pub trail_brightness: f64,
    /// Share of the dirt class's colour in the trail surface's (`sensor.trail_dirt`); 0 in
    /// manifests written before the option existed.
    #[serde(default)]
    pub trail_dirt: f64,
    /// Darkening of the ground under full tall cover (`sensor.canopy_shade`); 0 in manifests
    /// written before the option existed.
    #[serde(default)]
    pub canopy_shade: f64,
    /// Share of the verge inside the trail's edge (`sensor.verge_inside`); 0 in manifests
    /// written before the option existed.
    #[serde(default)]
    pub verge_inside: f64,
    /// Depth of the trails' worn lines, m (`sensor.worn_line_depth_m`); 0 in manifests
    /// written before the option existed.
    #[serde(default)]
    pub worn_line_depth_m: f64,
    /// Darkening of the trails' worn lines (`sensor.worn_line_shade`); 0 in manifests
    /// written before the option existed.
    #[serde(default)]
    pub worn_line_shade: f64,
    /// Darkening of the trail surface's stains (`sensor.trail_stains`); 0 in manifests
    /// written before the option existed.
    #[serde(default)]
    pub trail_stains: f64,
    /// Routes driven.
    pub routes: usize,
    /// Routes truncated because they entered an obstacle or left the scene.
    pub truncated_routes: usize,
    /// Samples cut.
    pub samples: usize,
}

/// Everything a dataset directory holds besides the samples.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// [`FORMAT`].
    pub format: String,
    /// `crate::io::code_version()` of the generator.
    pub code_version: String,
    /// The seed.
    pub seed: u64,
    /// The resolved generator configuration.
    pub config: GeneratorConfig,
    /// The site's dominant trail orientation, deg.
    pub site_orientation_deg: f64,
    /// The cover classes.
    pub classes: Vec<ClassInfo>,
    /// The scenes.
    pub scenes: Vec<SceneInfo>,
    /// The samples, by scene then index.
    pub samples: Vec<SampleInfo>,
}

impl Manifest {
    /// Reads `dir/manifest.json`.
    pub fn read(dir: &Path) -> Result<Manifest> {
        let path = dir.join("manifest.json");
        let bytes = crate::io::read(&path)?;
        let m: Manifest =
            serde_json::from_slice(&bytes).map_err(|e| Error::format(&path, "manifest", e.to_string()))?;
        if m.format != FORMAT {
            return Err(Error::format(&path, "format", format!("`{}` is not `{FORMAT}`", m.format)));
        }
        Ok(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::synthetic::config::SamplingConfig;

    #[test]
    fn trajectory_types_at_the_thresholds() {
        let t = |deg| TrajectoryType::of_heading_change(deg, 15.0, 45.0);
        assert_eq!(t(0.0), TrajectoryType::Straight);
        assert_eq!(t(14.9), TrajectoryType::Straight);
        assert_eq!(t(15.0), TrajectoryType::SmallCurve, "the straight threshold is exclusive");
        assert_eq!(t(45.0), TrajectoryType::SmallCurve, "the small-curve threshold is inclusive");
        assert_eq!(t(45.1), TrajectoryType::LargeCurve);
    }

    #[test]
    fn a_scene_written_before_the_colour_options_reads_as_their_defaults() {
        let old = r#"{"scene": 3, "split": "test", "base_elevation_m": 380.5, "orientations_deg": [10.0, 100.0],
            "trails": 9, "junctions": 10, "clearings": 5, "brightness": 0.9, "colour_temperature": 0.01,
            "trail_roughness": 1.0, "routes": 12, "truncated_routes": 0, "samples": 25}"#;
        let info: SceneInfo = serde_json::from_str(old).unwrap();
        assert_eq!(info.trail_brightness, 1.0);
        assert_eq!(serde_json::to_value(&info).unwrap()["trail_brightness"], 1.0);
        assert_eq!((info.trail_dirt, serde_json::to_value(&info).unwrap()["trail_dirt"].as_f64()), (0.0, Some(0.0)));
        assert_eq!((info.canopy_shade, info.verge_inside), (0.0, 0.0));
        assert_eq!((info.worn_line_depth_m, info.worn_line_shade, info.trail_stains), (0.0, 0.0, 0.0));
        // Any other field missing, or one it does not know, is still an error.
        assert!(serde_json::from_str::<SceneInfo>(&old.replace(r#""routes": 12, "#, "")).is_err());
        assert!(serde_json::from_str::<SceneInfo>(&old.replace(r#""scene": 3"#, r#""scene": 3, "x": 1"#)).is_err());
    }

    #[test]
    fn paths_without_a_manifest_use_the_generators_default_thresholds() {
        let s = SamplingConfig::default();
        assert_eq!(TRAJECTORY_THRESHOLDS_DEG, (s.straight_max_deg, s.small_curve_max_deg));
    }

    #[test]
    fn trajectory_types_from_cells() {
        let straight: Vec<Cell> = (0..20).map(|i| (40 + i, 40)).collect();
        assert_eq!(TrajectoryType::of_cells(&straight), TrajectoryType::Straight);
        let mut turn: Vec<Cell> = (0..10).map(|i| (40 + i, 40)).collect();
        turn.extend((1..10).map(|j| (49, 40 + j)));
        assert_eq!(TrajectoryType::of_cells(&turn), TrajectoryType::LargeCurve);
        // A staircase at ~27° from its start direction: small curve.
        let mut bend: Vec<Cell> = (0..8).map(|i| (40 + i, 40)).collect();
        for k in 0..6 {
            let (x, y) = *bend.last().unwrap();
            bend.push((x + 1, y));
            if k % 2 == 0 {
                bend.push((x + 1, y + 1));
            }
        }
        assert_eq!(TrajectoryType::of_cells(&bend), TrajectoryType::SmallCurve);
        // Straight along x, then a diagonal staircase: a heading change of exactly 45°, which
        // is still a small curve (as the generator labels it).
        let mut diagonal: Vec<Cell> = (0..8).map(|i| (40 + i, 40)).collect();
        for k in 0..8 {
            let (x, y) = *diagonal.last().unwrap();
            diagonal.push(if k % 2 == 0 { (x, y + 1) } else { (x + 1, y) });
        }
        let change = {
            let n = diagonal.len();
            let (a, b) = (diagonal[n - 5], diagonal[n - 1]);
            (((b.1 - a.1) as f64).atan2((b.0 - a.0) as f64)).to_degrees()
        };
        assert_eq!(change, 45.0);
        assert_eq!(TrajectoryType::of_cells(&diagonal), TrajectoryType::SmallCurve);
    }

    #[test]
    fn labels_are_the_serde_names_and_splits_parse() {
        let serde_name = |v: serde_json::Value| v.as_str().unwrap().to_string();
        for t in [TrajectoryType::Straight, TrajectoryType::SmallCurve, TrajectoryType::LargeCurve] {
            assert_eq!(t.name(), serde_name(serde_json::to_value(t).unwrap()));
        }
        for s in [Situation::Trail, Situation::Junction, Situation::Clearing] {
            assert_eq!(s.name(), serde_name(serde_json::to_value(s).unwrap()));
        }
        for s in Split::ALL {
            assert_eq!(s.name(), serde_name(serde_json::to_value(s).unwrap()));
            assert_eq!(s.name().parse::<Split>().unwrap(), s);
        }
        assert!("validation".parse::<Split>().unwrap_err().to_string().contains("validation"));
    }
}
