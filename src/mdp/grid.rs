//! The 4-connected grid MDP of the paper (§3.1) and the authors' `OffroadGrid`.
//!
//! Conventions, as in the authors' code: a state is a cell `(x, y)` with `x` the **row** and
//! `y` the **column**, stored row-major (`s = x · cols + y`). The four deterministic actions are,
//! in order, `(0, +1)` right, `(+1, 0)` up, `(0, −1)` left, `(−1, 0)` down in `(x, y)`. A move
//! that would leave the grid keeps the vehicle where it is.

use crate::error::{Error, Result};

/// The four actions as `(dx, dy)` steps, in the authors' order.
pub const ACTIONS: [(i64, i64); 4] = [(0, 1), (1, 0), (0, -1), (-1, 0)];

/// The actions' names, in the same order (the authors' names in `(x, y)`; with row `x` drawn
/// downwards, "up" moves down the image).
pub const ACTION_NAMES: [&str; 4] = ["right", "up", "left", "down"];

/// Number of actions.
pub const N_ACTIONS: usize = 4;

/// A cell `(x = row, y = column)`.
pub type Cell = (i64, i64);

/// A rectangular grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Grid {
    /// Number of rows (extent of `x`).
    pub rows: usize,
    /// Number of columns (extent of `y`).
    pub cols: usize,
}

impl Grid {
    /// A square grid (the paper's is 80 × 80).
    pub fn square(n: usize) -> Self {
        Grid { rows: n, cols: n }
    }

    /// Number of states.
    pub fn len(&self) -> usize {
        self.rows * self.cols
    }

    /// Whether the grid has no cells.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// A per-cell map (row-major) as JSON: an array of rows.
    pub fn rows_json(&self, values: &[f64]) -> serde_json::Value {
        serde_json::Value::Array(values.chunks(self.cols).map(|row| serde_json::json!(row)).collect())
    }

    /// Whether a cell lies on the grid.
    pub fn contains(&self, (x, y): Cell) -> bool {
        x >= 0 && y >= 0 && (x as usize) < self.rows && (y as usize) < self.cols
    }

    /// Cells between an on-grid cell and the nearest border (0 on the border).
    pub fn border_distance(&self, (x, y): Cell) -> i64 {
        debug_assert!(self.contains((x, y)));
        x.min(y).min(self.rows as i64 - 1 - x).min(self.cols as i64 - 1 - y)
    }

    /// State index of an on-grid cell.
    pub fn index(&self, (x, y): Cell) -> usize {
        debug_assert!(self.contains((x, y)));
        x as usize * self.cols + y as usize
    }

    /// Cell of a state index.
    pub fn cell(&self, s: usize) -> Cell {
        ((s / self.cols) as i64, (s % self.cols) as i64)
    }

    /// The cell reached from `c` by action `a` (staying put at the border).
    pub fn step(&self, c: Cell, a: usize) -> Cell {
        let (dx, dy) = ACTIONS[a];
        let n = (c.0 + dx, c.1 + dy);
        if self.contains(n) {
            n
        } else {
            c
        }
    }

    /// The action that moves from `a` to the 4-neighbour `b`, if they are 4-neighbours.
    pub fn action_between(a: Cell, b: Cell) -> Option<usize> {
        ACTIONS.iter().position(|&(dx, dy)| (a.0 + dx, a.1 + dy) == b)
    }

    /// Checks that every cell of `path` is on the grid. The error names `source` (a file) and
    /// the offending index.
    pub fn check_cells(&self, path: &[Cell], source: &str) -> Result<()> {
        match path.iter().position(|&c| !self.contains(c)) {
            Some(i) => Err(Error::invalid(
                format!("path in {source}, index {i}"),
                format!("cell {:?} is outside the {}×{} grid", path[i], self.rows, self.cols),
            )),
            None => Ok(()),
        }
    }

    /// Checks that `path` is non-empty, on the grid and made of unit 4-connected moves. The
    /// error names `source` (a file) and the offending index.
    pub fn check_path(&self, path: &[Cell], source: &str) -> Result<()> {
        if path.is_empty() {
            return Err(Error::invalid(format!("path in {source}"), "it is empty"));
        }
        self.check_cells(path, source)?;
        for (i, &c) in path.iter().enumerate() {
            if i > 0 && Self::action_between(path[i - 1], c).is_none() {
                return Err(Error::invalid(
                    format!("path in {source}, index {i}"),
                    format!(
                        "step {:?} → {c:?} is not a 4-connected unit move (use the repair option to fill gaps)",
                        path[i - 1]
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// Fills the ghost rows of a buffer of `rows` grid rows between one ghost row above and one
/// below, each `width` wide, with the edge rows next to them: a move off the grid stays put.
pub(super) fn repeat_edge_rows(buffer: &mut [f64], rows: usize, width: usize) {
    buffer.copy_within(width..2 * width, 0);
    buffer.copy_within(rows * width..(rows + 1) * width, (rows + 1) * width);
}

/// Repairs a path that skips cells: each gap is filled with unit moves (first along `x`, then
/// along `y`), and repeated cells are dropped. Returns every output cell with the index of the
/// input point it leads to (inserted cells belong to the point after the gap). (The authors'
/// loader has a `correct_connection` for the same purpose; it can leave a diagonal step in
/// place, so this is our own rule.)
pub fn repair_path(path: &[Cell]) -> Vec<(Cell, usize)> {
    let mut out: Vec<(Cell, usize)> = Vec::with_capacity(path.len());
    for (i, &c) in path.iter().enumerate() {
        if let Some(&(last, _)) = out.last() {
            let mut cur = last;
            while (c.0 - cur.0).abs() + (c.1 - cur.1).abs() > 1 {
                cur = if cur.0 != c.0 {
                    (cur.0 + (c.0 - cur.0).signum(), cur.1)
                } else {
                    (cur.0, cur.1 + (c.1 - cur.1).signum())
                };
                out.push((cur, i));
            }
            if c == cur {
                continue;
            }
        }
        out.push((c, i));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moves_off_the_grid_stay_put() {
        let g = Grid::square(3);
        assert_eq!(g.step((0, 0), 3), (0, 0));
        assert_eq!(g.step((0, 0), 2), (0, 0));
        assert_eq!(g.step((0, 0), 0), (0, 1));
        assert_eq!(g.step((0, 0), 1), (1, 0));
        assert_eq!(g.step((2, 2), 0), (2, 2));
        assert_eq!(g.index((2, 1)), 7);
        assert_eq!(g.cell(7), (2, 1));
    }

    #[test]
    fn path_checks_name_the_index() {
        let g = Grid::square(5);
        assert!(g.check_path(&[(2, 2), (2, 3), (3, 3)], "f.mat").is_ok());
        let e = g.check_path(&[(2, 2), (2, 3), (3, 4)], "f.mat").unwrap_err().to_string();
        assert!(e.contains("f.mat") && e.contains("index 2"), "{e}");
        let e = g.check_path(&[(2, 2), (2, 2)], "f.mat").unwrap_err().to_string();
        assert!(e.contains("index 1"), "{e}");
        assert!(g.check_path(&[(5, 0)], "f.mat").unwrap_err().to_string().contains("outside"));
    }

    #[test]
    fn repair_fills_gaps_with_unit_moves() {
        let fixed: Vec<(Cell, usize)> = repair_path(&[(0, 0), (2, 1), (2, 1), (2, 2)]);
        assert_eq!(fixed, vec![((0, 0), 0), ((1, 0), 1), ((2, 0), 1), ((2, 1), 1), ((2, 2), 3)]);
        let fixed: Vec<Cell> = fixed.into_iter().map(|(c, _)| c).collect();
        assert!(Grid::square(4).check_path(&fixed, "t").is_ok());
    }
}
