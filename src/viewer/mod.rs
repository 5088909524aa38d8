//! The interactive viewer: every traced step (`trace/index.html`) and every prediction
//! (`prediction.html`) as one self-contained HTML page — data, script and styles inline, no
//! server, no network access (a content security policy forbids any fetch), opened from disk
//! in a browser.
//!
//! A page shows maps on the grid (input channels, reward, value, the policy per action and as
//! arrows, visitation and the gradient seed, stage-one features) with colour legends in
//! colour-blind-safe colour maps (viridis or cividis; purple–orange for signed maps), the
//! demonstrated and sampled paths, and, for a trace, the tape, per-layer statistics and the
//! training curve. Hovering a cell shows every map's value there; a click pins it, so that the
//! same cell can be followed from step to step. The page's script is `page.js` (plain, no
//! build step); its self-test (`#selftest`, see [`SELFTEST`]) is what the browser tests run.
//!
//! Maps are inlined as little-endian `f32`, base64-encoded: 6400 cells cost 34 KB, about a
//! fifth of trace's pretty-printed JSON of them (values below `f32`'s range show as 0). A page
//! is capped at [`PAGE_CAP_BYTES`]; a trace with more steps than fit shows evenly spaced ones
//! and says so on the page and on stderr.

mod prediction;
mod steps;

pub use prediction::write_prediction_viewer;
pub use steps::write_trace_viewer;

use crate::data::features::INPUT_CHANNEL_NAMES;
use crate::error::{Error, Result};
use crate::mdp::{Cell, ACTIONS, ACTION_NAMES};
use serde::Serialize;
use std::path::Path;

/// The page template; `{{TITLE}}`, `{{STYLE}}`, `{{DATA}}` and `{{SCRIPT}}` are filled in.
const TEMPLATE: &str = include_str!("page.html");
const STYLE: &str = include_str!("page.css");
const SCRIPT: &str = include_str!("page.js");

/// The URL fragment that makes a page test itself: it hovers and pins a cell (`#selftest&x=…&y=…`,
/// default the centre), moves the step slider and presses a key, and writes what it saw as JSON
/// into `<pre id="selftest-result">` (read back with Chromium's `--dump-dom`).
pub const SELFTEST: &str = "#selftest";

/// Largest page written, in bytes (50 MB: about 32 traced steps of the 80 × 80 network, at
/// about 1.5 MB each). At least one step is always shown.
pub const PAGE_CAP_BYTES: usize = 50_000_000;

/// How a map's values become colours.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
enum Scale {
    /// Linear between the map's minimum and maximum.
    Linear,
    /// `ln(v + 1e-3)` between its minimum and maximum (visitation, which spans many decades).
    Log,
    /// Symmetric about zero, in a diverging colour map (signed maps: the gradient seed).
    Diverging,
    /// Fixed to [0, 1] (probabilities).
    Unit,
}

/// One map on the grid, row-major.
#[derive(Debug, Serialize)]
struct MapLayer {
    /// Key, stable across frames (`reward`, `policy_up`, `input_3`, …).
    name: String,
    /// What the page calls it.
    title: String,
    /// The panel it is shown in.
    group: &'static str,
    scale: Scale,
    /// The values as little-endian `f32`, base64.
    data: String,
}

impl MapLayer {
    fn new(
        name: impl Into<String>,
        title: impl Into<String>,
        group: &'static str,
        scale: Scale,
        values: &[f64],
    ) -> Self {
        let bytes: Vec<u8> = values.iter().flat_map(|&v| (v as f32).to_le_bytes()).collect();
        MapLayer { name: name.into(), title: title.into(), group, scale, data: base64(&bytes) }
    }
}

/// A path drawn over the maps.
#[derive(Debug, Serialize)]
struct PathLayer {
    name: String,
    /// `past`, `future` or `sampled` (sets the colour and line style).
    kind: &'static str,
    cells: Vec<Cell>,
}

/// What the page shows of one step (or of the one prediction).
#[derive(Debug, Serialize)]
struct Frame {
    label: String,
    /// The training step (traces).
    step: Option<u64>,
    maps: Vec<MapLayer>,
    paths: Vec<PathLayer>,
    /// `(label, value)` rows of the step's summary table.
    info: Vec<(String, serde_json::Value)>,
    /// The tape (`tape.json`), traces only.
    tape: Option<serde_json::Value>,
    /// Activation and parameter statistics (`layers.json`), traces only.
    layers: Option<serde_json::Value>,
}

/// The training curve from `train_log.jsonl`.
#[derive(Debug, Default, Serialize)]
struct Curve {
    step: Vec<u64>,
    nll: Vec<Option<f64>>,
    val_nll: Vec<Option<f64>>,
    grad_norm: Vec<Option<f64>>,
}

/// An action as the page draws it.
#[derive(Debug, Serialize)]
struct Action {
    name: &'static str,
    dx: i64,
    dy: i64,
}

/// Everything a page shows.
#[derive(Debug, Serialize)]
struct Page {
    /// `trace` or `prediction`.
    kind: &'static str,
    title: String,
    rows: usize,
    cols: usize,
    actions: Vec<Action>,
    /// Shown in a banner at the top (e.g. steps left out by the size cap).
    notice: Option<String>,
    frames: Vec<Frame>,
    /// Trace only: the training curve and every traced step (shown or not).
    curve: Option<Curve>,
    traced_steps: Vec<u64>,
    code_version: String,
}

impl Page {
    fn new(kind: &'static str, title: String, g: crate::mdp::Grid) -> Self {
        Page {
            kind,
            title,
            rows: g.rows,
            cols: g.cols,
            actions: ACTION_NAMES.iter().zip(ACTIONS).map(|(&name, (dx, dy))| Action { name, dx, dy }).collect(),
            notice: None,
            frames: Vec::new(),
            curve: None,
            traced_steps: Vec::new(),
            code_version: crate::io::code_version(),
        }
    }
}

/// The ten input channels as maps.
fn input_maps(planes: &[Vec<f64>]) -> Vec<MapLayer> {
    planes
        .iter()
        .zip(INPUT_CHANNEL_NAMES)
        .enumerate()
        .map(|(k, (p, name))| {
            MapLayer::new(format!("input_{k}"), format!("{k}: {name}"), "input channels", Scale::Linear, p)
        })
        .collect()
}

/// The policy, one map per action (`prob[a]`, in [`ACTIONS`] order).
fn policy_maps(prob: &[Vec<f64>]) -> Vec<MapLayer> {
    prob.iter()
        .zip(ACTION_NAMES.iter().zip(ACTIONS))
        .map(|(p, (name, (dx, dy)))| {
            MapLayer::new(
                format!("policy_{name}"),
                format!("π({name} | s), move ({dx:+}, {dy:+})"),
                "policy",
                Scale::Unit,
                p,
            )
        })
        .collect()
}

/// Standard base64 (RFC 4648, with padding).
fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [chunk[0], chunk.get(1).copied().unwrap_or(0), chunk.get(2).copied().unwrap_or(0)];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for (i, shift) in [18, 12, 6, 0].into_iter().enumerate() {
            out.push(if i <= chunk.len() { ALPHABET[(n >> shift) as usize & 63] as char } else { '=' });
        }
    }
    out
}

/// The page's data as JSON that is safe inside `<script type="application/json">`: `<` only
/// occurs inside JSON strings, where `\u003c` means the same.
fn data_json<S: Serialize>(value: &S) -> Result<String> {
    let text = serde_json::to_string(value).map_err(|e| Error::invalid("viewer data", e.to_string()))?;
    Ok(text.replace('<', "\\u003c"))
}

/// Escapes text for HTML (and `{`, so that no placeholder can come in with it).
fn escape_html(text: &str) -> String {
    text.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;").replace('{', "&#123;")
}

/// The whole page.
fn render(page: &Page) -> Result<String> {
    Ok(TEMPLATE
        .replace("{{TITLE}}", &escape_html(&page.title))
        .replace("{{STYLE}}", STYLE)
        .replace("{{SCRIPT}}", SCRIPT)
        .replace("{{DATA}}", &data_json(page)?))
}

/// Renders `page` and writes it atomically.
fn write_page(path: &Path, page: &Page) -> Result<()> {
    crate::io::write_atomic(path, render(page)?.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc_4648_with_padding() {
        // RFC 4648, section 10.
        let cases =
            [("", ""), ("f", "Zg=="), ("fo", "Zm8="), ("foo", "Zm9v"), ("foob", "Zm9vYg=="), ("fooba", "Zm9vYmE=")];
        for (plain, encoded) in cases {
            assert_eq!(base64(plain.as_bytes()), encoded, "{plain}");
        }
        assert_eq!(base64(&[0xff, 0xfe, 0xfd]), "//79");
    }

    #[test]
    fn maps_are_little_endian_f32() {
        // 1.0f32 is 0x3f800000: bytes 00 00 80 3f.
        let m = MapLayer::new("m", "m", "g", Scale::Linear, &[1.0]);
        assert_eq!(m.data, base64(&[0, 0, 0x80, 0x3f]));
    }

    #[test]
    fn the_page_is_self_contained_and_its_data_cannot_close_the_script() {
        let mut page = Page::new("prediction", "a </script> & b".into(), crate::mdp::Grid::square(2));
        page.notice = Some("</script><script>alert(1)</script>".into());
        let html = render(&page).unwrap();
        assert_eq!(html.matches("</script>").count(), 2, "only the data and the code scripts close");
        assert!(html.contains("a &lt;/script&gt; &amp; b"));
        assert!(!html.contains("{{"), "every placeholder is filled");
        for fetch in ["<script src", "<link", "<img", "@import", "url("] {
            assert!(!html.contains(fetch), "the page would load `{fetch}`");
        }
    }
}
