//! Reading the frames shown in the window on a background thread, so a slow seek in a long
//! video never blocks the UI. The newest request wins; older ones are skipped.

use std::path::PathBuf;
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::Arc;

use image::RgbImage;
use sagitta_engine::video::{self, VideoInfo};

use super::jobs::Waker;

/// What the reader thread sends back.
enum Reply {
    Opened(Result<VideoInfo, String>),
    Frame(usize, Result<Arc<RgbImage>, String>),
}

/// A video opened on its own thread, answering frame requests.
pub struct FrameReader {
    /// The video file or image folder.
    pub path: PathBuf,
    /// The rate asked for (image folders).
    pub fps: Option<f64>,
    /// The video's info once opened, or why it did not open.
    pub info: Option<Result<VideoInfo, String>>,
    requests: Sender<usize>,
    replies: Receiver<Reply>,
    requested: Option<usize>,
    /// The newest frame received: its index and pixels.
    pub frame: Option<(usize, Arc<RgbImage>)>,
    /// The last frame error.
    pub frame_error: Option<String>,
}

impl FrameReader {
    /// Opens `path` on a thread named `sagitta-frames`.
    ///
    /// # Errors
    /// The thread could not be spawned.
    pub fn open(path: PathBuf, fps: Option<f64>, waker: Waker) -> std::io::Result<Self> {
        let (req_tx, req_rx) = mpsc::channel::<usize>();
        let (rep_tx, rep_rx) = mpsc::channel();
        let thread_path = path.clone();
        std::thread::Builder::new()
            .name("sagitta-frames".into())
            .spawn(move || {
                let mut source = match video::open(&thread_path, fps) {
                    Ok(s) => {
                        let _ = rep_tx.send(Reply::Opened(Ok(s.info().clone())));
                        waker();
                        s
                    }
                    Err(e) => {
                        let _ = rep_tx.send(Reply::Opened(Err(e.to_string())));
                        waker();
                        return;
                    }
                };
                while let Ok(mut index) = req_rx.recv() {
                    // Only the newest request matters.
                    while let Ok(newer) = req_rx.try_recv() {
                        index = newer;
                    }
                    let reply = source
                        .frame(index)
                        .map(|f| f.rgb)
                        .map_err(|e| e.to_string());
                    if rep_tx.send(Reply::Frame(index, reply)).is_err() {
                        return;
                    }
                    waker();
                }
            })?;
        Ok(Self {
            path,
            fps,
            info: None,
            requests: req_tx,
            replies: rep_rx,
            requested: None,
            frame: None,
            frame_error: None,
        })
    }

    /// Asks for frame `index` unless it is already shown or asked for.
    pub fn request(&mut self, index: usize) {
        if self.requested == Some(index) {
            return;
        }
        if let Some(Ok(info)) = &self.info {
            if index >= info.frame_count {
                return;
            }
        }
        self.requested = Some(index);
        let _ = self.requests.send(index);
    }

    /// Takes the replies received; true when a new frame arrived.
    pub fn poll(&mut self) -> bool {
        let mut new_frame = false;
        while let Ok(reply) = self.replies.try_recv() {
            match reply {
                Reply::Opened(info) => self.info = Some(info),
                Reply::Frame(index, Ok(rgb)) => {
                    self.frame = Some((index, rgb));
                    self.frame_error = None;
                    new_frame = true;
                }
                Reply::Frame(index, Err(e)) => {
                    self.frame_error = Some(format!("frame {index}: {e}"));
                }
            }
        }
        new_frame
    }

    /// Frame count once opened.
    pub fn frame_count(&self) -> Option<usize> {
        match &self.info {
            Some(Ok(info)) => Some(info.frame_count),
            _ => None,
        }
    }
}
