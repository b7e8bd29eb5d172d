//! Deterministic generation and checking of identifier sets under distance and run constraints.
//!
//! # Greedy order
//!
//! [`Codebook::generate`] walks every word of the requested length in increasing numeric
//! order, keeps only words that are their own canonical form (the least rotation, so each
//! rotation class is visited exactly once), skips words that break a per-word constraint
//! (aperiodicity, self-distance, maximum cyclic run, weight range) and accepts a word if its
//! cyclic Hamming distance to every word accepted before it is at least `min_distance`. The
//! order depends on nothing but the parameters, so the same parameters always give the same
//! codebook, in the same order.

use core::fmt;

use crate::id::{Id, MAX_BITS};

/// Most identifiers a codebook can hold (4080 rotation classes exist for 16 bits).
pub const CAPACITY: usize = 4096;

/// Constraints for [`Codebook::generate`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CodebookParams {
    /// Identifier length in bits (2 to 16).
    pub bits: u8,
    /// Minimum cyclic Hamming distance between any two members, and of each member to its own
    /// non-trivial rotations. `1` means "no constraint beyond aperiodicity".
    pub min_distance: u32,
    /// Maximum cyclic run of equal bits (`None`: unlimited).
    pub max_run: Option<u8>,
    /// Inclusive range of allowed weights (number of ones), `None`: any.
    pub weight: Option<(u32, u32)>,
}

impl Default for CodebookParams {
    fn default() -> Self {
        CodebookParams {
            bits: crate::DEFAULT_BITS,
            min_distance: 1,
            max_run: None,
            weight: None,
        }
    }
}

impl CodebookParams {
    /// Whether `id` satisfies the per-word constraints (not the distance to other members).
    pub fn admits(&self, id: &Id) -> bool {
        id.len() == self.bits
            && id.self_distance() >= self.min_distance
            && self.max_run.is_none_or(|r| id.max_run() <= r)
            && self
                .weight
                .is_none_or(|(lo, hi)| (lo..=hi).contains(&id.weight()))
    }
}

/// Why a codebook cannot be generated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CodebookError {
    /// The identifier length is outside `2..=16`.
    BadLength {
        /// Requested length.
        bits: u8,
    },
}

impl fmt::Display for CodebookError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CodebookError::BadLength { bits } => {
                write!(f, "identifier length {bits} is outside 2..={MAX_BITS}")
            }
        }
    }
}

impl core::error::Error for CodebookError {}

/// A set of identifiers, each given by its canonical form, in generation order.
#[derive(Clone)]
pub struct Codebook {
    params: CodebookParams,
    words: [u16; CAPACITY],
    len: usize,
}

impl fmt::Debug for Codebook {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Codebook")
            .field("params", &self.params)
            .field("len", &self.len)
            .finish()
    }
}

impl Codebook {
    /// Generates the codebook greedily (see the module documentation for the order).
    pub fn generate(params: CodebookParams) -> Result<Codebook, CodebookError> {
        if !(2..=MAX_BITS).contains(&params.bits) {
            return Err(CodebookError::BadLength { bits: params.bits });
        }
        let mut book = Codebook {
            params,
            words: [0; CAPACITY],
            len: 0,
        };
        let top: u32 = 1u32 << params.bits;
        for w in 0..top {
            let Ok(id) = Id::new(w as u16, params.bits) else {
                continue;
            };
            if id.canonical().word() != id.word() || !params.admits(&id) {
                continue;
            }
            if book
                .iter()
                .all(|m| m.cyclic_distance(&id) >= params.min_distance)
                && book.len < CAPACITY
            {
                book.words[book.len] = id.word();
                book.len += 1;
            }
        }
        Ok(book)
    }

    /// The parameters the codebook was generated with.
    pub fn params(&self) -> &CodebookParams {
        &self.params
    }

    /// Number of identifiers.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the codebook is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Identifier `i` in generation order.
    pub fn get(&self, i: usize) -> Option<Id> {
        self.words[..self.len]
            .get(i)
            .and_then(|&w| Id::new(w, self.params.bits).ok())
    }

    /// The identifiers in generation order.
    pub fn iter(&self) -> impl Iterator<Item = Id> + '_ {
        self.words[..self.len]
            .iter()
            .filter_map(|&w| Id::new(w, self.params.bits).ok())
    }

    /// Smallest cyclic distance between two members (`None` with fewer than two).
    pub fn min_pairwise_distance(&self) -> Option<u32> {
        min_pairwise_distance(
            self.words[..self.len]
                .iter()
                .filter_map(|&w| Id::new(w, self.params.bits).ok()),
        )
    }
}

/// Smallest cyclic distance over all pairs of a list of identifiers (`None` with fewer than
/// two). Works on any cloneable iterator so callers need no allocation.
pub fn min_pairwise_distance<I>(ids: I) -> Option<u32>
where
    I: Iterator<Item = Id> + Clone,
{
    let mut best: Option<u32> = None;
    for (i, a) in ids.clone().enumerate() {
        for b in ids.clone().skip(i + 1) {
            let d = a.cyclic_distance(&b);
            best = Some(best.map_or(d, |x| x.min(d)));
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::string::ToString;

    #[test]
    fn twelve_bits_have_335_classes() {
        let book = Codebook::generate(CodebookParams::default()).unwrap();
        assert_eq!(book.len(), 335);
        // Generation order is numeric order of canonical forms.
        assert_eq!(book.get(0).unwrap().to_string(), "000000000001");
        assert_eq!(book.get(1).unwrap().to_string(), "000000000011");
        assert!(book
            .iter()
            .zip(book.iter().skip(1))
            .all(|(a, b)| a.word() < b.word()));
    }

    #[test]
    fn class_counts_match_necklace_formula() {
        // Aperiodic binary necklaces: (1/n) sum_{d|n} mu(d) 2^(n/d).
        for (bits, n) in [
            (2u8, 1usize),
            (3, 2),
            (4, 3),
            (5, 6),
            (6, 9),
            (8, 30),
            (16, 4080),
        ] {
            let book = Codebook::generate(CodebookParams {
                bits,
                ..Default::default()
            })
            .unwrap();
            assert_eq!(book.len(), n, "bits {bits}");
        }
    }

    #[test]
    fn min_distance_is_respected() {
        for d in 2..=4 {
            let book = Codebook::generate(CodebookParams {
                min_distance: d,
                ..Default::default()
            })
            .unwrap();
            assert!(book.len() > 1);
            assert!(book.min_pairwise_distance().unwrap() >= d);
            assert!(book.iter().all(|i| i.self_distance() >= d));
        }
    }

    #[test]
    fn run_and_weight_constraints() {
        let p = CodebookParams {
            max_run: Some(3),
            weight: Some((5, 7)),
            ..Default::default()
        };
        let book = Codebook::generate(p).unwrap();
        assert!(!book.is_empty());
        assert!(book
            .iter()
            .all(|i| i.max_run() <= 3 && (5..=7).contains(&i.weight())));
    }

    #[test]
    fn generation_is_deterministic() {
        let p = CodebookParams {
            min_distance: 3,
            ..Default::default()
        };
        let a = Codebook::generate(p).unwrap();
        let b = Codebook::generate(p).unwrap();
        assert!(a.iter().eq(b.iter()));
    }

    #[test]
    fn bad_length_is_an_error() {
        let p = CodebookParams {
            bits: 17,
            ..Default::default()
        };
        assert_eq!(
            Codebook::generate(p).unwrap_err(),
            CodebookError::BadLength { bits: 17 }
        );
    }
}
