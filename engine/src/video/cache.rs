//! A small least-recently-used cache of decoded frames.

use std::collections::VecDeque;

use super::Frame;

/// Keeps the most recently used frames, up to a fixed count.
///
/// Linear search is the fastest structure at this size (tens of entries).
#[derive(Debug)]
pub(crate) struct FrameCache {
    capacity: usize,
    /// Most recently used at the back.
    frames: VecDeque<Frame>,
}

/// The cache never holds fewer frames than this, whatever the budget.
const MIN_FRAMES: usize = 4;
/// Nor more than this: past it, memory matters more than speed.
const MAX_FRAMES: usize = 128;

impl FrameCache {
    /// A cache holding as many frames of `frame_bytes` as fit in `budget_bytes`.
    pub(crate) fn with_budget(budget_bytes: usize, frame_bytes: usize) -> Self {
        let capacity = (budget_bytes / frame_bytes.max(1)).clamp(MIN_FRAMES, MAX_FRAMES);
        Self {
            capacity,
            frames: VecDeque::with_capacity(capacity),
        }
    }

    /// The frame, if cached; marks it most recently used.
    pub(crate) fn get(&mut self, index: usize) -> Option<Frame> {
        let pos = self.frames.iter().position(|f| f.index == index)?;
        let frame = self.frames.remove(pos)?;
        self.frames.push_back(frame.clone());
        Some(frame)
    }

    /// Adds a frame, evicting the least recently used one when full.
    pub(crate) fn insert(&mut self, frame: Frame) {
        if let Some(pos) = self.frames.iter().position(|f| f.index == frame.index) {
            self.frames.remove(pos);
        }
        if self.frames.len() == self.capacity {
            self.frames.pop_front();
        }
        self.frames.push_back(frame);
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use image::RgbImage;

    use super::*;

    fn frame(index: usize) -> Frame {
        Frame {
            index,
            time_s: index as f64,
            rgb: Arc::new(RgbImage::new(1, 1)),
        }
    }

    #[test]
    fn evicts_least_recently_used() {
        let mut cache = FrameCache::with_budget(4, 1);
        for i in 0..4 {
            cache.insert(frame(i));
        }
        assert!(cache.get(0).is_some()); // 0 is now the most recent.
        cache.insert(frame(4)); // Evicts 1.
        assert!(cache.get(1).is_none());
        assert!(cache.get(0).is_some());
        assert!(cache.get(4).is_some());
        assert_eq!(cache.frames.len(), 4);
    }

    #[test]
    fn capacity_follows_budget_within_bounds() {
        assert_eq!(FrameCache::with_budget(100, 10).capacity, 10);
        assert_eq!(FrameCache::with_budget(1, 10).capacity, MIN_FRAMES);
        assert_eq!(FrameCache::with_budget(usize::MAX, 1).capacity, MAX_FRAMES);
    }
}
