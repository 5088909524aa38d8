//! PNG previews of a generated dataset, like the paper's Figure 3.
//!
//! * `preview/scene_<k>.png`: the first [`PreviewConfig::scenes`] scenes, regenerated from the
//!   manifest's configuration and seed (checked to give the listed samples): the RGB channels,
//!   junctions in yellow, every driven route in its driver's colour and every sample's t0 in
//!   white;
//! * `preview/samples.png`: [`PreviewConfig::samples`] samples taken in turn from each
//!   situation (trail, junction, clearing), one row each: RGB, max height, height variance,
//!   each with the past path in red and the future in white.
//!
//! [`PreviewConfig::scenes`]: super::config::PreviewConfig::scenes
//! [`PreviewConfig::samples`]: super::config::PreviewConfig::samples

use super::scene;
use super::sensor::channel;
use crate::data::mat::MatFile;
use crate::data::schema::{Manifest, Situation};
use crate::error::{Error, Result};
use crate::viz::{draw_cells, heatmap, rgb_image, Image, Scale};
use std::path::{Path, PathBuf};

/// Route colours by driver profile (cycled).
const PALETTE: [[u8; 3]; 8] = [
    [230, 25, 75],
    [60, 180, 75],
    [0, 130, 200],
    [245, 130, 48],
    [145, 30, 180],
    [70, 240, 240],
    [240, 50, 230],
    [210, 245, 60],
];
const PAST: [u8; 3] = [255, 0, 0];
const FUTURE: [u8; 3] = [255, 255, 255];
const JUNCTION: [u8; 3] = [255, 225, 25];
/// Gutter between panels, pixels.
const GAP: usize = 4;

/// Writes the previews of the dataset in `dir`; returns the files written.
pub fn write_preview(dir: &Path) -> Result<Vec<PathBuf>> {
    let m = Manifest::read(dir)?;
    let c = &m.config;
    let out = dir.join("preview");
    let mut written = Vec::new();
    for s in 0..c.preview.scenes.min(m.scenes.len()) {
        let run = scene::run(c, m.seed, s)?;
        let listed: Vec<f64> = m.samples.iter().filter(|x| x.scene == s).map(|x| x.t0_unix).collect();
        let regenerated: Vec<f64> = run.samples.iter().map(|x| x.t0_unix).collect();
        if listed.len() != regenerated.len() || listed.iter().zip(&regenerated).any(|(a, b)| (a - b).abs() > 1e-3) {
            return Err(Error::format(
                dir.join("manifest.json"),
                format!("scenes[{s}]"),
                "regenerating the scene does not give the listed samples (made by another code version?)",
            ));
        }
        let w = &run.world;
        let ch = &w.features.channels;
        let mut img = rgb_image(&ch[channel::RED], &ch[channel::GREEN], &ch[channel::BLUE], w.side, w.side);
        for route in &run.routes {
            let colour = PALETTE[route.profile % PALETTE.len()];
            draw_cells(
                &mut img,
                route.ticks.iter().map(|t| (t.state.x.floor() as i64, t.state.y.floor() as i64)),
                colour,
            );
        }
        for j in &w.net.junctions {
            let (x, y) = (j.pos[0].floor() as i64, j.pos[1].floor() as i64);
            draw_cells(&mut img, (-1..=1).flat_map(|a| (-1..=1).map(move |b| (x + a, y + b))), JUNCTION);
        }
        draw_cells(&mut img, run.samples.iter().map(|s| (s.cut.centre[0], s.cut.centre[1])), FUTURE);
        let path = out.join(format!("scene_{s:04}.png"));
        img.upscale(c.preview.scene_scale).save_png(&path)?;
        written.push(path);
    }
    // Samples in turn from each situation.
    let order = [Situation::Trail, Situation::Junction, Situation::Clearing];
    let mut queues: Vec<Vec<usize>> =
        order.iter().map(|&sit| (0..m.samples.len()).filter(|&k| m.samples[k].situation == sit).collect()).collect();
    let mut picked = Vec::new();
    while picked.len() < c.preview.samples && queues.iter().any(|q| !q.is_empty()) {
        for q in &mut queues {
            if picked.len() < c.preview.samples && !q.is_empty() {
                picked.push(q.remove(0));
            }
        }
    }
    let g = c.grid;
    let mut panels = Vec::new();
    for k in picked {
        let mat = MatFile::read(&dir.join(&m.samples[k].file))?;
        let feat = mat.get_shaped("feat", &[5, g, g])?.to_f32_vec();
        let cells = |name: &str| -> Result<Vec<(i64, i64)>> {
            let d = mat.get_shaped(name, &[usize::MAX, 4])?.to_f64_vec();
            Ok(d.chunks(4).map(|r| (r[0] as i64, r[1] as i64)).collect())
        };
        let (past, future) = (cells("past_traj")?, cells("future_traj")?);
        let plane = |c: usize| &feat[c * g * g..(c + 1) * g * g];
        let as_f64 = |c: usize| plane(c).iter().map(|&v| f64::from(v)).collect::<Vec<f64>>();
        let mut row = [
            rgb_image(plane(channel::RED), plane(channel::GREEN), plane(channel::BLUE), g, g),
            heatmap(&as_f64(channel::HEIGHT), g, g, Scale::Auto),
            heatmap(&as_f64(channel::VARIANCE), g, g, Scale::Fixed(0.0, c.sensor.variance_clip)),
        ];
        for img in &mut row {
            draw_cells(img, past.iter().copied(), PAST);
            draw_cells(img, future.iter().copied(), FUTURE);
            *img = img.upscale(c.preview.crop_scale);
        }
        panels.extend(row);
    }
    if !panels.is_empty() {
        let path = out.join("samples.png");
        Image::grid(&panels, 3, GAP).save_png(&path)?;
        written.push(path);
    }
    Ok(written)
}
