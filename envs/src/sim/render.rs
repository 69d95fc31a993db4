//! A software ray caster: one ray per pixel from a fixed camera against every collider
//! (parry's exact ray casts), Lambert shading with one directional light. No GPU, no
//! dependencies; a 128×128 frame of a table-top scene takes a few milliseconds.
//!
//! Colliders carry their colour in `user_data` ([`rgb`]), so a scene needs no separate
//! material table and every collider added to it is drawn.

use rapier3d::parry::query::{Ray, RayCast};
use rapier3d::prelude::*;

/// RGB colours, packed into a collider's `user_data` for the renderer.
pub fn rgb(r: u8, g: u8, b: u8) -> u128 {
    ((r as u128) << 16) | ((g as u128) << 8) | b as u128
}

/// Unpack a colour from a collider's `user_data`.
pub fn unpack_rgb(data: u128) -> [u8; 3] {
    [(data >> 16) as u8, (data >> 8) as u8, data as u8]
}

/// Colours of the rig's own parts.
pub mod colours {
    /// Table top.
    pub const TABLE: u128 = 0x8a_6a_4a;
    /// Floor.
    pub const FLOOR: u128 = 0x50_50_58;
    /// Gripper palm.
    pub const PALM: u128 = 0x30_30_38;
    /// Gripper fingers.
    pub const FINGER: u128 = 0xc8_c8_d0;
}

/// A pinhole camera fixed in the world, looking at a point with z up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Camera position.
    pub eye: Vector,
    /// The point the camera looks at.
    pub look_at: Vector,
    /// Vertical field of view, radians.
    pub fov_y: f32,
}

const SKY: [u8; 3] = [200, 210, 225];

/// Draw every collider of `colliders` as `camera` sees it into `out` (`width * height * 3`
/// bytes, row-major from the top-left).
pub fn draw(colliders: &ColliderSet, camera: &Camera, width: u32, height: u32, out: &mut [u8]) {
    let eye = camera.eye;
    let fwd = (camera.look_at - eye).normalize();
    let right = fwd.cross(Vector::Z).normalize();
    let up = right.cross(fwd);
    let light = Vector::new(0.3, -0.5, 1.0).normalize();
    let tan = (camera.fov_y * 0.5).tan();
    let aspect = width as f32 / height as f32;
    let shapes: Vec<(&Collider, rapier3d::parry::bounding_volume::Aabb)> = colliders
        .iter()
        .map(|(_, c)| (c, c.compute_aabb()))
        .collect();
    for py in 0..height {
        let sy = (1.0 - 2.0 * (py as f32 + 0.5) / height as f32) * tan;
        for px in 0..width {
            let sx = (2.0 * (px as f32 + 0.5) / width as f32 - 1.0) * tan * aspect;
            let dir = (fwd + right * sx + up * sy).normalize();
            let ray = Ray::new(eye, dir);
            let mut best = f32::MAX;
            let mut hit: Option<([u8; 3], Vector)> = None;
            for (c, aabb) in &shapes {
                if aabb.cast_local_ray(&ray, best, true).is_none() {
                    continue;
                }
                if let Some(i) = c
                    .shape()
                    .cast_ray_and_get_normal(c.position(), &ray, best, true)
                {
                    best = i.time_of_impact;
                    hit = Some((unpack_rgb(c.user_data), i.normal));
                }
            }
            let rgb = match hit {
                None => SKY,
                Some((col, n)) => {
                    let k = 0.35 + 0.65 * n.dot(light).abs();
                    col.map(|v| (v as f32 * k).min(255.0) as u8)
                }
            };
            let i = ((py * width + px) * 3) as usize;
            out[i..i + 3].copy_from_slice(&rgb);
        }
    }
}
