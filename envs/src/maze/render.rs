//! A top-down picture of the maze: walls, the four balls, the agent.

use super::{BALL_RADIUS, Maze2D, MazeMap, TARGETS};

pub(super) fn draw(m: &Maze2D, width: u32, height: u32, out: &mut [u8]) {
    let map = MazeMap::get();
    let (w, h) = (width as usize, height as usize);
    // Rows of the map run down the picture, columns across.
    let sx = map.cols as f32 / w as f32;
    let sy = map.rows as f32 / h as f32;
    let marker = 0.35f32;
    let agent = BALL_RADIUS.max(0.25);
    for py in 0..h {
        let x = (py as f32 + 0.5) * sy - 0.5;
        for px in 0..w {
            let y = (px as f32 + 0.5) * sx - 0.5;
            let cell = ((x + 0.5).floor() as i64, (y + 0.5).floor() as i64);
            let mut rgb = if map.is_wall(cell.0, cell.1) {
                [60, 60, 70]
            } else {
                [235, 235, 225]
            };
            for (_, (r, c), col) in TARGETS.iter() {
                let (dx, dy) = (x - *r as f32, y - *c as f32);
                if dx * dx + dy * dy <= marker * marker {
                    rgb = *col;
                }
            }
            let (dx, dy) = (x - m.pos[0], y - m.pos[1]);
            if dx * dx + dy * dy <= agent * agent {
                rgb = [20, 20, 20];
            }
            let i = (py * w + px) * 3;
            out[i..i + 3].copy_from_slice(&rgb);
        }
    }
}
