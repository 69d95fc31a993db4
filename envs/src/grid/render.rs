//! A top-down picture of the room: walls, the target corner, the agent.

use super::SIZE;

/// Draw the room with the agent at cell `agent` and the target at cell `goal` into `out`
/// (`width × height` RGB).
pub(super) fn draw(agent: (i32, i32), goal: (i32, i32), width: u32, height: u32, out: &mut [u8]) {
    let n = (SIZE + 2) as f32;
    for py in 0..height as usize {
        // y grows upwards, so the picture's top row is y = 7.
        let cy = (n - (py as f32 + 0.5) * n / height as f32).floor() as i32;
        for px in 0..width as usize {
            let cx = ((px as f32 + 0.5) * n / width as f32).floor() as i32;
            let rgb = if cx < 1 || cy < 1 || cx > SIZE || cy > SIZE {
                [90, 90, 90]
            } else if (cx, cy) == agent {
                [220, 40, 40]
            } else if (cx, cy) == goal {
                [40, 180, 60]
            } else {
                [15, 15, 15]
            };
            let i = (py * width as usize + px) * 3;
            out[i..i + 3].copy_from_slice(&rgb);
        }
    }
}
