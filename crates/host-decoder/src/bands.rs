//! Multi-threaded labelling: a frame cut into horizontal bands, labelled on worker threads,
//! with the components joined again where they cross band edges.
//!
//! Each band is labelled by its own [`Labeller`] (one pass over its rows, as on one thread).
//! A component cut by a band edge then has a piece in each band; the runs of a band's last
//! row and of the next band's first row are compared (8-connectivity: overlapping or
//! diagonally adjacent) and touching pieces are joined with a union-find over all pieces,
//! adding their statistics. Pieces are numbered in band order, so the joined components come
//! out in exactly the order, and with exactly the statistics, of [`Labeller::label`].
//!
//! The bands run on the current rayon pool (the global one, or the pool a caller `install`s),
//! so the caller chooses the threads. Buffers are kept between frames, and nothing is
//! allocated per frame once they have grown, provided the frame loop runs inside the pool
//! (one `install` around the loop): an `install` per frame from outside the pool queues a
//! job on rayon's injector, which allocates a queue block every 63 jobs.
//!
//! ```
//! use host_decoder::bands::BandLabeller;
//! use beacon_capture::Frame;
//! use host_decoder::label::Labeller;
//! #[rustfmt::skip]
//! let px = [
//!     0, 9, 0, 0,
//!     0, 9, 0, 0,
//!     9, 0, 0, 7,
//!     0, 9, 0, 7,
//! ];
//! let frame = Frame::new_checked(0, 0, 4, 4, 4, &px).unwrap();
//! let mut bands = BandLabeller::new(4); // one row a band: every join crosses an edge
//! let joined = bands.label(&frame, 5).to_vec();
//! assert_eq!(joined.len(), 2);
//! assert_eq!(joined[0].pixels, 4);
//! assert_eq!(joined, Labeller::new().label(&frame, 5));
//! ```

use rayon::prelude::*;

use crate::label::{Blob, EdgeRun, Labeller};
use beacon_capture::Frame;

/// Band-split labelling state (one per decoder or per thread that labels frames).
#[derive(Debug)]
pub struct BandLabeller {
    bands: Vec<Labeller>,
    first_piece: Vec<u32>,
    parent: Vec<u32>,
    pieces: Vec<Blob>,
    blobs: Vec<Blob>,
    upper: Vec<EdgeRun>,
    lower: Vec<EdgeRun>,
}

impl BandLabeller {
    /// A labeller that cuts each frame into `bands` bands (at least 1; a frame with fewer rows
    /// gets one band a row). A few bands per worker thread even out the load when the
    /// components crowd into part of the frame.
    pub fn new(bands: usize) -> BandLabeller {
        BandLabeller {
            bands: (0..bands.max(1)).map(|_| Labeller::new()).collect(),
            first_piece: Vec::new(),
            parent: Vec::new(),
            pieces: Vec::new(),
            blobs: Vec::new(),
            upper: Vec::new(),
            lower: Vec::new(),
        }
    }

    /// Number of bands a frame is cut into.
    pub fn band_count(&self) -> usize {
        self.bands.len()
    }

    fn find(&mut self, mut a: u32) -> u32 {
        while self.parent[a as usize] != a {
            let g = self.parent[self.parent[a as usize] as usize];
            self.parent[a as usize] = g;
            a = g;
        }
        a
    }

    fn union(&mut self, a: u32, b: u32) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra == rb {
            return;
        }
        let (keep, gone) = if ra < rb { (ra, rb) } else { (rb, ra) };
        self.parent[gone as usize] = keep;
        let g = self.pieces[gone as usize];
        self.pieces[keep as usize].merge(&g);
    }

    /// Labels the pixels of `frame` strictly above `threshold`: the same components, in the
    /// same order, as [`Labeller::label`].
    pub fn label(&mut self, frame: &Frame<'_>, threshold: u8) -> &[Blob] {
        let h = frame.height as usize;
        let n = self.bands.len().min(h.max(1));
        let rows_per_band = h.div_ceil(n).max(1);
        let band_rows = |k: usize| {
            let y0 = (k * rows_per_band).min(h);
            (y0 as u32, ((k + 1) * rows_per_band).min(h) as u32)
        };
        self.bands[..n]
            .par_iter_mut()
            .enumerate()
            .for_each(|(k, lab)| {
                let (y0, y1) = band_rows(k);
                lab.label_rows(frame, threshold, y0, y1);
            });

        self.first_piece.clear();
        self.parent.clear();
        self.pieces.clear();
        self.blobs.clear();
        let want = 2 * h + 256;
        if self.pieces.capacity() < want {
            self.pieces.reserve(want);
            self.parent.reserve(want);
            self.blobs.reserve(want);
            self.upper.reserve(1024);
            self.lower.reserve(1024);
        }
        for lab in &self.bands[..n] {
            self.first_piece.push(self.pieces.len() as u32);
            self.pieces.extend_from_slice(lab.blobs());
        }
        self.parent.extend(0..self.pieces.len() as u32);

        for k in 1..n {
            let (y0, y1) = band_rows(k);
            if y0 == y1 {
                continue;
            }
            // The band above ends on row y0 - 1; an empty band in between cannot occur since
            // bands are filled from the top.
            self.upper.clear();
            self.lower.clear();
            let (above, below) = (&self.bands[k - 1], &self.bands[k]);
            self.upper.extend(above.edge_runs().1);
            self.lower.extend(below.edge_runs().0);
            let (up_base, low_base) = (self.first_piece[k - 1], self.first_piece[k]);
            let mut j = 0usize;
            for i in 0..self.lower.len() {
                let r = self.lower[i];
                while j < self.upper.len() && self.upper[j].x1 + 1 < r.x0 {
                    j += 1;
                }
                let mut m = j;
                while m < self.upper.len() && self.upper[m].x0 <= r.x1 + 1 {
                    let u = self.upper[m].blob + up_base;
                    self.union(u, r.blob + low_base);
                    m += 1;
                }
            }
        }
        for p in 0..self.pieces.len() as u32 {
            if self.find(p) == p {
                self.blobs.push(self.pieces[p as usize]);
            }
        }
        &self.blobs
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn frame<'a>(w: u32, h: u32, px: &'a [u8]) -> Frame<'a> {
        Frame::new_checked(0, 0, w, h, w, px).unwrap()
    }

    #[test]
    fn a_u_shape_cut_by_every_row_edge_is_one_component() {
        #[rustfmt::skip]
        static PX: [u8; 25] = [
            9, 0, 0, 0, 9,
            9, 0, 0, 9, 0,
            9, 0, 0, 9, 0,
            0, 9, 9, 0, 0,
            0, 0, 0, 0, 0,
        ];
        let f = frame(5, 5, &PX);
        for bands in 1..=6 {
            let mut b = BandLabeller::new(bands);
            let got = b.label(&f, 5);
            assert_eq!(got.len(), 1, "{bands} bands");
            assert_eq!(got[0].pixels, 8);
            assert_eq!((got[0].x0, got[0].y0, got[0].x1, got[0].y1), (0, 0, 4, 3));
            assert_eq!(got, Labeller::new().label(&f, 5));
        }
    }

    #[test]
    fn pieces_apart_by_two_columns_stay_apart() {
        #[rustfmt::skip]
        static PX: [u8; 8] = [
            9, 0, 0, 0,
            0, 0, 9, 0,
        ];
        let mut b = BandLabeller::new(2);
        assert_eq!(b.label(&frame(4, 2, &PX), 5).len(), 2);
    }

    proptest! {
        #[test]
        fn equals_one_thread_labelling(
            w in 1u32..90,
            h in 1u32..40,
            bands in 1usize..9,
            density in 1u32..10,
            seed in any::<u32>(),
        ) {
            let mut state = seed | 1;
            let px: Vec<u8> = (0..w * h)
                .map(|_| {
                    state ^= state << 13;
                    state ^= state >> 17;
                    state ^= state << 5;
                    if state % 10 < density { (state >> 8) as u8 } else { (state >> 24) as u8 % 6 }
                })
                .collect();
            let f = frame(w, h, &px);
            let thr = (seed % 7) as u8 + 2;
            let mut b = BandLabeller::new(bands);
            let mut one = Labeller::new();
            prop_assert_eq!(b.label(&f, thr), one.label(&f, thr));
            // Buffers are reused: a second frame through the same state agrees too.
            let px2: Vec<u8> = px.iter().rev().copied().collect();
            let f2 = frame(w, h, &px2);
            prop_assert_eq!(b.label(&f2, thr), one.label(&f2, thr));
        }
    }
}
