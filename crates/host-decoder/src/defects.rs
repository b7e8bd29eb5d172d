//! Fixed-pattern defects (hot and stuck pixels) learned online from the frames, so that they
//! never enter a beacon's moment window.
//!
//! A defect is a pixel that stands above the detection threshold in nearly every frame while
//! its neighbours are background: the optics blur every real light source over several pixels,
//! so only the sensor can light one pixel alone, and a source of the scene moves when the
//! camera does. The map follows *candidates*: the brightest pixel of each small component
//! (a hot pixel alone, or merged with a far beacon's blob beside it) with no neighbour half
//! as bright and whose eight neighbours have, by their median, almost nothing of its excess
//! over the local background (the median of the eight pixels two steps away). Each candidate
//! is then looked at in every frame, bright or not, and becomes a defect once it has been
//! followed for [`LEARN_FRAMES`] frames, was bright in at least 90 % of them, and its
//! neighbours' median carried on average at most 1/16 of its excess (plus the noise of that
//! average). The neighbours' *median* makes the test hold for a defect beside a beacon's blob
//! (at most three of its neighbours touch the blob) and fail for any image of a light, even a
//! point source with sharp optics (its four edge neighbours carry a fifth of the peak or
//! more, so their median an eighth); a static beacon is never even a candidate, since its
//! brightest pixel has bright neighbours. A defect is forgotten once it has been dark in
//! more than half of the last [`MEMORY_FRAMES`] frames or so; while a light covers it, it
//! stays bright and stays known.
//!
//! Memory is bounded: at most [`CAPACITY`] pixels are followed (candidates beyond it wait
//! until a slot frees), in buffers reserved once, so a frame allocates nothing. The cost is a
//! few dozen pixel reads per followed pixel and frame.
//!
//! ```
//! use beacon_capture::Frame;
//! use host_decoder::defects::{DefectMap, LEARN_FRAMES};
//! use host_decoder::label::Labeller;
//! // A hot pixel at (5, 3) on a flat background of 10.
//! let mut px = vec![10u8; 12 * 8];
//! px[3 * 12 + 5] = 70;
//! let frame = Frame::new_checked(0, 0, 12, 8, 12, &px).unwrap();
//! let mut map = DefectMap::new();
//! let mut lab = Labeller::new();
//! for _ in 0..LEARN_FRAMES {
//!     let blobs = lab.label(&frame, 14);
//!     map.observe(&frame, blobs, 10.0, 0.5, 14);
//! }
//! assert!(map.is_defect(5, 3));
//! assert_eq!(map.len(), 1);
//! ```

use beacon_capture::Frame;

use crate::label::Blob;

/// Most pixels followed at once (learned defects and candidates together).
pub const CAPACITY: usize = 4096;

/// Largest component whose peak can become a candidate: a hot pixel alone, or merged with the
/// blob of a far beacon beside it.
const CANDIDATE_PIXELS: u32 = 64;

/// Frames a candidate is followed before it can become a defect.
pub const LEARN_FRAMES: u32 = 32;

/// Frames over which the running shares and means average (a window, once full): a defect
/// dark for about this many frames is forgotten.
pub const MEMORY_FRAMES: u32 = 64;

/// Largest share of its excess that a defect's neighbours may carry (their median).
const ISOLATION: f32 = 1.0 / 16.0;

/// Beyond this share a followed pixel is no defect and is dropped.
const NOT_ISOLATED: f32 = 1.0 / 8.0;

/// Share of frames in which a pixel must be bright to be learned.
const LEARN_BRIGHT: f32 = 0.9;

/// Below this share of bright frames a defect is forgotten and a candidate dropped.
const KEEP_BRIGHT: f32 = 0.5;

/// Standard deviation of the median of eight samples of unit Gaussian noise (about
/// `1.2533 / sqrt(8)`, the large-sample value, which holds to a few percent for eight).
const MEDIAN8_SIGMA: f32 = 0.44;

#[derive(Debug, Clone, Copy)]
struct Entry {
    /// Pixel index `y * width + x`.
    idx: u32,
    /// Frames followed.
    seen: u32,
    /// Frames in which it was bright.
    bright_frames: u32,
    /// Running share of bright frames.
    bright: f32,
    /// Running mean, over bright frames, of its excess over the local background.
    excess: f32,
    /// Running mean, over bright frames, of its neighbours' median excess.
    shoulder: f32,
    defect: bool,
}

/// Brightness of one pixel and its surroundings.
#[derive(Debug, Clone, Copy)]
struct Local {
    /// Excess of the pixel over the local background.
    excess: f32,
    /// Excess of the median of its eight neighbours over the local background.
    shoulder: f32,
    /// Excess of its brightest neighbour over the local background.
    brightest: f32,
}

/// The learned defect pixels of one camera and the candidates being followed.
#[derive(Debug, Clone)]
pub struct DefectMap {
    width: u32,
    height: u32,
    entries: Vec<Entry>,
    next: Vec<Entry>,
    fresh: Vec<u32>,
    defects: Vec<u32>,
}

impl Default for DefectMap {
    fn default() -> Self {
        DefectMap::new()
    }
}

impl DefectMap {
    /// An empty map; its buffers are reserved here, once.
    pub fn new() -> DefectMap {
        DefectMap {
            width: 0,
            height: 0,
            entries: Vec::with_capacity(CAPACITY),
            next: Vec::with_capacity(CAPACITY),
            fresh: Vec::with_capacity(CAPACITY),
            defects: Vec::with_capacity(CAPACITY),
        }
    }

    /// Forgets everything (a new camera or image size).
    pub fn clear(&mut self) {
        self.entries.clear();
        self.defects.clear();
    }

    /// Number of learned defects.
    pub fn len(&self) -> usize {
        self.defects.len()
    }

    /// Whether no defect is known.
    pub fn is_empty(&self) -> bool {
        self.defects.is_empty()
    }

    /// Pixels followed (defects and candidates).
    pub fn followed(&self) -> usize {
        self.entries.len()
    }

    /// Whether pixel `(x, y)` is a learned defect.
    pub fn is_defect(&self, x: u32, y: u32) -> bool {
        x < self.width
            && y < self.height
            && self.defects.binary_search(&(y * self.width + x)).is_ok()
    }

    /// The learned defects as `(x, y)`, in raster order.
    pub fn defects(&self) -> impl ExactSizeIterator<Item = (u32, u32)> + '_ {
        let w = self.width.max(1);
        self.defects.iter().map(move |&i| (i % w, i / w))
    }

    /// The columns of the learned defects in row `y` between `x0` and `x1` (inclusive), left
    /// to right.
    pub fn defects_in_row(&self, y: u32, x0: u32, x1: u32) -> impl Iterator<Item = u32> + '_ {
        let (w, lo, hi) = if y < self.height && x0 <= x1 && x0 < self.width {
            let w = self.width;
            (w, y * w + x0, y * w + x1.min(w - 1))
        } else {
            (1, 1, 0)
        };
        let start = self.defects.partition_point(|&i| i < lo);
        self.defects[start..]
            .iter()
            .take_while(move |&&i| i <= hi)
            .map(move |&i| i % w)
    }

    /// Learns from one frame: `blobs` are its components above `threshold`, `level` and `sigma`
    /// the background level and noise the threshold was set from.
    pub fn observe(
        &mut self,
        frame: &Frame<'_>,
        blobs: &[Blob],
        level: f64,
        sigma: f64,
        threshold: u8,
    ) {
        if (frame.width, frame.height) != (self.width, self.height) {
            self.clear();
            self.width = frame.width;
            self.height = frame.height;
        }
        if frame.width < 5 || frame.height < 5 {
            return;
        }
        // Bright means standing out of the local background by as much as the threshold
        // stands above the frame's background level.
        let min_excess = (f64::from(threshold) - level).max(1.0) as f32;
        let sigma = sigma.max(0.3) as f32;

        self.fresh.clear();
        for b in blobs {
            if b.pixels > CANDIDATE_PIXELS || self.fresh.len() == self.fresh.capacity() {
                continue;
            }
            let (x, y) = (b.peak_x, b.peak_y);
            if !self.inside(x, y) {
                continue;
            }
            let idx = y * self.width + x;
            // A pixel already followed is looked at below anyway.
            if self.entries.binary_search_by_key(&idx, |e| e.idx).is_ok() {
                continue;
            }
            let n = Neighbourhood::of(frame, x, y);
            // A neighbour as bright as the pixel fails the tests below whatever the
            // background: skip the sorting.
            if n.near.iter().any(|&v| v >= n.centre) {
                continue;
            }
            let background = n.background();
            if f32::from(n.centre) - background <= min_excess {
                continue;
            }
            let l = n.local(background);
            // Also no neighbour half as bright: the corner of a flat plateau has a quiet
            // median too, but neighbours as bright as itself.
            if l.shoulder <= ISOLATION * l.excess && l.brightest <= 0.5 * l.excess {
                self.fresh.push(idx);
            }
        }
        self.fresh.sort_unstable();

        // Merge the followed pixels and the fresh candidates (both in raster order), look at
        // each in this frame, and keep those still worth following.
        self.next.clear();
        let mut changed = false;
        let (mut i, mut j) = (0usize, 0usize);
        let noise = MEDIAN8_SIGMA * sigma;
        loop {
            let old = self.entries.get(i).copied();
            let new = self.fresh.get(j).copied();
            let mut e = match (old, new) {
                (None, None) => break,
                (Some(o), Some(n)) if n == o.idx => {
                    i += 1;
                    j += 1;
                    o
                }
                (Some(o), Some(n)) if o.idx < n => {
                    i += 1;
                    o
                }
                (Some(o), None) => {
                    i += 1;
                    o
                }
                (_, Some(n)) => {
                    j += 1;
                    if self.entries.len() - i + self.next.len() >= CAPACITY {
                        continue;
                    }
                    Entry {
                        idx: n,
                        seen: 0,
                        bright_frames: 0,
                        bright: 0.0,
                        excess: 0.0,
                        shoulder: 0.0,
                        defect: false,
                    }
                }
            };
            let (x, y) = (e.idx % self.width, e.idx / self.width);
            let n = Neighbourhood::of(frame, x, y);
            let background = n.background();
            let lit = f32::from(n.centre) - background > min_excess;
            e.seen += 1;
            e.bright += (f32::from(u8::from(lit)) - e.bright) / e.seen.min(MEMORY_FRAMES) as f32;
            if lit {
                let l = n.local(background);
                e.bright_frames += 1;
                let k = e.bright_frames.min(MEMORY_FRAMES) as f32;
                e.excess += (l.excess - e.excess) / k;
                e.shoulder += (l.shoulder - e.shoulder) / k;
            }
            // The noise of the neighbours' running mean, three standard deviations.
            let allowance = 3.0 * noise / (e.bright_frames.clamp(1, MEMORY_FRAMES) as f32).sqrt();
            let isolated = e.shoulder <= ISOLATION * e.excess + allowance;
            let keep = if e.defect {
                if e.bright < KEEP_BRIGHT {
                    e.defect = false;
                    changed = true;
                    false
                } else {
                    true
                }
            } else if e.seen >= LEARN_FRAMES && e.bright >= LEARN_BRIGHT && isolated {
                e.defect = true;
                changed = true;
                true
            } else {
                let dark = e.seen >= 4 && e.bright < KEEP_BRIGHT;
                let lit_around =
                    e.seen >= LEARN_FRAMES && e.shoulder > NOT_ISOLATED * e.excess + allowance;
                !(dark || lit_around)
            };
            if keep {
                self.next.push(e);
            }
        }
        std::mem::swap(&mut self.entries, &mut self.next);
        if changed {
            self.defects.clear();
            self.defects
                .extend(self.entries.iter().filter(|e| e.defect).map(|e| e.idx));
        }
    }

    /// Whether the 5x5 neighbourhood of `(x, y)` lies in the frame.
    fn inside(&self, x: u32, y: u32) -> bool {
        x >= 2 && y >= 2 && x + 2 < self.width && y + 2 < self.height
    }
}

/// The median of eight values (the mean of the middle two).
fn median8(v: [u8; 8]) -> f32 {
    let v = sort8(v);
    (f32::from(v[3]) + f32::from(v[4])) * 0.5
}

/// Eight values sorted by Knuth's 19-comparator network: branch-free minima and maxima.
fn sort8(mut v: [u8; 8]) -> [u8; 8] {
    const NET: [(usize, usize); 19] = [
        (0, 2),
        (1, 3),
        (4, 6),
        (5, 7),
        (0, 4),
        (1, 5),
        (2, 6),
        (3, 7),
        (0, 1),
        (2, 3),
        (4, 5),
        (6, 7),
        (2, 4),
        (3, 5),
        (1, 4),
        (3, 6),
        (1, 2),
        (3, 4),
        (5, 6),
    ];
    for (a, b) in NET {
        let (lo, hi) = (v[a].min(v[b]), v[a].max(v[b]));
        v[a] = lo;
        v[b] = hi;
    }
    v
}

/// A pixel, its eight neighbours and the eight pixels two steps away.
#[derive(Debug, Clone, Copy)]
struct Neighbourhood {
    centre: u8,
    near: [u8; 8],
    ring: [u8; 8],
}

impl Neighbourhood {
    /// The neighbourhood of `(x, y)`, which the caller keeps two pixels from the frame's edges.
    fn of(frame: &Frame<'_>, x: u32, y: u32) -> Neighbourhood {
        let (d, s) = (frame.data, frame.step as usize);
        let c = y as usize * s + x as usize;
        let (up2, up, down, down2) = (c - 2 * s, c - s, c + s, c + 2 * s);
        Neighbourhood {
            centre: d[c],
            near: [
                d[up - 1],
                d[up],
                d[up + 1],
                d[c - 1],
                d[c + 1],
                d[down - 1],
                d[down],
                d[down + 1],
            ],
            ring: [
                d[up2 - 2],
                d[up2],
                d[up2 + 2],
                d[c - 2],
                d[c + 2],
                d[down2 - 2],
                d[down2],
                d[down2 + 2],
            ],
        }
    }

    /// The local background: the median of the pixels two steps away.
    fn background(&self) -> f32 {
        median8(self.ring)
    }

    /// Excess of the pixel and of its neighbours' median over `background`.
    fn local(&self, background: f32) -> Local {
        let top = self.near.iter().copied().max().unwrap_or(0);
        Local {
            excess: f32::from(self.centre) - background,
            shoulder: median8(self.near) - background,
            brightest: f32::from(top) - background,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::label::Labeller;

    fn frame<'a>(w: u32, h: u32, px: &'a [u8]) -> Frame<'a> {
        Frame::new_checked(0, 0, w, h, w, px).unwrap()
    }

    /// A small deterministic noise source (xorshift).
    struct Noise(u32);
    impl Noise {
        fn next(&mut self) -> u32 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 17;
            self.0 ^= self.0 << 5;
            self.0
        }
        /// Background of 10 with about one DN of noise.
        fn fill(&mut self, px: &mut [u8]) {
            for p in px.iter_mut() {
                let r = self.next();
                *p = 9 + (r % 3) as u8;
            }
        }
    }

    /// Runs `frames` frames through a map, calling `draw` on each fresh noisy background.
    fn run(w: u32, h: u32, frames: u32, mut draw: impl FnMut(u32, &mut [u8])) -> DefectMap {
        let mut map = DefectMap::new();
        let mut lab = Labeller::new();
        let mut noise = Noise(0x9e37_79b9);
        let mut px = vec![0u8; (w * h) as usize];
        for k in 0..frames {
            noise.fill(&mut px);
            draw(k, &mut px);
            let f = frame(w, h, &px);
            let blobs = lab.label(&f, 14);
            map.observe(&f, blobs, 10.0, 0.8, 14);
        }
        map
    }

    #[test]
    fn a_hot_pixel_is_learned_after_the_learning_frames() {
        let put = |px: &mut [u8]| px[7 * 20 + 9] = 60;
        let early = run(20, 14, LEARN_FRAMES - 1, |_, px| put(px));
        assert!(!early.is_defect(9, 7) && early.followed() == 1);
        let map = run(20, 14, LEARN_FRAMES, |_, px| put(px));
        assert!(map.is_defect(9, 7));
        assert_eq!(map.defects().collect::<Vec<_>>(), vec![(9, 7)]);
        assert_eq!(map.defects_in_row(7, 0, 19).collect::<Vec<_>>(), vec![9]);
        assert_eq!(map.defects_in_row(7, 10, 19).count(), 0);
        assert_eq!(map.defects_in_row(6, 0, 19).count(), 0);
    }

    #[test]
    fn a_hot_pixel_beside_a_blob_is_learned_and_kept_while_the_blob_touches_it() {
        // A 3x3 blob at columns 4..=6; the hot pixel two columns to its right, then the blob
        // grows over its neighbours for a while (as vibration would move it).
        let map = run(20, 14, 3 * LEARN_FRAMES, |k, px| {
            let reach = if k > LEARN_FRAMES + 10 { 8 } else { 6 };
            for y in 5..=7 {
                for x in 4..=reach {
                    px[y * 20 + x] = 80;
                }
            }
            px[6 * 20 + 8] = px[6 * 20 + 8].max(60);
        });
        assert!(map.is_defect(8, 6));
        assert_eq!(map.len(), 1, "{:?}", map.defects().collect::<Vec<_>>());
    }

    #[test]
    fn a_static_blurred_point_and_a_flipping_beacon_are_not_defects() {
        let map = run(24, 16, 4 * LEARN_FRAMES, |k, px| {
            // A far beacon: one bright pixel, its edge neighbours a quarter as bright (sharp
            // optics), the corners less.
            px[5 * 24 + 5] = 70;
            for (dx, dy) in [(-1i32, 0i32), (1, 0), (0, -1), (0, 1)] {
                px[((5 + dy) * 24 + 5 + dx) as usize] = 25;
            }
            // A faint far beacon: only its centre above the threshold (14), its edge
            // neighbours at a quarter of its excess, just below.
            px[12 * 24 + 4] = 26;
            for (dx, dy) in [(-1i32, 0i32), (1, 0), (0, -1), (0, 1)] {
                px[((12 + dy) * 24 + 4 + dx) as usize] = 14;
            }
            // A near beacon: a 4x4 diagonal that flips every seven frames.
            let one = (k / 7) % 2 == 0;
            for r in 0..4usize {
                for c in 0..4usize {
                    let on = if one {
                        r.abs_diff(c) <= 1
                    } else {
                        (r + c).abs_diff(3) <= 1
                    };
                    if on {
                        px[(8 + r) * 24 + 15 + c] = 90;
                    }
                }
            }
        });
        assert!(map.is_empty(), "{:?}", map.defects().collect::<Vec<_>>());
    }

    #[test]
    fn a_pixel_that_goes_dark_is_forgotten_and_noise_is_not_followed() {
        let on = 2 * LEARN_FRAMES;
        let lit = |k: u32, px: &mut [u8]| {
            if k < on {
                px[4 * 20 + 4] = 60;
            }
        };
        assert!(run(20, 14, on + MEMORY_FRAMES / 4, lit).is_defect(4, 4));
        assert!(!run(20, 14, on + MEMORY_FRAMES, lit).is_defect(4, 4));
        // One bright isolated pixel in a single frame is followed for a few frames at most.
        let map = run(20, 14, 10, |k, px| {
            if k == 0 {
                px[8 * 20 + 12] = 60;
            }
        });
        assert_eq!(map.followed(), 0);
    }

    #[test]
    fn the_median_network_sorts_every_input() {
        // 0-1 principle: a comparator network that sorts every 0/1 input sorts every input.
        for bits in 0u32..256 {
            let v: [u8; 8] = std::array::from_fn(|i| ((bits >> i) & 1) as u8);
            let mut want = v;
            want.sort_unstable();
            assert_eq!(sort8(v), want, "{bits:08b}");
        }
        assert_eq!(median8([9, 1, 8, 2, 7, 3, 6, 4]), 5.0);
    }

    #[test]
    fn memory_is_bounded_and_a_new_size_starts_afresh() {
        // Far more isolated candidates than the capacity, at new places every frame.
        let (w, h) = (400u32, 400u32);
        let mut map = DefectMap::new();
        let mut lab = Labeller::new();
        let mut px = vec![10u8; (w * h) as usize];
        for k in 0..8u32 {
            px.fill(10);
            for y in (2 + k % 3..h - 2).step_by(3) {
                for x in (2 + k % 3..w - 2).step_by(3) {
                    px[(y * w + x) as usize] = 60;
                }
            }
            let f = frame(w, h, &px);
            let blobs = lab.label(&f, 14);
            map.observe(&f, blobs, 10.0, 0.8, 14);
            assert!(map.followed() <= CAPACITY);
        }
        assert_eq!(map.entries.capacity(), CAPACITY);
        let small = vec![10u8; 64];
        map.observe(&frame(8, 8, &small), &[], 10.0, 0.8, 14);
        assert_eq!(map.followed(), 0);
    }
}
