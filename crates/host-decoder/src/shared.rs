//! Append-mostly buffers whose clones share their filled segments, so that a checkpoint (a
//! clone of the decoder) costs a long track's history its last segment, not its length.
//!
//! A [`SharedVec`] keeps its elements in segments of [`SEGMENT`]: the filled ones are sealed
//! behind an [`Arc`] and never change, the last one is an ordinary `Vec`. Cloning copies the
//! last segment and the segment pointers; pushing, reading and dropping from the front work as
//! on a `Vec`, without a contiguous slice of the whole. Sealing a segment allocates once per
//! [`SEGMENT`] pushes.
//!
//! ```
//! use host_decoder::shared::{SharedVec, SEGMENT};
//! let mut v = SharedVec::new();
//! for i in 0..SEGMENT + 3 {
//!     v.push(i);
//! }
//! let snapshot = v.clone(); // copies 3 elements and one segment pointer
//! v.push(7);
//! assert_eq!(snapshot.len(), SEGMENT + 3);
//! assert_eq!(v[SEGMENT + 3], 7);
//! v.drain_front(SEGMENT);
//! assert_eq!(v.iter().copied().collect::<Vec<_>>(), vec![SEGMENT, SEGMENT + 1, SEGMENT + 2, 7]);
//! ```

use std::sync::Arc;

/// Elements of a sealed segment.
pub const SEGMENT: usize = 1024;

/// A growable buffer whose clones share its sealed segments (see the module documentation).
#[derive(Debug, Clone)]
pub struct SharedVec<T> {
    /// Full segments, oldest first, each [`SEGMENT`] long.
    sealed: Vec<Arc<[T]>>,
    /// Elements dropped from the front of `sealed[0]`; 0 when nothing is sealed.
    head: usize,
    /// The open segment, shorter than [`SEGMENT`].
    tail: Vec<T>,
}

impl<T> Default for SharedVec<T> {
    fn default() -> Self {
        SharedVec {
            sealed: Vec::new(),
            head: 0,
            tail: Vec::new(),
        }
    }
}

impl<T: Clone> SharedVec<T> {
    /// An empty buffer that allocates on its first push.
    pub fn new() -> Self {
        Self::default()
    }

    /// An empty buffer with room for a whole open segment (pushes allocate only to seal).
    pub fn reserved() -> Self {
        SharedVec {
            tail: Vec::with_capacity(SEGMENT),
            ..Self::default()
        }
    }

    /// An empty buffer with room for `n` elements (at most a segment) before it allocates.
    pub fn with_capacity(n: usize) -> Self {
        SharedVec {
            tail: Vec::with_capacity(n.min(SEGMENT)),
            ..Self::default()
        }
    }

    /// Elements held.
    pub fn len(&self) -> usize {
        self.sealed.len() * SEGMENT + self.tail.len() - self.head
    }

    /// Whether it holds nothing.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Appends `v`; the open segment is sealed when it fills.
    pub fn push(&mut self, v: T) {
        self.tail.push(v);
        if self.tail.len() == SEGMENT {
            self.sealed.push(Arc::from(self.tail.as_slice()));
            self.tail.clear();
        }
    }

    /// Drops every element (the open segment keeps its room).
    pub fn clear(&mut self) {
        self.sealed.clear();
        self.head = 0;
        self.tail.clear();
    }

    /// Drops the first `n` elements (all of them when there are fewer).
    pub fn drain_front(&mut self, n: usize) {
        let n = n.min(self.len());
        if self.sealed.is_empty() {
            self.tail.drain(..n);
            return;
        }
        self.head += n;
        let whole = (self.head / SEGMENT).min(self.sealed.len());
        self.sealed.drain(..whole);
        self.head -= whole * SEGMENT;
        if self.sealed.is_empty() {
            self.tail.drain(..self.head);
            self.head = 0;
        }
    }

    /// The element at `i`.
    pub fn get(&self, i: usize) -> Option<&T> {
        let j = i.checked_add(self.head)?;
        let s = j / SEGMENT;
        match self.sealed.get(s) {
            Some(seg) => seg.get(j % SEGMENT),
            None => self.tail.get(j - self.sealed.len() * SEGMENT),
        }
    }

    /// The first element.
    pub fn first(&self) -> Option<&T> {
        self.get(0)
    }

    /// The last element.
    pub fn last(&self) -> Option<&T> {
        match self.tail.last() {
            Some(v) => Some(v),
            None => self.sealed.last().and_then(|s| s.last()),
        }
    }

    /// The elements as contiguous runs, oldest first, starting at element `start`.
    pub fn runs_from(&self, start: usize) -> impl Iterator<Item = &[T]> + '_ {
        let mut skip = start.saturating_add(self.head);
        self.sealed
            .iter()
            .map(|s| &s[..])
            .chain(std::iter::once(self.tail.as_slice()))
            .filter_map(move |run| {
                let from = skip.min(run.len());
                skip -= from;
                (from < run.len()).then(|| &run[from..])
            })
    }

    /// The elements, oldest first.
    pub fn iter(&self) -> impl Iterator<Item = &T> + '_ {
        self.iter_from(0)
    }

    /// The elements from `start` on.
    pub fn iter_from(&self, start: usize) -> impl Iterator<Item = &T> + '_ {
        self.runs_from(start).flatten()
    }

    /// The last `n` elements (all of them when there are fewer), oldest first.
    pub fn last_n(&self, n: usize) -> impl Iterator<Item = &T> + '_ {
        self.iter_from(self.len().saturating_sub(n))
    }

    /// Copies the last elements into the front of `out`, as many as fit (all of them when
    /// there are fewer), oldest first, and gives back that part of `out`: a contiguous view of
    /// the most recent history, without allocating.
    pub fn copy_last<'o>(&self, out: &'o mut [T]) -> &'o [T] {
        let n = out.len().min(self.len());
        for (slot, v) in out.iter_mut().zip(self.last_n(n)) {
            *slot = v.clone();
        }
        &out[..n]
    }

    /// A copy as one `Vec`.
    pub fn to_vec(&self) -> Vec<T> {
        let mut v = Vec::with_capacity(self.len());
        for run in self.runs_from(0) {
            v.extend_from_slice(run);
        }
        v
    }

    /// The elements as one `Vec` (the open segment's buffer when nothing is sealed).
    pub fn into_vec(self) -> Vec<T> {
        if self.sealed.is_empty() {
            self.tail
        } else {
            self.to_vec()
        }
    }

    /// Writes the open segment to `out` (its length, then each element by `put`) and frees it
    /// here; the sealed segments stay ([`crate::checkpoint`]).
    pub(crate) fn pack_open(&mut self, out: &mut Vec<u8>, put: impl Fn(&T, &mut Vec<u8>)) {
        crate::bytes::put_u64(out, self.tail.len() as u64);
        for v in &self.tail {
            put(v, out);
        }
        self.tail = Vec::new();
    }

    /// Reads back what [`SharedVec::pack_open`] wrote; `bytes` is what `put` writes of one
    /// element.
    pub(crate) fn unpack_open(
        &mut self,
        r: &mut crate::bytes::Reader<'_>,
        bytes: usize,
        get: impl Fn(&mut crate::bytes::Reader<'_>) -> Result<T, crate::Error>,
    ) -> Result<(), crate::Error> {
        let n = r.len(bytes)?;
        if n >= SEGMENT {
            return Err(r.error(format!("an open segment of {n} elements")));
        }
        self.tail = Vec::with_capacity(SEGMENT);
        for _ in 0..n {
            self.tail.push(get(r)?);
        }
        Ok(())
    }

    /// Bytes of the elements held, each sealed segment counted in equal shares among the
    /// buffers that share it now: what a clone taken now adds, on the high side for a long
    /// history that many clones share (a segment is held once, whoever holds it).
    pub fn fair_bytes(&self) -> usize {
        let seg = SEGMENT * std::mem::size_of::<T>();
        self.tail.len() * std::mem::size_of::<T>()
            + self
                .sealed
                .iter()
                .map(|s| seg / Arc::strong_count(s))
                .sum::<usize>()
    }
}

impl<T: Clone> std::ops::Index<usize> for SharedVec<T> {
    type Output = T;

    fn index(&self, i: usize) -> &T {
        match self.get(i) {
            Some(v) => v,
            None => panic!("index {i} out of range for a SharedVec of {}", self.len()),
        }
    }
}

impl<T: Clone + PartialEq> PartialEq for SharedVec<T> {
    fn eq(&self, other: &Self) -> bool {
        self.len() == other.len() && self.iter().eq(other.iter())
    }
}

impl<T: Clone> Extend<T> for SharedVec<T> {
    fn extend<I: IntoIterator<Item = T>>(&mut self, items: I) {
        for v in items {
            self.push(v);
        }
    }
}

impl<T: Clone> FromIterator<T> for SharedVec<T> {
    fn from_iter<I: IntoIterator<Item = T>>(items: I) -> Self {
        let mut s = SharedVec::reserved();
        s.extend(items);
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every operation against a plain `Vec` doing the same, across segment boundaries.
    #[test]
    fn it_behaves_as_a_vec() {
        let mut s = SharedVec::reserved();
        let mut v: Vec<u32> = Vec::new();
        let mut snapshots = Vec::new();
        let mut x = 0u32;
        for round in 0..40usize {
            for _ in 0..(round * 97) % 700 {
                s.push(x);
                v.push(x);
                x += 1;
            }
            let n = (round * 331) % 900;
            s.drain_front(n);
            v.drain(..n.min(v.len()));
            assert_eq!(s.len(), v.len(), "round {round}");
            assert_eq!(s.to_vec(), v, "round {round}");
            assert_eq!(s.first(), v.first());
            assert_eq!(s.last(), v.last());
            for i in [
                0,
                1,
                SEGMENT - 1,
                SEGMENT,
                v.len().saturating_sub(1),
                v.len(),
            ] {
                assert_eq!(s.get(i), v.get(i), "round {round}, index {i}");
            }
            let from = v.len() / 3;
            assert!(s.iter_from(from).eq(v[from..].iter()));
            assert!(s.last_n(5).eq(v[v.len().saturating_sub(5)..].iter()));
            let mut recent = [0u32; 5];
            assert_eq!(s.copy_last(&mut recent), &v[v.len().saturating_sub(5)..]);
            snapshots.push((s.clone(), v.clone()));
            if round == 25 {
                s.clear();
                v.clear();
            }
        }
        // Clones taken along the way are unaffected by later changes.
        for (s, v) in &snapshots {
            assert_eq!(&s.to_vec(), v);
            assert_eq!(s, &v.iter().copied().collect::<SharedVec<_>>());
        }
    }

    #[test]
    fn a_clone_shares_the_sealed_segments() {
        let mut s = SharedVec::reserved();
        for i in 0..3 * SEGMENT + 10 {
            s.push(i as u64);
        }
        let seg = SEGMENT * 8;
        assert_eq!(s.fair_bytes(), 3 * seg + 10 * 8);
        let c = s.clone();
        // Three sealed segments now held by two buffers: each pays half.
        assert_eq!(s.fair_bytes(), 3 * seg / 2 + 10 * 8);
        assert_eq!(c.fair_bytes(), s.fair_bytes());
        assert_eq!(c.len(), 3 * SEGMENT + 10);
    }
}
