//! Partial occlusion of a patch, seen in its own pixels.
//!
//! A patch half covered by an arm, or whose background half is crossed by the other leg,
//! often keeps a fair overall correlation (0.7–0.8) and is pulled towards the occluder. Its
//! area is cut into a grid of cells and each cell of the reference patch is correlated with
//! the same cell of the frame sampled at the patch's pose: an unoccluded patch correlates
//! well in every textured cell, an occluded one has cells that do not correlate at all,
//! whatever covers them (another segment, the other leg, the arm, an object).

/// How a patch is cut into cells and when a cell counts as covered.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CellCheck {
    /// Cells across the patch's width.
    pub columns: u32,
    /// Cells across the patch's height.
    pub rows: u32,
    /// A textured cell correlating below this with the reference is covered.
    pub min_cell_score: f64,
    /// Cells whose reference pixels vary less than this (standard deviation, grey levels)
    /// are not judged: their correlation is noise.
    pub min_cell_std: f64,
}

impl Default for CellCheck {
    /// 3 × 2 cells, covered below a correlation of 0.35, cells flatter than 4 grey levels
    /// not judged.
    fn default() -> Self {
        Self {
            columns: 3,
            rows: 2,
            min_cell_score: 0.35,
            min_cell_std: 4.0,
        }
    }
}

/// The correlation coefficient of each cell of `reference` with the same cell of `found`
/// (both `width × height`, row-major), cells in row-major order; `None` for a cell too flat
/// to judge (in the reference) or too small (under 2 × 2 pixels).
///
/// # Panics
/// When the slices do not have `width * height` values.
pub fn cell_scores(
    reference: &[f32],
    found: &[f32],
    width: usize,
    height: usize,
    check: &CellCheck,
) -> Vec<Option<f64>> {
    assert_eq!(reference.len(), width * height, "reference size");
    assert_eq!(found.len(), width * height, "found size");
    let (cols, rows) = (check.columns.max(1) as usize, check.rows.max(1) as usize);
    let mut out = Vec::with_capacity(cols * rows);
    for r in 0..rows {
        let (y0, y1) = (r * height / rows, (r + 1) * height / rows);
        for c in 0..cols {
            let (x0, x1) = (c * width / cols, (c + 1) * width / cols);
            if x1 - x0 < 2 || y1 - y0 < 2 {
                out.push(None);
                continue;
            }
            let n = ((x1 - x0) * (y1 - y0)) as f64;
            let (mut sa, mut sb, mut saa, mut sbb, mut sab) = (0.0f64, 0.0, 0.0, 0.0, 0.0);
            for y in y0..y1 {
                for x in x0..x1 {
                    let (a, b) = (
                        f64::from(reference[y * width + x]),
                        f64::from(found[y * width + x]),
                    );
                    sa += a;
                    sb += b;
                    saa += a * a;
                    sbb += b * b;
                    sab += a * b;
                }
            }
            let var_a = (saa - sa * sa / n).max(0.0);
            let var_b = (sbb - sb * sb / n).max(0.0);
            if (var_a / n).sqrt() < check.min_cell_std {
                out.push(None);
                continue;
            }
            let cov = sab - sa * sb / n;
            out.push(Some(if var_b <= 0.0 {
                0.0
            } else {
                cov / (var_a * var_b).sqrt()
            }));
        }
    }
    out
}

/// The row-major index of the cell holding pixel `(x, y)` of a `width × height` patch, with
/// the cells of [`cell_scores`].
pub fn cell_index(x: usize, y: usize, width: usize, height: usize, check: &CellCheck) -> usize {
    let (cols, rows) = (check.columns.max(1) as usize, check.rows.max(1) as usize);
    let column = (0..cols)
        .rev()
        .find(|&c| c * width / cols <= x)
        .unwrap_or(0);
    let row = (0..rows)
        .rev()
        .find(|&r| r * height / rows <= y)
        .unwrap_or(0);
    row * cols + column
}

/// Whether any judged cell correlates below [`CellCheck::min_cell_score`].
pub fn is_partly_covered(scores: &[Option<f64>], check: &CellCheck) -> bool {
    scores.iter().flatten().any(|&s| s < check.min_cell_score)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tracking::test_util::{random_image, Lcg};

    #[test]
    fn an_identical_patch_correlates_in_every_cell() {
        let mut rng = Lcg::new(3);
        let img = random_image(&mut rng, 30, 20);
        let check = CellCheck::default();
        let s = cell_scores(img.as_raw(), img.as_raw(), 30, 20, &check);
        assert_eq!(s.len(), 6);
        for v in &s {
            assert!((v.expect("textured") - 1.0).abs() < 1e-9, "{s:?}");
        }
        assert!(!is_partly_covered(&s, &check));
    }

    #[test]
    fn a_brightness_change_is_not_an_occlusion() {
        let mut rng = Lcg::new(4);
        let img = random_image(&mut rng, 30, 20);
        let brighter: Vec<f32> = img.as_raw().iter().map(|&v| 1.3 * v + 20.0).collect();
        let check = CellCheck::default();
        let s = cell_scores(img.as_raw(), &brighter, 30, 20, &check);
        assert!(!is_partly_covered(&s, &check), "{s:?}");
    }

    #[test]
    fn a_covered_corner_is_found_in_its_cell() {
        let mut rng = Lcg::new(5);
        let img = random_image(&mut rng, 30, 20);
        let other = random_image(&mut rng, 30, 20);
        // The right third of the bottom half replaced by something else.
        let mut covered = img.as_raw().clone();
        for y in 10..20 {
            for x in 20..30 {
                covered[y * 30 + x] = other.as_raw()[y * 30 + x];
            }
        }
        let check = CellCheck::default();
        let s = cell_scores(img.as_raw(), &covered, 30, 20, &check);
        for (i, v) in s.iter().enumerate() {
            let v = v.expect("textured");
            if i == 5 {
                assert!(v.abs() < 0.35, "covered cell {v}");
            } else {
                assert!((v - 1.0).abs() < 1e-9, "cell {i}: {v}");
            }
        }
        assert!(is_partly_covered(&s, &check));
        // A flat occluder (skin, a plain sleeve) is found too.
        for y in 10..20 {
            for x in 20..30 {
                covered[y * 30 + x] = 180.0;
            }
        }
        let s = cell_scores(img.as_raw(), &covered, 30, 20, &check);
        assert_eq!(s[5], Some(0.0));
    }

    #[test]
    fn pixels_fall_in_the_cells_that_score_them() {
        let check = CellCheck::default();
        for (w, h) in [(30, 20), (31, 17), (7, 5)] {
            for y in 0..h {
                for x in 0..w {
                    let i = cell_index(x, y, w, h, &check);
                    let (c, r) = (i % 3, i / 3);
                    assert!(c * w / 3 <= x && x < (c + 1) * w / 3, "{w}x{h} ({x},{y})");
                    assert!(r * h / 2 <= y && y < (r + 1) * h / 2, "{w}x{h} ({x},{y})");
                }
            }
        }
    }

    #[test]
    fn flat_cells_are_not_judged() {
        let flat = vec![100.0f32; 30 * 20];
        let mut rng = Lcg::new(6);
        let img = random_image(&mut rng, 30, 20);
        let check = CellCheck::default();
        let s = cell_scores(&flat, img.as_raw(), 30, 20, &check);
        assert!(s.iter().all(Option::is_none));
        assert!(!is_partly_covered(&s, &check));
    }
}
