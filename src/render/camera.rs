//! The camera of the CPU renderer: eye, target, up and a projection, in world units (the
//! volume's box spans `[0, dims·spacing]` on each axis, voxel `i`'s centre at
//! `(i + 0.5)·spacing`).

use super::RenderError;
use glam::Vec3;

/// How pixels map to rays.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Projection {
    /// Rays from the eye through the image plane; `fov_y_degrees` is the vertical field of
    /// view, in (0, 180).
    Perspective {
        /// Vertical field of view in degrees.
        fov_y_degrees: f32,
    },
    /// Parallel rays along the view direction from a plane through the eye; `height` is the
    /// image's height in world units. Exact axis-aligned rays for tests and slice-like views.
    Orthographic {
        /// Height of the view in world units.
        height: f32,
    },
}

/// A camera looking from `eye` at `target`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Camera {
    /// Eye position (world units).
    pub eye: [f32; 3],
    /// The point the camera looks at; it projects to the image centre.
    pub target: [f32; 3],
    /// Up direction; only its component across the view direction matters. Parallel to the
    /// view direction, another axis is used instead.
    pub up: [f32; 3],
    /// Perspective or orthographic.
    pub projection: Projection,
}

impl Camera {
    /// A perspective camera.
    pub fn perspective(eye: [f32; 3], target: [f32; 3], up: [f32; 3], fov_y_degrees: f32) -> Self {
        Self {
            eye,
            target,
            up,
            projection: Projection::Perspective { fov_y_degrees },
        }
    }

    /// A perspective camera on a sphere around the centre of a box of `world_size`, at
    /// `azimuth_degrees` around +z from +x and `elevation_degrees` above the xy plane, far
    /// enough that the box's bounding sphere fills `fill` (e.g. 0.9) of the image height.
    pub fn orbit(
        world_size: [f32; 3],
        azimuth_degrees: f32,
        elevation_degrees: f32,
        fov_y_degrees: f32,
        fill: f32,
    ) -> Self {
        let size = Vec3::from(world_size);
        let centre = size * 0.5;
        let radius = size.length() * 0.5;
        let half = (fov_y_degrees.to_radians() * 0.5).clamp(1e-3, 1.5);
        let distance = radius / (half.sin() * fill.clamp(1e-3, 1.0));
        let (az, el) = (azimuth_degrees.to_radians(), elevation_degrees.to_radians());
        let dir = Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
        Self::perspective(
            (centre + dir * distance).into(),
            centre.into(),
            [0.0, 0.0, 1.0],
            fov_y_degrees,
        )
    }

    /// Precomputes the pixel-to-ray mapping for a `width`×`height` image.
    pub(crate) fn rays(&self, width: u32, height: u32) -> Result<RayGenerator, RenderError> {
        let bad = |why: &'static str| Err(RenderError::BadCamera(why));
        let (eye, target, up) = (
            Vec3::from(self.eye),
            Vec3::from(self.target),
            Vec3::from(self.up),
        );
        if !eye.is_finite() || !target.is_finite() || !up.is_finite() {
            return bad("eye, target and up must be finite");
        }
        let forward = (target - eye).normalize_or_zero();
        if forward == Vec3::ZERO {
            return bad("eye and target coincide");
        }
        let mut right = forward.cross(up).normalize_or_zero();
        if right.length_squared() < 0.5 {
            // Up is zero or along the view: take the world axis least aligned with the view.
            let alt = if forward.z.abs() < 0.9 {
                Vec3::Z
            } else {
                Vec3::Y
            };
            right = forward.cross(alt).normalize();
        }
        let true_up = right.cross(forward);
        let aspect = width as f32 / height as f32;
        let (half_h, ortho) = match self.projection {
            Projection::Perspective { fov_y_degrees } => {
                if !(fov_y_degrees > 0.0 && fov_y_degrees < 180.0) {
                    return bad("the field of view must lie in (0, 180) degrees");
                }
                ((fov_y_degrees.to_radians() * 0.5).tan(), false)
            }
            Projection::Orthographic { height } => {
                if !(height.is_finite() && height > 0.0) {
                    return bad("the orthographic height must be positive and finite");
                }
                (height * 0.5, true)
            }
        };
        Ok(RayGenerator {
            eye,
            forward,
            right: right * half_h * aspect,
            up: true_up * half_h,
            width: width as f32,
            height: height as f32,
            ortho,
        })
    }
}

/// Pixel → world ray, precomputed per frame.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RayGenerator {
    eye: Vec3,
    forward: Vec3,
    /// Right and up scaled to half the image's extent (tangent space or world units).
    right: Vec3,
    up: Vec3,
    width: f32,
    height: f32,
    ortho: bool,
}

impl RayGenerator {
    /// Origin and unit direction of the ray through the centre of pixel (x, y); y = 0 is the
    /// top row.
    #[inline]
    pub(crate) fn ray(&self, x: u32, y: u32) -> (Vec3, Vec3) {
        let sx = 2.0 * (x as f32 + 0.5) / self.width - 1.0;
        let sy = 1.0 - 2.0 * (y as f32 + 0.5) / self.height;
        let offset = self.right * sx + self.up * sy;
        if self.ortho {
            (self.eye + offset, self.forward)
        } else {
            (self.eye, (self.forward + offset).normalize())
        }
    }
}
