//! Identification: which beacon a track's bits show, or that they show none.
//!
//! Two methods. The paper's [`exact_match`]: the most recent bits equal a rotation of a known
//! identifier. And an open-set posterior ([`IdModel`]) over everything a track can show:
//!
//! - every phase-aligned word of the identifier length `L` (4096 for 12 bits), grouped into
//!   rotation classes: each aperiodic class is an admissible beacon identifier, listed or not
//!   (335 classes for 12 bits); the alternating words are the *unconfigured* pattern
//!   (`beacon_core::unconfigured_bit`, in either phase; a period-2 hypothesis of its own when
//!   `L` is odd);
//!   the other periodic words (constant, `001001...`) are no beacon, as a steady glint;
//! - random bits: a track that is no beacon at all (noise, a flickering glint).
//!
//! A track's bits reach the model through an [`Evidence`]: per phase `k mod L` and bit value,
//! the (faded, weighted) number of bit slots that showed it. This is a sufficient statistic
//! for every word hypothesis at once: a word's disagreement count `e` is a sum over phases,
//! and a new bit slot costs `O(1)`. A word with `e` disagreements out of `n` weighted bits has
//! the likelihood of a binary symmetric channel whose error rate `p` is not known: it is
//! integrated out, `E[p^e (1 - p)^(n - e)]`, under a prior that is uniform on the scale of `p`
//! (log-uniform from 1e-6 to 1/2: nothing is assumed about its order of magnitude), so that
//! the confidence accounts for what the data say about the channel rather than for a guessed
//! error rate.
//!
//! Soft evidence ([`Evidence::soft`], what the decoder's clock path gives) keeps, besides
//! those counts, each slot's *value*: its mean anisotropy over the track's typical magnitude.
//! Its likelihood under a bit is that of a Student-t scatter around `±1` whose scale and tails
//! are not known and are integrated out (module `soft`), so a bit shown clearly by a track
//! whose values cluster tightly is very unlikely to be wrong, a marginal one may well be, and
//! a track that shows confident outliers is treated as one that makes confident errors. The
//! hypotheses, the prior and the decision are the same for both kinds of evidence.
//!
//! The prior over hypotheses is uniform:
//! half the mass on "random bits", half spread evenly over the phase-aligned words, so each
//! beacon class gets the same prior whether it is listed or not. A listed identifier is named
//! only when it wins by two margins. Against every other identifier, listed or not, and every
//! pattern (the unconfigured one, steady glints), its posterior must reach
//! `min_among_beacons` (0.999). Against everything, random bits included, it must reach
//! `min_confidence` (0.99); that posterior is the confidence the naming reports. Without a
//! list every admissible identifier can be named.
//!
//! Why two margins: the identifiers and patterns are what beacons show, so a naming must beat
//! them by the strict one. Random bits stand for a source that shows the beacon's two symbols
//! cleanly but repeats no word: no beacon does for long (the firmware loops an identifier,
//! shows the unconfigured pattern, blinks every group or shows a fixed mask; only a longer
//! identifier than the model's looks random until its loop closes), and its prior of one half
//! is a deliberate overstatement. Only bits after the first loop tell a word from random bits,
//! each at most doubling the odds, so 999:1 against them takes ten such bits (22 in all, 1.54 s
//! at 70 ms a bit) where 99:1 takes seven (19, 1.33 s). The looser margin still bounds what it
//! guards: under random bits the odds of "some word" are a martingale of mean 1, so a clean
//! random source is named, ever, with probability at most about 1/99 without a list (exactly
//! so for sources drawn from the model's own mixture of noise levels;
//! `clean_random_bits_are_seldom_named_ever`: 11 of 1000 streams of 72 bits; with the
//! paper's three listed, none). A beacon configured with a longer identifier (13 to 16 bits)
//! shows random bits until its own loop closes: 3 of 400 were named at some moment without a
//! list, none with the paper's three or with 0.999 against random bits
//! (`longer_identifiers_are_seldom_named_ever`). Both margins are options
//! (`--min-confidence`, `--min-among-beacons`).
//!
//! # Constants and where they come from
//!
//! Derived, not tuned: the prior (uniform over the `2^L` phase-aligned words, so a class
//! weighs by its number of rotations; half the mass on random bits), the channel error rate
//! (integrated out under a log-uniform prior, `P_MIN` to 1/2: the confidence depends on
//! `P_MIN` only logarithmically), and the numerics (`QUAD_NODES`, `TOP_CLASSES`, checked
//! by the unit tests against brute force).
//!
//! Chosen by the user, not by the simulator: `min_among_beacons` (0.999: at most 0.1 % of
//! namings a wrong beacon when the channel behaves as modelled), `min_confidence` (0.99, see
//! above) and `tolerance` (0.1: a limit on top of the posterior that rarely binds, since a
//! 10 % error rate leaves a 1-bit neighbour competitive).
//!
//! Chosen from simulator runs (commit 9e42e7d, the street scene): `memory` (0.98, about the
//! last 50 bits). It should hold elsewhere because it only bounds how long old, noisy
//! evidence from a track that started far away keeps a track unidentified; fading removes
//! evidence and so makes the posterior more cautious, never more confident. The slot
//! weighting (a slot's magnitude against the track's running mean, `signal.rs`) and its
//! averaging gains are heuristics of the same kind: a weak slot counts as a fraction of a bit.
//!
//! The soft channel's grid (`TAU_MIN` 0.02 to `TAU_MAX` 2 of the typical magnitude; tails of
//! 1, 3 and 30 degrees of freedom) is stated, not fitted: it spans from a steady bright blob to
//! values that carry almost no information, and the Cauchy tails let the data declare
//! confident errors.
//!
//! Measured: on synthetic streams with known error rates (0 to 20 %, listed, unlisted and
//! one-bit neighbours, random bits; `confidence_is_calibrated_on_streams_with_known_error_rates`)
//! the namings at confidence >= 0.5 / 0.9 / 0.99 / 0.999 were 0.25 % / 0.24 % / 0 / 0 wrong;
//! on soft streams with Gaussian or heavy-tailed scatter of 5 % to 100 % of the magnitude,
//! fluctuating magnitude and 0 to 10 % confident sign errors
//! (`soft_confidence_is_calibrated_on_noisy_streams`) 1.1 % / 0.21 % / 0 / 0.
//! The price of the open set is time. With hard bits, against the one-bit neighbours of a
//! listed identifier a clean beacon needs about two and a half loops (about 30 bits, 2.1 s at
//! 70 ms a bit) to reach 0.999 among beacons. With soft values the neighbours fall behind
//! within a loop, and a clean beacon needs about 19 bits: the first loop reads the word, and
//! only the bits after it show that the track repeats a word at all, each halving the odds of
//! random bits, so that 0.99 takes seven of them.

use beacon_core::Id;

use crate::Error;

mod soft;
use soft::{Channel, SoftEvidence};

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

/// Likelihood identification parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IdParams {
    /// Smallest posterior probability for naming an identifier (and for calling a track
    /// unconfigured), against every hypothesis, random bits included: the confidence a
    /// naming reports. Calibrated: among namings at confidence `c`, at most `1 - c` are wrong
    /// when the channel behaves as modelled (see the module documentation).
    pub min_confidence: f64,
    /// Smallest posterior probability of a naming against every other identifier, listed or
    /// not, and every pattern (the unconfigured one included): the posterior given that the
    /// track shows some word ([`Candidate::among_beacons`]), which leaves out random bits only.
    /// The open-set margin against the beacons that exist, stricter than `min_confidence`,
    /// which also covers random bits, a source no beacon is (see the module documentation).
    pub min_among_beacons: f64,
    /// Largest fraction of (weighted) bit disagreements with a named identifier: a user limit
    /// on top of the posterior (0.1 = 10 %).
    pub tolerance: f64,
    /// Factor by which the evidence of earlier bits fades with each new bit slot once the
    /// track has shown `1 / (1 - memory)` weighted bits (0.98: the last 50 bits, 3.5 s at
    /// 70 ms a bit), so that the noisy bits of a track that started far away do not keep it
    /// unidentified once the beacon is near and clear. Fading only removes evidence, so it
    /// makes the posterior more cautious, never more confident.
    pub memory: f64,
    /// Identifier length when no identifiers are listed (every admissible identifier of this
    /// length may then be named).
    pub bits: u8,
}

impl IdParams {
    /// Checks every parameter's range.
    pub fn validate(&self) -> Result<(), Error> {
        use crate::error::check;
        check("id.min_confidence", self.min_confidence, "(0, 1)", |p| {
            p > 0.0 && p < 1.0
        })?;
        check(
            "id.min_among_beacons",
            self.min_among_beacons,
            "(0, 1)",
            |p| p > 0.0 && p < 1.0,
        )?;
        check("id.tolerance", self.tolerance, "[0, 0.5]", |p| {
            (0.0..=0.5).contains(&p)
        })?;
        check("id.memory", self.memory, "(0, 1]", |p| p > 0.0 && p <= 1.0)
    }

    /// Whether a posterior `confidence` (against everything) and `among_beacons` (against
    /// every identifier and pattern) pass both margins.
    pub fn passes(&self, confidence: f64, among_beacons: f64) -> bool {
        confidence >= self.min_confidence && among_beacons >= self.min_among_beacons
    }
}

impl Default for IdParams {
    fn default() -> Self {
        IdParams {
            min_confidence: 0.99,
            min_among_beacons: 0.999,
            tolerance: 0.1,
            memory: 0.98,
            bits: beacon_core::DEFAULT_BITS,
        }
    }
}

/// What a rotation class of words is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PatternKind {
    /// An aperiodic word: an admissible beacon identifier.
    Beacon,
    /// The alternating pattern of a beacon without an identifier.
    Unconfigured,
    /// Another periodic word (constant, `001001...`): no beacon shows it.
    Periodic,
}

#[derive(Debug, Clone, Copy)]
struct Class {
    /// Least rotation.
    canonical: u16,
    kind: PatternKind,
    /// Index in the listed identifiers.
    listed: Option<u16>,
    /// Number of distinct rotations (the period).
    words: u8,
}

/// Nodes of the quadrature over the channel error rate (odd: composite Simpson).
const QUAD_NODES: usize = 49;
/// Smallest error rate the prior considers: one wrong bit in about 20 hours of one beacon at
/// 14 bits a second, far below what any track can show. The prior is log-uniform between it
/// and 1/2, so the confidence depends on it only logarithmically.
const P_MIN: f64 = 1e-6;
/// Classes kept while scanning the words (by their best word), of which the posterior is
/// computed exactly. The others' best words are further from the bits, so each holds less
/// mass than any kept one.
const TOP_CLASSES: usize = 3;

/// One beacon identifier that the evidence supports, with its posterior.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// The identifier: as listed, or its least rotation when it is not listed.
    pub id: Id,
    /// Its index in the listed identifiers.
    pub listed: Option<usize>,
    /// Posterior probability of its class.
    pub confidence: f64,
    /// Weighted bit disagreements with its best rotation, per weighted bit.
    pub error_rate: f64,
    /// Posterior probability of its class given that the track shows some pattern at all:
    /// against every other identifier, listed or not, and every pattern (the unconfigured one
    /// included), but not against random bits. A naming needs it to reach
    /// [`IdParams::min_among_beacons`]; a caller that knows from elsewhere that the track is a
    /// beacon (a localizer that predicted one there) may use it alone, never a naming by
    /// itself.
    pub among_beacons: f64,
}

/// The posterior of one track's evidence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// The most probable beacon identifier, listed or not.
    pub best: Option<Candidate>,
    /// The most probable identifier that is not listed (`None` without a list).
    pub best_unlisted: Option<Candidate>,
    /// The identifier named: `best` when it is admissible (listed, or no list given), its
    /// posterior reaches `min_confidence`, its posterior among beacons `min_among_beacons`,
    /// and its error rate is within `tolerance`.
    pub named: Option<Candidate>,
    /// Posterior probability of the unconfigured pattern.
    pub unconfigured: f64,
    /// Whether that posterior reaches `min_confidence`, and the one without random bits
    /// `min_among_beacons`.
    pub is_unconfigured: bool,
    /// Weighted bits the decision rests on (after fading).
    pub bits: f64,
}

/// Quadrature over the channel error rate `p` under its prior, log-uniform on
/// `[P_MIN, 1/2]`: `E[f(p)] ≈ Σ w_i f(p_i)`, composite Simpson in `ln p` (where the prior is
/// flat and the integrands `p^e (1 - p)^(n - e)` are smooth).
#[derive(Debug, Clone)]
struct Quadrature {
    ln_p: [f64; QUAD_NODES],
    ln_q: [f64; QUAD_NODES],
    ln_w: [f64; QUAD_NODES],
}

impl Quadrature {
    fn new() -> Quadrature {
        let (a, b) = (P_MIN.ln(), 0.5f64.ln());
        let h = (b - a) / (QUAD_NODES - 1) as f64;
        let mut q = Quadrature {
            ln_p: [0.0; QUAD_NODES],
            ln_q: [0.0; QUAD_NODES],
            ln_w: [0.0; QUAD_NODES],
        };
        for i in 0..QUAD_NODES {
            let lp = a + h * i as f64;
            let simpson = if i == 0 || i == QUAD_NODES - 1 {
                1.0
            } else if i % 2 == 1 {
                4.0
            } else {
                2.0
            };
            q.ln_p[i] = lp;
            q.ln_q[i] = (-lp.exp()).ln_1p();
            q.ln_w[i] = (simpson * h / 3.0 / (b - a)).ln();
        }
        q
    }

    /// `ln E[p^e (1 - p)^(n - e)]` over the prior of `p`.
    fn ln_likelihood(&self, e: f64, n: f64) -> f64 {
        let c = n - e;
        let mut terms = [0.0; QUAD_NODES];
        for (i, t) in terms.iter_mut().enumerate() {
            *t = self.ln_w[i] + e * self.ln_p[i] + c * self.ln_q[i];
        }
        ln_sum_exp(&terms)
    }
}

/// A term more than `e^-LN_NEGLIGIBLE` below the largest of a sum changes it by less than
/// `4e-18` relative: such terms are skipped (no `exp` computed for them).
const LN_NEGLIGIBLE: f64 = 40.0;

/// `ln(e^a + e^b)`.
fn ln_add(a: f64, b: f64) -> f64 {
    let (hi, lo) = if a > b { (a, b) } else { (b, a) };
    if hi == f64::NEG_INFINITY || lo < hi - LN_NEGLIGIBLE {
        // Also the case of `lo` at minus infinity; both there is `ln 0` again, not NaN.
        return hi;
    }
    hi + (lo - hi).exp().ln_1p()
}

/// `ln Σ e^t` over `terms` (minus infinity for none).
fn ln_sum_exp(terms: &[f64]) -> f64 {
    let top = terms.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if top == f64::NEG_INFINITY || top.is_nan() {
        return top;
    }
    let floor = top - LN_NEGLIGIBLE;
    let sum: f64 = terms
        .iter()
        .filter(|&&t| t > floor)
        .map(|t| (t - top).exp())
        .sum();
    top + sum.ln()
}

fn rotl(word: u16, len: u8, k: u8) -> u16 {
    let mask = if len >= 16 {
        u16::MAX
    } else {
        (1u16 << len) - 1
    };
    let k = k % len;
    if k == 0 {
        word
    } else {
        ((word << k) | (word >> (len - k))) & mask
    }
}

/// Per-phase evidence of one track: the sufficient statistic of every word hypothesis.
#[derive(Debug, Clone, PartialEq)]
pub struct Evidence {
    len: u8,
    memory: f64,
    /// `acc[b][j]`: weighted bit slots at phase `j = index mod len` that showed bit `b`.
    acc: [[f64; 16]; 2],
    /// The same per phase `index mod 2` (the unconfigured pattern).
    alt: [[f64; beacon_core::UNCONFIGURED_LOOP_BITS as usize]; 2],
    weight: f64,
    seen: f64,
    /// The soft-value likelihoods ([`Evidence::soft`]), boxed: they are large and a track
    /// allocates them once.
    soft: Option<Box<SoftEvidence>>,
}

impl Evidence {
    /// Heap bytes it holds (the soft-value likelihoods, when it has them).
    pub fn heap_bytes(&self) -> usize {
        self.soft
            .as_ref()
            .map_or(0, |_| std::mem::size_of::<SoftEvidence>())
    }

    /// Writes the soft-value likelihoods to `out` (a flag, then the values) and frees them
    /// here ([`crate::checkpoint`]).
    pub(crate) fn pack(&mut self, out: &mut Vec<u8>) {
        match self.soft.take() {
            Some(s) => {
                out.push(1);
                s.write(out);
            }
            None => out.push(0),
        }
    }

    /// Reads back what [`Evidence::pack`] wrote.
    pub(crate) fn unpack(&mut self, r: &mut crate::bytes::Reader<'_>) -> Result<(), Error> {
        match r.u8()? {
            0 => self.soft = None,
            1 => self.soft = Some(SoftEvidence::read(r)?),
            f => return Err(r.error(format!("evidence flag {f}, not 0 or 1"))),
        }
        Ok(())
    }

    /// Empty evidence for identifiers of `len` bits, fading by `memory` each bit slot, for
    /// hard bits: a bit's likelihood is that of a binary symmetric channel whose error rate is
    /// not known (see the module documentation).
    pub fn new(len: u8, memory: f64) -> Evidence {
        Evidence {
            len: len.clamp(2, 16),
            memory,
            acc: [[0.0; 16]; 2],
            alt: [[0.0; beacon_core::UNCONFIGURED_LOOP_BITS as usize]; 2],
            weight: 0.0,
            seen: 0.0,
            soft: None,
        }
    }

    /// Empty evidence for soft values ([`Evidence::push_soft`]): a slot's likelihood under
    /// each bit comes from its value, under a noise model whose scale and tails are not known
    /// (module `soft`), so that clearly shown bits count for more than marginal ones.
    pub fn soft(len: u8, memory: f64) -> Evidence {
        Evidence {
            soft: Some(Box::new(SoftEvidence::new())),
            ..Evidence::new(len, memory)
        }
    }

    /// Whether this evidence takes soft values.
    #[cfg(test)]
    pub(crate) fn is_soft(&self) -> bool {
        self.soft.is_some()
    }

    /// Forgets every bit (keeping its buffers).
    pub fn reset(&mut self) {
        let soft = self.soft.take().map(|mut s| {
            *s = SoftEvidence::new();
            s
        });
        *self = Evidence {
            soft,
            ..Evidence::new(self.len, self.memory)
        };
    }

    /// Adds the bit of slot `index` (slot indices count bit periods from any fixed origin)
    /// with weight `w` in `[0, 1]`; a weight of 0 (an erased slot) adds nothing. Soft evidence
    /// takes it as the soft value `±w`.
    pub fn push(&mut self, index: i64, bit: bool, w: f64) {
        if w.is_nan() || w <= 0.0 {
            return;
        }
        let w = w.min(1.0);
        self.push_slot(index, bit, w, if bit { w } else { -w });
    }

    /// Adds the soft value `x` of slot `index`: positive for bit 1, scaled so that a typical
    /// clean slot of the track is near `±1` (its mean magnitude). Zero or NaN (an erased slot)
    /// adds nothing. Hard evidence takes it as the bit `x > 0` with weight `min(|x|, 1)`.
    pub fn push_soft(&mut self, index: i64, x: f64) {
        if x.is_nan() || x == 0.0 {
            return;
        }
        // Beyond a few typical magnitudes a value says nothing more about its bit, and a huge
        // one (a glint merging with the blob) should not dominate the scale estimate.
        let x = x.clamp(-4.0, 4.0);
        self.push_slot(index, x > 0.0, x.abs().min(1.0), x);
    }

    fn push_slot(&mut self, index: i64, bit: bool, w: f64, x: f64) {
        // Fading keeps about the last 1 / (1 - memory) bits; until that much evidence has
        // come in, nothing fades (a young track's first bits are all it has).
        let window = 1.0 / (1.0 - self.memory).max(1e-9);
        let m = if self.weight + w > window {
            self.memory
        } else {
            1.0
        };
        for row in &mut self.acc {
            row.iter_mut().for_each(|a| *a *= m);
        }
        for row in &mut self.alt {
            row.iter_mut().for_each(|a| *a *= m);
        }
        self.weight *= m;
        let b = usize::from(bit);
        let phase = index.rem_euclid(i64::from(self.len)) as usize;
        let alt_phase = index.rem_euclid(i64::from(beacon_core::UNCONFIGURED_LOOP_BITS)) as usize;
        self.acc[b][phase] += w;
        self.alt[b][alt_phase] += w;
        self.weight += w;
        self.seen += w;
        if let Some(soft) = self.soft.as_mut() {
            soft.fade(m);
            soft.push(phase, alt_phase, x);
        }
    }

    /// Weighted bits after fading.
    pub fn weight(&self) -> f64 {
        self.weight
    }

    /// Weighted bits without fading (all the evidence the track has shown).
    pub fn seen(&self) -> f64 {
        self.seen
    }

    /// Whether every phase has been seen. Until then the bit of an unseen phase is unknown,
    /// and flipping it gives another class of equal likelihood: no class can reach 1/2.
    pub fn complete(&self) -> bool {
        (0..self.len as usize).all(|j| self.acc[0][j] + self.acc[1][j] > 0.0)
    }
}

/// The open-set identification model of one decoder: hypothesis tables shared by all tracks.
#[derive(Debug, Clone)]
pub struct IdModel {
    params: IdParams,
    len: u8,
    lo_bits: u8,
    class_of: Vec<u16>,
    classes: Vec<Class>,
    /// The words of class `c` are `class_words[class_start[c]..class_start[c + 1]]`.
    class_words: Vec<u16>,
    class_start: Vec<u32>,
    listed: Vec<Id>,
    ln_word_prior: f64,
    ln_noise_prior: f64,
    quad: Quadrature,
}

/// Posterior masses of one evaluation, before they become a [`Decision`].
struct Scan {
    /// Ranking costs of the low and high halves of a word: hard disagreements, or (soft) the
    /// log-likelihood shortfall at the dominant channel node.
    lo: [f64; 256],
    hi: [f64; 256],
    top: [(f64, u16); TOP_CLASSES],
    unlisted: Option<(f64, u16)>,
    ln_z: f64,
    /// `ln` of the patterns' total (prior included): every word and the unconfigured
    /// pattern, the normaliser without random bits.
    ln_patterns: f64,
    ln_unconf: f64,
    /// `ln` likelihood of random bits (no prior).
    ln_noise: f64,
    n: f64,
}

impl IdModel {
    /// The model for the listed identifiers `ids` (empty: every admissible identifier of
    /// `params.bits` bits may be named). Listed identifiers must share one length.
    pub fn new(ids: &[Id], params: IdParams) -> Result<IdModel, Error> {
        let len = ids.first().map_or(params.bits, Id::len);
        if let Some(other) = ids.iter().find(|i| i.len() != len) {
            return Err(Error::Config {
                reason: format!(
                    "likelihood identification needs identifiers of one length: {} has {} bits, {} has {}",
                    ids[0], len, other, other.len()
                ),
            });
        }
        if !(2..=16).contains(&len) {
            return Err(Error::Config {
                reason: format!("identifier length {len} is outside 2..=16"),
            });
        }
        params.validate()?;
        let words = 1usize << len;
        let mut class_of = vec![u16::MAX; words];
        let mut classes = Vec::new();
        for w in 0..words as u16 {
            if class_of[w as usize] != u16::MAX {
                continue;
            }
            let period = (1..len).find(|&k| rotl(w, len, k) == w).unwrap_or(len);
            let kind = if period == len {
                PatternKind::Beacon
            } else if beacon_core::is_unconfigured_word(u64::from(w), len) {
                // 1010... or 0101...: the unconfigured pattern in either phase.
                PatternKind::Unconfigured
            } else {
                PatternKind::Periodic
            };
            let listed = if kind == PatternKind::Beacon {
                ids.iter()
                    .position(|id| id.canonical().word() == w)
                    .map(|i| i as u16)
            } else {
                None
            };
            let c = classes.len() as u16;
            for k in 0..period {
                class_of[rotl(w, len, k) as usize] = c;
            }
            classes.push(Class {
                canonical: w,
                kind,
                listed,
                words: period,
            });
        }
        let mut class_words = Vec::with_capacity(words);
        let mut class_start = Vec::with_capacity(classes.len() + 1);
        for cl in &classes {
            class_start.push(class_words.len() as u32);
            class_words.extend((0..cl.words).map(|k| rotl(cl.canonical, len, k)));
        }
        class_start.push(class_words.len() as u32);
        // Words with a prior each: all 2^L, plus the period-2 pattern's two when L is odd
        // (then no L-bit word alternates).
        let prior_words = words as f64 + if len % 2 == 1 { 2.0 } else { 0.0 };
        Ok(IdModel {
            params,
            len,
            lo_bits: len / 2,
            class_of,
            classes,
            class_words,
            class_start,
            listed: ids.to_vec(),
            ln_word_prior: 0.5f64.ln() - prior_words.ln(),
            ln_noise_prior: 0.5f64.ln(),
            quad: Quadrature::new(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &IdParams {
        &self.params
    }

    /// Identifier length.
    pub fn len(&self) -> u8 {
        self.len
    }

    /// Whether no beacon class exists (never: every length has aperiodic words).
    pub fn is_empty(&self) -> bool {
        self.classes.is_empty()
    }

    /// The listed identifiers (empty: open set).
    pub fn listed(&self) -> &[Id] {
        &self.listed
    }

    /// Number of admissible identifiers (aperiodic rotation classes), listed or not.
    pub fn admissible(&self) -> usize {
        self.classes
            .iter()
            .filter(|c| c.kind == PatternKind::Beacon)
            .count()
    }

    /// Empty evidence for this model, for hard bits.
    pub fn evidence(&self) -> Evidence {
        Evidence::new(self.len, self.params.memory)
    }

    /// Empty evidence for this model, for soft values ([`Evidence::push_soft`]).
    pub fn soft_evidence(&self) -> Evidence {
        Evidence::soft(self.len, self.params.memory)
    }

    fn errors(&self, s: &Scan, w: u16) -> f64 {
        let m = (1u16 << self.lo_bits) - 1;
        // Both halves have at most 8 bits (len <= 16).
        s.lo[usize::from((w & m) as u8)] + s.hi[usize::from((w >> self.lo_bits) as u8)]
    }

    fn words_of(&self, c: u16) -> &[u16] {
        let c = c as usize;
        &self.class_words[self.class_start[c] as usize..self.class_start[c + 1] as usize]
    }

    /// The sum over word `w`'s bits of `value(bit, phase)`: word bit `i` (least significant
    /// first) is shown at phase `len - 1 - i`.
    fn word_sum(&self, w: u16, value: impl Fn(usize, usize) -> f64) -> f64 {
        (0..self.len)
            .map(|i| value(usize::from((w >> i) & 1), usize::from(self.len - 1 - i)))
            .sum()
    }

    /// Weighted hard disagreements of word `w` with the evidence.
    fn hard_errors(&self, ev: &Evidence, w: u16) -> f64 {
        self.word_sum(w, |bit, phase| ev.acc[1 - bit][phase])
    }

    /// `ln` of the posterior mass (unnormalised) of class `c`, and its best word's errors.
    fn class_mass(&self, s: &Scan, ev: &Evidence, c: u16) -> (f64, f64) {
        let mut mass = f64::NEG_INFINITY;
        let mut emin = f64::INFINITY;
        match ev.soft.as_deref() {
            None => {
                for &w in self.words_of(c) {
                    let e = self.errors(s, w);
                    emin = emin.min(e);
                    mass = ln_add(mass, self.quad.ln_likelihood(e, s.n));
                }
            }
            Some(soft) => {
                let ch = Channel::get();
                // Every (word, node) term first, then one log-sum-exp: most terms are far
                // below the largest and need no `exp` at all.
                let mut terms = [f64::NEG_INFINITY; 16 * soft::NODES];
                let mut k = 0;
                for &w in self.words_of(c) {
                    emin = emin.min(self.hard_errors(ev, w));
                    // The word's log-likelihood at every node at once, bit by bit.
                    let mut ll = [0.0; soft::NODES];
                    for i in 0..self.len {
                        let bit = usize::from((w >> i) & 1);
                        let row = &soft.ll[bit][usize::from(self.len - 1 - i)];
                        ll.iter_mut().zip(row).for_each(|(a, r)| *a += r);
                    }
                    for (t, l) in terms[k..k + soft::NODES].iter_mut().zip(&ll) {
                        *t = ch.ln_prior + l;
                    }
                    k += soft::NODES;
                }
                mass = ln_sum_exp(&terms[..k]);
            }
        }
        (self.ln_word_prior + mass, emin)
    }

    /// Fills the ranking tables from per-phase costs `cost(bit, phase)`.
    fn fill_tables(&self, s: &mut Scan, cost: impl Fn(u16, usize) -> f64) {
        let len = self.len;
        let (h, rest) = (self.lo_bits, len - self.lo_bits);
        // Word bit i (least significant first) is shown at phase len - 1 - i.
        for x in 0..1u16 << h {
            s.lo[x as usize] = (0..h)
                .map(|i| cost((x >> i) & 1, (len - 1 - i) as usize))
                .sum();
        }
        for y in 0..1u16 << rest {
            s.hi[y as usize] = (0..rest)
                .map(|i| cost((y >> i) & 1, (len - 1 - h - i) as usize))
                .sum();
        }
    }

    /// Ranks the classes by their best word's cost: the kept top ones and the best unlisted.
    fn rank(&self, s: &mut Scan) {
        let listed = !self.listed.is_empty();
        for (c, cl) in self.classes.iter().enumerate() {
            if cl.kind == PatternKind::Unconfigured {
                continue;
            }
            let c = c as u16;
            let mut e = f64::INFINITY;
            for &w in self.words_of(c) {
                let x = self.errors(s, w);
                if x < e {
                    e = x;
                }
            }
            if e < s.top[TOP_CLASSES - 1].0 {
                s.top[TOP_CLASSES - 1] = (e, c);
                s.top.sort_by(|a, b| a.0.total_cmp(&b.0));
            }
            if listed
                && cl.kind == PatternKind::Beacon
                && cl.listed.is_none()
                && s.unlisted.is_none_or(|u| e < u.0)
            {
                s.unlisted = Some((e, c));
            }
        }
    }

    /// The normaliser from the words' total, the unconfigured pattern and random bits.
    fn finish(&self, s: &mut Scan, ln_words: f64) {
        let words = self.ln_word_prior + ln_words;
        // With L even the unconfigured pattern is two of the words already.
        let pattern = if self.len % 2 == 1 {
            ln_add(words, s.ln_unconf)
        } else {
            words
        };
        s.ln_patterns = pattern;
        s.ln_z = ln_add(pattern, self.ln_noise_prior + s.ln_noise);
    }

    fn empty_scan(ev: &Evidence) -> Scan {
        Scan {
            lo: [0.0; 256],
            hi: [0.0; 256],
            top: [(f64::INFINITY, u16::MAX); TOP_CLASSES],
            unlisted: None,
            ln_z: 0.0,
            ln_patterns: 0.0,
            ln_unconf: 0.0,
            ln_noise: 0.0,
            n: ev.weight,
        }
    }

    fn scan(&self, ev: &Evidence) -> Scan {
        match ev.soft.as_deref() {
            None => self.scan_hard(ev),
            Some(soft) => self.scan_soft(ev, soft),
        }
    }

    fn scan_soft(&self, ev: &Evidence, soft: &SoftEvidence) -> Scan {
        let ch = Channel::get();
        let len = usize::from(self.len);
        let mut s = Self::empty_scan(ev);
        // All 2^L words at once at each node (the sum over words of a product over phases is
        // the product over phases of a sum over that phase's bit), and the dominant node, at
        // which the classes are ranked.
        let mut total = f64::NEG_INFINITY;
        let (mut dominant, mut dominant_ll) = (0, f64::NEG_INFINITY);
        let (mut unconf, mut noise) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
        for n in 0..soft::NODES {
            let ll: f64 = (0..len)
                .map(|j| ln_add(soft.ll[0][j][n], soft.ll[1][j][n]))
                .sum();
            total = ln_add(total, ch.ln_prior + ll);
            if ll > dominant_ll {
                (dominant, dominant_ll) = (n, ll);
            }
            // The unconfigured pattern: bit 1 at even slots (or, other phase, at odd ones).
            let alt = &soft.alt[n];
            let even = alt[1][0] + alt[0][1];
            let odd = alt[0][0] + alt[1][1];
            unconf = ln_add(unconf, ch.ln_prior + ln_add(even, odd));
            noise = ln_add(noise, ch.ln_prior + soft.noise[n]);
        }
        self.fill_tables(&mut s, |bit, j| {
            let (l0, l1) = (soft.ll[0][j][dominant], soft.ll[1][j][dominant]);
            l0.max(l1) - if bit == 1 { l1 } else { l0 }
        });
        self.rank(&mut s);
        s.ln_unconf = self.ln_word_prior + unconf;
        s.ln_noise = noise;
        self.finish(&mut s, total);
        s
    }

    fn scan_hard(&self, ev: &Evidence) -> Scan {
        let len = self.len;
        let mut s = Self::empty_scan(ev);
        // A word with bit b at a phase disagrees with the slots that showed !b.
        self.fill_tables(&mut s, |bit, phase| ev.acc[usize::from(bit == 0)][phase]);
        self.rank(&mut s);
        // All 2^L words at once: the sum over words of a product over phases is the product
        // over phases of the sum over that phase's bit, for each error rate on the grid.
        let q = &self.quad;
        let mut total = f64::NEG_INFINITY;
        for i in 0..QUAD_NODES {
            let (lp, lq) = (q.ln_p[i], q.ln_q[i]);
            let mut t = q.ln_w[i];
            // Each factor is in [1, 2]: their product (at most 2^16) needs no logarithm.
            let mut factors = 1.0;
            for j in 0..len as usize {
                // p^a1 q^a0 + p^a0 q^a1 = (pq)^lo q^d (1 + (p/q)^d), d = |a0 - a1|, p < q.
                let (a0, a1) = (ev.acc[0][j], ev.acc[1][j]);
                let (lo, d) = (a0.min(a1), (a0 - a1).abs());
                t += lo * (lp + lq) + d * lq;
                factors *= 1.0 + (d * (lp - lq)).exp();
            }
            total = ln_add(total, t + factors.ln());
        }
        // The unconfigured pattern: bit 1 at even slots (or, other phase, at odd ones).
        let e_even = ev.alt[0][0] + ev.alt[1][1];
        let e_odd = ev.alt[1][0] + ev.alt[0][1];
        s.ln_unconf =
            self.ln_word_prior + ln_add(q.ln_likelihood(e_even, s.n), q.ln_likelihood(e_odd, s.n));
        s.ln_noise = s.n * 0.5f64.ln();
        self.finish(&mut s, total);
        s
    }

    fn candidate(&self, s: &Scan, ev: &Evidence, c: u16) -> Option<Candidate> {
        let cl = self.classes[c as usize];
        if cl.kind != PatternKind::Beacon {
            return None;
        }
        let (mass, emin) = self.class_mass(s, ev, c);
        let listed = cl.listed.map(usize::from);
        let id = match listed {
            Some(i) => self.listed[i],
            None => Id::new(cl.canonical, self.len).ok()?,
        };
        Some(Candidate {
            id,
            listed,
            confidence: (mass - s.ln_z).exp().min(1.0),
            error_rate: if s.n > 0.0 { emin / s.n } else { 0.0 },
            among_beacons: (mass - s.ln_patterns).exp().min(1.0),
        })
    }

    /// The posterior of `ev`, or `None` while some phase has never been seen (no class can
    /// then reach a posterior of 1/2).
    pub fn decide(&self, ev: &Evidence) -> Option<Decision> {
        if ev.len != self.len || !ev.complete() {
            return None;
        }
        let s = self.scan(ev);
        let mut best: Option<Candidate> = None;
        // The best unlisted class is often one of the top ones: its candidate is kept.
        let mut unlisted = None;
        for &(e, c) in &s.top {
            if c == u16::MAX || !e.is_finite() {
                continue;
            }
            let Some(cand) = self.candidate(&s, ev, c) else {
                continue;
            };
            if s.unlisted.is_some_and(|(_, u)| u == c) {
                unlisted = Some(cand);
            }
            if best.is_none_or(|b| cand.confidence > b.confidence) {
                best = Some(cand);
            }
        }
        let best_unlisted = unlisted.or_else(|| {
            s.unlisted
                .filter(|&(_, u)| !s.top.iter().any(|&(_, c)| c == u))
                .and_then(|(_, c)| self.candidate(&s, ev, c))
        });
        let p = &self.params;
        let named = best.filter(|b| {
            (self.listed.is_empty() || b.listed.is_some())
                && p.passes(b.confidence, b.among_beacons)
                && b.error_rate <= p.tolerance
        });
        let unconfigured = (s.ln_unconf - s.ln_z).exp().min(1.0);
        let unconfigured_among = (s.ln_unconf - s.ln_patterns).exp().min(1.0);
        Some(Decision {
            best,
            best_unlisted,
            named,
            unconfigured,
            is_unconfigured: p.passes(unconfigured, unconfigured_among),
            bits: s.n,
        })
    }

    /// Natural-log likelihood ratio of identifier `id` (any rotation) against the best
    /// alternative explanation of `ev`: another identifier (listed or not), another
    /// pattern, the unconfigured pattern, or random bits. Each hypothesis's likelihood is its
    /// average over its rotations (a beacon is equally likely in any phase), without the
    /// decoder's own prior, so a caller with its own prior odds `o` (a localizer that
    /// predicts which beacon it should see) gets posterior odds of at most `o * exp(value)`
    /// against that alternative. `None` when `id` has another length or some phase has never
    /// been seen.
    pub fn evidence_for(&self, ev: &Evidence, id: &Id) -> Option<f64> {
        if id.len() != self.len || ev.len != self.len || !ev.complete() {
            return None;
        }
        let s = self.scan(ev);
        let target = self.class_of[id.word() as usize];
        let ln_lik = |c: u16| {
            let (mass, _) = self.class_mass(&s, ev, c);
            mass - self.ln_word_prior - f64::from(self.classes[c as usize].words).ln()
        };
        let mine = ln_lik(target);
        let mut alt = s.ln_noise;
        alt = alt.max(s.ln_unconf - self.ln_word_prior - 2f64.ln());
        for &(e, c) in &s.top {
            if c != u16::MAX && c != target && e.is_finite() {
                alt = alt.max(ln_lik(c));
            }
        }
        Some(mine - alt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use beacon_sim::rng::SplitMix;

    fn paper_ids() -> Vec<Id> {
        beacon_core::PAPER_IDS
            .iter()
            .map(|s| Id::parse(s).unwrap())
            .collect()
    }

    fn id(s: &str) -> Id {
        Id::parse(s).unwrap()
    }

    /// Feeds `n` clean bits of `word` (as shown from bit `start` on) and returns the decision
    /// after each bit.
    fn feed(
        model: &IdModel,
        ev: &mut Evidence,
        word: &Id,
        start: usize,
        n: usize,
    ) -> Vec<Option<Decision>> {
        (0..n)
            .map(|k| {
                ev.push(k as i64, word.bit(start + k), 1.0);
                model.decide(ev)
            })
            .collect()
    }

    #[test]
    fn exact_match_finds_rotations() {
        let ids = paper_ids();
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
    fn quadrature_integrates_the_error_rate_prior() {
        let q = Quadrature::new();
        let span = (0.5 / P_MIN).ln();
        // The prior integrates to 1.
        assert!(q.ln_likelihood(0.0, 0.0).abs() < 1e-9);
        // E[p] = (1/2 - P_MIN) / ln(0.5 / P_MIN).
        let exact = ((0.5 - P_MIN) / span).ln();
        assert!((q.ln_likelihood(1.0, 1.0) - exact).abs() < 1e-3);
        // E[p^e (1-p)^(n-e)] against a fine midpoint rule in ln p.
        // Tight where decisions are made (few errors), loose for a channel near 1/2, where no
        // identifier can be named anyway.
        for (e, n, tol) in [
            (0.0, 12.0, 2e-3),
            (0.0, 50.0, 2e-3),
            (2.0, 24.0, 2e-3),
            (0.3, 7.5, 2e-3),
            (5.0, 50.0, 1e-2),
            (20.0, 50.0, 0.1),
        ] {
            let steps = 200_000;
            let mut sum = 0.0;
            for i in 0..steps {
                let u = P_MIN.ln() + span * (i as f64 + 0.5) / steps as f64;
                let p = u.exp();
                sum += (e * u + (n - e) * (1.0 - p).ln()).exp();
            }
            let exact = (sum / steps as f64).ln();
            let got = q.ln_likelihood(e, n);
            assert!((got - exact).abs() < tol, "e {e} n {n}: {got} vs {exact}");
        }
    }

    #[test]
    fn twelve_bits_have_335_admissible_identifiers() {
        let m = IdModel::new(&[], IdParams::default()).unwrap();
        assert_eq!(m.admissible(), 335);
        assert_eq!(m.len(), 12);
        let five =
            IdModel::new(&[Id::parse_len("00101", 5).unwrap()], IdParams::default()).unwrap();
        assert_eq!(five.admissible(), 6);
        assert!(IdModel::new(&[id("0001"), id("000100110010")], IdParams::default()).is_err());
    }

    #[test]
    fn a_listed_beacon_is_named_after_about_two_loops() {
        let ids = paper_ids();
        let m = IdModel::new(&ids, IdParams::default()).unwrap();
        let mut ev = m.evidence();
        let d = feed(&m, &mut ev, &ids[0], 5, 48);
        // Not before a full loop, not named after one loop (its one-bit neighbours fit as well
        // as it does but for one bit each).
        assert!(d[10].is_none());
        assert!(d[11].unwrap().named.is_none(), "{:?}", d[11]);
        let first = d
            .iter()
            .position(|x| x.is_some_and(|x| x.named.is_some()))
            .unwrap();
        assert!((20..=36).contains(&first), "named after {} bits", first + 1);
        let last = d[47].unwrap();
        let named = last.named.unwrap();
        assert_eq!(named.id, ids[0]);
        assert_eq!(named.listed, Some(0));
        assert!(named.confidence > 0.9999, "{last:?}");
    }

    /// Issue 12, failure 1: an unlisted beacon one bit away from a listed one, decoded without
    /// a single error, is not named as the listed one.
    #[test]
    fn an_unlisted_neighbour_of_a_listed_beacon_is_not_named() {
        let ids = paper_ids();
        let m = IdModel::new(&ids, IdParams::default()).unwrap();
        let unlisted = id("000100110011");
        assert_eq!(unlisted.cyclic_distance(&ids[0]), 1);
        let mut ev = m.evidence();
        for d in feed(&m, &mut ev, &unlisted, 3, 120).into_iter().flatten() {
            assert!(d.named.is_none(), "{d:?}");
        }
        let d = m.decide(&ev).unwrap();
        let b = d.best_unlisted.unwrap();
        assert!(b.id.same_beacon(&unlisted), "{d:?}");
        assert!(b.confidence > 0.9999, "{d:?}");
        // The listed neighbour is far behind: its evidence against the unlisted one is strongly
        // negative, the unlisted one's strongly positive.
        assert!(m.evidence_for(&ev, &ids[0]).unwrap() < -10.0);
        assert!(m.evidence_for(&ev, &unlisted).unwrap() > 10.0);
        // Without a list it is named for what it is.
        let open = IdModel::new(&[], IdParams::default()).unwrap();
        let mut ev = open.evidence();
        feed(&open, &mut ev, &unlisted, 3, 48);
        let named = open.decide(&ev).unwrap().named.unwrap();
        assert_eq!(named.id, unlisted.canonical());
        assert_eq!(named.listed, None);
    }

    #[test]
    fn the_unconfigured_pattern_is_reported_as_such() {
        let m = IdModel::new(&paper_ids(), IdParams::default()).unwrap();
        let mut ev = m.evidence();
        for k in 0..60i64 {
            ev.push(k, beacon_core::unconfigured_bit(k as u64 + 1), 1.0);
        }
        let d = m.decide(&ev).unwrap();
        assert!(d.is_unconfigured && d.unconfigured > 0.999, "{d:?}");
        assert!(d.named.is_none());
        // Odd identifier lengths have no alternating word: the pattern is a hypothesis of its
        // own there.
        let five =
            IdModel::new(&[Id::parse_len("00101", 5).unwrap()], IdParams::default()).unwrap();
        let mut ev = five.evidence();
        for k in 0..60i64 {
            ev.push(k, beacon_core::unconfigured_bit(k as u64), 1.0);
        }
        let d = five.decide(&ev).unwrap();
        assert!(d.is_unconfigured && d.named.is_none(), "{d:?}");
    }

    #[test]
    fn glints_and_noise_are_no_beacon() {
        let m = IdModel::new(&[], IdParams::default()).unwrap();
        // A steady glint: one orientation throughout. Its nearest identifiers (000000000001)
        // miss one bit a loop, which the constant pattern explains better.
        let mut ev = m.evidence();
        for k in 0..120i64 {
            ev.push(k, false, 1.0);
            if let Some(d) = m.decide(&ev) {
                assert!(d.named.is_none() && !d.is_unconfigured, "{k}: {d:?}");
            }
        }
        // Random bits.
        let mut rng = SplitMix::new(7, 1);
        for _ in 0..20 {
            let mut ev = m.evidence();
            for k in 0..120i64 {
                ev.push(k, rng.below(2) == 1, 1.0);
                if let Some(d) = m.decide(&ev) {
                    assert!(d.named.is_none() && !d.is_unconfigured, "{k}: {d:?}");
                }
            }
        }
    }

    /// Over `runs` soft streams of 72 clean values whose bits `bit(rng, run, k)` gives, how
    /// many were named at some moment: without a list, and with the paper's three listed. Each
    /// is checked against the bound of random bits, 1/99 of the runs (Ville's inequality), with
    /// three standard deviations of sampling slack; the list can only make it rarer.
    fn named_ever(
        seed: (u64, u64),
        runs: usize,
        mut bit: impl FnMut(&mut SplitMix, usize, usize) -> bool,
    ) -> [usize; 2] {
        let open = IdModel::new(&[], IdParams::default()).unwrap();
        let listed = IdModel::new(&paper_ids(), IdParams::default()).unwrap();
        let mut rng = SplitMix::new(seed.0, seed.1);
        let mut named = [0usize; 2];
        for run in 0..runs {
            let (mut a, mut b) = (open.soft_evidence(), listed.soft_evidence());
            let mut ever = [false; 2];
            for k in 0..72usize {
                let s = if bit(&mut rng, run, k) { 1.0 } else { -1.0 };
                let x = s + 0.05 * gauss(&mut rng);
                a.push_soft(k as i64, x);
                b.push_soft(k as i64, x);
                ever[0] |= open.decide(&a).is_some_and(|d| d.named.is_some());
                ever[1] |= listed.decide(&b).is_some_and(|d| d.named.is_some());
            }
            for (n, e) in named.iter_mut().zip(ever) {
                *n += usize::from(e);
            }
        }
        let bound = runs as f64 / 99.0;
        assert!(
            (named[0] as f64) <= bound + 3.0 * bound.sqrt(),
            "{named:?} of {runs}"
        );
        assert!(named[1] <= named[0], "{named:?}");
        named
    }

    /// The bound behind `min_confidence` for the one hypothesis it alone guards: a source that
    /// shows the two symbols cleanly in random order (no beacon does for long). Under it the
    /// odds of "some word" against random bits are a martingale of mean 1 (prior odds 1), so
    /// they ever reach the 99:1 of a naming at 0.99 with probability at most 1/99 (Ville's
    /// inequality), over the whole life of the track, without a list (every identifier
    /// admissible); with a list only the listed classes count and it is rarer still.
    #[test]
    fn clean_random_bits_are_seldom_named_ever() {
        let named = named_ever((21, 4), 1000, |rng, _, _| rng.below(2) == 1);
        eprintln!(
            "clean random bits named within 72 bits: {} of 1000 without a list, {} with the paper's three",
            named[0], named[1]
        );
    }

    /// A beacon configured with a longer identifier (13 to 16 bits) shows a 12-bit decoder
    /// random bits until its own loop closes, and contradicts every 12-bit word after: the
    /// bound of random bits covers it, and a list makes it rarer still. It is the price of the
    /// looser margin: with 0.999 against random bits none of these was named.
    #[test]
    fn longer_identifiers_are_seldom_named_ever() {
        let mut word = Id::new(1, 13).unwrap();
        let named = named_ever((8, 8), 400, |rng, run, k| {
            if k == 0 {
                let len = 13 + (run % 4) as u8;
                word = loop {
                    if let Ok(id) = Id::new(rng.below(1 << len) as u16, len) {
                        break id;
                    }
                };
            }
            word.bit(k)
        });
        eprintln!(
            "13- to 16-bit identifiers named within 72 bits: {} of 400 without a list, {} with the paper's three",
            named[0], named[1]
        );
    }

    #[test]
    fn erased_and_weak_slots_carry_no_or_less_evidence() {
        let m = IdModel::new(&paper_ids(), IdParams::default()).unwrap();
        let mut ev = m.evidence();
        ev.push(0, true, 0.0);
        ev.push(1, true, f64::NAN);
        assert_eq!(ev.weight(), 0.0);
        ev.push(2, true, 0.25);
        assert!((ev.weight() - 0.25).abs() < 1e-12);
        assert!(!ev.complete());
    }

    /// What a calibration run's track shows for each bit: its slot value.
    type Channel = Box<dyn FnMut(&mut SplitMix, bool) -> f64>;

    /// Monte-Carlo calibration: 1500 runs of 72 slots, each with three listed identifiers (a
    /// fresh choice each run) and a track that shows a listed beacon, a one-bit neighbour of
    /// one, any beacon or random bits, through the channel that `channel` draws for the run,
    /// into hard or soft evidence. Among decisions naming an identifier with confidence >= c,
    /// at most 1 - c may be wrong.
    fn assert_calibrated(
        seed: (u64, u64),
        soft: bool,
        mut channel: impl FnMut(&mut SplitMix) -> Channel,
    ) {
        let mut rng = SplitMix::new(seed.0, seed.1);
        let all = IdModel::new(&[], IdParams::default()).unwrap();
        let classes: Vec<Id> = all
            .classes
            .iter()
            .filter(|c| c.kind == PatternKind::Beacon)
            .filter_map(|c| Id::new(c.canonical, 12).ok())
            .collect();
        let thresholds = [0.5, 0.9, 0.99, 0.999];
        let mut named = [0usize; 4];
        let mut wrong = [0usize; 4];
        let params = IdParams {
            min_confidence: 0.5,
            min_among_beacons: 0.5,
            tolerance: 0.5,
            ..IdParams::default()
        };
        for run in 0..1500 {
            let listed: Vec<Id> = (0..3)
                .map(|_| classes[rng.below(classes.len() as u64) as usize])
                .collect();
            let mut uniq = listed.clone();
            uniq.dedup_by(|a, b| a.same_beacon(b));
            let m = IdModel::new(&uniq, params).unwrap();
            let truth: Option<Id> = match run % 4 {
                0 => Some(uniq[0]),
                1 => Id::new(uniq[0].word() ^ (1 << rng.below(12)), 12).ok(),
                2 => Some(classes[rng.below(classes.len() as u64) as usize]),
                _ => None,
            };
            let mut shows = channel(&mut rng);
            let start = rng.below(12) as usize;
            let mut ev = if soft {
                m.soft_evidence()
            } else {
                m.evidence()
            };
            for k in 0..72usize {
                let bit = match truth {
                    Some(t) => t.bit(start + k),
                    None => rng.below(2) == 1,
                };
                ev.push_soft(k as i64, shows(&mut rng, bit));
                if (k + 1) % 6 != 0 {
                    continue;
                }
                let Some(d) = m.decide(&ev) else { continue };
                let Some(n) = d.named else { continue };
                let right = truth.is_some_and(|t| t.same_beacon(&n.id));
                for (i, &c) in thresholds.iter().enumerate() {
                    if n.confidence >= c {
                        named[i] += 1;
                        wrong[i] += usize::from(!right);
                    }
                }
            }
        }
        for (i, &c) in thresholds.iter().enumerate() {
            let rate = wrong[i] as f64 / named[i].max(1) as f64;
            eprintln!(
                "soft {soft}, confidence >= {c}: {} named, {} wrong ({rate:.5})",
                named[i], wrong[i]
            );
            assert!(named[i] > 1000, "too few namings at {c}: {}", named[i]);
            assert!(
                rate <= 1.0 - c,
                "confidence >= {c}: {} of {} wrong",
                wrong[i],
                named[i]
            );
        }
    }

    /// The confidence means what it says: over Monte-Carlo bit streams with known error rates
    /// (0 to 20 %; listed and unlisted beacons, one-bit neighbours of listed ones, random
    /// bits), into hard evidence.
    #[test]
    fn confidence_is_calibrated_on_streams_with_known_error_rates() {
        assert_calibrated((12, 0x1d), false, |rng| {
            let p = [0.0, 0.02, 0.05, 0.1, 0.2][rng.below(5) as usize];
            Box::new(
                move |rng, bit| {
                    if bit ^ (rng.unit() < p) {
                        1.0
                    } else {
                        -1.0
                    }
                },
            )
        });
    }

    fn gauss(rng: &mut SplitMix) -> f64 {
        let u = rng.unit().max(1e-300);
        let v = rng.unit();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }

    /// Running mean magnitude, as the decoder normalises a track's slot values.
    struct Scale(f64, u32);
    impl Scale {
        fn norm(&mut self, raw: f64) -> f64 {
            self.1 += 1;
            self.0 += (1.0f64 / 20.0).max(1.0 / f64::from(self.1)) * (raw.abs() - self.0);
            raw / self.0
        }
    }

    /// Soft values: a clean beacon is named after about 19 bits instead of about 30, because
    /// its values show that none of its bits is marginal, so its one-bit neighbours fall
    /// behind within a loop. What remains is random bits: only bits beyond the first loop show
    /// that the track repeats a word at all, each halving the odds of random bits (half the
    /// prior), so 0.99 needs 7 of them.
    #[test]
    fn soft_values_name_a_clean_beacon_sooner() {
        let ids = paper_ids();
        let m = IdModel::new(&ids, IdParams::default()).unwrap();
        let mut rng = SplitMix::new(3, 9);
        let mut clean = 0;
        for sigma in [0.05, 0.15] {
            let mut ev = m.soft_evidence();
            let mut sc = Scale(0.0, 0);
            let mut first = None;
            for k in 0..48usize {
                let s = if ids[0].bit(5 + k) { 1.0 } else { -1.0 };
                ev.push_soft(k as i64, sc.norm(0.3 * (s + sigma * gauss(&mut rng))));
                let d = m.decide(&ev);
                if let Some(n) = d.and_then(|d| d.named) {
                    assert_eq!(n.id, ids[0]);
                    first.get_or_insert(k + 1);
                }
            }
            let first = first.unwrap();
            assert!(
                (19..=22).contains(&first),
                "sigma {sigma}: named after {first} bits"
            );
            clean = clean.max(first);
        }
        // Noisy values (half the magnitude as scatter: 2 % of the bits wrong by sign) are named
        // too, not sooner than clean ones.
        let mut ev = m.soft_evidence();
        let mut sc = Scale(0.0, 0);
        let mut first = None;
        for k in 0..96usize {
            let s = if ids[1].bit(k) { 1.0 } else { -1.0 };
            ev.push_soft(k as i64, sc.norm(s + 0.5 * gauss(&mut rng)));
            if m.decide(&ev).and_then(|d| d.named).is_some() {
                first.get_or_insert(k + 1);
            }
        }
        assert!(
            first.is_some_and(|f| f >= clean),
            "{first:?} against {clean}"
        );
    }

    /// Each margin binds on its own: 99:1 against random bits takes 7 bits after the first loop
    /// of a clean beacon, 999:1 takes 10; a stricter margin among beacons delays the naming
    /// further, a looser one changes nothing (the first loop already puts the neighbours far
    /// behind).
    #[test]
    fn each_margin_delays_a_naming() {
        let ids = paper_ids();
        let first_naming = |params: IdParams| {
            let m = IdModel::new(&ids, params).unwrap();
            let mut rng = SplitMix::new(4, 4);
            let mut ev = m.soft_evidence();
            (0..60usize).find_map(|k| {
                let s = if ids[2].bit(7 + k) { 1.0 } else { -1.0 };
                ev.push_soft(k as i64, s + 0.05 * gauss(&mut rng));
                m.decide(&ev).and_then(|d| d.named).map(|n| {
                    assert_eq!(n.id, ids[2]);
                    k + 1
                })
            })
        };
        let default = IdParams::default();
        assert_eq!(first_naming(default), Some(19));
        let strict = IdParams {
            min_confidence: 0.999,
            ..default
        };
        assert_eq!(first_naming(strict), Some(22));
        let loose_among = IdParams {
            min_among_beacons: 0.9,
            ..default
        };
        assert_eq!(first_naming(loose_among), Some(19));
        let strict_among = IdParams {
            min_among_beacons: 1.0 - 1e-12,
            ..default
        };
        assert!(first_naming(strict_among).is_some_and(|n| n > 19));
        assert!(IdModel::new(
            &ids,
            IdParams {
                min_among_beacons: 1.0,
                ..default
            }
        )
        .is_err());
    }

    /// With soft values too, an unlisted one-bit neighbour of a listed beacon, shown cleanly,
    /// is never named as the listed one, and one confident wrong value delays a naming rather
    /// than making it wrong.
    #[test]
    fn soft_values_keep_the_open_set_guard() {
        let ids = paper_ids();
        let m = IdModel::new(&ids, IdParams::default()).unwrap();
        let unlisted = id("000100110011");
        let mut rng = SplitMix::new(5, 2);
        let mut ev = m.soft_evidence();
        for k in 0..120usize {
            let s = if unlisted.bit(k) { 1.0 } else { -1.0 };
            ev.push_soft(k as i64, s + 0.05 * gauss(&mut rng));
            if let Some(d) = m.decide(&ev) {
                assert!(d.named.is_none(), "{k}: {d:?}");
            }
        }
        let d = m.decide(&ev).unwrap();
        assert!(d.best_unlisted.unwrap().id.same_beacon(&unlisted));
        assert!(m.evidence_for(&ev, &ids[0]).unwrap() < -10.0);
        assert!(m.evidence_for(&ev, &unlisted).unwrap() > 10.0);
        // The listed beacon with one confidently wrong value in its first loop and a half.
        let mut ev = m.soft_evidence();
        let mut named = None;
        for k in 0..60usize {
            let mut s = if ids[0].bit(k) { 1.0 } else { -1.0 };
            if k == 4 {
                s = -s;
            }
            ev.push_soft(k as i64, s + 0.05 * gauss(&mut rng));
            if let Some(n) = m.decide(&ev).and_then(|d| d.named) {
                assert_eq!(n.id, ids[0], "{k}");
                named.get_or_insert(k + 1);
            }
        }
        assert!(named.is_some_and(|n| n > 18), "{named:?}");
    }

    /// One clean loop is not enough to tell a beacon from random bits, but among beacons it
    /// already points at one identifier; a one-bit neighbour that is not listed is never taken
    /// for the listed one, whatever is known about the track being a beacon.
    #[test]
    fn one_loop_names_among_beacons_only() {
        let ids = paper_ids();
        let m = IdModel::new(&ids, IdParams::default()).unwrap();
        let mut rng = SplitMix::new(9, 1);
        let show = |word: &Id, n: usize, rng: &mut SplitMix| {
            let mut ev = m.soft_evidence();
            for k in 0..n {
                let s = if word.bit(k + 3) { 1.0 } else { -1.0 };
                ev.push_soft(k as i64, s + 0.05 * gauss(rng));
            }
            m.decide(&ev).unwrap()
        };
        let d = show(&ids[1], 12, &mut rng);
        let best = d.best.unwrap();
        assert_eq!(best.id, ids[1]);
        assert!(d.named.is_none() && best.confidence < 0.999, "{d:?}");
        assert!(best.among_beacons > 0.999, "{d:?}");
        // The unlisted neighbour of a listed identifier: the best is the unlisted one.
        let unlisted = id("000100110011");
        for n in [12, 14, 20] {
            let d = show(&unlisted, n, &mut rng);
            let best = d.best.unwrap();
            assert!(
                best.listed.is_none() && best.id.same_beacon(&unlisted),
                "{n}: {d:?}"
            );
            assert!(best.among_beacons > 0.99, "{n}: {d:?}");
        }
    }

    #[test]
    fn soft_evidence_of_erased_slots_and_reset() {
        let m = IdModel::new(&paper_ids(), IdParams::default()).unwrap();
        let mut ev = m.soft_evidence();
        assert!(ev.is_soft() && !m.evidence().is_soft());
        ev.push_soft(0, 0.0);
        ev.push_soft(1, f64::NAN);
        assert_eq!(ev.weight(), 0.0);
        ev.push_soft(2, -0.25);
        assert!((ev.weight() - 0.25).abs() < 1e-12);
        ev.reset();
        assert!(ev.is_soft());
        assert_eq!(ev, m.soft_evidence());
    }

    /// The confidence means what it says on soft values: Monte-Carlo streams with Gaussian or
    /// heavy-tailed scatter of unknown size (5 % to 100 % of the magnitude), fluctuating
    /// magnitude and confident wrong values (a bit shown as the other one, 0 to 10 %).
    #[test]
    fn soft_confidence_is_calibrated_on_noisy_streams() {
        assert_calibrated((21, 0x5f), true, |rng| {
            let sigma = [0.05, 0.15, 0.3, 0.6, 1.0][rng.below(5) as usize];
            let heavy = rng.below(2) == 1;
            let flips = [0.0, 0.01, 0.03, 0.1][rng.below(4) as usize];
            let mut sc = Scale(0.0, 0);
            Box::new(move |rng, bit| {
                let s = if bit ^ (rng.unit() < flips) {
                    1.0
                } else {
                    -1.0
                };
                // Heavy tails: Student-t with 2 degrees of freedom.
                let noise = if heavy {
                    let z = gauss(rng);
                    let chi = gauss(rng).powi(2) + gauss(rng).powi(2);
                    z / (chi / 2.0).sqrt().max(1e-3)
                } else {
                    gauss(rng)
                };
                let magnitude = 0.5 + rng.unit();
                sc.norm(magnitude * s + sigma * noise)
            })
        });
    }
}
