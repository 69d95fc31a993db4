//! A software ray caster: one ray per pixel from a fixed camera against every collider
//! (parry's exact ray casts), Lambert shading with one directional light. No GPU, no
//! dependencies; a 128×128 frame of a FactorWorld scene takes a few milliseconds.

use rapier3d::parry::query::{Ray, RayCast};
use rapier3d::prelude::*;

use super::scene::{Scene, unpack_rgb};

/// Camera position (fixed in the world, like Meta-World's `corner` cameras).
pub const EYE: Vector = Vector::new(0.62, 0.18, 0.55);
/// The point the camera looks at.
pub const LOOK_AT: Vector = Vector::new(0.0, 0.72, 0.12);
/// Vertical field of view, radians.
pub const FOV_Y: f32 = 0.85;

const SKY: [u8; 3] = [200, 210, 225];

/// Draw `scene` into `out` (`width * height * 3` bytes, row-major from the top-left).
pub fn draw(scene: &Scene, width: u32, height: u32, out: &mut [u8]) {
    let fwd = (LOOK_AT - EYE).normalize();
    let right = fwd.cross(Vector::Z).normalize();
    let up = right.cross(fwd);
    let light = Vector::new(0.3, -0.5, 1.0).normalize();
    let tan = (FOV_Y * 0.5).tan();
    let aspect = width as f32 / height as f32;
    let shapes: Vec<(&Collider, rapier3d::parry::bounding_volume::Aabb)> = scene
        .world
        .colliders
        .iter()
        .map(|(_, c)| (c, c.compute_aabb()))
        .collect();
    for py in 0..height {
        let sy = (1.0 - 2.0 * (py as f32 + 0.5) / height as f32) * tan;
        for px in 0..width {
            let sx = (2.0 * (px as f32 + 0.5) / width as f32 - 1.0) * tan * aspect;
            let dir = (fwd + right * sx + up * sy).normalize();
            let ray = Ray::new(EYE, dir);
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
