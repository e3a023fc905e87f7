//! A small raster canvas for the project's pictures (loss curves, benchmark plots): lines,
//! dots and text in a 3x5 pixel font (digits, letters, a few signs; no font files needed),
//! written as PNG; [`curves`]: the training curves of `cssc train`.

pub mod curves;

use crate::formats::png;
use anyhow::Result;
use std::path::Path;

/// Series colors (matplotlib's first six).
pub const COLORS: [[u8; 3]; 6] = [
    [31, 119, 180],
    [214, 39, 40],
    [44, 160, 44],
    [148, 103, 189],
    [255, 127, 14],
    [23, 190, 207],
];

/// 3x5 glyphs, rows top to bottom, bit 2 = left column; letters are drawn as capitals.
fn glyph(c: char) -> [u8; 5] {
    match c.to_ascii_uppercase() {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        '-' => [0, 0, 7, 0, 0],
        '_' => [0, 0, 0, 0, 7],
        ':' => [0, 2, 0, 2, 0],
        '/' => [1, 1, 2, 4, 4],
        '(' => [1, 2, 2, 2, 1],
        ')' => [4, 2, 2, 2, 4],
        '%' => [5, 1, 2, 4, 5],
        '=' => [0, 7, 0, 7, 0],
        '+' => [0, 2, 7, 2, 0],
        ',' => [0, 0, 0, 2, 4],
        '\'' => [2, 2, 0, 0, 0],
        'A' => [2, 5, 7, 5, 5],
        'B' => [6, 5, 6, 5, 6],
        'C' => [3, 4, 4, 4, 3],
        'D' => [6, 5, 5, 5, 6],
        'E' => [7, 4, 6, 4, 7],
        'F' => [7, 4, 6, 4, 4],
        'G' => [3, 4, 5, 5, 3],
        'H' => [5, 5, 7, 5, 5],
        'I' => [7, 2, 2, 2, 7],
        'J' => [1, 1, 1, 5, 2],
        'K' => [5, 5, 6, 5, 5],
        'L' => [4, 4, 4, 4, 7],
        'M' => [5, 7, 7, 5, 5],
        'N' => [6, 5, 5, 5, 5],
        'O' => [2, 5, 5, 5, 2],
        'P' => [6, 5, 6, 4, 4],
        'Q' => [2, 5, 5, 6, 3],
        'R' => [6, 5, 6, 5, 5],
        'S' => [3, 4, 2, 1, 6],
        'T' => [7, 2, 2, 2, 2],
        'U' => [5, 5, 5, 5, 7],
        'V' => [5, 5, 5, 5, 2],
        'W' => [5, 5, 7, 7, 5],
        'X' => [5, 5, 2, 5, 5],
        'Y' => [5, 5, 2, 2, 2],
        'Z' => [7, 1, 2, 4, 7],
        _ => [0; 5],
    }
}

/// Width in pixels of `s` in the font at `scale`.
pub fn text_width(s: &str, scale: usize) -> usize {
    s.chars().count() * 4 * scale
}

/// Height in pixels of a line of text at `scale`.
pub fn text_height(scale: usize) -> usize {
    5 * scale
}

/// The largest scale up to `max` at which `s` fits in `width` pixels (at least 1).
pub fn fit_scale(s: &str, width: usize, max: usize) -> usize {
    (1..=max.max(1))
        .rev()
        .find(|&k| text_width(s, k) <= width)
        .unwrap_or(1)
}

/// A titled row of tiles of [`tile_grid`] (each tile row-major RGB).
pub type TileRow = (String, Vec<Vec<[u8; 3]>>);

/// Height of the title bands of [`tile_grid`].
pub const BAND: usize = 16;

/// Tiles of `tw` x `th` pixels in a grid that explains itself: a band of column titles
/// (`columns`, what each column shows) on top, and above each row a band with its title.
pub fn tile_grid(columns: &[&str], rows: &[TileRow], tw: usize, th: usize) -> Canvas {
    let cols = rows
        .iter()
        .map(|r| r.1.len())
        .max()
        .unwrap_or(0)
        .max(columns.len())
        .max(1);
    let mut c = Canvas::new(tw * cols, BAND + (BAND + th) * rows.len());
    for (k, t) in columns.iter().enumerate() {
        c.title(k * tw + 4, 0, tw.saturating_sub(8), BAND, t);
    }
    for (r, (title, tiles)) in rows.iter().enumerate() {
        let y0 = BAND + r * (BAND + th);
        c.title(4, y0, c.w - 8, BAND, title);
        for (k, px) in tiles.iter().enumerate() {
            c.blit(k * tw, y0 + BAND, tw, th, px);
        }
    }
    c
}

/// An RGB canvas, white to begin with.
pub struct Canvas {
    pub px: Vec<[u8; 3]>,
    pub w: usize,
    pub h: usize,
}

impl Canvas {
    pub fn new(w: usize, h: usize) -> Self {
        Canvas {
            px: vec![[255; 3]; w * h],
            w,
            h,
        }
    }

    pub fn set(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            self.px[y as usize * self.w + x as usize] = c;
        }
    }

    pub fn line(&mut self, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: [u8; 3]) {
        let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
        for i in 0..=n {
            let t = i as f64 / n as f64;
            self.set(
                (x0 + (x1 - x0) * t).round() as i64,
                (y0 + (y1 - y0) * t).round() as i64,
                c,
            );
        }
    }

    /// A filled square of side `2r + 1` around `(x, y)`.
    pub fn dot(&mut self, (x, y): (f64, f64), r: i64, c: [u8; 3]) {
        let (x, y) = (x.round() as i64, y.round() as i64);
        for dy in -r..=r {
            for dx in -r..=r {
                self.set(x + dx, y + dy, c);
            }
        }
    }

    /// Black text at `(x, y)` (top left), glyphs `scale` pixels per font pixel.
    pub fn text(&mut self, x: usize, y: usize, s: &str) {
        self.text_scaled(x, y, s, 1, [0, 0, 0]);
    }

    pub fn text_scaled(&mut self, x: usize, y: usize, s: &str, scale: usize, c: [u8; 3]) {
        for (k, ch) in s.chars().enumerate() {
            for (r, bits) in glyph(ch).iter().enumerate() {
                for col in 0..3 {
                    if bits >> (2 - col) & 1 == 1 {
                        for sy in 0..scale {
                            for sx in 0..scale {
                                self.set(
                                    (x + (k * 4 + col) * scale + sx) as i64,
                                    (y + r * scale + sy) as i64,
                                    c,
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    /// A title in a band of `band` pixels at `(x, y)`: `s` at the largest scale up to 2 that
    /// fits in `width`, centred vertically.
    pub fn title(&mut self, x: usize, y: usize, width: usize, band: usize, s: &str) {
        let k = fit_scale(s, width, 2);
        let dy = band.saturating_sub(text_height(k)) / 2;
        self.text_scaled(x, y + dy, s, k, [0, 0, 0]);
    }

    /// Copy an image of `w` x `h` pixels in at `(x, y)`.
    pub fn blit(&mut self, x: usize, y: usize, w: usize, h: usize, px: &[[u8; 3]]) {
        for r in 0..h {
            for c in 0..w {
                self.set((x + c) as i64, (y + r) as i64, px[r * w + c]);
            }
        }
    }

    pub fn image(self) -> png::RgbImage {
        png::RgbImage {
            width: self.w as u32,
            height: self.h as u32,
            data: self.px,
        }
    }

    pub fn save(self, path: &Path) -> Result<()> {
        png::write_rgb(path, &self.image())
    }

    /// The canvas as PNG bytes.
    pub fn png(self) -> Result<Vec<u8>> {
        png::encode_rgb(&self.image())
    }
}
