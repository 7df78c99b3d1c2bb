//! Connected components of a mask, labelled by runs.
//!
//! One scan finds each row's runs of pixels that belong; a run is joined (union-find) to the
//! runs of the row above that it touches. A silhouette of a few hundred rows is a few thousand
//! runs, so the work beyond the scan is small. Shared by the MoG mask's clean-up
//! ([`super::cleanup`]) and the hybrid protocol's garment labelling
//! (`hybrid::ops::label_components`), each checked against a pixel-by-pixel reference.

use image::GrayImage;

/// The pixels `[x0, x1)` of row `y`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Run {
    pub y: u32,
    pub x0: u32,
    pub x1: u32,
}

impl Run {
    pub fn len(&self) -> usize {
        (self.x1 - self.x0) as usize
    }
}

/// The runs of a mask, row by row, left to right, and the component of each.
pub(crate) struct RunComponents {
    pub runs: Vec<Run>,
    /// Per run, its component, numbered from 0 in the order of their first pixel in row-major
    /// order.
    pub component: Vec<u32>,
    /// How many components.
    pub count: usize,
}

/// The first index from `x` on where `inside` is not `state` (`row.len()` if none). Where the
/// next eight bytes are all equal (inside a silhouette, or in the background around it), they
/// are passed over in one step.
fn scan(row: &[u8], mut x: usize, inside: &impl Fn(u8) -> bool, state: bool) -> usize {
    while let Some(&b) = row.get(x) {
        if inside(b) != state {
            return x;
        }
        x += match row[x..].first_chunk::<8>() {
            Some(chunk) if u64::from_ne_bytes(*chunk) == u64::from(b) * 0x0101_0101_0101_0101 => 8,
            _ => 1,
        };
    }
    row.len()
}

/// Labels the connected components of the pixels of `mask` where `inside` holds, 8-connected
/// or 4-connected.
pub(crate) fn label_runs(
    mask: &GrayImage,
    inside: impl Fn(u8) -> bool,
    eight_connected: bool,
) -> RunComponents {
    fn find(parent: &mut [u32], mut a: u32) -> u32 {
        while parent[a as usize] != a {
            let up = parent[parent[a as usize] as usize];
            parent[a as usize] = up;
            a = up;
        }
        a
    }
    let w = mask.width() as usize;
    // A run touches one of the row above when they overlap, or, 8-connected, when they meet
    // at a corner: with `slack` = 1, [b0, b1) touches [a0, a1) iff b0 < a1 + 1 and a0 < b1 + 1.
    let slack = u32::from(eight_connected);
    let mut runs: Vec<Run> = Vec::new();
    let mut parent: Vec<u32> = Vec::new();
    let mut above = 0..0;
    for (y, row) in mask.as_raw().chunks_exact(w.max(1)).enumerate() {
        let start = runs.len();
        let mut x = 0;
        while x < w {
            let x0 = scan(row, x, &inside, false);
            if x0 >= w {
                break;
            }
            x = scan(row, x0, &inside, true);
            runs.push(Run {
                y: y as u32,
                x0: x0 as u32,
                x1: x as u32,
            });
        }
        // Runs of the row above that end left of a run touch neither it nor any to its right.
        let mut j = above.start;
        for a in start..runs.len() {
            let id = a as u32;
            parent.push(id);
            let Run { x0, x1, .. } = runs[a];
            while j < above.end && runs[j].x1 + slack <= x0 {
                j += 1;
            }
            let mut k = j;
            while k < above.end && runs[k].x0 < x1 + slack {
                let (ra, rb) = (find(&mut parent, id), find(&mut parent, k as u32));
                if ra != rb {
                    // The root stays the set's first run.
                    parent[ra.max(rb) as usize] = ra.min(rb);
                }
                k += 1;
            }
        }
        above = start..runs.len();
    }
    let mut component = vec![0u32; runs.len()];
    let mut count = 0;
    for r in 0..runs.len() {
        let root = find(&mut parent, r as u32) as usize;
        component[r] = if root == r {
            count += 1;
            count as u32 - 1
        } else {
            component[root]
        };
    }
    RunComponents {
        runs,
        component,
        count,
    }
}
