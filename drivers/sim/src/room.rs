//! A shoebox room around the world: early reflections by the image-source method (Allen &
//! Berkley, JASA 1979) up to a configurable order, and a diffuse late tail from a feedback
//! delay network (Jot) that decays at the room's RT60 and is decorrelated between the ears.
//!
//! Walls absorb uniformly; their reflection coefficient comes from the RT60 by inverting
//! Eyring's formula, T60 = 0.161·V / (−S·ln(1 − α)), which is the decay an image-source
//! response actually has (each reflection keeps 1 − α of the energy, one reflection per mean
//! free path 4V/S). The tail's energy is the diffuse field's that arrives after the images
//! stop: the steady-state reverberant mean square is 16π/R times the direct sound's at 1 m
//! (R = S·α/(1 − α), the room constant), and of an exponential decay the share after t is
//! exp(−13.8·t/T60). The tail does not move with the robot: the standing-wave pattern a
//! tone makes as the robot drives comes from the images.
//!
//! A room of materials ([`RoomConfig::with_materials`]) absorbs per octave band: each
//! source's signal is split into the [`OCTAVES`] (1, 2 and 4 kHz) as it is played, each
//! image reflects each band with that band's coefficients, and each band has a tail of its
//! own at its own reverberation time and late energy ([`RoomConfig::octave`]: the band as a
//! frequency-flat room). Without materials the room is frequency-flat.

use serde::{Deserialize, Serialize};

use crate::course::LeaderPath;

/// The room's settings (world frame: the room spans `origin_m` to `origin_m + size_m` in
/// x and y, the floor at z = 0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoomConfig {
    /// Length (x), width (y), height (z), m.
    pub size_m: (f64, f64, f64),
    /// The room's corner of least x and y, in the world frame, m.
    pub origin_m: (f64, f64),
    /// Reverberation time, s (−60 dB).
    pub rt60_s: f64,
    /// Highest image order (reflections per path) synthesized as discrete arrivals.
    pub image_order: u32,
    /// Whether the diffuse tail after the images is synthesized.
    pub diffuse_tail: bool,
    /// Height of the ears and of the leader's speaker, m.
    pub height_m: f64,
    /// Each surface's own energy absorption — walls at x = 0, x = L, y = 0, y = W, the
    /// floor, the ceiling — from their materials ([`MATERIALS`]); `None`: every surface
    /// alike, at what `rt60_s` asks (Eyring). With them `rt60_s` is theirs (see
    /// [`RoomConfig::with_surfaces`]).
    #[serde(default)]
    pub surfaces: Option<[f64; 6]>,
    /// Each surface's absorption in each of the [`OCTAVES`] (the materials' 1, 2 and 4 kHz
    /// octave coefficients), in [`RoomConfig::surfaces`]' order; with them the reflections
    /// and the tail are synthesized octave by octave ([`RoomConfig::octave`]), and
    /// `surfaces` holds their mean. `None`: frequency-flat.
    #[serde(default)]
    pub octaves: Option<[[f64; 6]; OCTAVES]>,
}

/// The octave bands a room of materials is synthesized in (centred on 1, 2 and 4 kHz:
/// every band the hearing listens in lies within them). Below the first split every
/// surface absorbs as in the 1 kHz octave, above the second as in the 4 kHz one.
pub const OCTAVES: usize = 3;

/// Where one octave band hands over to the next, Hz: the geometric mid-points of the
/// octaves' centres (1 kHz·√2, 2 kHz·√2).
pub const OCTAVE_SPLITS_HZ: [f64; OCTAVES - 1] = [
    1000.0 * std::f64::consts::SQRT_2,
    2000.0 * std::f64::consts::SQRT_2,
];

/// Wall materials' energy absorption per octave band (125, 250, 500, 1000, 2000, 4000 Hz),
/// typical published values: heavy carpet on concrete, smooth plaster, window glass,
/// suspended acoustic tile, painted concrete.
pub const MATERIALS: [(&str, [f64; 6]); 5] = [
    ("carpet", [0.02, 0.06, 0.14, 0.37, 0.60, 0.65]),
    ("plaster", [0.013, 0.015, 0.02, 0.03, 0.04, 0.05]),
    ("glass", [0.35, 0.25, 0.18, 0.12, 0.07, 0.04]),
    ("acoustic-tile", [0.50, 0.70, 0.60, 0.70, 0.70, 0.50]),
    ("concrete", [0.10, 0.05, 0.06, 0.07, 0.09, 0.08]),
];

/// A material's absorption in each of the [`OCTAVES`]: its 1, 2 and 4 kHz coefficients.
pub fn material_octaves(name: &str) -> Option<[f64; OCTAVES]> {
    MATERIALS
        .iter()
        .find(|m| m.0 == name)
        .map(|m| [m.1[3], m.1[4], m.1[5]])
}

/// The materials' names.
pub fn material_names() -> Vec<&'static str> {
    MATERIALS.iter().map(|m| m.0).collect()
}

/// Each surface's absorption in each of the [`OCTAVES`], from the materials of the walls,
/// the floor and the ceiling (for [`RoomConfig::with_materials`]); an unknown name is
/// refused, naming the allowed.
pub fn octaves_of(walls: &str, floor: &str, ceiling: &str) -> Result<[[f64; 6]; OCTAVES], String> {
    let a = |name: &str| {
        material_octaves(name).ok_or_else(|| {
            format!(
                "{name:?} is not a material; allowed: {}",
                material_names().join(", ")
            )
        })
    };
    let (w, f, c) = (a(walls)?, a(floor)?, a(ceiling)?);
    Ok(std::array::from_fn(|b| {
        [w[b], w[b], w[b], w[b], f[b], c[b]]
    }))
}

/// An image source: its position (world frame, m), its reflection count and the product of
/// the pressure reflection coefficients of the surfaces it reflected from.
pub type Image = ([f64; 3], u32, f64);

/// The named rooms: `lab` (10 × 7 × 3 m, 0.4 s), `hall` (18 × 12 × 5 m, 0.9 s), `office`
/// (small and live: 4.5 × 3.6 × 2.7 m, 0.5 s) and `corridor` (long and narrow: 24 × 2.4 ×
/// 2.7 m, 1.2 s), the last two inside what such rooms measure (0.3–0.5 s, 0.8–1.5 s).
pub const PRESETS: [&str; 5] = ["anechoic", "lab", "hall", "office", "corridor"];

/// Nearest a leader's course and the follower's start come to a wall when placed, m.
pub const COURSE_WALL_MARGIN_M: f64 = 1.0;

/// Allowed reverberation times, s.
pub const RT60_RANGE_S: (f64, f64) = (0.1, 3.0);

/// Allowed image orders.
pub const MAX_IMAGE_ORDER: u32 = 8;

impl RoomConfig {
    /// A named room, its corner at `origin_m`; `anechoic` is no room (`None`).
    pub fn preset(name: &str) -> Option<Option<RoomConfig>> {
        let room = |size_m, rt60_s, image_order| RoomConfig {
            size_m,
            origin_m: (0.0, 0.0),
            rt60_s,
            image_order,
            diffuse_tail: true,
            height_m: 0.4,
            surfaces: None,
            octaves: None,
        };
        match name {
            "anechoic" => Some(None),
            // Each image order is the lowest at which the room agrees with a full-order
            // reference (tests/room_reference.rs): smaller, livelier rooms need more.
            "lab" => Some(Some(room((10.0, 7.0, 3.0), 0.4, 3))),
            "hall" => Some(Some(room((18.0, 12.0, 5.0), 0.9, 2))),
            "office" => Some(Some(room((4.5, 3.6, 2.7), 0.5, 6))),
            "corridor" => Some(Some(room((24.0, 2.4, 2.7), 1.2, 6))),
            _ => None,
        }
    }

    /// Checks the settings; the message names the field, its value and the range.
    pub fn validate(&self) -> Result<(), String> {
        let (x, y, z) = self.size_m;
        for (name, v, lo, hi) in [
            ("size_m x", x, 2.0, 100.0),
            ("size_m y", y, 2.0, 100.0),
            ("size_m z", z, 2.0, 30.0),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(format!(
                    "{name} = {v} m is out of range; allowed: {lo}..={hi} m"
                ));
            }
        }
        let (lo, hi) = RT60_RANGE_S;
        if !(self.rt60_s.is_finite() && (lo..=hi).contains(&self.rt60_s)) {
            return Err(format!(
                "rt60_s = {} s is out of range; allowed: {lo}..={hi} s",
                self.rt60_s
            ));
        }
        // Eyring cannot give a T60 shorter than a fully absorbent room's.
        if self.absorption() >= 0.99 {
            return Err(format!(
                "rt60_s = {} s is too short for a {x} × {y} × {z} m room (its walls would \
                 absorb {:.0} %); allowed: at least {:.2} s",
                self.rt60_s,
                100.0 * self.absorption(),
                0.161 * self.volume_m3() / (-self.surface_m2() * 0.01f64.ln())
            ));
        }
        if self.image_order > MAX_IMAGE_ORDER {
            return Err(format!(
                "image_order = {} is out of range; allowed: 0..={MAX_IMAGE_ORDER}",
                self.image_order
            ));
        }
        if !(self.height_m.is_finite() && self.height_m > 0.0 && self.height_m < z) {
            return Err(format!(
                "height_m = {} m must be inside the room (0..{z} m)",
                self.height_m
            ));
        }
        if !(self.origin_m.0.is_finite() && self.origin_m.1.is_finite()) {
            return Err("origin_m must be finite".into());
        }
        Ok(())
    }

    /// Volume, m³.
    pub fn volume_m3(&self) -> f64 {
        self.size_m.0 * self.size_m.1 * self.size_m.2
    }

    /// Wall, floor and ceiling area, m².
    pub fn surface_m2(&self) -> f64 {
        let (x, y, z) = self.size_m;
        2.0 * (x * y + x * z + y * z)
    }

    /// The walls' energy absorption α from Eyring: α = 1 − exp(−0.161·V / (S·T60)); with
    /// materials, their area-weighted mean.
    pub fn absorption(&self) -> f64 {
        match self.surfaces {
            Some(a) => {
                let areas = self.areas_m2();
                a.iter().zip(areas).map(|(a, s)| a * s).sum::<f64>() / self.surface_m2()
            }
            None => 1.0 - (-0.161 * self.volume_m3() / (self.surface_m2() * self.rt60_s)).exp(),
        }
    }

    /// The six surfaces' areas, m², in [`RoomConfig::surfaces`]' order.
    pub fn areas_m2(&self) -> [f64; 6] {
        let (x, y, z) = self.size_m;
        [y * z, y * z, x * z, x * z, x * y, x * y]
    }

    /// The room with each surface's absorption, and the reverberation time Eyring's
    /// formula gives for their area-weighted mean, T60 = 0.161·V / (−S·ln(1 − ᾱ)).
    pub fn with_surfaces(self, absorption: [f64; 6]) -> Self {
        let mut r = RoomConfig {
            surfaces: Some(absorption),
            octaves: None,
            ..self
        };
        let mean = r.absorption().min(0.999);
        r.rt60_s = 0.161 * r.volume_m3() / (-r.surface_m2() * (1.0 - mean).ln());
        r
    }

    /// The room with each surface absorbing per octave band as `octaves` say, synthesized
    /// band by band; its `surfaces` (and so its reverberation time as reported, and every
    /// frequency-flat figure) are their mean over the bands.
    pub fn with_materials(self, octaves: [[f64; 6]; OCTAVES]) -> Self {
        let mean =
            std::array::from_fn(|k| octaves.iter().map(|o| o[k]).sum::<f64>() / OCTAVES as f64);
        RoomConfig {
            octaves: Some(octaves),
            ..self.with_surfaces(mean)
        }
    }

    /// Octave band `band` of a room of materials as a frequency-flat room of its own: each
    /// surface at its absorption in that band, the reverberation time Eyring's for them.
    /// Its images and tail are what the band hears. `None` for a frequency-flat room.
    pub fn octave(&self, band: usize) -> Option<RoomConfig> {
        let o = self.octaves?;
        Some(
            RoomConfig {
                octaves: None,
                ..*self
            }
            .with_surfaces(*o.get(band)?),
        )
    }

    /// Each surface's pressure reflection coefficient √(1 − α), in
    /// [`RoomConfig::surfaces`]' order.
    pub fn reflections(&self) -> [f64; 6] {
        match self.surfaces {
            Some(a) => a.map(|a| (1.0 - a).max(0.0).sqrt()),
            None => [self.reflection(); 6],
        }
    }

    /// The walls' pressure reflection coefficient β = √(1 − α).
    pub fn reflection(&self) -> f64 {
        (1.0 - self.absorption()).sqrt()
    }

    /// The room constant R = S·α / (1 − α), m².
    pub fn room_constant_m2(&self) -> f64 {
        let a = self.absorption();
        self.surface_m2() * a / (1.0 - a)
    }

    /// Mean free path between reflections, 4V/S, m.
    pub fn mean_free_path_m(&self) -> f64 {
        4.0 * self.volume_m3() / self.surface_m2()
    }

    /// Whether a point (world frame, m) is at least `margin_m` inside the walls.
    pub fn contains(&self, x_m: f64, y_m: f64, margin_m: f64) -> bool {
        let (ox, oy) = self.origin_m;
        x_m >= ox + margin_m
            && x_m <= ox + self.size_m.0 - margin_m
            && y_m >= oy + margin_m
            && y_m <= oy + self.size_m.1 - margin_m
    }

    /// The room's extent in x and y, (min, max) each, world frame.
    pub fn extent(&self) -> ((f64, f64), (f64, f64)) {
        let (ox, oy) = self.origin_m;
        ((ox, ox + self.size_m.0), (oy, oy + self.size_m.1))
    }

    /// Every image of a source at `src` (world frame, z included) up to the configured
    /// order: its position, its reflection count and its reflections' product. Along one
    /// axis of length L with the source at s (from the wall at 0), image m sits at m·L + s
    /// for even m and (m + 1)·L − s for odd m, after |m| reflections: ⌈m/2⌉ off the wall at
    /// L and ⌊m/2⌋ off the wall at 0 for m > 0, the other way round for m < 0; an image's
    /// order is the sum over the three axes (Allen & Berkley's lattice, enumerated by
    /// index).
    pub fn images(&self, src: [f64; 3], out: &mut Vec<Image>) {
        out.clear();
        let n = self.image_order as i64;
        let (ox, oy) = self.origin_m;
        let axis = self.axis_images(src);
        for mx in -n..=n {
            for my in -(n - mx.abs())..=(n - mx.abs()) {
                let rest = n - mx.abs() - my.abs();
                for mz in -rest..=rest {
                    let order = (mx.abs() + my.abs() + mz.abs()) as u32;
                    let ((x, ax), (y, ay), (z, az)) = (axis(mx, 0), axis(my, 1), axis(mz, 2));
                    out.push(([x + ox, y + oy, z], order, ax * ay * az));
                }
            }
        }
    }

    /// Each image's signs, in [`RoomConfig::images`]' order: −1 on an axis the image is
    /// mirrored in (an odd number of reflections there), else 1. A directional source's ray
    /// toward an ear from an image leaves the real source in that ray's direction with these
    /// components flipped.
    pub fn image_signs(&self) -> Vec<[f64; 3]> {
        let n = self.image_order as i64;
        let sign = |m: i64| if m.rem_euclid(2) == 0 { 1.0 } else { -1.0 };
        let mut out = Vec::new();
        for mx in -n..=n {
            for my in -(n - mx.abs())..=(n - mx.abs()) {
                let rest = n - mx.abs() - my.abs();
                for mz in -rest..=rest {
                    out.push([sign(mx), sign(my), sign(mz)]);
                }
            }
        }
        out
    }

    /// Image `m` along axis `k` of a source at `src`: its coordinate in the room's frame and
    /// the product of that axis's reflections.
    fn axis_images(&self, src: [f64; 3]) -> impl Fn(i64, usize) -> (f64, f64) {
        let (ox, oy) = self.origin_m;
        let rel = [src[0] - ox, src[1] - oy, src[2]];
        let len = [self.size_m.0, self.size_m.1, self.size_m.2];
        let beta = self.reflections();
        move |m: i64, k: usize| {
            let p = if m.rem_euclid(2) == 0 {
                m as f64 * len[k] + rel[k]
            } else {
                (m + 1) as f64 * len[k] - rel[k]
            };
            let (hi, lo) = if m >= 0 {
                ((m + 1) / 2, m / 2)
            } else {
                (-m / 2, (-m + 1) / 2)
            };
            let (b_lo, b_hi) = (beta[2 * k], beta[2 * k + 1]);
            (p, b_lo.powi(lo as i32) * b_hi.powi(hi as i32))
        }
    }

    /// The room placed around a leader's course: the course scaled about its start (never
    /// enlarged) until it and a follower starting `behind_m` behind its start fit at least
    /// `margin_m` inside the walls, then centred. Returns the placed room, the course and
    /// the scale; a room that would need the course shrunk below a quarter is refused.
    pub fn place_course(
        &self,
        path: &LeaderPath,
        behind_m: f64,
        margin_m: f64,
    ) -> Result<(RoomConfig, LeaderPath, f64), String> {
        let LeaderPath::Course {
            waypoints,
            speed_m_s,
            turn_rate_deg_s,
            laps,
        } = path
        else {
            return Err("only a course (waypoints) can be placed in a room".into());
        };
        let (x0, y0) = waypoints[0];
        let heading = {
            let (x1, y1) = waypoints[1 % waypoints.len()];
            (y1 - y0).atan2(x1 - x0)
        };
        let fit = |k: f64| {
            let mut pts: Vec<(f64, f64)> = waypoints
                .iter()
                .map(|&(x, y)| (x0 + k * (x - x0), y0 + k * (y - y0)))
                .collect();
            pts.push((x0 - behind_m * heading.cos(), y0 - behind_m * heading.sin()));
            let (lo_x, hi_x, lo_y, hi_y) = crate::course::bounds(&pts);
            let fits = hi_x - lo_x <= self.size_m.0 - 2.0 * margin_m
                && hi_y - lo_y <= self.size_m.1 - 2.0 * margin_m;
            fits.then_some(((lo_x + hi_x) / 2.0, (lo_y + hi_y) / 2.0))
        };
        // Scale down in steps of 1 % until it fits.
        let mut k = 1.0f64;
        let centre = loop {
            if let Some(c) = fit(k) {
                break c;
            }
            k -= 0.01;
            if k < 0.25 {
                return Err(format!(
                    "the room ({} × {} m) is too small for the course: it would have to shrink below a quarter to keep {margin_m} m to the walls",
                    self.size_m.0, self.size_m.1
                ));
            }
        };
        let k = (k * 100.0).round() / 100.0;
        let placed = RoomConfig {
            origin_m: (
                centre.0 - self.size_m.0 / 2.0,
                centre.1 - self.size_m.1 / 2.0,
            ),
            ..*self
        };
        let course = LeaderPath::Course {
            waypoints: waypoints
                .iter()
                .map(|&(x, y)| (x0 + k * (x - x0), y0 + k * (y - y0)))
                .collect(),
            speed_m_s: *speed_m_s,
            turn_rate_deg_s: *turn_rate_deg_s,
            laps: *laps,
        };
        Ok((placed, course, k))
    }

    /// When the tail takes over from the images, s after emission: one mean free path per
    /// order beyond the last synthesized one.
    pub fn tail_start_s(&self, speed_of_sound_m_s: f64) -> f64 {
        f64::from(self.image_order + 1) * self.mean_free_path_m() / speed_of_sound_m_s
    }

    /// The tail's energy relative to the direct sound's at 1 m (omni): what the room's own
    /// images beyond the synthesized order bring to an ear, as band energy in
    /// [`LATE_BAND_HZ`] (see [`Self::late_energy`]).
    ///
    /// Remembered per room and speed of sound: it sums tens of thousands of images over
    /// hundreds of frequencies (tens of ms), and every world built in the same room —
    /// each bearing of `earshot room`, each controller's course — asks for it again.
    pub fn tail_energy(&self, speed_of_sound_m_s: f64) -> f64 {
        type Memo = Vec<(RoomConfig, u64, f64)>;
        static MEMO: std::sync::Mutex<Memo> = std::sync::Mutex::new(Vec::new());
        let key = speed_of_sound_m_s.to_bits();
        let found = MEMO.lock().ok().and_then(|m| {
            m.iter()
                .find(|(r, c, _)| r == self && *c == key)
                .map(|&(_, _, e)| e)
        });
        if let Some(e) = found {
            return e;
        }
        let e = self.late_energy(speed_of_sound_m_s, self.image_order);
        if let Ok(mut m) = MEMO.lock() {
            // A handful of rooms per process; the oldest goes first past that.
            if m.len() >= 32 {
                m.remove(0);
            }
            m.push((*self, key, e));
        }
        e
    }

    /// The band energy (in [`LATE_BAND_HZ`], per unit direct energy at 1 m, omni) of every
    /// image of order above `order`, averaged over [`LATE_PLACEMENTS`].
    ///
    /// The energy is the band's mean of |H(f)|², H = Σᵢ aᵢ·e^(−j2πfτᵢ), not Σᵢ aᵢ²: far
    /// images come in floor–ceiling columns whose delays differ by less than a period, so
    /// they add in pressure. Summing them in power (or using the diffuse field's
    /// 16π/R·e^(−13.8·t/T60)) gave a late field 2.3× (3.6 dB) weaker than a full-order
    /// reference's, and a room that kept too much of the direct sound's level difference
    /// at small bearings. Orders up to [`LATE_COHERENT_ORDERS`] past `order` are summed in
    /// pressure; the rest, whose energy is under 1 % of it in the presets, in power scaled
    /// by the same ratio. The placements stand off the room's symmetry planes, where
    /// images of a source on the plane coincide and add further.
    pub fn late_energy(&self, speed_of_sound_m_s: f64, order: u32) -> f64 {
        let c = speed_of_sound_m_s;
        let (ox, oy) = self.origin_m;
        let (lx, ly, _) = self.size_m;
        let exact_to = order + LATE_COHERENT_ORDERS;
        let mut total = 0.0;
        let mut images = Vec::new();
        let mut h = vec![(0.0f64, 0.0f64); LATE_FREQUENCIES];
        for &((sx, sy), (rx, ry)) in &LATE_PLACEMENTS {
            let src = [ox + sx * lx, oy + sy * ly, self.height_m];
            let rcv = [ox + rx * lx, oy + ry * ly, self.height_m];
            let far = RoomConfig {
                image_order: exact_to,
                ..*self
            };
            far.images(src, &mut images);
            let (coherent, power) = late_band_energy(&images, order, rcv, c, &mut h);
            let beyond = self.power_beyond(src, rcv, exact_to);
            let ratio = if power > 0.0 { coherent / power } else { 1.0 };
            total += coherent + ratio * beyond;
        }
        total / LATE_PLACEMENTS.len() as f64
    }

    /// Σ β^(2·order)/d² over the images of orders above `order` until a shell holds under
    /// 10⁻⁴ of the sum (at most [`LATE_MAX_ORDER`]): the far field summed in power.
    fn power_beyond(&self, src: [f64; 3], rcv: [f64; 3], order: u32) -> f64 {
        let (ox, oy) = self.origin_m;
        let at = [rcv[0] - ox, rcv[1] - oy, rcv[2]];
        let images = self.axis_images(src);
        let axis = |m: i64, k: usize| -> (f64, f64) {
            let (p, b) = images(m, k);
            (p - at[k], b * b)
        };
        let mut sum = 0.0;
        for n in (order + 1) as i64..=LATE_MAX_ORDER as i64 {
            // The shell of order n: |mx| + |my| + |mz| = n.
            let mut shell = 0.0;
            for mx in -n..=n {
                let (dx, bx) = axis(mx, 0);
                let rest = n - mx.abs();
                for my in -rest..=rest {
                    let (dy, by) = axis(my, 1);
                    let mz_abs = rest - my.abs();
                    let mzs: &[i64] = if mz_abs == 0 {
                        &[0]
                    } else {
                        &[-mz_abs, mz_abs]
                    };
                    for &mz in mzs {
                        let (dz, bz) = axis(mz, 2);
                        shell += bx * by * bz / (dx * dx + dy * dy + dz * dz);
                    }
                }
            }
            sum += shell;
            if shell < 1e-4 * sum {
                break;
            }
        }
        sum
    }
}

/// The band the late field's energy is taken in, Hz: the hearing's (the code's and
/// `wide-noise`'s band, and the tone's within it).
pub const LATE_BAND_HZ: (f64, f64) = (1000.0, 4000.0);

/// The band's mean of |H(f)|² over [`LATE_FREQUENCIES`] in [`LATE_BAND_HZ`], H the sum of
/// the images of order above `order` heard at `rcv` (each aᵢ·e^(−j2πfτᵢ)), and Σ aᵢ²;
/// `h` is scratch.
fn late_band_energy(
    images: &[Image],
    order: u32,
    rcv: [f64; 3],
    c: f64,
    h: &mut [(f64, f64)],
) -> (f64, f64) {
    let (lo, hi) = LATE_BAND_HZ;
    let df = (hi - lo) / (LATE_FREQUENCIES - 1) as f64;
    h.iter_mut().for_each(|z| *z = (0.0, 0.0));
    let mut power = 0.0;
    // Each image's phasor: e^(−j2πfτ) at f = lo, then rotated by e^(−j2π·df·τ) per
    // step. Four images' rotations run side by side (independent chains, so they
    // overlap), each frequency still summing the images in their order: the same
    // bits as one image after another.
    let mut lanes = Vec::with_capacity(4);
    let late = images.iter().filter(|(_, o, _)| *o > order);
    let mut late = late.peekable();
    while late.peek().is_some() {
        lanes.clear();
        for (img, _, refl) in late.by_ref().take(4) {
            let d =
                ((img[0] - rcv[0]).powi(2) + (img[1] - rcv[1]).powi(2) + (img[2] - rcv[2]).powi(2))
                    .sqrt();
            let a = refl / d;
            power += a * a;
            let tau = d / c;
            let (s0, c0) = (-std::f64::consts::TAU * lo * tau).sin_cos();
            let (sd, cd) = (-std::f64::consts::TAU * df * tau).sin_cos();
            lanes.push((a * c0, a * s0, sd, cd));
        }
        if let [a, b, cc, d] = lanes[..] {
            let (mut re, mut im) = ([a.0, b.0, cc.0, d.0], [a.1, b.1, cc.1, d.1]);
            let (sd, cd) = ([a.2, b.2, cc.2, d.2], [a.3, b.3, cc.3, d.3]);
            for z in h.iter_mut() {
                for k in 0..4 {
                    z.0 += re[k];
                    z.1 += im[k];
                    let nre = re[k] * cd[k] - im[k] * sd[k];
                    im[k] = re[k] * sd[k] + im[k] * cd[k];
                    re[k] = nre;
                }
            }
        } else {
            for &(mut re, mut im, sd, cd) in &lanes {
                for z in h.iter_mut() {
                    z.0 += re;
                    z.1 += im;
                    let nre = re * cd - im * sd;
                    im = re * sd + im * cd;
                    re = nre;
                }
            }
        }
    }
    let coherent = h.iter().map(|z| z.0 * z.0 + z.1 * z.1).sum::<f64>() / h.len() as f64;
    (coherent, power)
}

/// Frequencies the band is sampled at (2.9 Hz apart: finer than 1/τ for the late images'
/// spread of delays, ~0.15 s in the lab).
const LATE_FREQUENCIES: usize = 1024;

/// Orders past the synthesized ones whose images are summed in pressure.
pub const LATE_COHERENT_ORDERS: u32 = 10;

/// Highest order the far field is summed to in power.
const LATE_MAX_ORDER: u32 = 80;

/// Source and receiver placements, as fractions of the room's length and width (at the
/// ears' height), that the late field is averaged over.
pub const LATE_PLACEMENTS: [((f64, f64), (f64, f64)); 4] = [
    ((0.37, 0.41), (0.56, 0.56)),
    ((0.62, 0.66), (0.33, 0.30)),
    ((0.23, 0.73), (0.49, 0.37)),
    ((0.71, 0.28), (0.44, 0.62)),
];

/// Lines of the feedback delay network.
const LINES: usize = 8;
/// Their lengths at 48 kHz, samples (primes, 21–60 ms: dense echoes, no common period).
const LINE_SAMPLES_48K: [usize; LINES] = [1031, 1327, 1523, 1801, 2053, 2339, 2579, 2861];

/// The diffuse tail: an 8-line feedback delay network with a Hadamard feedback matrix, each
/// line attenuated by 10^(−3·m/(fs·T60)) per pass so every mode decays 60 dB in T60; the
/// ears listen through two orthogonal output vectors, so their tails are decorrelated.
/// Output energy is normalized: the impulse response of each ear has unit energy.
#[derive(Debug, Clone)]
pub struct Tail {
    lines: [Vec<f64>; LINES],
    pos: [usize; LINES],
    gain: [f64; LINES],
    /// Output scale per ear (unit impulse-response energy).
    norm: [f64; 2],
}

/// The Walsh–Hadamard transform of 8 values, scaled to be orthonormal.
#[inline]
fn hadamard(v: &mut [f64; LINES]) {
    let mut h = 1;
    while h < LINES {
        for i in (0..LINES).step_by(2 * h) {
            for j in i..i + h {
                let (a, b) = (v[j], v[j + h]);
                v[j] = a + b;
                v[j + h] = a - b;
            }
        }
        h *= 2;
    }
    let s = 1.0 / (LINES as f64).sqrt();
    for x in v.iter_mut() {
        *x *= s;
    }
}

/// Input and output sign patterns (rows of an 8×8 Hadamard matrix: orthogonal).
const INPUT: [f64; LINES] = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0];
const OUT_LEFT: [f64; LINES] = [1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0];
const OUT_RIGHT: [f64; LINES] = [1.0, 1.0, -1.0, -1.0, 1.0, 1.0, -1.0, -1.0];

impl Tail {
    /// A silent tail for a room of `rt60_s` at `sample_rate_hz`.
    pub fn new(rt60_s: f64, sample_rate_hz: u32) -> Self {
        let fs = f64::from(sample_rate_hz);
        let lens = LINE_SAMPLES_48K.map(|m| ((m as f64 * fs / 48_000.0).round() as usize).max(2));
        let gain = lens.map(|m| 10f64.powf(-3.0 * m as f64 / (fs * rt60_s)));
        let mut t = Tail {
            lines: lens.map(|m| vec![0.0; m]),
            pos: [0; LINES],
            gain,
            norm: [1.0, 1.0],
        };
        // Measure the impulse response's energy per ear (to −80 dB) and normalize it.
        let mut probe = t.clone();
        let mut e = [0.0; 2];
        let n = (rt60_s * fs * 4.0 / 3.0) as usize + 4 * lens[LINES - 1];
        let mut x = vec![0.0; 4096.min(n)];
        let (mut l, mut r) = (x.clone(), x.clone());
        x[0] = 1.0;
        let mut done = 0;
        while done < n {
            let m = x.len().min(n - done);
            probe.run_block(&x[..m], &mut l[..m], &mut r[..m]);
            for i in 0..m {
                e[0] += l[i] * l[i];
                e[1] += r[i] * r[i];
            }
            x[0] = 0.0;
            done += m;
        }
        t.norm = [1.0 / e[0].sqrt(), 1.0 / e[1].sqrt()];
        t
    }

    /// One sample in (the source's signal), the two ears' tail samples out.
    #[inline]
    pub fn run(&mut self, x: f64) -> (f64, f64) {
        let mut y = [0.0; LINES];
        for (k, v) in y.iter_mut().enumerate() {
            *v = self.lines[k][self.pos[k]] * self.gain[k];
        }
        let (mut l, mut r) = (0.0, 0.0);
        for k in 0..LINES {
            l += OUT_LEFT[k] * y[k];
            r += OUT_RIGHT[k] * y[k];
        }
        hadamard(&mut y);
        for k in 0..LINES {
            self.lines[k][self.pos[k]] = y[k] + INPUT[k] * x;
            self.pos[k] += 1;
            if self.pos[k] == self.lines[k].len() {
                self.pos[k] = 0;
            }
        }
        (l * self.norm[0], r * self.norm[1])
    }

    /// [`Tail::run`] over `x`, a block at a time: each ear's tail samples into `left` and
    /// `right` (as long as `x`). Bit for bit the same as sample by sample: a block no
    /// longer than the shortest line reads only samples written before it, so all its
    /// reads can come first, and each sample's arithmetic is the same, in the same order
    /// — across the block's samples instead of one at a time, which the compiler
    /// vectorizes.
    pub fn run_block(&mut self, x: &[f64], left: &mut [f64], right: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU was just checked for AVX-512F, the one feature the
                // function is compiled for (no fused multiply-adds: the same bits as without).
                unsafe { self.run_block_avx512(x, left, right) };
                return;
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU was just checked for AVX2, the one feature the function
                // is compiled for (no fused multiply-adds: the same bits as without).
                unsafe { self.run_block_avx2(x, left, right) };
                return;
            }
        }
        self.run_block_any(x, left, right);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn run_block_avx2(&mut self, x: &[f64], left: &mut [f64], right: &mut [f64]) {
        self.run_block_any(x, left, right);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    fn run_block_avx512(&mut self, x: &[f64], left: &mut [f64], right: &mut [f64]) {
        self.run_block_any(x, left, right);
    }

    #[inline(always)]
    fn run_block_any(&mut self, x: &[f64], left: &mut [f64], right: &mut [f64]) {
        const BLOCK: usize = 256;
        let step = BLOCK.min(self.lines.iter().map(Vec::len).min().unwrap_or(1));
        let mut y = [[0.0f64; BLOCK]; LINES];
        let mut done = 0;
        while done < x.len() {
            let n = step.min(x.len() - done);
            for (k, yk) in y.iter_mut().enumerate() {
                let (line, g, p) = (&self.lines[k], self.gain[k], self.pos[k]);
                // The line's next n samples: up to its end, then from its start.
                let first = (line.len() - p).min(n);
                let (a, b) = yk[..n].split_at_mut(first);
                for (v, &s) in a.iter_mut().zip(&line[p..p + first]) {
                    *v = s * g;
                }
                for (v, &s) in b.iter_mut().zip(&line[..n - first]) {
                    *v = s * g;
                }
            }
            let (mut l, mut r) = ([0.0f64; BLOCK], [0.0f64; BLOCK]);
            for (k, yk) in y.iter().enumerate() {
                for ((l, r), &v) in l[..n].iter_mut().zip(&mut r[..n]).zip(&yk[..n]) {
                    *l += OUT_LEFT[k] * v;
                    *r += OUT_RIGHT[k] * v;
                }
            }
            for i in 0..n {
                left[done + i] = l[i] * self.norm[0];
                right[done + i] = r[i] * self.norm[1];
            }
            let mut h = 1;
            while h < LINES {
                for a in (0..LINES).step_by(2 * h) {
                    for j in a..a + h {
                        let (lo, hi) = y.split_at_mut(j + h);
                        for (u, w) in lo[j][..n].iter_mut().zip(&mut hi[0][..n]) {
                            let (p, q) = (*u, *w);
                            *u = p + q;
                            *w = p - q;
                        }
                    }
                }
                h *= 2;
            }
            let s = 1.0 / (LINES as f64).sqrt();
            let x = &x[done..done + n];
            for (k, yk) in y.iter().enumerate() {
                let line = &mut self.lines[k];
                let (len, p) = (line.len(), self.pos[k]);
                let first = (len - p).min(n);
                let (head, tail) = line.split_at_mut(p);
                let (ya, yb) = yk[..n].split_at(first);
                let (xa, xb) = x.split_at(first);
                for ((o, &v), &x) in tail[..first].iter_mut().zip(ya).zip(xa) {
                    *o = v * s + INPUT[k] * x;
                }
                for ((o, &v), &x) in head[..n - first].iter_mut().zip(yb).zip(xb) {
                    *o = v * s + INPUT[k] * x;
                }
                self.pos[k] = (p + n) % len;
            }
            done += n;
        }
    }

    /// Samples from input to first output (the shortest line).
    pub fn latency_samples(&self) -> usize {
        self.lines[0].len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lab() -> RoomConfig {
        RoomConfig::preset("lab").unwrap().unwrap()
    }

    #[test]
    fn eyring_inverted_gives_back_the_rt60() {
        for name in ["lab", "hall"] {
            let r = RoomConfig::preset(name).unwrap().unwrap();
            let t = 0.161 * r.volume_m3() / (-r.surface_m2() * (1.0 - r.absorption()).ln());
            assert!((t - r.rt60_s).abs() < 1e-12, "{name}: {t}");
            assert!(r.validate().is_ok());
        }
    }

    #[test]
    fn image_count_is_the_octahedral_number() {
        let mut v = Vec::new();
        for (order, count) in [(0, 1), (1, 7), (2, 25), (3, 63)] {
            let r = RoomConfig {
                image_order: order,
                ..lab()
            };
            r.images([2.0, 3.0, 0.4], &mut v);
            assert_eq!(v.len(), count);
        }
    }

    #[test]
    fn each_surface_weights_only_the_images_it_reflects() {
        let uniform = RoomConfig {
            image_order: 3,
            ..lab()
        };
        let a = uniform.absorption();
        // Six surfaces all at the uniform room's absorption: the same images, the same
        // reverberation time.
        let same = uniform.with_surfaces([a; 6]);
        assert!(
            (same.rt60_s - uniform.rt60_s).abs() < 1e-9,
            "{}",
            same.rt60_s
        );
        let (mut u, mut v) = (Vec::new(), Vec::new());
        uniform.images([2.0, 3.0, 0.4], &mut u);
        same.images([2.0, 3.0, 0.4], &mut v);
        for (p, q) in u.iter().zip(&v) {
            assert!(p.0 == q.0 && p.1 == q.1 && (p.2 - q.2).abs() < 1e-12);
        }
        // Only the floor absorbs: an image is weighted by √(1 − α) per floor reflection
        // and by nothing else. Along z, image m reflects off the floor ⌈|m|/2⌉ times for
        // m < 0 and ⌊m/2⌋ for m > 0.
        let floor = uniform.with_surfaces([0.0, 0.0, 0.0, 0.0, 0.75, 0.0]);
        floor.images([2.0, 3.0, 0.4], &mut v);
        for (img, order, refl) in &v {
            // Recover mz from the height: images at 2kH ± 0.4.
            let z = img[2];
            let h = 3.0;
            let mz = (0..=3)
                .flat_map(|m: i64| [m, -m])
                .find(|&m| {
                    let p = if m.rem_euclid(2) == 0 {
                        m as f64 * h + 0.4
                    } else {
                        (m + 1) as f64 * h - 0.4
                    };
                    (p - z).abs() < 1e-9
                })
                .unwrap();
            let floors = if mz < 0 { (-mz + 1) / 2 } else { mz / 2 };
            let want = 0.5f64.powi(floors as i32);
            assert!(
                (refl - want).abs() < 1e-12,
                "mz {mz} order {order}: {refl} vs {want}"
            );
        }
        assert!(octaves_of("plaster", "carpet", "wool")
            .unwrap_err()
            .contains("acoustic-tile"));
    }

    #[test]
    fn first_order_images_mirror_each_wall() {
        let r = RoomConfig {
            image_order: 1,
            origin_m: (-1.0, -2.0),
            ..lab()
        };
        let mut v = Vec::new();
        r.images([1.0, 1.0, 0.4], &mut v);
        let mut firsts: Vec<[f64; 3]> = v.iter().filter(|i| i.1 == 1).map(|i| i.0).collect();
        firsts.sort_by(|a, b| a.partial_cmp(b).unwrap());
        // Walls at x = −1 and 9, y = −2 and 5, z = 0 and 3.
        let want = [
            [-3.0, 1.0, 0.4],
            [1.0, -5.0, 0.4],
            [1.0, 1.0, -0.4],
            [1.0, 1.0, 5.6],
            [1.0, 9.0, 0.4],
            [17.0, 1.0, 0.4],
        ];
        for (a, b) in firsts.iter().zip(want) {
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() < 1e-12, "{firsts:?}");
            }
        }
    }

    /// The late band energy's interleaved images are the images one after another, bit
    /// for bit (the first way it was written, kept here as the reference).
    #[test]
    fn the_late_band_energy_is_the_image_by_image_sum() {
        for (name, order) in [("lab", 3), ("hall", 2), ("office", 6)] {
            let room = RoomConfig::preset(name).unwrap().unwrap();
            let far = RoomConfig {
                image_order: order + 4,
                ..room
            };
            let mut images = Vec::new();
            far.images([1.3, 1.1, room.height_m], &mut images);
            let rcv = [2.2, 1.9, room.height_m];
            let mut h = vec![(0.0, 0.0); LATE_FREQUENCIES];
            let got = late_band_energy(&images, order, rcv, 343.0, &mut h);
            let (lo, hi) = LATE_BAND_HZ;
            let df = (hi - lo) / (LATE_FREQUENCIES - 1) as f64;
            let mut h = vec![(0.0f64, 0.0f64); LATE_FREQUENCIES];
            let mut power = 0.0;
            for (img, o, refl) in &images {
                if *o <= order {
                    continue;
                }
                let d = ((img[0] - rcv[0]).powi(2)
                    + (img[1] - rcv[1]).powi(2)
                    + (img[2] - rcv[2]).powi(2))
                .sqrt();
                let a = refl / d;
                power += a * a;
                let tau = d / 343.0;
                let (s0, c0) = (-std::f64::consts::TAU * lo * tau).sin_cos();
                let (sd, cd) = (-std::f64::consts::TAU * df * tau).sin_cos();
                let (mut re, mut im) = (a * c0, a * s0);
                for z in h.iter_mut() {
                    z.0 += re;
                    z.1 += im;
                    let nre = re * cd - im * sd;
                    im = re * sd + im * cd;
                    re = nre;
                }
            }
            let coherent = h.iter().map(|z| z.0 * z.0 + z.1 * z.1).sum::<f64>() / h.len() as f64;
            assert_eq!(got.0.to_bits(), coherent.to_bits(), "{name}");
            assert_eq!(got.1.to_bits(), power.to_bits(), "{name}");
        }
    }

    /// The block tail is the sample-by-sample tail, bit for bit, over blocks longer and
    /// shorter than its shortest line, at three rates, on every path the CPU has.
    #[test]
    fn the_tail_by_blocks_is_the_tail_sample_by_sample() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        for (rt60, rate) in [(0.5, 48_000), (1.6, 44_100), (0.3, 8_000)] {
            let mut one = Tail::new(rt60, rate);
            let blocks = one.clone();
            let x: Vec<f64> = (0..30_000).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let want: Vec<(f64, f64)> = x.iter().map(|&v| one.run(v)).collect();
            // The generic path, AVX2 and AVX-512 where the CPU has them, and the dispatch.
            for path in crate::kernel_paths() {
                let mut blocks = blocks.clone();
                let (mut l, mut r) = (vec![0.0; x.len()], vec![0.0; x.len()]);
                let mut at = 0;
                for len in [1usize, 255, 256, 257, 4800, 1031, 3000].iter().cycle() {
                    let n = (*len).min(x.len() - at);
                    let (xs, ls, rs) = (&x[at..at + n], &mut l[at..at + n], &mut r[at..at + n]);
                    match path {
                        "generic" => blocks.run_block_any(xs, ls, rs),
                        // SAFETY: each feature was checked just above.
                        #[cfg(target_arch = "x86_64")]
                        "avx2" => unsafe { blocks.run_block_avx2(xs, ls, rs) },
                        #[cfg(target_arch = "x86_64")]
                        "avx512" => unsafe { blocks.run_block_avx512(xs, ls, rs) },
                        _ => blocks.run_block(xs, ls, rs),
                    }
                    at += n;
                    if at == x.len() {
                        break;
                    }
                }
                for (i, w) in want.iter().enumerate() {
                    assert!(
                        w.0.to_bits() == l[i].to_bits() && w.1.to_bits() == r[i].to_bits(),
                        "rt60 {rt60} at {rate} Hz, sample {i}, path {path}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_tails_ears_are_decorrelated_and_decay_at_the_rt60() {
        let mut t = Tail::new(0.5, 48_000);
        let n = 48_000;
        let ir: Vec<(f64, f64)> = (0..n)
            .map(|i| t.run(if i == 0 { 1.0 } else { 0.0 }))
            .collect();
        let el: f64 = ir.iter().map(|p| p.0 * p.0).sum();
        let er: f64 = ir.iter().map(|p| p.1 * p.1).sum();
        let c: f64 = ir.iter().map(|p| p.0 * p.1).sum();
        assert!(
            (el - 1.0).abs() < 0.01 && (er - 1.0).abs() < 0.01,
            "{el} {er}"
        );
        assert!(c.abs() < 0.1, "correlation {c}");
        // Energy in 100–200 ms against 300–400 ms: 200 ms at 120 dB/s is 24 dB.
        let e = |a: usize, b: usize| ir[a..b].iter().map(|p| p.0 * p.0).sum::<f64>();
        let drop = 10.0 * (e(4800, 9600) / e(14_400, 19_200)).log10();
        assert!((drop - 24.0).abs() < 2.0, "{drop} dB");
    }

    #[test]
    fn the_course_is_placed_with_a_metre_to_the_walls() {
        let course = LeaderPath::paper_course();
        // The hall holds the paper's 12 × 6 m course as it is; the lab a scaled one.
        let hall = RoomConfig::preset("hall").unwrap().unwrap();
        let (room, path, k) = hall.place_course(&course, 1.5, 1.0).unwrap();
        assert_eq!(k, 1.0);
        assert_eq!(path, course);
        let (room_l, path_l, kl) = lab().place_course(&course, 1.5, 1.0).unwrap();
        assert!(kl < 1.0 && kl > 0.5, "{kl}");
        for (room, path) in [(room, path), (room_l, path_l)] {
            let LeaderPath::Course { waypoints, .. } = path else {
                unreachable!()
            };
            for (x, y) in waypoints.into_iter().chain([(-1.5, 0.0)]) {
                assert!(room.contains(x, y, 1.0 - 1e-9), "{x},{y} in {room:?}");
            }
        }
        let tiny = RoomConfig {
            size_m: (3.0, 3.0, 3.0),
            ..lab()
        };
        assert!(tiny
            .place_course(&course, 1.5, 1.0)
            .unwrap_err()
            .contains("too small"));
    }

    #[test]
    fn validation_names_the_field_and_range() {
        let e = RoomConfig {
            rt60_s: 9.0,
            ..lab()
        }
        .validate()
        .unwrap_err();
        assert!(e.contains("rt60_s = 9") && e.contains("0.1..=3"), "{e}");
        let e = RoomConfig {
            size_m: (100.0, 100.0, 30.0),
            rt60_s: 0.2,
            height_m: 0.4,
            ..lab()
        }
        .validate()
        .unwrap_err();
        assert!(e.contains("too short"), "{e}");
        assert!(RoomConfig::preset("gym").is_none());
        assert!(lab().contains(1.0, 1.0, 1.0) && !lab().contains(0.5, 3.0, 1.0));
    }
}
