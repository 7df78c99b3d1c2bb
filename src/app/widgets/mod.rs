//! Widgets shared by the screens.

pub mod frame_view;
pub mod overlay;
pub mod timeline;
