//! The synthetic off-road benchmark: kinirl's built-in default dataset.
//!
//! The paper's data (Zhang et al., CoRL 2018) was never released, so this module generates a
//! procedural, seeded stand-in in the authors' layout: one MAT file per demonstration with
//! `feat` (5, 80, 80) — max height, height variance, mean red, green, blue per 1 m cell —,
//! `past_traj` and `future_traj` as 4-connected cell paths with time stamps, plus the ground
//! truth the real data lacks: the `cover` class and the traversal `cost` of every cell.
//!
//! The pipeline, one module per concept, in the order it runs:
//!
//! | module | what it models |
//! | --- | --- |
//! | [`config`] | every parameter, with its default |
//! | [`noise`] | seeded gradient noise, the source of all smooth randomness |
//! | [`terrain`] | absolute elevation with multi-scale relief |
//! | [`trails`] | curved trails with T and X junctions and forks, in dominant orientations |
//! | [`cover`] | clearings, woodland, grass, trees, bushes, rocks; the cost map |
//! | [`crossings`] | clearing exits, the arcs to them, and the worn tracks along those arcs |
//! | [`worn_lines`] | the line earlier traffic wore along each trail (off by default) |
//! | [`sensor`] | the five point-cloud channels, with lighting and noise |
//! | [`vehicle`] | the kinematic bicycle model with speed-dependent limits |
//! | [`driver`] | route choice, pure pursuit, speed planning, clearing arcs |
//! | [`raster`] | continuous paths to 4-connected cell paths; the sample crop |
//! | [`scene`] | one scene's world, routes and labelled samples |
//! | [`dataset`] | the directory: MAT files, splits by scene, normalisation, manifest (its schema is [`crate::data::schema`]) |
//! | [`stats`] | what a generated set contains, checked against the real data |
//! | [`preview`] | PNG overviews of scenes and sample crops |
//!
//! The phenomena the paper relies on follow from mechanisms, not labels: slow drivers turn at
//! junctions and fast ones keep straight because braking for a sharp branch costs a fast
//! driver time and may be infeasible within the sight distance (see [`driver`]); a driver
//! crossing a clearing heads for one of its trail exits on an arc, so the curvature tells which
//! one and the map where they are, and earlier crossings have worn faint tracks along those
//! arcs; trails run in a few dominant directions
//! per site, so headings are far from uniform; most six-second stretches of trail are nearly
//! straight, so trajectory types are imbalanced.
//!
//! ```no_run
//! use kinirl::data::synthetic::{dataset_stats, generate, GeneratorConfig};
//! let dir = std::path::Path::new("data/synthetic");
//! let manifest = generate(dir, &GeneratorConfig::default(), 0, &|done, total| {
//!     eprintln!("{done}/{total}")
//! })?;
//! println!("{}", dataset_stats(dir)?);
//! # Ok::<(), kinirl::Error>(())
//! ```

pub mod config;
pub mod cover;
pub mod crossings;
pub mod dataset;
pub mod driver;
pub mod noise;
pub mod preview;
pub mod raster;
pub mod scene;
pub mod sensor;
pub mod stats;
pub mod terrain;
pub mod trails;
pub mod vehicle;
pub mod worn_lines;

pub use config::GeneratorConfig;
pub use dataset::generate;
pub use preview::write_preview;
pub use stats::{dataset_stats, DatasetStats};

use crate::rng::ChaCha8Rng;
use rand::RngExt;

/// A uniform draw from `[lo, hi]` (exactly `lo` when the span is empty).
fn draw(rng: &mut ChaCha8Rng, span: config::Span) -> f64 {
    if span[1] > span[0] {
        rng.random_range(span[0]..=span[1])
    } else {
        span[0]
    }
}

/// A log-uniform draw from `[lo, hi]`, `0 < lo` (exactly `lo` when the span is empty): for
/// factors, where ×2 and ÷2 are equally far.
fn draw_log(rng: &mut ChaCha8Rng, span: config::Span) -> f64 {
    draw(rng, [span[0].ln(), span[1].ln()]).exp()
}

/// A uniform integer from `[lo, hi]`.
fn draw_count(rng: &mut ChaCha8Rng, span: [usize; 2]) -> usize {
    rng.random_range(span[0]..=span[1])
}

/// The angle in `(-π, π]`.
fn wrap_angle(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let w = a.rem_euclid(t);
    if w > std::f64::consts::PI {
        w - t
    } else {
        w
    }
}
