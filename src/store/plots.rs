//! The run's two PNG plots, drawn directly (no font or system library needed): distance
//! and heading difference to the leader over time, and both trajectories from above.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

/// One tick of a simulated run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    /// Loop time, s.
    pub t: f64,
    /// Leader–follower distance, m.
    pub distance_m: f64,
    /// Leader's yaw minus the follower's, wrapped, deg.
    pub heading_diff_deg: f64,
    /// Leader position (x, y), m.
    pub leader: (f64, f64),
    /// Follower position (x, y), m.
    pub follower: (f64, f64),
}

/// A run's plotted series, bounded: past `max` rows every other row is dropped and the
/// stride doubles, so a daemon running for days keeps about `max` rows (1 MB at 20,000),
/// evenly spread over the whole run, not every tick.
#[derive(Debug, Clone)]
pub struct Series {
    rows: Vec<Row>,
    max: usize,
    stride: u64,
    seen: u64,
}

impl Series {
    /// An empty series of at most `max` rows (at least 2).
    pub fn new(max: usize) -> Self {
        Self {
            rows: Vec::new(),
            max: max.max(2),
            stride: 1,
            seen: 0,
        }
    }

    /// Offers one tick's row; kept if it falls on the stride.
    pub fn push(&mut self, row: Row) {
        if self.seen % self.stride == 0 {
            self.rows.push(row);
            if self.rows.len() >= self.max {
                let kept = std::mem::take(&mut self.rows);
                self.rows = kept.into_iter().step_by(2).collect();
                self.stride *= 2;
            }
        }
        self.seen += 1;
    }

    /// The rows kept, oldest first.
    pub fn rows(&self) -> &[Row] {
        &self.rows
    }
}

impl From<&crate::core::metrics::Tick> for Row {
    fn from(k: &crate::core::metrics::Tick) -> Row {
        Row {
            t: k.t,
            distance_m: k.distance_m(),
            heading_diff_deg: k.heading_diff_deg(),
            leader: (k.leader.0, k.leader.1),
            follower: (k.follower.0, k.follower.1),
        }
    }
}

type Rgb = [u8; 3];
const GREY: Rgb = [215, 215, 215];
const BLACK: Rgb = [30, 30, 30];
const BLUE: Rgb = [31, 90, 180];
const ORANGE: Rgb = [220, 110, 20];

/// A 5×7 font for the labels: digits, a few signs and lowercase letters.
fn glyph(c: char) -> Option<[u8; 7]> {
    let rows: [&str; 7] = match c {
        '0' => [
            ".###.", "#...#", "#..##", "#.#.#", "##..#", "#...#", ".###.",
        ],
        '1' => [
            "..#..", ".##..", "..#..", "..#..", "..#..", "..#..", ".###.",
        ],
        '2' => [
            ".###.", "#...#", "....#", "...#.", "..#..", ".#...", "#####",
        ],
        '3' => [
            "####.", "....#", "....#", ".###.", "....#", "....#", "####.",
        ],
        '4' => [
            "...#.", "..##.", ".#.#.", "#..#.", "#####", "...#.", "...#.",
        ],
        '5' => [
            "#####", "#....", "####.", "....#", "....#", "#...#", ".###.",
        ],
        '6' => [
            ".###.", "#....", "#....", "####.", "#...#", "#...#", ".###.",
        ],
        '7' => [
            "#####", "....#", "...#.", "..#..", ".#...", ".#...", ".#...",
        ],
        '8' => [
            ".###.", "#...#", "#...#", ".###.", "#...#", "#...#", ".###.",
        ],
        '9' => [
            ".###.", "#...#", "#...#", ".####", "....#", "....#", ".###.",
        ],
        '-' => [
            ".....", ".....", ".....", "#####", ".....", ".....", ".....",
        ],
        '.' => [
            ".....", ".....", ".....", ".....", ".....", ".##..", ".##..",
        ],
        '(' => [
            "...#.", "..#..", ".#...", ".#...", ".#...", "..#..", "...#.",
        ],
        ')' => [
            ".#...", "..#..", "...#.", "...#.", "...#.", "..#..", ".#...",
        ],
        ',' => [
            ".....", ".....", ".....", ".....", ".##..", "..#..", ".#...",
        ],
        'a' => [
            ".....", ".....", ".###.", "....#", ".####", "#...#", ".####",
        ],
        'c' => [
            ".....", ".....", ".###.", "#....", "#....", "#...#", ".###.",
        ],
        'd' => [
            "....#", "....#", ".####", "#...#", "#...#", "#...#", ".####",
        ],
        'e' => [
            ".....", ".....", ".###.", "#...#", "#####", "#....", ".###.",
        ],
        'f' => [
            "..##.", ".#..#", ".#...", "###..", ".#...", ".#...", ".#...",
        ],
        'g' => [
            ".....", ".####", "#...#", "#...#", ".####", "....#", ".###.",
        ],
        'h' => [
            "#....", "#....", "#.##.", "##..#", "#...#", "#...#", "#...#",
        ],
        'i' => [
            "..#..", ".....", ".##..", "..#..", "..#..", "..#..", ".###.",
        ],
        'l' => [
            ".##..", "..#..", "..#..", "..#..", "..#..", "..#..", ".###.",
        ],
        'm' => [
            ".....", ".....", "##.#.", "#.#.#", "#.#.#", "#...#", "#...#",
        ],
        'n' => [
            ".....", ".....", "#.##.", "##..#", "#...#", "#...#", "#...#",
        ],
        'o' => [
            ".....", ".....", ".###.", "#...#", "#...#", "#...#", ".###.",
        ],
        'r' => [
            ".....", ".....", "#.##.", "##..#", "#....", "#....", "#....",
        ],
        's' => [
            ".....", ".....", ".####", "#....", ".###.", "....#", "####.",
        ],
        't' => [
            ".#...", ".#...", "###..", ".#...", ".#...", ".#..#", "..##.",
        ],
        'u' => [
            ".....", ".....", "#...#", "#...#", "#...#", "#..##", ".##.#",
        ],
        'w' => [
            ".....", ".....", "#...#", "#...#", "#.#.#", "#.#.#", ".#.#.",
        ],
        'x' => [
            ".....", ".....", "#...#", ".#.#.", "..#..", ".#.#.", "#...#",
        ],
        'y' => [
            ".....", ".....", "#...#", "#...#", ".####", "....#", ".###.",
        ],
        'v' => [
            ".....", ".....", "#...#", "#...#", "#...#", ".#.#.", "..#..",
        ],
        'b' => [
            "#....", "#....", "#.##.", "##..#", "#...#", "#...#", "####.",
        ],
        'p' => [
            ".....", ".....", "####.", "#...#", "####.", "#....", "#....",
        ],
        'j' => [
            "...#.", ".....", "..##.", "...#.", "...#.", "#..#.", ".##..",
        ],
        'q' => [
            ".....", ".....", ".####", "#...#", ".####", "....#", "....#",
        ],
        'z' => [
            ".....", ".....", "#####", "...#.", "..#..", ".#...", "#####",
        ],
        'k' => [
            "#....", "#....", "#..#.", "#.#..", "##...", "#.#..", "#..#.",
        ],
        _ => return None,
    };
    let mut g = [0u8; 7];
    for (i, r) in rows.iter().enumerate() {
        for (j, ch) in r.chars().enumerate() {
            if ch == '#' {
                g[i] |= 1 << (4 - j);
            }
        }
    }
    Some(g)
}

struct Canvas {
    w: usize,
    h: usize,
    px: Vec<u8>,
}

impl Canvas {
    fn new(w: usize, h: usize) -> Self {
        Self {
            w,
            h,
            px: vec![255; w * h * 3],
        }
    }

    fn set(&mut self, x: i64, y: i64, c: Rgb) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            let i = (y as usize * self.w + x as usize) * 3;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }

    /// A line two pixels wide (Bresenham, doubled).
    fn line(&mut self, a: (f64, f64), b: (f64, f64), c: Rgb, thick: bool) {
        let (mut x0, mut y0) = (a.0.round() as i64, a.1.round() as i64);
        let (x1, y1) = (b.0.round() as i64, b.1.round() as i64);
        let dx = (x1 - x0).abs();
        let dy = -(y1 - y0).abs();
        let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
        let mut err = dx + dy;
        loop {
            self.set(x0, y0, c);
            if thick {
                self.set(x0 + 1, y0, c);
                self.set(x0, y0 + 1, c);
            }
            if x0 == x1 && y0 == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x0 += sx;
            }
            if e2 <= dx {
                err += dx;
                y0 += sy;
            }
        }
    }

    fn text(&mut self, x: i64, y: i64, s: &str, c: Rgb) {
        for (k, ch) in s.chars().enumerate() {
            if let Some(g) = glyph(ch) {
                for (i, row) in g.iter().enumerate() {
                    for j in 0..5 {
                        if row & (1 << (4 - j)) != 0 {
                            self.set(x + k as i64 * 6 + j, y + i as i64, c);
                        }
                    }
                }
            }
        }
    }

    fn png(&self, path: &Path) -> Result<()> {
        let mut bytes = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut bytes, self.w as u32, self.h as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header().context("PNG header")?;
            w.write_image_data(&self.px).context("PNG data")?;
        }
        crate::store::write_atomic(path, &bytes)
            .with_context(|| format!("cannot write {}", path.display()))
    }
}

/// A round step giving about `n` ticks over `span`.
fn step(span: f64, n: f64) -> f64 {
    let raw = (span / n).max(1e-9);
    let mag = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag)
}

/// A plot panel: data ranges mapped onto a pixel rectangle, with grid, ticks and labels.
struct Panel {
    x0: f64,
    y0: f64,
    w: f64,
    h: f64,
    xr: (f64, f64),
    yr: (f64, f64),
}

impl Panel {
    fn map(&self, x: f64, y: f64) -> (f64, f64) {
        (
            self.x0 + (x - self.xr.0) / (self.xr.1 - self.xr.0) * self.w,
            self.y0 + self.h - (y - self.yr.0) / (self.yr.1 - self.yr.0) * self.h,
        )
    }

    fn axes(&self, c: &mut Canvas, title: &str, xlabel: &str, ylabel: &str) {
        let sx = step(self.xr.1 - self.xr.0, 8.0);
        let mut v = (self.xr.0 / sx).ceil() * sx;
        while v <= self.xr.1 + 1e-9 {
            let (px, _) = self.map(v, self.yr.0);
            c.line((px, self.y0), (px, self.y0 + self.h), GREY, false);
            c.text(
                px as i64 - 8,
                (self.y0 + self.h) as i64 + 6,
                &fmt(v, sx),
                BLACK,
            );
            v += sx;
        }
        let sy = step(self.yr.1 - self.yr.0, 5.0);
        let mut v = (self.yr.0 / sy).ceil() * sy;
        while v <= self.yr.1 + 1e-9 {
            let (_, py) = self.map(self.xr.0, v);
            c.line((self.x0, py), (self.x0 + self.w, py), GREY, false);
            let label = fmt(v, sy);
            c.text(
                self.x0 as i64 - 8 - 6 * label.len() as i64,
                py as i64 - 3,
                &label,
                BLACK,
            );
            v += sy;
        }
        let (l, t, r, b) = (self.x0, self.y0, self.x0 + self.w, self.y0 + self.h);
        for (a, z) in [
            ((l, t), (r, t)),
            ((r, t), (r, b)),
            ((r, b), (l, b)),
            ((l, b), (l, t)),
        ] {
            c.line(a, z, BLACK, false);
        }
        c.text(l as i64, t as i64 - 14, title, BLACK);
        c.text(
            (l + self.w / 2.0) as i64 - 3 * xlabel.len() as i64,
            b as i64 + 20,
            xlabel,
            BLACK,
        );
        c.text(
            r as i64 - 6 * ylabel.len() as i64,
            t as i64 - 14,
            ylabel,
            BLACK,
        );
    }

    fn series(&self, c: &mut Canvas, pts: impl Iterator<Item = (f64, f64)>, col: Rgb) {
        let mut prev: Option<(f64, f64)> = None;
        for (x, y) in pts {
            let p = self.map(x, y);
            if let Some(q) = prev {
                c.line(q, p, col, true);
            }
            prev = Some(p);
        }
    }
}

fn fmt(v: f64, step: f64) -> String {
    if step >= 1.0 {
        format!("{:.0}", v)
    } else {
        format!("{:.1}", v)
    }
}

fn range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = vals.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    if !lo.is_finite() || hi - lo < 1e-9 {
        (lo.min(0.0), lo.max(0.0) + 1.0)
    } else {
        (lo, hi)
    }
}

/// Writes `distance-heading.png` and `trajectories.png` into `dir`; returns their paths.
pub fn write_run_plots(dir: &Path, rows: &[Row]) -> Result<Vec<PathBuf>> {
    write_plots(dir, "", "", rows)
}

/// The same plots named `<prefix>distance-heading.png` and `<prefix>trajectories.png`,
/// with `title` ahead of each panel's title.
pub fn write_plots(dir: &Path, prefix: &str, title: &str, rows: &[Row]) -> Result<Vec<PathBuf>> {
    let t_end = rows.last().map(|r| r.t).unwrap_or(1.0).max(1.0);
    let mut c = Canvas::new(900, 560);
    let dmax = range(rows.iter().map(|r| r.distance_m)).1.max(1.0);
    let top = Panel {
        x0: 70.0,
        y0: 30.0,
        w: 800.0,
        h: 200.0,
        xr: (0.0, t_end),
        yr: (0.0, dmax * 1.05),
    };
    top.axes(
        &mut c,
        &format!("{title}distance to the leader"),
        "time s",
        "m",
    );
    top.series(&mut c, rows.iter().map(|r| (r.t, r.distance_m)), BLUE);
    let bottom = Panel {
        x0: 70.0,
        y0: 300.0,
        w: 800.0,
        h: 200.0,
        xr: (0.0, t_end),
        yr: (-180.0, 180.0),
    };
    bottom.axes(
        &mut c,
        "heading difference (leader - follower)",
        "time s",
        "deg",
    );
    bottom.series(
        &mut c,
        rows.iter().map(|r| (r.t, r.heading_diff_deg)),
        ORANGE,
    );
    let p1 = dir.join(format!("{prefix}distance-heading.png"));
    c.png(&p1)?;

    let xs = range(rows.iter().flat_map(|r| [r.leader.0, r.follower.0]));
    let ys = range(rows.iter().flat_map(|r| [r.leader.1, r.follower.1]));
    // Equal scale on both axes, so the course keeps its shape.
    let span = (xs.1 - xs.0).max(ys.1 - ys.0) * 1.1;
    let (cx, cy) = ((xs.0 + xs.1) / 2.0, (ys.0 + ys.1) / 2.0);
    let mut c = Canvas::new(700, 700);
    let p = Panel {
        x0: 70.0,
        y0: 40.0,
        w: 600.0,
        h: 600.0,
        xr: (cx - span / 2.0, cx + span / 2.0),
        yr: (cy - span / 2.0, cy + span / 2.0),
    };
    p.axes(
        &mut c,
        &format!("{title}trajectories from above"),
        "x m",
        "y m",
    );
    p.series(&mut c, rows.iter().map(|r| r.leader), ORANGE);
    p.series(&mut c, rows.iter().map(|r| r.follower), BLUE);
    c.text(80, 652, "leader", ORANGE);
    c.text(140, 652, "follower", BLUE);
    let p2 = dir.join(format!("{prefix}trajectories.png"));
    c.png(&p2)?;
    Ok(vec![p1, p2])
}

/// One cell of a room map: a leader standing at its centre, and the share of ticks its
/// cue pointed the right way (`None`: dead ahead or behind, no side to point to).
#[derive(Debug, Clone, Copy)]
pub struct MapCell {
    /// Centre, m (world frame).
    pub x_m: f64,
    /// Centre, m.
    pub y_m: f64,
    /// Right-side share, 0…1.
    pub share: Option<f64>,
}

/// Writes a map of the room seen from above (x right, y up, REP-103): each cell coloured by
/// where a leader standing there is heard — green on the right side, red on the wrong
/// side, grey with no side — and the robot as a black arrow.
pub fn write_room_map(
    path: &Path,
    title: &str,
    extent: ((f64, f64), (f64, f64)),
    cell_m: f64,
    robot: (f64, f64, f64),
    cells: &[MapCell],
) -> Result<()> {
    let ((x0, x1), (y0, y1)) = extent;
    let scale = (760.0 / (x1 - x0)).min(520.0 / (y1 - y0));
    let (w, h) = ((x1 - x0) * scale, (y1 - y0) * scale);
    let mut c = Canvas::new((w + 110.0) as usize, (h + 90.0) as usize);
    let p = Panel {
        x0: 60.0,
        y0: 30.0,
        w,
        h,
        xr: (x0, x1),
        yr: (y0, y1),
    };
    for cell in cells {
        let col: Rgb = match cell.share {
            None => GREY,
            Some(s) => {
                let s = s.clamp(0.0, 1.0);
                [
                    (220.0 * (1.0 - s) + 40.0 * s) as u8,
                    (50.0 * (1.0 - s) + 170.0 * s) as u8,
                    (40.0 * (1.0 - s) + 60.0 * s) as u8,
                ]
            }
        };
        let (a, b) = (
            p.map(cell.x_m - cell_m / 2.0, cell.y_m + cell_m / 2.0),
            p.map(cell.x_m + cell_m / 2.0, cell.y_m - cell_m / 2.0),
        );
        for y in a.1.round() as i64..b.1.round() as i64 {
            for x in a.0.round() as i64..b.0.round() as i64 {
                c.set(x, y, col);
            }
        }
    }
    p.axes(&mut c, title, "x m", "y m");
    let (rx, ry, yaw) = (robot.0, robot.1, robot.2.to_radians());
    let len = 0.6;
    let tip = (rx + len * yaw.cos(), ry + len * yaw.sin());
    c.line(p.map(rx, ry), p.map(tip.0, tip.1), BLACK, true);
    for side in [2.6f64, -2.6] {
        let b = (
            tip.0 + 0.25 * (yaw + side).cos(),
            tip.1 + 0.25 * (yaw + side).sin(),
        );
        c.line(p.map(tip.0, tip.1), p.map(b.0, b.1), BLACK, true);
    }
    c.png(path)
}

#[cfg(test)]
mod series_tests {
    use super::*;

    /// Issue 15.6: a week of ticks keeps a bounded series that still spans the whole run,
    /// evenly (it grew 56 bytes a tick).
    #[test]
    fn a_long_run_keeps_a_bounded_even_series() {
        let mut s = Series::new(20_000);
        let row = |t: f64| Row {
            t,
            distance_m: 0.0,
            heading_diff_deg: 0.0,
            leader: (0.0, 0.0),
            follower: (0.0, 0.0),
        };
        let n = 6_048_000u64; // a week at 10 Hz
        for i in 0..n {
            s.push(row(i as f64 * 0.1));
        }
        let r = s.rows();
        assert!(r.len() < 20_000 && r.len() >= 10_000, "{}", r.len());
        assert_eq!(r[0].t, 0.0);
        assert!(r.last().unwrap().t > (n as f64 * 0.1) * 0.99, "to the end");
        let step = r[1].t - r[0].t;
        assert!(
            r.windows(2)
                .all(|w| ((w[1].t - w[0].t) - step).abs() < 1e-3),
            "evenly"
        );
        // A short run keeps every tick.
        let mut short = Series::new(20_000);
        for i in 0..4436 {
            short.push(row(f64::from(i)));
        }
        assert_eq!(short.rows().len(), 4436);
    }
}
