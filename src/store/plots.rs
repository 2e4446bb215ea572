//! The run's two PNG plots, drawn directly (no font or system library needed): distance
//! and heading difference to the leader over time, shaded by what the robot was doing
//! (exploring, training, following) with each retrain marked, and both trajectories from
//! above.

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
        if self.seen.is_multiple_of(self.stride) {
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

/// What the robot was doing over a stretch of time, shaded behind the time plots.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shade {
    /// Exploring to fill its memory.
    Explore,
    /// A training job running (it explores or follows meanwhile: drawn over either).
    Train,
    /// Following with a trained network.
    Follow,
}

impl Shade {
    /// The span's fill: light, so the series stays readable over it.
    pub fn colour(self) -> Rgb {
        match self {
            Shade::Explore => [252, 236, 196],
            Shade::Train => [226, 214, 244],
            Shade::Follow => [212, 238, 214],
        }
    }

    fn label(self) -> &'static str {
        match self {
            Shade::Explore => "exploring",
            Shade::Train => "training",
            Shade::Follow => "following",
        }
    }
}

/// The colour of a retrain mark (a controller swapped in).
pub const RETRAIN: Rgb = [170, 30, 40];

/// When the robot learned: phase spans and the moments a trained controller took over,
/// read off the lifecycle's events.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Timeline {
    /// `(start s, end s, what)`, in time order; training spans overlap the phase spans.
    pub spans: Vec<(f64, f64, Shade)>,
    /// Loop times a newly trained controller was swapped in, s.
    pub retrains: Vec<f64>,
}

impl Timeline {
    /// The timeline of `events` up to `t_end` s: a `phase` event opens a span (a fixed
    /// controller's phase has none), a training job spans from its start to its outcome
    /// (trained, kept or insufficient; still running at `t_end` it ends there), and each
    /// `trained` event is a retrain mark.
    pub fn from_events(events: &[crate::core::lifecycle::LifeEvent], t_end: f64) -> Self {
        use crate::core::lifecycle::{LifeEvent, Phase};
        let mut tl = Timeline::default();
        let mut phase: Option<(f64, Option<Shade>)> = None;
        let mut training: Option<f64> = None;
        let close = |tl: &mut Timeline, open: Option<(f64, Option<Shade>)>, t: f64| {
            if let Some((t0, Some(s))) = open {
                if t > t0 {
                    tl.spans.push((t0, t, s));
                }
            }
        };
        for e in events {
            match e {
                LifeEvent::Phase { t, to, .. } => {
                    close(&mut tl, phase, *t);
                    let shade = if to == Phase::Exploring.name() {
                        Some(Shade::Explore)
                    } else if to == Phase::Following.name() {
                        Some(Shade::Follow)
                    } else {
                        None
                    };
                    phase = Some((*t, shade));
                }
                LifeEvent::TrainingStarted { t, .. } => training = training.or(Some(*t)),
                LifeEvent::Trained { t, .. }
                | LifeEvent::Kept { t, .. }
                | LifeEvent::Insufficient { t, .. } => {
                    if let LifeEvent::Trained { .. } = e {
                        tl.retrains.push(*t);
                    }
                    // A job done within its tick (virtual time) spans nothing to shade.
                    if let Some(t0) = training.take().filter(|t0| t > t0) {
                        tl.spans.push((t0, *t, Shade::Train));
                    }
                }
                _ => {}
            }
        }
        close(&mut tl, phase, t_end);
        if let Some(t0) = training {
            tl.spans.push((t0, t_end.max(t0), Shade::Train));
        }
        // Phases first, then training over them: the drawing order.
        tl.spans.sort_by(|a, b| {
            (a.2 == Shade::Train)
                .cmp(&(b.2 == Shade::Train))
                .then(a.0.total_cmp(&b.0))
        });
        tl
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
    /// The 600 × 600 panel of a picture from above around `pts`, at one scale on both axes
    /// so that a course keeps its shape.
    fn from_above(pts: impl Iterator<Item = (f64, f64)> + Clone) -> Panel {
        let xs = range(pts.clone().map(|p| p.0));
        let ys = range(pts.map(|p| p.1));
        let span = (xs.1 - xs.0).max(ys.1 - ys.0) * 1.1;
        let (cx, cy) = ((xs.0 + xs.1) / 2.0, (ys.0 + ys.1) / 2.0);
        Panel {
            x0: 70.0,
            y0: 40.0,
            w: 600.0,
            h: 600.0,
            xr: (cx - span / 2.0, cx + span / 2.0),
            yr: (cy - span / 2.0, cy + span / 2.0),
        }
    }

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

    fn x_of(&self, t: f64) -> i64 {
        self.map(t.clamp(self.xr.0, self.xr.1), self.yr.0).0.round() as i64
    }

    /// Fills the time spans, behind everything else in the panel.
    fn shade(&self, c: &mut Canvas, tl: &Timeline) {
        let (top, bottom) = (self.y0.round() as i64, (self.y0 + self.h).round() as i64);
        for &(t0, t1, s) in &tl.spans {
            for x in self.x_of(t0)..self.x_of(t1).max(self.x_of(t0) + 1) {
                for y in top..bottom {
                    c.set(x, y, s.colour());
                }
            }
        }
    }

    /// Draws the retrain marks, over the grid and under the series.
    fn marks(&self, c: &mut Canvas, tl: &Timeline) {
        let (top, bottom) = (self.y0.round() as i64, (self.y0 + self.h).round() as i64);
        for &t in &tl.retrains {
            let x = self.x_of(t);
            for y in top..bottom {
                c.set(x, y, RETRAIN);
                c.set(x + 1, y, RETRAIN);
            }
        }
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
pub fn write_run_plots(dir: &Path, rows: &[Row], timeline: &Timeline) -> Result<Vec<PathBuf>> {
    write_plots(dir, "", "", rows, timeline)
}

/// The legend under the time plots: a swatch per kind of span shown, and the mark.
fn legend(c: &mut Canvas, x: i64, y: i64, tl: &Timeline) {
    let mut x = x;
    for s in [Shade::Explore, Shade::Train, Shade::Follow] {
        if tl.spans.iter().any(|sp| sp.2 == s) {
            for dy in 0..9 {
                for dx in 0..14 {
                    c.set(x + dx, y - 1 + dy, s.colour());
                }
            }
            c.text(x + 18, y, s.label(), BLACK);
            x += 18 + 6 * s.label().len() as i64 + 16;
        }
    }
    if !tl.retrains.is_empty() {
        for dy in 0..9 {
            c.set(x + 6, y - 1 + dy, RETRAIN);
            c.set(x + 7, y - 1 + dy, RETRAIN);
        }
        c.text(x + 18, y, "retrained", BLACK);
    }
}

/// The same plots named `<prefix>distance-heading.png` and `<prefix>trajectories.png`,
/// with `title` ahead of each panel's title and the time plots shaded by `timeline`.
pub fn write_plots(
    dir: &Path,
    prefix: &str,
    title: &str,
    rows: &[Row],
    timeline: &Timeline,
) -> Result<Vec<PathBuf>> {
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
    top.shade(&mut c, timeline);
    top.axes(
        &mut c,
        &format!("{title}distance to the leader"),
        "time s",
        "m",
    );
    top.marks(&mut c, timeline);
    top.series(&mut c, rows.iter().map(|r| (r.t, r.distance_m)), BLUE);
    let bottom = Panel {
        x0: 70.0,
        y0: 300.0,
        w: 800.0,
        h: 200.0,
        xr: (0.0, t_end),
        yr: (-180.0, 180.0),
    };
    bottom.shade(&mut c, timeline);
    bottom.axes(
        &mut c,
        "heading difference (leader - follower)",
        "time s",
        "deg",
    );
    bottom.marks(&mut c, timeline);
    legend(&mut c, 70, 538, timeline);
    bottom.series(
        &mut c,
        rows.iter().map(|r| (r.t, r.heading_diff_deg)),
        ORANGE,
    );
    let p1 = dir.join(format!("{prefix}distance-heading.png"));
    c.png(&p1)?;

    let mut c = Canvas::new(700, 700);
    let p = Panel::from_above(rows.iter().flat_map(|r| [r.leader, r.follower]));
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

/// A convoy's two plots: `<prefix>trajectories.png`, the leader and every follower from
/// above in one picture, and `<prefix>links.png`, a panel per follower of its distance to
/// the robot ahead of it (`robots[k]`'s rows measure follower k + 1 against its
/// predecessor).
pub fn write_convoy_plots(
    dir: &Path,
    prefix: &str,
    title: &str,
    leader: &[(f64, f64)],
    robots: &[Vec<Row>],
) -> Result<Vec<PathBuf>> {
    const COLOURS: [Rgb; 5] = [
        BLUE,
        [40, 150, 60],
        [170, 30, 40],
        [120, 60, 170],
        [20, 140, 150],
    ];
    let colour = |k: usize| COLOURS[k % COLOURS.len()];
    let all = || {
        leader
            .iter()
            .copied()
            .chain(robots.iter().flat_map(|r| r.iter().map(|r| r.follower)))
    };
    let mut c = Canvas::new(700, 720);
    let p = Panel::from_above(all());
    p.axes(
        &mut c,
        &format!("{title}trajectories from above"),
        "x m",
        "y m",
    );
    p.series(&mut c, leader.iter().copied(), ORANGE);
    c.text(80, 652, "leader", ORANGE);
    for (k, r) in robots.iter().enumerate() {
        p.series(&mut c, r.iter().map(|r| r.follower), colour(k));
        c.text(
            150 + 90 * k as i64,
            652,
            &format!("follower {}", k + 1),
            colour(k),
        );
    }
    let p1 = dir.join(format!("{prefix}trajectories.png"));
    c.png(&p1)?;

    let t_end = robots
        .iter()
        .filter_map(|r| r.last())
        .map(|r| r.t)
        .fold(1.0, f64::max);
    let dmax = range(robots.iter().flat_map(|r| r.iter().map(|r| r.distance_m)))
        .1
        .max(1.0);
    let n = robots.len().max(1);
    let mut c = Canvas::new(900, 60 + 170 * n);
    for (k, r) in robots.iter().enumerate() {
        let panel = Panel {
            x0: 70.0,
            y0: 30.0 + 170.0 * k as f64,
            w: 800.0,
            h: 120.0,
            xr: (0.0, t_end),
            yr: (0.0, dmax * 1.05),
        };
        let ahead = if k == 0 {
            "the leader".to_string()
        } else {
            format!("follower {k}")
        };
        panel.axes(
            &mut c,
            &format!("{title}follower {} to {ahead}", k + 1),
            "time s",
            "m",
        );
        panel.series(&mut c, r.iter().map(|r| (r.t, r.distance_m)), colour(k));
    }
    let p2 = dir.join(format!("{prefix}links.png"));
    c.png(&p2)?;
    Ok(vec![p1, p2])
}

/// One tick of a replay: the recorded action's turn sign (+1 left, 0, −1 right) and the
/// replayed one (`None`: not replayed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplayPoint {
    /// Loop time, s.
    pub t: f64,
    /// The recorded action's turn sign.
    pub recorded: f64,
    /// The replayed controller's.
    pub replayed: Option<f64>,
}

/// Writes `replay.png` into `dir`: both actions over time (recorded a little above its
/// level, replayed a little below, so both show where they agree) and the share that agree
/// over the last `window_s`. Returns its path.
pub fn write_replay_plot(
    dir: &Path,
    title: &str,
    points: &[ReplayPoint],
    window_s: f64,
) -> Result<PathBuf> {
    let t0 = points.first().map_or(0.0, |p| p.t);
    let t_end = points.last().map_or(1.0, |p| p.t).max(t0 + 1.0);
    let mut c = Canvas::new(900, 560);
    let top = Panel {
        x0: 70.0,
        y0: 30.0,
        w: 800.0,
        h: 200.0,
        xr: (t0, t_end),
        yr: (-1.5, 1.5),
    };
    top.axes(
        &mut c,
        &format!("{title}action, recorded (blue) and replayed (orange), 1 left, -1 right"),
        "time s",
        "turn",
    );
    // Unbroken only across consecutive ticks: a gap (not replayed, or not recorded) is
    // left open, not bridged by a line.
    let tick = points
        .windows(2)
        .map(|w| w[1].t - w[0].t)
        .fold(f64::INFINITY, f64::min)
        .clamp(1e-3, 10.0);
    let segments = |pts: Vec<(f64, f64)>| -> Vec<Vec<(f64, f64)>> {
        let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
        for p in pts {
            match out.last_mut() {
                Some(seg) if seg.last().is_some_and(|q| p.0 - q.0 <= 1.5 * tick) => seg.push(p),
                _ => out.push(vec![p]),
            }
        }
        out
    };
    let replayed: Vec<(f64, f64)> = points
        .iter()
        .filter_map(|p| p.replayed.map(|r| (p.t, r - 0.12)))
        .collect();
    for seg in segments(replayed) {
        top.series(&mut c, seg.into_iter(), ORANGE);
    }
    for seg in segments(points.iter().map(|p| (p.t, p.recorded + 0.12)).collect()) {
        top.series(&mut c, seg.into_iter(), BLUE);
    }
    let bottom = Panel {
        x0: 70.0,
        y0: 300.0,
        w: 800.0,
        h: 200.0,
        xr: (t0, t_end),
        yr: (0.0, 1.05),
    };
    bottom.axes(
        &mut c,
        &format!("share that agree over the last {window_s:.0} s"),
        "time s",
        "share",
    );
    let mut window: std::collections::VecDeque<(f64, bool)> = Default::default();
    let mut agree = 0usize;
    let mut share = Vec::new();
    for p in points {
        let Some(r) = p.replayed else { continue };
        let same = r == p.recorded;
        window.push_back((p.t, same));
        agree += usize::from(same);
        while window.front().is_some_and(|f| p.t - f.0 > window_s) {
            let (_, s) = window.pop_front().unwrap_or_default();
            agree -= usize::from(s);
        }
        share.push((p.t, agree as f64 / window.len().max(1) as f64));
    }
    for seg in segments(share) {
        bottom.series(&mut c, seg.into_iter(), BLUE);
    }
    let path = dir.join("replay.png");
    c.png(&path)?;
    Ok(path)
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

#[cfg(test)]
mod timeline_tests {
    use super::*;
    use crate::core::lifecycle::LifeEvent;

    fn phase(t: f64, from: &str, to: &str) -> LifeEvent {
        LifeEvent::Phase {
            t,
            from: from.into(),
            to: to.into(),
            controller: "x".into(),
        }
    }

    fn started(t: f64) -> LifeEvent {
        LifeEvent::TrainingStarted {
            t,
            ticks: 100,
            reason: "alarm".into(),
        }
    }

    /// A learner's life: explore, train, follow, an alarm's retrain that kept the old
    /// network, and one still running at the end.
    fn life() -> Vec<LifeEvent> {
        vec![
            phase(0.0, "start", "exploring"),
            started(30.0),
            LifeEvent::Trained {
                t: 40.0,
                examples: 10,
                accuracy: 0.9,
                train_ms: 5.0,
            },
            phase(40.0, "exploring", "following"),
            LifeEvent::Alarm {
                t: 69.0,
                score: 0.2,
            },
            started(70.0),
            LifeEvent::Kept {
                t: 75.0,
                why: "worse".into(),
            },
            started(90.0),
        ]
    }

    #[test]
    fn the_events_give_the_phase_and_training_spans_and_the_retrains() {
        let tl = Timeline::from_events(&life(), 100.0);
        assert_eq!(
            tl.spans,
            vec![
                (0.0, 40.0, Shade::Explore),
                (40.0, 100.0, Shade::Follow),
                (30.0, 40.0, Shade::Train),
                (70.0, 75.0, Shade::Train),
                (90.0, 100.0, Shade::Train),
            ]
        );
        assert_eq!(tl.retrains, vec![40.0]);
        // A fixed controller's run has no spans to shade.
        let fixed = Timeline::from_events(&[phase(0.0, "start", "fixed")], 100.0);
        assert_eq!(fixed, Timeline::default());
    }

    fn pixel(img: &[u8], w: usize, x: usize, y: usize) -> Rgb {
        let i = (y * w + x) * 3;
        [img[i], img[i + 1], img[i + 2]]
    }

    fn decode(path: &Path) -> (Vec<u8>, usize) {
        let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).unwrap();
        (buf, info.width as usize)
    }

    /// The drawn plot shows each span in its colour at its times, the retrain as a mark,
    /// and a legend naming them; without a timeline the same place is white.
    #[test]
    fn the_time_plot_is_shaded_where_the_robot_explored_trained_and_followed() {
        let dir = std::env::temp_dir().join(format!("earshot-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let rows: Vec<Row> = (0..=1000)
            .map(|i| Row {
                t: f64::from(i) * 0.1,
                distance_m: 2.0,
                heading_diff_deg: 0.0,
                leader: (0.0, 0.0),
                follower: (0.0, 0.0),
            })
            .collect();
        let tl = Timeline::from_events(&life(), 100.0);
        let shaded = write_plots(&dir, "a-", "", &rows, &tl).unwrap();
        let plain = write_plots(&dir, "b-", "", &rows, &Timeline::default()).unwrap();
        let (img, w) = decode(&shaded[0]);
        let (bare, _) = decode(&plain[0]);
        // The top panel spans x 70..870 for 0..100 s; y 110 lies between grid lines and
        // away from the series (at y 40), the bottom panel's y 350 likewise. The plain
        // plot is white there (or grid grey at 40 s, where the mark is drawn over it).
        let x_of = |t: f64| (70.0 + t * 8.0).round() as usize;
        for (t, want) in [
            (10.0, Shade::Explore.colour()),
            (35.0, Shade::Train.colour()),
            (55.0, Shade::Follow.colour()),
            (72.0, Shade::Train.colour()),
            (85.0, Shade::Follow.colour()),
            (95.0, Shade::Train.colour()),
            (40.0, RETRAIN),
        ] {
            for y in [110, 350] {
                assert_eq!(pixel(&img, w, x_of(t), y), want, "t {t} s, y {y}");
                assert_ne!(pixel(&bare, w, x_of(t), y), want, "unshaded t {t} s");
            }
        }
        // The legend, under the bottom panel, holds every colour; the plain one none.
        let legend_row = |im: &[u8]| (0..w).map(|x| pixel(im, w, x, 540)).collect::<Vec<_>>();
        for c in [
            Shade::Explore.colour(),
            Shade::Train.colour(),
            Shade::Follow.colour(),
            RETRAIN,
        ] {
            assert!(legend_row(&img).contains(&c), "legend has {c:?}");
            assert!(!legend_row(&bare).contains(&c), "plain legend lacks {c:?}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
