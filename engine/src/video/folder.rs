//! Folders of numbered image files (PNG, JPEG, TIFF, BMP), read in natural numeric order.

use std::cmp::Ordering;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::cache::FrameCache;
use super::{Frame, FrameSource, VideoError, VideoInfo};

/// File extensions read as frames (compared without case).
pub const IMAGE_EXTENSIONS: [&str; 6] = ["png", "jpg", "jpeg", "tif", "tiff", "bmp"];

/// Decoded frames kept for scrubbing, bytes.
const CACHE_BUDGET_BYTES: usize = 128 * 1024 * 1024;

/// A folder of numbered images, one frame per file.
pub struct ImageFolderSource {
    files: Vec<PathBuf>,
    times_s: Vec<f64>,
    info: VideoInfo,
    cache: FrameCache,
}

/// Compares two file names in natural order: digit runs by their value (`f2` < `f10`),
/// other runs by their characters, ignoring case; names equal in that order (`f2`, `f02`,
/// `F2`) are ordered by their bytes, so the order is total.
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    natural_cmp_loose(a, b).then_with(|| a.cmp(b))
}

fn natural_cmp_loose(a: &str, b: &str) -> Ordering {
    let (mut a, mut b) = (a, b);
    loop {
        match (a.is_empty(), b.is_empty()) {
            (true, true) => return Ordering::Equal,
            (true, false) => return Ordering::Less,
            (false, true) => return Ordering::Greater,
            (false, false) => {}
        }
        let (ra, rest_a) = split_run(a);
        let (rb, rest_b) = split_run(b);
        let a_digits = ra.as_bytes()[0].is_ascii_digit();
        let b_digits = rb.as_bytes()[0].is_ascii_digit();
        let order = match (a_digits, b_digits) {
            (true, true) => {
                let (ta, tb) = (ra.trim_start_matches('0'), rb.trim_start_matches('0'));
                ta.len().cmp(&tb.len()).then_with(|| ta.cmp(tb))
            }
            (false, false) => ra.to_lowercase().cmp(&rb.to_lowercase()),
            (true, false) => Ordering::Less,
            (false, true) => Ordering::Greater,
        };
        if order != Ordering::Equal {
            return order;
        }
        (a, b) = (rest_a, rest_b);
    }
}

/// Splits off the leading run of ASCII digits, or of non-digits. `s` must not be empty.
fn split_run(s: &str) -> (&str, &str) {
    let digits = s.as_bytes()[0].is_ascii_digit();
    let end = s
        .char_indices()
        .find(|&(_, c)| c.is_ascii_digit() != digits)
        .map_or(s.len(), |(i, _)| i);
    s.split_at(end)
}

fn is_frame_file(path: &Path) -> bool {
    let ext_ok = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| IMAGE_EXTENSIONS.iter().any(|x| x.eq_ignore_ascii_case(e)));
    let numbered = path
        .file_stem()
        .and_then(|s| s.to_str())
        .is_some_and(|s| s.bytes().any(|b| b.is_ascii_digit()));
    ext_ok && numbered && path.is_file()
}

impl ImageFolderSource {
    /// Lists the numbered images of `dir` and checks that they all have one size.
    ///
    /// # Errors
    /// [`VideoError::NotFound`], [`VideoError::EmptyFolder`], [`VideoError::BadFps`],
    /// [`VideoError::BadImage`] for a file whose header cannot be read,
    /// [`VideoError::SizeMismatch`] naming the first image of another size.
    pub fn open(dir: &Path, fps: f64) -> Result<Self, VideoError> {
        if !(fps.is_finite() && fps > 0.0) {
            return Err(VideoError::BadFps { fps });
        }
        let entries = std::fs::read_dir(dir).map_err(|source| match source.kind() {
            std::io::ErrorKind::NotFound => VideoError::NotFound {
                path: dir.to_path_buf(),
            },
            _ => VideoError::Io {
                source,
                path: dir.to_path_buf(),
            },
        })?;
        let mut files: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| is_frame_file(p))
            .collect();
        if files.is_empty() {
            return Err(VideoError::EmptyFolder {
                path: dir.to_path_buf(),
            });
        }
        files.sort_by(|a, b| {
            let name = |p: &PathBuf| p.file_name().map(|n| n.to_string_lossy().into_owned());
            natural_cmp(&name(a).unwrap_or_default(), &name(b).unwrap_or_default())
        });
        let dimensions = |path: &Path| {
            image::image_dimensions(path).map_err(|e| VideoError::BadImage {
                reason: e.to_string(),
                path: path.to_path_buf(),
            })
        };
        let (width, height) = dimensions(&files[0])?;
        for path in &files[1..] {
            let (w, h) = dimensions(path)?;
            if (w, h) != (width, height) {
                return Err(VideoError::SizeMismatch {
                    first_w: width,
                    first_h: height,
                    found_w: w,
                    found_h: h,
                    path: path.clone(),
                });
            }
        }
        let codec = files[0]
            .extension()
            .map(|e| e.to_string_lossy().to_lowercase())
            .unwrap_or_default();
        let times_s = (0..files.len()).map(|i| i as f64 / fps).collect();
        let info = VideoInfo {
            frame_count: files.len(),
            fps,
            width,
            height,
            codec,
            variable_frame_rate: false,
        };
        let frame_bytes = width as usize * height as usize * 3;
        Ok(Self {
            files,
            times_s,
            info,
            cache: FrameCache::with_budget(CACHE_BUDGET_BYTES, frame_bytes),
        })
    }

    /// The image files, in frame order.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }
}

impl FrameSource for ImageFolderSource {
    fn info(&self) -> &VideoInfo {
        &self.info
    }

    fn times_s(&self) -> &[f64] {
        &self.times_s
    }

    fn frame(&mut self, index: usize) -> Result<Frame, VideoError> {
        if let Some(frame) = self.cache.get(index) {
            return Ok(frame);
        }
        let frame = self.decode(index)?;
        self.cache.insert(frame.clone());
        Ok(frame)
    }

    fn frames(&mut self, indices: std::ops::Range<usize>) -> Vec<Result<Frame, VideoError>> {
        use rayon::prelude::*;
        let cached: Vec<Option<Frame>> = indices.clone().map(|i| self.cache.get(i)).collect();
        let this = &*self;
        let frames: Vec<Result<Frame, VideoError>> = indices
            .into_par_iter()
            .zip(cached)
            .map(|(index, cached)| match cached {
                Some(frame) => Ok(frame),
                None => this.decode(index),
            })
            .collect();
        for frame in frames.iter().flatten() {
            self.cache.insert(frame.clone());
        }
        frames
    }
}

impl ImageFolderSource {
    /// Reads and decodes frame `index` from its file (no cache).
    fn decode(&self, index: usize) -> Result<Frame, VideoError> {
        let Some(path) = self.files.get(index) else {
            return Err(VideoError::FrameOutOfRange {
                index,
                frame_count: self.files.len(),
            });
        };
        let image = image::open(path).map_err(|e| VideoError::BadImage {
            reason: e.to_string(),
            path: path.clone(),
        })?;
        let rgb = image.to_rgb8();
        if rgb.dimensions() != (self.info.width, self.info.height) {
            // The file changed on disk since the folder was opened.
            return Err(VideoError::SizeMismatch {
                first_w: self.info.width,
                first_h: self.info.height,
                found_w: rgb.width(),
                found_h: rgb.height(),
                path: path.clone(),
            });
        }
        Ok(Frame {
            index,
            time_s: self.times_s[index],
            rgb: Arc::new(rgb),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_order() {
        let mut names = vec!["f10.png", "f2.png", "f1.png", "F3.png", "f02.png", "a.png"];
        names.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(
            names,
            ["a.png", "f1.png", "f02.png", "f2.png", "F3.png", "f10.png"]
        );
        assert_eq!(natural_cmp("img_0009", "img_0010"), Ordering::Less);
        assert_eq!(
            natural_cmp("x99999999999999999999999", "x100000000000000000000000"),
            Ordering::Less
        );
    }
}

#[cfg(test)]
mod batch_tests {
    use super::*;

    /// Five 4 x 3 frames, frame k filled with grey 40 k.
    fn folder() -> tempfile::TempDir {
        let dir = tempfile::tempdir().expect("temp dir");
        for k in 0..5u8 {
            image::RgbImage::from_pixel(4, 3, image::Rgb([40 * k; 3]))
                .save(dir.path().join(format!("f{k}.png")))
                .expect("writes");
        }
        dir
    }

    #[test]
    fn a_batch_of_frames_is_the_frames_one_by_one() {
        let dir = folder();
        let mut batch = ImageFolderSource::open(dir.path(), 25.0).expect("opens");
        let mut single = ImageFolderSource::open(dir.path(), 25.0).expect("opens");
        // Frame 2 cached first, so the batch mixes cached and decoded frames.
        single.frame(2).expect("frame 2");
        batch.frame(2).expect("frame 2");
        let frames = batch.frames(1..5);
        assert_eq!(frames.len(), 4);
        for (k, f) in (1..5).zip(frames) {
            let f = f.expect("decoded");
            let one = single.frame(k).expect("decoded");
            assert_eq!(f.index, k);
            assert_eq!(f.time_s, one.time_s);
            assert_eq!(*f.rgb, *one.rgb);
            assert_eq!(f.rgb.get_pixel(0, 0)[0], 40 * k as u8);
        }
        // Past the end: an error in its place, the frames before still given.
        let frames = batch.frames(3..7);
        assert!(frames[0].is_ok() && frames[1].is_ok());
        assert!(matches!(
            frames[2],
            Err(VideoError::FrameOutOfRange {
                index: 5,
                frame_count: 5
            })
        ));
    }
}
