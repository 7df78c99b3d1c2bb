//! Points and directions in image pixels and in the walking frame.
//!
//! Image pixels: origin at the centre of the top-left pixel, `x` to the right, `y` down.
//! Walking frame: `forward` is the direction of progression in the image, `up` is `-y`
//! (`shared/spec/session-format.md`, "Coordinates").

use serde::{Deserialize, Serialize};

/// A point in full-resolution image pixels (x right, y down), sub-pixel.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(from = "[f64; 2]", into = "[f64; 2]")]
pub struct ImagePoint {
    /// Column, pixels.
    pub x: f64,
    /// Row, pixels (down).
    pub y: f64,
}

impl ImagePoint {
    /// A point at `(x, y)` pixels.
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }

    /// The vector from `self` to `other`, in pixels.
    pub fn to(self, other: Self) -> ImageVector {
        ImageVector {
            dx: other.x - self.x,
            dy: other.y - self.y,
        }
    }
}

impl From<[f64; 2]> for ImagePoint {
    fn from([x, y]: [f64; 2]) -> Self {
        Self { x, y }
    }
}

impl From<ImagePoint> for [f64; 2] {
    fn from(p: ImagePoint) -> Self {
        [p.x, p.y]
    }
}

/// A direction or displacement in image pixels (x right, y down).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ImageVector {
    /// Horizontal component, pixels (right positive).
    pub dx: f64,
    /// Vertical component, pixels (down positive).
    pub dy: f64,
}

impl ImageVector {
    /// Length in pixels.
    pub fn length_px(self) -> f64 {
        self.dx.hypot(self.dy)
    }
}

/// Direction of progression of the subject in the image.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WalkingDirection {
    /// The subject walks towards `+x`.
    LeftToRight,
    /// The subject walks towards `-x`.
    RightToLeft,
}

impl WalkingDirection {
    /// The spec's spelling (`left-to-right`, `right-to-left`).
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::LeftToRight => "left-to-right",
            Self::RightToLeft => "right-to-left",
        }
    }
}

/// A vector in the walking frame: `forward` along progression, `up` against image `y`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WalkVector {
    /// Component along the direction of progression.
    pub forward: f64,
    /// Component upwards (image `-y`).
    pub up: f64,
}

/// Expresses an image vector in the walking frame for the given direction.
pub fn walk_from_image(v: ImageVector, direction: WalkingDirection) -> WalkVector {
    let forward = match direction {
        WalkingDirection::LeftToRight => v.dx,
        WalkingDirection::RightToLeft => -v.dx,
    };
    WalkVector { forward, up: -v.dy }
}

/// `theta(v) = atan2(v_up, v_forward)` in degrees, in (-180, 180].
pub fn theta_deg(v: WalkVector) -> f64 {
    v.up.atan2(v.forward).to_degrees()
}

/// Wraps an angle in degrees to (-180, 180].
pub fn wrap_deg(angle_deg: f64) -> f64 {
    let mut a = angle_deg % 360.0;
    if a <= -180.0 {
        a += 360.0;
    } else if a > 180.0 {
        a -= 360.0;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn theta_follows_walking_direction() {
        // A segment pointing straight down has theta = -90 whichever way the subject walks.
        let down = ImageVector { dx: 0.0, dy: 10.0 };
        for dir in [WalkingDirection::LeftToRight, WalkingDirection::RightToLeft] {
            assert!((theta_deg(walk_from_image(down, dir)) + 90.0).abs() < 1e-12);
        }
        // Pointing forward and a little down.
        let fwd_ltr = ImageVector { dx: 10.0, dy: 10.0 };
        let fwd_rtl = ImageVector {
            dx: -10.0,
            dy: 10.0,
        };
        let a = theta_deg(walk_from_image(fwd_ltr, WalkingDirection::LeftToRight));
        let b = theta_deg(walk_from_image(fwd_rtl, WalkingDirection::RightToLeft));
        assert!((a + 45.0).abs() < 1e-12);
        assert!((a - b).abs() < 1e-12);
    }

    #[test]
    fn wrap_is_half_open() {
        assert_eq!(wrap_deg(180.0), 180.0);
        assert_eq!(wrap_deg(-180.0), 180.0);
        assert_eq!(wrap_deg(540.0), 180.0);
        assert_eq!(wrap_deg(-190.0), 170.0);
        assert_eq!(wrap_deg(190.0), -170.0);
        assert_eq!(wrap_deg(0.0), 0.0);
    }
}
