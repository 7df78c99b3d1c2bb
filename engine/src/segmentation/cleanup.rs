//! Mask clean-up: removing small foreground blobs and filling small holes.
//!
//! Both work on 8-connected components (4-connected for the holes' background, so that a
//! diagonal gap in a silhouette's outline does not leak a hole into the background).

use image::GrayImage;

use super::runs::label_runs;
use super::{MogParams, BACKGROUND, FOREGROUND};

/// Labels the connected components of the pixels where `inside` holds; calls `decide` with
/// each component's area and whether it touches the border, and sets its pixels to `value`
/// when `decide` returns true.
///
/// Labelled by runs ([`label_runs`]); checked against a breadth-first reference in the tests.
fn rewrite_components(
    mask: &mut GrayImage,
    inside: impl Fn(u8) -> bool,
    eight_connected: bool,
    decide: impl Fn(usize, bool) -> bool,
    value: u8,
) {
    let (w, h) = mask.dimensions();
    let labelled = label_runs(mask, inside, eight_connected);
    let mut area = vec![0usize; labelled.count];
    let mut border = vec![false; labelled.count];
    for (run, &c) in labelled.runs.iter().zip(&labelled.component) {
        area[c as usize] += run.len();
        border[c as usize] |= run.y == 0 || run.y + 1 == h || run.x0 == 0 || run.x1 == w;
    }
    let rewrite: Vec<bool> = area
        .iter()
        .zip(&border)
        .map(|(&a, &b)| decide(a, b))
        .collect();
    let out: &mut [u8] = mask.as_mut();
    for (run, &c) in labelled.runs.iter().zip(&labelled.component) {
        if rewrite[c as usize] {
            let start = run.y as usize * w as usize;
            out[start + run.x0 as usize..start + run.x1 as usize].fill(value);
        }
    }
}

/// Sets to background every 8-connected foreground blob of fewer than `min_area_px` pixels.
///
/// ```
/// use sagitta_engine::segmentation::remove_small_blobs;
/// let mut mask = image::GrayImage::from_raw(4, 4, vec![
///     255, 0, 0, 0,
///     0, 0, 255, 255,
///     0, 0, 255, 255,
///     0, 0, 0, 0,
/// ]).unwrap();
/// remove_small_blobs(&mut mask, 2);
/// assert_eq!(mask.as_raw().iter().filter(|&&v| v == 255).count(), 4);
/// ```
pub fn remove_small_blobs(mask: &mut GrayImage, min_area_px: usize) {
    rewrite_components(
        mask,
        |v| v == FOREGROUND,
        true,
        |area, _| area < min_area_px,
        BACKGROUND,
    );
}

/// Sets to foreground every 4-connected background region that does not touch the image
/// border and has at most `max_area_px` pixels (the holes inside silhouettes).
///
/// ```
/// use sagitta_engine::segmentation::fill_holes;
/// let mut mask = image::GrayImage::from_raw(4, 4, vec![
///     255, 255, 255, 0,
///     255, 0, 255, 0,
///     255, 255, 255, 0,
///     0, 0, 0, 0,
/// ]).unwrap();
/// fill_holes(&mut mask, 10);
/// assert_eq!(mask.get_pixel(1, 1).0[0], 255);
/// assert_eq!(mask.get_pixel(3, 3).0[0], 0);
/// ```
pub fn fill_holes(mask: &mut GrayImage, max_area_px: usize) {
    rewrite_components(
        mask,
        |v| v != FOREGROUND,
        false,
        |area, border| !border && area <= max_area_px,
        FOREGROUND,
    );
}

/// The usual clean-up of a MoG mask: blobs below `params.min_blob_area_px` removed, then holes
/// up to `params.max_hole_area_px` filled.
pub fn clean_mask(mask: &mut GrayImage, params: &MogParams) {
    if params.min_blob_area_px > 1 {
        remove_small_blobs(mask, params.min_blob_area_px);
    }
    if params.max_hole_area_px > 0 {
        fill_holes(mask, params.max_hole_area_px);
    }
}

#[cfg(test)]
mod tests {
    use std::collections::VecDeque;

    use super::*;
    use crate::tracking::test_util::Lcg;

    /// The slow obvious reference: breadth-first search. Labels the connected components of the pixels where `inside` holds; calls `decide` with
    /// each component's pixel indices and whether it touches the border, and sets its pixels to
    /// `value` when `decide` returns true.
    fn rewrite_components_bfs(
        mask: &mut GrayImage,
        inside: impl Fn(u8) -> bool,
        eight_connected: bool,
        decide: impl Fn(usize, bool) -> bool,
        value: u8,
    ) {
        let (w, h) = (mask.width() as usize, mask.height() as usize);
        let mut seen = vec![false; w * h];
        let mut queue = VecDeque::new();
        let mut component = Vec::new();
        let offsets: &[(isize, isize)] = if eight_connected {
            &[
                (-1, -1),
                (0, -1),
                (1, -1),
                (-1, 0),
                (1, 0),
                (-1, 1),
                (0, 1),
                (1, 1),
            ]
        } else {
            &[(0, -1), (-1, 0), (1, 0), (0, 1)]
        };
        for start in 0..w * h {
            if seen[start] || !inside(mask.as_raw()[start]) {
                continue;
            }
            seen[start] = true;
            queue.push_back(start);
            component.clear();
            let mut touches_border = false;
            while let Some(i) = queue.pop_front() {
                component.push(i);
                let (x, y) = ((i % w) as isize, (i / w) as isize);
                if x == 0 || y == 0 || x as usize == w - 1 || y as usize == h - 1 {
                    touches_border = true;
                }
                for &(dx, dy) in offsets {
                    let (nx, ny) = (x + dx, y + dy);
                    if nx < 0 || ny < 0 || nx as usize >= w || ny as usize >= h {
                        continue;
                    }
                    let j = ny as usize * w + nx as usize;
                    if !seen[j] && inside(mask.as_raw()[j]) {
                        seen[j] = true;
                        queue.push_back(j);
                    }
                }
            }
            if decide(component.len(), touches_border) {
                let pixels: &mut [u8] = mask.as_mut();
                for &i in &component {
                    pixels[i] = value;
                }
            }
        }
    }

    #[test]
    fn run_labelling_equals_breadth_first_reference() {
        let mut rng = Lcg::new(31);
        for case in 0..300 {
            let (w, h) = (1 + rng.below(24) as u32, 1 + rng.below(24) as u32);
            let density = rng.unit();
            let mask = GrayImage::from_fn(w, h, |_, _| {
                image::Luma([if rng.unit() < density {
                    FOREGROUND
                } else {
                    BACKGROUND
                }])
            });
            let min_area = 1 + rng.below(6) as usize;
            for eight in [false, true] {
                for (inside_fg, value) in [(true, BACKGROUND), (false, FOREGROUND)] {
                    let inside = |v: u8| (v == FOREGROUND) == inside_fg;
                    let decide = |area: usize, border: bool| !border || area < min_area;
                    let mut fast = mask.clone();
                    rewrite_components(&mut fast, inside, eight, decide, value);
                    let mut slow = mask.clone();
                    rewrite_components_bfs(&mut slow, inside, eight, decide, value);
                    assert_eq!(fast, slow, "case {case}, eight-connected {eight}");
                }
            }
        }
    }

    fn count(mask: &GrayImage) -> usize {
        mask.as_raw().iter().filter(|&&v| v == FOREGROUND).count()
    }

    #[test]
    fn known_counts() {
        // A 6x6 ring with a 2x2 hole, a single-pixel speck, and a 3-pixel diagonal line.
        let mut mask = GrayImage::new(16, 12);
        for y in 2..8 {
            for x in 2..8 {
                let hole = (4..6).contains(&x) && (4..6).contains(&y);
                if !hole {
                    mask.put_pixel(x, y, image::Luma([FOREGROUND]));
                }
            }
        }
        mask.put_pixel(12, 2, image::Luma([FOREGROUND]));
        for k in 0..3 {
            mask.put_pixel(11 + k, 6 + k, image::Luma([FOREGROUND]));
        }
        assert_eq!(count(&mask), 32 + 1 + 3);
        let mut a = mask.clone();
        remove_small_blobs(&mut a, 2);
        assert_eq!(
            count(&a),
            32 + 3,
            "speck removed, diagonal line is one 8-blob"
        );
        remove_small_blobs(&mut a, 4);
        assert_eq!(count(&a), 32);
        fill_holes(&mut a, 3);
        assert_eq!(count(&a), 32, "hole of 4 is larger than 3");
        fill_holes(&mut a, 4);
        assert_eq!(count(&a), 36);
        // The background outside touches the border: never filled.
        fill_holes(&mut a, usize::MAX);
        assert_eq!(count(&a), 36);
    }
}
