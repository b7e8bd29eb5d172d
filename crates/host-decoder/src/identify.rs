//! Identification: which known identifier a track's bits belong to.
//!
//! Two methods: the paper's ([`exact_match`]: the last bits equal a rotation of a known
//! id) and a likelihood over every rotation of every known id ([`IdScorer`]), accumulated
//! over the loops seen (older bits fading). The scorer counts, for each (id, rotation), the confidence-weighted
//! disagreements between the decoded soft bits and what that id would have shown, turns them
//! into a posterior under a binary symmetric channel whose error rate is estimated from the
//! best hypothesis, and sums rotations per id. A track is identified when the posterior of the
//! best id reaches `min_confidence` and its bit error rate is within `tolerance`; otherwise it
//! is explicitly unknown.

use beacon_core::Id;

/// The paper's recognition: the first of `ids` that the most recent bits end with, in any
/// rotation. `recent` holds the bits as `0`/`1` bytes, oldest first; an identifier of length
/// `n` is compared with the last `n` of them, and needs at least `n`.
pub fn exact_match(recent: &[u8], ids: &[Id]) -> Option<usize> {
    ids.iter().position(|id| {
        let n = id.len() as usize;
        let Some(last) = recent.len().checked_sub(n).map(|s| &recent[s..]) else {
            return false;
        };
        (0..n).any(|r| {
            last.iter()
                .enumerate()
                .all(|(i, &b)| (b == b'1') == id.bit(i + r))
        })
    })
}

/// Pseudo-count of errors added to the best hypothesis when estimating the channel's error
/// rate, so that a short clean track does not claim a vanishing error rate.
const ERROR_PRIOR: f64 = 0.1;

/// Likelihood identification parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IdParams {
    /// Largest tolerated fraction of bit errors against the best id (0.1 = 10 %).
    pub tolerance: f64,
    /// Smallest posterior probability for an identification.
    pub min_confidence: f64,
    /// Smallest number of decoded bits before any decision.
    pub min_bits: usize,
    /// Below `consistency_bits` bits, the samples of each bit must also agree in sign this
    /// well (see [`IdScorer::push_consistency`]): 16 random bits match one of three ids with
    /// at most one error in 1 % of glint tracks, but such tracks do not hold one sign per bit.
    pub min_consistency: f64,
    /// Factor by which the evidence of earlier bits fades with each new bit (0.98: about the
    /// last 50 bits count), so that the noisy bits of a track that started far away do not
    /// keep it unidentified once the beacon is near and clear.
    pub memory: f64,
    /// Bits from which the likelihood alone decides (32 random bits match one of three ids
    /// with at most three errors in 0.005 % of tracks).
    pub consistency_bits: usize,
}

impl Default for IdParams {
    fn default() -> Self {
        IdParams {
            tolerance: 0.1,
            min_confidence: 0.999,
            min_bits: 16,
            min_consistency: 0.7,
            consistency_bits: 32,
            memory: 0.98,
        }
    }
}

/// The current identification of a track.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// Index of the best id in the known list.
    pub id: usize,
    /// Its best rotation: slot `k` carries bit `(k + rotation) mod len` of the id.
    pub rotation: usize,
    /// Posterior probability of that id.
    pub confidence: f64,
    /// Weighted bit disagreements with it.
    pub errors: f64,
    /// Bits scored.
    pub bits: usize,
    /// Whether the decision passes the confidence and tolerance tests.
    pub identified: bool,
}

/// Accumulated per-(id, rotation) disagreements of one track.
#[derive(Debug, Clone)]
pub struct IdScorer {
    params: IdParams,
    /// `(id index, rotation)` per hypothesis.
    hyps: Vec<(usize, usize)>,
    /// Word of each hypothesis, first bit most significant, and its length.
    expected: Vec<(u16, u8)>,
    errors: Vec<f64>,
    weight: f64,
    /// Sum of the weights without fading: how much evidence the track has shown in all.
    seen: f64,
    bits: usize,
    agree: f64,
    total: f64,
}

impl IdScorer {
    /// A scorer over `ids`.
    pub fn new(ids: &[Id], params: IdParams) -> IdScorer {
        let mut hyps = Vec::new();
        let mut expected = Vec::new();
        for (i, id) in ids.iter().enumerate() {
            for r in 0..id.len() as usize {
                hyps.push((i, r));
                expected.push((id.rotate(r).word(), id.len()));
            }
        }
        let errors = vec![0.0; hyps.len()];
        IdScorer {
            params,
            hyps,
            expected,
            errors,
            weight: 0.0,
            seen: 0.0,
            bits: 0,
            agree: 0.0,
            total: 0.0,
        }
    }

    /// Forgets every bit.
    pub fn reset(&mut self) {
        self.errors.iter_mut().for_each(|e| *e = 0.0);
        self.weight = 0.0;
        self.seen = 0.0;
        self.bits = 0;
        self.agree = 0.0;
        self.total = 0.0;
    }

    /// Adds one bit's sign agreement: `|sum of its samples|` and `sum of |samples|`. Their
    /// ratio over all bits is 1 for a clean beacon and about `1/sqrt(n)` for noise.
    pub fn push_consistency(&mut self, agree: f64, total: f64) {
        let m = self.params.memory;
        self.agree = self.agree * m + agree.abs();
        self.total = self.total * m + total.abs();
    }

    /// Sign agreement of the samples within bits so far (1 when never measured).
    pub fn consistency(&self) -> f64 {
        if self.total > 0.0 {
            self.agree / self.total
        } else {
            1.0
        }
    }

    /// Adds the bit of slot `index` with soft value `soft` and weight `w` in `[0, 1]`
    /// (0 for an erased slot).
    pub fn push(&mut self, index: i64, soft: f64, w: f64) {
        if w <= 0.0 || soft == 0.0 {
            return;
        }
        let bit = soft > 0.0;
        let m = self.params.memory;
        for (e, &(word, len)) in self.errors.iter_mut().zip(&self.expected) {
            *e *= m;
            let k = index.rem_euclid(i64::from(len)) as u8;
            if ((word >> (len - 1 - k)) & 1 == 1) != bit {
                *e += w;
            }
        }
        self.weight = self.weight * m + w;
        self.seen += w;
        self.bits += 1;
    }

    /// The best hypothesis and its posterior, or `None` with no known ids or no bits.
    pub fn decision(&self) -> Option<Decision> {
        if self.hyps.is_empty() || self.bits == 0 {
            return None;
        }
        let (best, &emin) = self
            .errors
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))?;
        // Error rate of the channel, from the best hypothesis, kept away from 0 and 1/2.
        let p = ((emin + ERROR_PRIOR) / (self.weight + 1.0)).clamp(0.002, 0.45);
        let lambda = ((1.0 - p) / p).ln();
        let (id, rotation) = self.hyps[best];
        // Posterior per id: the hypotheses are grouped by id, so sum each run of rotations.
        let (mut total, mut mine, mut run, mut run_id) = (0.0, 0.0, 0.0, usize::MAX);
        for (h, e) in self.hyps.iter().zip(&self.errors) {
            if h.0 != run_id {
                run = 0.0;
                run_id = h.0;
            }
            let l = (-(e - emin) * lambda).exp();
            run += l;
            total += l;
            if h.0 == id {
                mine = run;
            }
        }
        let confidence = mine / total;
        let rate = emin / self.weight.max(1e-9);
        // Bits count by their weight: a few strong bits among many faint ones are few bits.
        let identified = self.seen >= self.params.min_bits as f64
            && confidence >= self.params.min_confidence
            && rate <= self.params.tolerance
            && (self.seen >= self.params.consistency_bits as f64
                || self.consistency() >= self.params.min_consistency);
        Some(Decision {
            id,
            rotation,
            confidence,
            errors: emin,
            bits: self.bits,
            identified,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ids() -> Vec<Id> {
        beacon_core::PAPER_IDS
            .iter()
            .map(|s| Id::parse(s).unwrap())
            .collect()
    }

    #[test]
    fn exact_match_finds_rotations() {
        let ids = ids();
        assert_eq!(exact_match(b"100110010000", &ids), Some(0));
        assert_eq!(exact_match(b"010100100110", &ids), Some(1));
        assert_eq!(exact_match(b"111111111111", &ids), None);
        assert_eq!(exact_match(b"0001", &ids), None);
        // The most recent bits count: older ones before them do not matter.
        assert_eq!(exact_match(b"1110100110010000", &ids), Some(0));
        // Other lengths than 12 compare that many bits.
        let short = [Id::parse_len("00101", 5).unwrap()];
        assert_eq!(exact_match(b"1110100", &short), Some(0));
        assert_eq!(exact_match(b"0100", &short), None);
    }

    #[test]
    fn tells_apart_ids_one_bit_apart_after_two_loops() {
        let ids = ids();
        let b1 = ids[0];
        let mut s = IdScorer::new(&ids, IdParams::default());
        // 24 bits of B1 from rotation 5, one of them wrong.
        for k in 0..24i64 {
            let mut bit = b1.bit(k as usize + 5);
            if k == 7 {
                bit = !bit;
            }
            s.push(k, if bit { 0.5 } else { -0.5 }, 1.0);
            if k == 11 {
                // After one loop with an error, the one-bit neighbour B2 is still plausible.
                let d = s.decision().unwrap();
                assert!(!d.identified, "{d:?}");
            }
        }
        let d = s.decision().unwrap();
        assert_eq!((d.id, d.rotation), (0, 5));
        // The one error, faded by the 16 bits that came after it.
        assert!((d.errors - 0.98f64.powi(16)).abs() < 1e-9, "{d:?}");
        // One loop against the neighbour id B2 is not enough evidence with an error in it.
        let mut s2 = s.clone();
        for k in 24..60i64 {
            let bit = b1.bit(k as usize + 5);
            s2.push(k, if bit { 0.5 } else { -0.5 }, 1.0);
        }
        let d2 = s2.decision().unwrap();
        assert!(
            d2.identified && d2.id == 0 && d2.confidence > 0.999,
            "{d2:?}"
        );
    }

    #[test]
    fn random_bits_stay_unknown() {
        let ids = ids();
        let mut s = IdScorer::new(&ids, IdParams::default());
        let mut x = 99u32;
        for k in 0..120i64 {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            s.push(k, if x & 1 == 1 { 0.5 } else { -0.5 }, 1.0);
        }
        assert!(!s.decision().unwrap().identified);
        // A constant track (a glint) is unknown too.
        let mut c = IdScorer::new(&ids, IdParams::default());
        for k in 0..120i64 {
            c.push(k, 0.5, 1.0);
        }
        assert!(!c.decision().unwrap().identified);
    }
}
