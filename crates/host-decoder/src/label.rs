//! Thresholding and 8-connected component labelling in one pass over the frame's runs.
//!
//! Each row is scanned for runs of pixels above the threshold; dark 64-byte spans are skipped
//! with one vectorisable comparison of their maximum. Runs touching a run of the previous row (8-connectivity:
//! overlapping or diagonally adjacent) are merged with a union-find, and the statistics of
//! each component (bounding box, pixel count, intensity sums, peak) are accumulated while the
//! run's pixels are in cache, so the frame is read exactly once. All buffers are kept between
//! frames: labelling allocates nothing once they have grown to the scene's size.
//!
//! Memory follows the pixels actually present, never a frame's claimed size: a frame without
//! pixels (width or height 0) is not scanned at all, the buffers are reserved up front for at
//! most two runs a row and [`RESERVE_RUNS`] runs, and beyond that grow only as runs are found.
//! A frame is labelled up to [`MAX_RUNS`] runs (about 70 MB of buffers, at most twice that
//! while they grow by doubling); the rows after the one that would exceed it are left out and
//! [`Labeller::truncated_at`] names the first of them. A real scene has a few thousand runs;
//! only noise at the threshold comes near the cap.
//!
//! ```
//! use beacon_capture::Frame;
//! use host_decoder::label::Labeller;
//! #[rustfmt::skip]
//! let px = [
//!     0, 9, 0, 0, 0,
//!     9, 0, 0, 0, 7,
//!     0, 0, 0, 7, 7,
//! ];
//! let frame = Frame::new_checked(0, 0, 5, 3, 5, &px).unwrap();
//! let mut lab = Labeller::new();
//! let blobs = lab.label(&frame, 5);
//! assert_eq!(blobs.len(), 2); // the diagonal pair is one 8-connected blob
//! assert_eq!((blobs[0].x0, blobs[0].y0, blobs[0].x1, blobs[0].y1), (0, 0, 1, 1));
//! assert_eq!(blobs[1].pixels, 3);
//! ```

use beacon_capture::Frame;

/// Statistics of one connected component of above-threshold pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Blob {
    /// Leftmost column (inclusive).
    pub x0: u32,
    /// Top row (inclusive).
    pub y0: u32,
    /// Rightmost column (inclusive).
    pub x1: u32,
    /// Bottom row (inclusive).
    pub y1: u32,
    /// Number of above-threshold pixels.
    pub pixels: u32,
    /// Sum of their values.
    pub sum: u64,
    /// Sum of `x * value`.
    pub sum_x: u64,
    /// Sum of `y * value`.
    pub sum_y: u64,
    /// Largest value.
    pub peak: u8,
    /// Column of the first pixel (in raster order of the runs) with the largest value.
    pub peak_x: u32,
    /// Row of that pixel.
    pub peak_y: u32,
}

impl Blob {
    fn from_run(y: u32, x0: u32, row: &[u8]) -> Blob {
        let mut b = Blob {
            x0,
            y0: y,
            x1: x0 + row.len() as u32 - 1,
            y1: y,
            pixels: row.len() as u32,
            sum: 0,
            sum_x: 0,
            sum_y: 0,
            peak: 0,
            peak_x: x0,
            peak_y: y,
        };
        let (mut s, mut sx, mut p) = (0u64, 0u64, 0u8);
        for (i, &v) in row.iter().enumerate() {
            s += u64::from(v);
            sx += (u64::from(x0) + i as u64) * u64::from(v);
            p = p.max(v);
        }
        // The peak's place in a second, short scan: a running arg-max would keep the loop
        // above from vectorising.
        let at = row.iter().position(|&v| v == p).unwrap_or(0);
        b.sum = s;
        b.sum_x = sx;
        b.sum_y = s * u64::from(y);
        b.peak = p;
        b.peak_x = x0 + at as u32;
        b
    }

    /// Adds the statistics of `o` (another piece of the same component).
    pub fn merge(&mut self, o: &Blob) {
        self.x0 = self.x0.min(o.x0);
        self.y0 = self.y0.min(o.y0);
        self.x1 = self.x1.max(o.x1);
        self.y1 = self.y1.max(o.y1);
        self.pixels = self.pixels.saturating_add(o.pixels);
        self.sum += o.sum;
        self.sum_x += o.sum_x;
        self.sum_y += o.sum_y;
        if o.peak > self.peak {
            self.peak = o.peak;
            self.peak_x = o.peak_x;
            self.peak_y = o.peak_y;
        }
    }

    /// Bounding-box width.
    pub fn width(&self) -> u32 {
        self.x1 - self.x0 + 1
    }

    /// Bounding-box height.
    pub fn height(&self) -> u32 {
        self.y1 - self.y0 + 1
    }

    /// Bounding-box area `w * h` (the paper's size criterion), saturating at `u32::MAX`.
    pub fn box_area(&self) -> u32 {
        self.width().saturating_mul(self.height())
    }

    /// Intensity-weighted centroid of the above-threshold pixels.
    pub fn centroid(&self) -> (f64, f64) {
        if self.sum == 0 {
            return (
                f64::from(self.x0 + self.x1) / 2.0,
                f64::from(self.y0 + self.y1) / 2.0,
            );
        }
        (
            self.sum_x as f64 / self.sum as f64,
            self.sum_y as f64 / self.sum as f64,
        )
    }
}

#[derive(Debug, Clone, Copy)]
struct Run {
    y: u32,
    x0: u32,
    x1: u32,
    label: u32,
}

/// A run of above-threshold pixels of the last labelled frame, with the index of its
/// component in [`Labeller::blobs`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ComponentRun {
    /// Row of the run.
    pub y: u32,
    /// First column of the run.
    pub x0: u32,
    /// Last column of the run (inclusive).
    pub x1: u32,
    /// Index of the run's component in [`Labeller::blobs`].
    pub blob: u32,
}

/// Runs reserved up front, at most (two runs a row below that): a day frame of 1600x1200
/// has about 500 runs, a 4K frame about 2,000.
pub const RESERVE_RUNS: usize = 1 << 16;

/// Most runs labelled in one frame: beyond half a million runs (about 140 bytes each over the
/// labeller's buffers) a frame is noise at the threshold, not a scene with beacons.
pub const MAX_RUNS: usize = 1 << 19;

/// Reusable labelling state (one per decoder).
#[derive(Debug, Default, Clone)]
pub struct Labeller {
    runs: Vec<Run>,
    parent: Vec<u32>,
    stats: Vec<Blob>,
    blobs: Vec<Blob>,
    blob_of_label: Vec<u32>,
    truncated_at: Option<u32>,
}

/// Bytes tested at once when skipping dark spans: one comparison of the span's maximum, which
/// the compiler turns into a few vector `max` instructions (SSE2 on any x86-64, NEON on
/// aarch64), so a dark row costs about as much as reading it.
const SPAN: usize = 64;

/// Bytes tested at once before spans: dark rows are mostly skipped a block at a time, which
/// saves the horizontal reductions of three span tests in four.
const BLOCK: usize = 4 * SPAN;

/// The largest value of a block: lane-wise maxima of its spans, then one reduction.
#[inline(always)]
fn block_max(block: &[u8; BLOCK]) -> u8 {
    let mut acc = [0u8; SPAN];
    for span in block.chunks_exact(SPAN) {
        for (a, &v) in acc.iter_mut().zip(span) {
            *a = (*a).max(v);
        }
    }
    span_max(&acc)
}

/// Bit `i` set where `span[i] > threshold`, eight bytes at a time in a `u64` (SWAR): the
/// high bit of each byte is set by an addition that cannot carry into the next byte, then the
/// eight high bits are gathered into one byte by a multiplication.
#[inline(always)]
fn bright_mask(span: &[u8; SPAN], threshold: u8) -> u64 {
    const LOW7: u64 = 0x7f7f_7f7f_7f7f_7f7f;
    const HIGH: u64 = 0x8080_8080_8080_8080;
    const ONES: u64 = 0x0101_0101_0101_0101;
    // Gathers bit 8k (k = 0..8) into bit 56 + k.
    const GATHER: u64 = 0x0102_0408_1020_4080;
    let t = u64::from(threshold);
    let mut m = 0u64;
    for (k, word) in span.chunks_exact(8).enumerate() {
        let x = u64::from_le_bytes(word.try_into().expect("8 bytes"));
        // (x & 0x7f) + c <= 0xfe per byte, so no carries between bytes.
        let high = if t < 128 {
            // v > t  <=>  v >= 128, or (v & 0x7f) + (127 - t) >= 128.
            (((x & LOW7) + (127 - t) * ONES) | x) & HIGH
        } else {
            // v > t  <=>  v >= 128 and (v & 0x7f) + (255 - t) >= 128.
            ((x & LOW7) + (255 - t) * ONES) & x & HIGH
        };
        m |= ((high >> 7).wrapping_mul(GATHER) >> 56) << (8 * k);
    }
    m
}

/// The largest value of a span, written as a fixed-length fold so that it vectorises.
#[inline(always)]
fn span_max(span: &[u8; SPAN]) -> u8 {
    span.iter().fold(0u8, |m, &v| m.max(v))
}

impl Labeller {
    /// An empty labeller.
    pub fn new() -> Labeller {
        Labeller::default()
    }

    fn find(&mut self, mut a: u32) -> u32 {
        while self.parent[a as usize] != a {
            let g = self.parent[self.parent[a as usize] as usize];
            self.parent[a as usize] = g;
            a = g;
        }
        a
    }

    fn union(&mut self, a: u32, b: u32) -> u32 {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra == rb {
            return ra;
        }
        let (keep, gone) = if ra < rb { (ra, rb) } else { (rb, ra) };
        self.parent[gone as usize] = keep;
        let g = self.stats[gone as usize];
        self.stats[keep as usize].merge(&g);
        keep
    }

    /// Grows the per-run buffers to two runs a row (more than the night or day scenes have)
    /// in one step, so that a noisy steady scene does not reallocate each time its run count
    /// finds a new maximum; scenes with more runs grow the buffers as usual, by doubling.
    /// The reserve never exceeds what the rows can hold (one run per two pixels, rounded up)
    /// nor [`RESERVE_RUNS`].
    fn reserve_for_rows(&mut self, rows: u32, width: u32) {
        let per_row = (width as usize).div_ceil(2).min(2);
        let want = (per_row * rows as usize + 256).min(RESERVE_RUNS);
        if self.runs.capacity() < want {
            self.runs.reserve(want);
            self.parent.reserve(want);
            self.stats.reserve(want);
            self.blobs.reserve(want);
            self.blob_of_label.reserve(want);
        }
    }

    /// Appends the runs of one row: dark blocks and spans are skipped with one vector
    /// comparison; a span with a bright pixel becomes a 64-bit mask whose bit transitions are
    /// the run ends, so the scan does not branch on every pixel.
    #[inline]
    fn scan_row(&mut self, y: u32, row: &[u8], threshold: u8) {
        let w = row.len();
        let mut x = 0usize;
        // Start of a run that goes on at `x`.
        let mut open: Option<usize> = None;
        while x < w {
            if open.is_none() {
                if let Some(block) = row.get(x..x + BLOCK) {
                    let block: &[u8; BLOCK] = block.try_into().expect("slice of BLOCK bytes");
                    if block_max(block) <= threshold {
                        x += BLOCK;
                        continue;
                    }
                }
            }
            let Some(span) = row.get(x..x + SPAN) else {
                // The row's last few pixels, one at a time.
                for (i, &v) in row.iter().enumerate().skip(x) {
                    match open {
                        Some(s) if v <= threshold => {
                            self.push_run(y, s, i, row);
                            open = None;
                        }
                        None if v > threshold => open = Some(i),
                        _ => {}
                    }
                }
                break;
            };
            let span: &[u8; SPAN] = span.try_into().expect("slice of SPAN bytes");
            let bright = if span_max(span) <= threshold {
                0
            } else {
                bright_mask(span, threshold)
            };
            // Walk the transitions; `pos < 64` always (a trailing-zero count of a non-zero word).
            let mut pos = 0u32;
            loop {
                let from = !0u64 << pos;
                if let Some(s) = open {
                    let dark = !bright & from;
                    if dark == 0 {
                        break; // the run goes on into the next span
                    }
                    pos = dark.trailing_zeros();
                    self.push_run(y, s, x + pos as usize, row);
                    open = None;
                } else {
                    let lit = bright & from;
                    if lit == 0 {
                        break;
                    }
                    pos = lit.trailing_zeros();
                    open = Some(x + pos as usize);
                }
            }
            x += SPAN;
        }
        if let Some(s) = open {
            self.push_run(y, s, w, row);
        }
    }

    #[inline]
    fn push_run(&mut self, y: u32, x0: usize, x1: usize, row: &[u8]) {
        let label = self.parent.len() as u32;
        self.parent.push(label);
        self.stats.push(Blob::from_run(y, x0 as u32, &row[x0..x1]));
        self.runs.push(Run {
            y,
            x0: x0 as u32,
            x1: x1 as u32 - 1,
            label,
        });
    }

    /// Labels the pixels of `frame` strictly above `threshold` and returns the components in
    /// order of their first (top-most, then left-most) run.
    pub fn label(&mut self, frame: &Frame<'_>, threshold: u8) -> &[Blob] {
        self.runs.clear();
        self.parent.clear();
        self.stats.clear();
        self.blobs.clear();
        self.blob_of_label.clear();
        self.truncated_at = None;
        if frame.width == 0 || frame.height == 0 {
            return &self.blobs;
        }
        self.reserve_for_rows(frame.height, frame.width);
        // A row adds at most one run per two pixels.
        let row_runs = (frame.width as usize).div_ceil(2);
        let mut prev = 0..0usize;
        for y in 0..frame.height {
            if self.runs.len() + row_runs > MAX_RUNS {
                self.truncated_at = Some(y);
                break;
            }
            let row = frame.row(y);
            let start = self.runs.len();
            self.scan_row(y, row, threshold);
            // Merge with the previous row's runs (both lists sorted by x).
            let cur = start..self.runs.len();
            let mut j = prev.start;
            for i in cur.clone() {
                let r = self.runs[i];
                while j < prev.end && self.runs[j].x1 + 1 < r.x0 {
                    j += 1;
                }
                let mut k = j;
                while k < prev.end && self.runs[k].x0 <= r.x1 + 1 {
                    let pl = self.runs[k].label;
                    self.union(pl, r.label);
                    k += 1;
                }
            }
            prev = cur;
        }
        // Roots have the smallest label of their component (union keeps the smaller), so
        // each root is met before the rest of its component.
        for l in 0..self.parent.len() as u32 {
            let r = self.find(l);
            if r == l {
                self.blob_of_label.push(self.blobs.len() as u32);
                self.blobs.push(self.stats[l as usize]);
            } else {
                let b = self.blob_of_label[r as usize];
                self.blob_of_label.push(b);
            }
        }
        &self.blobs
    }

    /// The components of the last call.
    pub fn blobs(&self) -> &[Blob] {
        &self.blobs
    }

    /// The first row the last call left out because the frame reached [`MAX_RUNS`] runs, or
    /// `None` when every row was labelled.
    pub fn truncated_at(&self) -> Option<u32> {
        self.truncated_at
    }

    /// The runs of the last call in the rows `y0..=y1`, top to bottom and left to right within
    /// a row, each with its component's index in [`Labeller::blobs`].
    pub fn runs_in_rows(&self, y0: u32, y1: u32) -> impl Iterator<Item = ComponentRun> + '_ {
        let start = self.runs.partition_point(|r| r.y < y0);
        self.runs[start..]
            .iter()
            .take_while(move |r| r.y <= y1)
            .map(move |r| ComponentRun {
                y: r.y,
                x0: r.x0,
                x1: r.x1,
                blob: self.blob_of_label[r.label as usize],
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame<'a>(w: u32, h: u32, px: &'a [u8]) -> Frame<'a> {
        Frame::new_checked(0, 0, w, h, w, px).unwrap()
    }

    #[test]
    fn bright_mask_agrees_with_a_comparison_for_every_threshold() {
        let mut span = [0u8; SPAN];
        for (i, v) in span.iter_mut().enumerate() {
            *v = (i as u8).wrapping_mul(37).wrapping_add(11);
        }
        span[5] = 255;
        span[6] = 0;
        for t in 0..=255u8 {
            let want = span
                .iter()
                .enumerate()
                .fold(0u64, |m, (i, &v)| m | (u64::from(v > t) << i));
            assert_eq!(bright_mask(&span, t), want, "threshold {t}");
        }
    }

    #[test]
    fn u_shape_merges_late() {
        #[rustfmt::skip]
        static PX: [u8; 20] = [
            9, 0, 0, 9, 0,
            9, 0, 0, 9, 0,
            9, 9, 9, 9, 0,
            0, 0, 0, 0, 8,
        ];
        let mut l = Labeller::new();
        let b = l.label(&frame(5, 4, &PX), 5);
        assert_eq!(b.len(), 1);
        assert_eq!(b[0].pixels, 9);
        assert_eq!((b[0].x0, b[0].y0, b[0].x1, b[0].y1), (0, 0, 4, 3));
        assert_eq!(b[0].peak, 9);
        assert_eq!(b[0].sum, 8 * 9 + 8);
    }

    #[test]
    fn threshold_is_strict_and_centroid_weighted() {
        #[rustfmt::skip]
        static PX: [u8; 8] = [
            5, 6, 10, 0,
            0, 0, 0, 5,
        ];
        let mut l = Labeller::new();
        let b = l.label(&frame(4, 2, &PX), 5);
        assert_eq!(b.len(), 1);
        assert_eq!(b[0].pixels, 2);
        let (cx, cy) = b[0].centroid();
        assert!((cx - (6.0 + 20.0) / 16.0).abs() < 1e-12 && cy == 0.0);
    }

    #[test]
    fn a_frame_without_pixels_cannot_be_labelled() {
        // Width 0 and a height of 2^32 - 1 (step * height = 0) is refused where frames are made;
        // the smallest frame there is labels without reserving for rows it does not have.
        assert!(Frame::new_checked(0, 0, 0, u32::MAX, 0, &[]).is_err());
        assert!(Frame::new_checked(0, 0, 7, 0, 7, &[]).is_err());
        let mut l = Labeller::new();
        assert!(l
            .label(&Frame::new_checked(0, 0, 1, 1, 1, &[0]).unwrap(), 5)
            .is_empty());
        assert_eq!(l.truncated_at(), None);
        assert!(
            l.runs.capacity() <= RESERVE_RUNS + 256,
            "{}",
            l.runs.capacity()
        );
    }

    #[test]
    fn buffers_follow_the_pixels_present() {
        // A column one pixel wide and as tall as a frame may be holds at most one run a row:
        // the reserve stays at the stated maximum, not two runs a row.
        let px = vec![0u8; 65_535];
        let f = Frame::new_checked(0, 0, 1, 65_535, 1, &px).unwrap();
        let mut l = Labeller::new();
        assert!(l.label(&f, 5).is_empty());
        assert!(
            l.runs.capacity() <= RESERVE_RUNS + 256,
            "{}",
            l.runs.capacity()
        );
        // A small frame reserves two runs a row.
        let px = vec![0u8; 64 * 10];
        let mut l = Labeller::new();
        l.label(&Frame::new_checked(0, 0, 64, 10, 64, &px).unwrap(), 5);
        assert!(l.runs.capacity() >= 2 * 10 + 256 && l.runs.capacity() < 1024);
    }

    #[test]
    fn labelling_stops_at_the_run_limit_and_says_where() {
        // Every other pixel bright: 1024 runs a row, more than MAX_RUNS in 600 rows.
        let (w, h) = (2048u32, 600u32);
        let px: Vec<u8> = (0..w * h)
            .map(|i| if (i % w) % 2 == 0 { 9 } else { 0 })
            .collect();
        let f = Frame::new_checked(0, 0, w, h, w, &px).unwrap();
        let mut l = Labeller::new();
        let n = l.label(&f, 5).len();
        let row = l.truncated_at().expect("truncated");
        assert_eq!(row as usize, MAX_RUNS / 1024);
        // The rows before it are labelled (each column a component of `row` pixels).
        assert_eq!(n, 1024);
        assert!(l.blobs().iter().all(|b| b.pixels == row && b.y1 + 1 == row));
        assert!(l.runs.capacity() <= 2 * MAX_RUNS);
        // The next, ordinary frame is labelled whole.
        let small = vec![9u8; 64];
        assert_eq!(
            l.label(&Frame::new_checked(0, 0, 8, 8, 8, &small).unwrap(), 5)
                .len(),
            1
        );
        assert_eq!(l.truncated_at(), None);
    }

    #[test]
    fn matches_a_flood_fill_on_random_images() {
        // Independent reference: 8-connected flood fill. Widths below, at and across the
        // 64-byte spans and 256-byte blocks; sparse specks and long runs crossing spans.
        let mut state = 12345u32;
        let mut next = move || {
            state = state.wrapping_mul(1664525).wrapping_add(1013904223);
            state
        };
        for (w, h, case) in [
            (70u32, 23u32, 0),
            (64, 9, 1),
            (129, 17, 1),
            (300, 11, 2),
            (520, 7, 1),
        ] {
            for _ in 0..8 {
                let mut px = vec![0u8; (w * h) as usize];
                let mut i = 0usize;
                while i < px.len() {
                    let r = next();
                    // case 0: specks; 1: runs of 1..=80 pixels; 2: runs over dark gaps of 0..300.
                    let (gap, run) = match case {
                        0 => ((r >> 28 >= 5) as usize, (r >> 28 < 5) as usize),
                        1 => ((r >> 8) as usize % 40, 1 + (r >> 16) as usize % 80),
                        _ => ((r >> 8) as usize % 300, 1 + (r >> 20) as usize % 100),
                    };
                    i += gap;
                    for p in px.iter_mut().skip(i).take(run) {
                        *p = 6 + (next() >> 25) as u8;
                    }
                    i += run;
                }
                let mut want = flood_fill(w, h, &px);
                let mut l = Labeller::new();
                let mut got: Vec<(u32, u32, u32, u32, u32)> = l
                    .label(&frame(w, h, &px), 5)
                    .iter()
                    .map(|b| (b.pixels, b.x0, b.y0, b.x1, b.y1))
                    .collect();
                want.sort();
                got.sort();
                assert_eq!(got, want, "{w}x{h} case {case}");
            }
        }
    }

    /// (pixels, x0, y0, x1, y1) of each 8-connected component above 5.
    fn flood_fill(w: u32, h: u32, px: &[u8]) -> Vec<(u32, u32, u32, u32, u32)> {
        let mut seen = vec![false; px.len()];
        let mut out = vec![];
        for s in 0..px.len() {
            if px[s] <= 5 || seen[s] {
                continue;
            }
            let mut stack = vec![s];
            seen[s] = true;
            let (mut n, mut x0, mut y0, mut x1, mut y1) = (0, u32::MAX, u32::MAX, 0, 0);
            while let Some(p) = stack.pop() {
                n += 1;
                let (x, y) = (p as u32 % w, p as u32 / w);
                (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
                for dy in -1..=1i32 {
                    for dx in -1..=1i32 {
                        let (nx, ny) = (x as i32 + dx, y as i32 + dy);
                        if nx >= 0 && ny >= 0 && nx < w as i32 && ny < h as i32 {
                            let q = (ny as u32 * w + nx as u32) as usize;
                            if px[q] > 5 && !seen[q] {
                                seen[q] = true;
                                stack.push(q);
                            }
                        }
                    }
                }
            }
            out.push((n, x0, y0, x1, y1));
        }
        out
    }
}
