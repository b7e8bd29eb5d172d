//! Signal reconstruction and identification of one track: from the orientation estimate of
//! each detection to bits, recognitions and an identification.
//!
//! The tracker hands each track's detections to its [`TrackSignal`] with
//! [`TrackSignal::push`]; the signal turns them into bits (the paper's sliding-window
//! Schmitt trigger, or per-beacon clock recovery and bit slots), scores the bits against the
//! known identifiers (the paper's exact match, or the likelihood scorer) and records each
//! recognition. Everything that the tracks of one decoder share (parameters, known
//! identifiers) lives once in a [`SignalSetup`].

use std::sync::Arc;

use beacon_core::{Id, SchmittDecoder, SchmittParams};

use crate::clock::{BitSlot, Clock, ClockBank, ClockParams, SlotCutter};
use crate::detect::Detection;
use crate::identify::{exact_match, IdParams, IdScorer};
use crate::report::TrackReport;
use crate::Error;

/// Signal-reconstruction and identification parameters of a decoder.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SignalParams {
    /// Soft bit estimates (signed anisotropy) instead of the sign of theta.
    pub soft_bits: bool,
    /// Per-beacon bit clock recovery instead of the Schmitt trigger's repetitions.
    pub clock_recovery: bool,
    /// No bits bridged over detection gaps.
    pub track_end_guard: bool,
    /// Likelihood identification instead of the exact match.
    pub likelihood_id: bool,
    /// The Schmitt trigger (window, k1, k2) and the nominal bit period.
    pub schmitt: SchmittParams,
    /// Clock recovery (its nominal period is the Schmitt trigger's).
    pub clock: ClockParams,
    /// Likelihood identification.
    pub id: IdParams,
}

/// What the signals of one decoder's tracks share: the parameters, the known identifiers and
/// a validated Schmitt decoder to copy. Built once, handed to every track as an [`Arc`].
#[derive(Debug)]
pub struct SignalSetup {
    params: SignalParams,
    ids: Vec<Id>,
    schmitt: SchmittDecoder,
}

impl SignalSetup {
    /// Validates `params` for the known identifiers `ids`.
    pub fn new(mut params: SignalParams, ids: &[Id]) -> Result<Arc<SignalSetup>, Error> {
        let schmitt = SchmittDecoder::new(params.schmitt).map_err(|e| Error::Config {
            reason: e.to_string(),
        })?;
        params.clock.nominal_period_ns = params.schmitt.bit_period_ns;
        Ok(Arc::new(SignalSetup {
            params,
            ids: ids.to_vec(),
            schmitt,
        }))
    }

    /// The parameters.
    pub fn params(&self) -> &SignalParams {
        &self.params
    }

    /// The known identifiers.
    pub fn ids(&self) -> &[Id] {
        &self.ids
    }
}

/// What one detection tells about the symbol shown: its orientation and the signed
/// anisotropy (positive for symbol `1`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BitEstimate {
    /// Orientation of the blob, radians (positive for symbol `1`).
    pub theta: f64,
    /// Signed anisotropy in `[-1, 1]` (the soft estimate).
    pub anisotropy: f64,
}

impl From<&Detection> for BitEstimate {
    fn from(d: &Detection) -> BitEstimate {
        BitEstimate {
            theta: d.theta,
            anisotropy: d.anisotropy,
        }
    }
}

/// Running mean magnitude of a track's estimates: the scale that maps a faint far blob's
/// estimates and a bright near one's to the same range. An exponential average over about the
/// last `1 / gain` values.
#[derive(Debug, Clone, Copy, PartialEq)]
struct MeanMagnitude {
    /// Weight of each new value.
    gain: f64,
    value: f64,
}

impl MeanMagnitude {
    fn new(gain: f64) -> MeanMagnitude {
        MeanMagnitude { gain, value: 0.0 }
    }

    fn update(&mut self, a: f64) {
        self.value = if self.value == 0.0 {
            a
        } else {
            (1.0 - self.gain) * self.value + self.gain * a
        };
    }

    fn reset(&mut self) {
        self.value = 0.0;
    }
}

/// Gain of the Schmitt path's scale, per detection (about the last 50 frames: half a second
/// at 100 Hz, several bits).
const SCHMITT_SCALE_GAIN: f64 = 0.02;
/// Gain of the clock path's scale, per bit slot (about the last 20 bits).
const SLOT_SCALE_GAIN: f64 = 0.05;

/// Score margin a clock hypothesis needs to replace the current one, in samples of the
/// track's typical magnitude.
const CLOCK_HYSTERESIS_SAMPLES: f64 = 3.0;

#[derive(Debug, Clone)]
enum BitDecoder {
    Schmitt {
        dec: SchmittDecoder,
    },
    Clock {
        bank: ClockBank,
        samples: Vec<(u64, f64)>,
        cutter: Option<SlotCutter>,
        slots: Vec<BitSlot>,
    },
}

/// The leading known identifier of a track and its posterior: a score, not an
/// identification (see [`TrackSignal::identification`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leader {
    /// Index into the known identifiers.
    pub id: usize,
    /// Its posterior (1 for the paper's exact match).
    pub confidence: f64,
}

/// What a track is identified as now.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Identification {
    /// Index into the known identifiers, when the identification criterion is met.
    pub id: Option<usize>,
    /// Confidence of the leading identifier (also when it is not identified).
    pub confidence: f64,
}

const BUF_RESERVE: usize = 2048;

/// The signal of one track: its bit decoder, bits, recognitions and identification.
#[derive(Debug, Clone)]
pub struct TrackSignal {
    setup: Arc<SignalSetup>,
    estimates: Vec<f64>,
    bits: Vec<u8>,
    bit_t_ns: Vec<u64>,
    recognitions: Vec<u64>,
    recog_ids: Vec<usize>,
    since_recog: usize,
    last_t_ns: Option<u64>,
    decoder: BitDecoder,
    scorer: Option<IdScorer>,
    scale: MeanMagnitude,
    scored: usize,
    leader: Option<Leader>,
}

impl TrackSignal {
    /// An empty signal (allocates its buffers once; [`TrackSignal::reset`] keeps them).
    pub fn new(setup: &Arc<SignalSetup>) -> TrackSignal {
        let p = setup.params;
        let (decoder, scale) = if p.clock_recovery {
            (
                BitDecoder::Clock {
                    bank: ClockBank::new(&p.clock),
                    samples: Vec::with_capacity(BUF_RESERVE),
                    cutter: None,
                    slots: Vec::with_capacity(BUF_RESERVE / 4),
                },
                MeanMagnitude::new(SLOT_SCALE_GAIN),
            )
        } else {
            (
                BitDecoder::Schmitt {
                    dec: setup.schmitt.clone(),
                },
                MeanMagnitude::new(SCHMITT_SCALE_GAIN),
            )
        };
        TrackSignal {
            setup: Arc::clone(setup),
            estimates: Vec::with_capacity(BUF_RESERVE),
            bits: Vec::with_capacity(BUF_RESERVE / 4),
            bit_t_ns: Vec::with_capacity(BUF_RESERVE / 4),
            recognitions: Vec::with_capacity(32),
            recog_ids: Vec::with_capacity(32),
            since_recog: usize::MAX / 2,
            last_t_ns: None,
            decoder,
            scorer: (p.likelihood_id && !setup.ids.is_empty())
                .then(|| IdScorer::new(&setup.ids, p.id)),
            scale,
            scored: 0,
            leader: None,
        }
    }

    /// Forgets the per-frame history but the last `keep` detections (the estimates and the
    /// clock path's samples), keeping bits, recognitions, the clock and the identification
    /// state: for a long track whose report is not kept, so that its memory stays bounded. A
    /// later clock switch recuts only the samples kept.
    pub fn forget_history(&mut self, keep: usize) {
        let excess = self.estimates.len().saturating_sub(keep);
        self.estimates.drain(..excess);
        if let BitDecoder::Clock { samples, .. } = &mut self.decoder {
            let excess = samples.len().saturating_sub(keep);
            samples.drain(..excess);
        }
    }

    /// Forgets everything, keeping every buffer.
    pub fn reset(&mut self) {
        self.estimates.clear();
        self.bits.clear();
        self.bit_t_ns.clear();
        self.recognitions.clear();
        self.recog_ids.clear();
        self.since_recog = usize::MAX / 2;
        self.last_t_ns = None;
        match &mut self.decoder {
            BitDecoder::Clock {
                bank,
                samples,
                cutter,
                slots,
            } => {
                bank.reset();
                samples.clear();
                *cutter = None;
                slots.clear();
            }
            BitDecoder::Schmitt { dec } => dec.reset(),
        }
        if let Some(sc) = self.scorer.as_mut() {
            sc.reset();
        }
        self.scale.reset();
        self.scored = 0;
        self.leader = None;
    }

    /// The known identifiers that indices in this signal refer to.
    pub fn ids(&self) -> &[Id] {
        &self.setup.ids
    }

    /// Bit estimate per detection, oldest first: theta (paper) or the soft value.
    pub fn estimates(&self) -> &[f64] {
        &self.estimates
    }

    /// Bits as `0`/`1` bytes, oldest first.
    pub fn bits(&self) -> &[u8] {
        &self.bits
    }

    /// Time each bit was appended.
    pub fn bit_t_ns(&self) -> &[u64] {
        &self.bit_t_ns
    }

    /// Times at which a full identifier was recognised.
    pub fn recognitions(&self) -> &[u64] {
        &self.recognitions
    }

    /// The leading known identifier at the last bit, identified or not (a best guess, for
    /// displays; use [`TrackSignal::identification`] for decisions).
    pub fn leader(&self) -> Option<Leader> {
        self.leader
    }

    /// The recovered bit clock (clock-recovery mode).
    pub fn clock(&self) -> Option<Clock> {
        match &self.decoder {
            BitDecoder::Clock { bank, samples, .. } if !samples.is_empty() => Some(bank.best()),
            _ => None,
        }
    }

    /// The Schmitt decoder's window sum and state (Schmitt mode).
    pub fn schmitt_state(&self) -> Option<(f32, Option<bool>)> {
        match &self.decoder {
            BitDecoder::Schmitt { dec } => Some((dec.window_sum(), dec.state())),
            BitDecoder::Clock { .. } => None,
        }
    }

    /// What the track is identified as now. Likelihood mode: the scorer's current decision
    /// (a track whose evidence faded after a recognition, such as a glint that matched for a
    /// while, is unidentified again). Exact mode: the identifier recognised most often (ties
    /// go to the first in the known list).
    pub fn identification(&self) -> Identification {
        if self.setup.params.likelihood_id {
            match self.scorer.as_ref().and_then(|s| s.decision()) {
                Some(d) => Identification {
                    id: d.identified.then_some(d.id),
                    confidence: d.confidence,
                },
                None => Identification::default(),
            }
        } else {
            let mut best: Option<(usize, usize)> = None;
            for i in 0..self.setup.ids.len() {
                let c = self.recog_ids.iter().filter(|&&r| r == i).count();
                if c > 0 && best.is_none_or(|(_, bc)| c > bc) {
                    best = Some((i, c));
                }
            }
            match best {
                Some((i, _)) => Identification {
                    id: Some(i),
                    confidence: 1.0,
                },
                None => Identification::default(),
            }
        }
    }

    /// Adds the estimate of a detection at `t_ns` (times increasing).
    pub fn push(&mut self, t_ns: u64, est: BitEstimate) {
        let p = self.setup.params;
        let gap_ns = self.last_t_ns.map(|l| t_ns.saturating_sub(l));
        self.last_t_ns = Some(t_ns);
        let soft = if p.soft_bits {
            est.anisotropy
        } else if est.theta > 0.0 {
            1.0
        } else {
            -1.0
        };
        self.estimates
            .push(if p.soft_bits { soft } else { est.theta });
        match self.decoder {
            BitDecoder::Schmitt { .. } => self.push_schmitt(t_ns, gap_ns, soft, est.theta),
            BitDecoder::Clock { .. } => self.push_clock(t_ns, soft),
        }
    }

    fn push_schmitt(&mut self, t: u64, gap_ns: Option<u64>, soft: f64, theta: f64) {
        let p = self.setup.params;
        if p.soft_bits {
            self.scale.update(soft.abs());
        }
        let scale = self.scale.value;
        let BitDecoder::Schmitt { dec } = &mut self.decoder else {
            return;
        };
        let half_bit = p.schmitt.bit_period_ns / 2;
        if p.track_end_guard && gap_ns.is_some_and(|g| g > half_bit) {
            // Do not bridge a gap with repetitions: restart the window.
            dec.reset();
        }
        let mut new_bits: [(bool, u64); 8] = [(false, 0); 8];
        let mut n = 0usize;
        let mut overflow: Vec<(bool, u64)> = Vec::new();
        let mut sink = |e: beacon_core::BitEvent| {
            if n < new_bits.len() {
                new_bits[n] = (e.bit, e.t_ns);
            } else {
                overflow.push((e.bit, e.t_ns));
            }
            n += 1;
        };
        if p.soft_bits {
            // The window sums estimates in [0, 1]: map the anisotropy relative to the track's
            // typical magnitude, so the paper's thresholds keep their meaning for a faint far
            // blob as for a bright near one.
            let v = 0.5 + 0.5 * (soft / scale.max(1e-6)).clamp(-1.0, 1.0);
            dec.push_soft(t, v as f32, &mut sink);
        } else {
            dec.push(t, theta > 0.0, &mut sink);
        }
        let all = new_bits.iter().take(n.min(8)).copied().chain(overflow);
        for (bit, bt) in all {
            self.append_bit(bit, bt);
        }
    }

    fn push_clock(&mut self, t: u64, est: f64) {
        let likelihood = self.setup.params.likelihood_id;
        let margin = CLOCK_HYSTERESIS_SAMPLES * self.scale.value;
        let BitDecoder::Clock {
            bank,
            samples,
            cutter,
            slots,
        } = &mut self.decoder
        else {
            return;
        };
        bank.push(t, est);
        samples.push((t, est));
        let origin = bank.origin().unwrap_or(t);
        // Switch clocks only when another hypothesis is clearly better, so that a track does
        // not recut its bits every frame between two near-equal hypotheses. The choice is
        // revisited once a bit, when the sample starts a new slot.
        let dt = t.saturating_sub(origin) as f64;
        let mut best = None;
        let switch = match cutter {
            Some(c) if c.open().is_some_and(|(k, _, _)| c.clock().slot_of(dt) != k) => {
                let b = bank.best();
                let better = bank.score_of(&b) > bank.score_of(c.clock()) + margin;
                best = Some(b);
                better
            }
            Some(_) => false,
            None => true,
        };
        if switch {
            let best = best.unwrap_or_else(|| bank.best());
            let mut c = SlotCutter::new(best, origin);
            slots.clear();
            for &(st, s) in samples.iter() {
                c.push(st, s, |sl| slots.push(sl));
            }
            *cutter = Some(c);
            self.scored = 0;
            if let Some(sc) = self.scorer.as_mut() {
                sc.reset();
            }
            if !likelihood {
                // Exact matching runs on the bit list itself: rebuild it too.
                self.bits.clear();
                self.bit_t_ns.clear();
            }
        } else if let Some(c) = cutter.as_mut() {
            c.push(t, est, |sl| slots.push(sl));
        }
        while let BitDecoder::Clock { slots, .. } = &self.decoder {
            let Some(&sl) = slots.get(self.scored) else {
                break;
            };
            self.scored += 1;
            self.score_slot(&sl, t);
        }
    }

    fn score_slot(&mut self, sl: &BitSlot, now: u64) {
        if sl.samples > 0 {
            self.scale.update(sl.soft.abs());
        }
        if self.setup.params.likelihood_id {
            let scale = self.scale.value;
            let w = if sl.samples == 0 || scale <= 0.0 {
                0.0
            } else {
                (sl.soft.abs() / scale).min(1.0)
            };
            if let Some(sc) = self.scorer.as_mut() {
                sc.push(sl.index, sl.soft, w);
                let n = f64::from(sl.samples);
                sc.push_consistency(sl.soft * n, sl.abs * n);
            }
            // Slots rescored after a clock change are history: only a slot completed by this
            // frame can make a recognition.
            if sl.t_ns == now {
                self.likelihood_recognition(now);
            }
        } else {
            let bit = held_bit(sl, self.bits.last().map(|&b| b == b'1'));
            self.append_bit(bit, sl.t_ns);
        }
    }

    /// Records a recognition when the scorer identifies the track, at most once a loop.
    fn likelihood_recognition(&mut self, now: u64) {
        let Some(d) = self.scorer.as_ref().and_then(|s| s.decision()) else {
            return;
        };
        self.leader = Some(Leader {
            id: d.id,
            confidence: d.confidence,
        });
        let period = self.setup.params.schmitt.bit_period_ns;
        let loop_ns = period.saturating_mul(u64::from(self.setup.ids[d.id].len()));
        let due = self
            .recognitions
            .last()
            .is_none_or(|&last| now >= last + loop_ns - period / 2);
        if d.identified && due {
            self.recognitions.push(now);
            self.recog_ids.push(d.id);
        }
    }

    fn append_bit(&mut self, bit: bool, t: u64) {
        self.bits.push(if bit { b'1' } else { b'0' });
        self.bit_t_ns.push(t);
        if self.setup.params.likelihood_id {
            // Schmitt bits into the likelihood scorer: hard bits, slot index = bit count.
            let k = self.bits.len() as i64 - 1;
            if let Some(sc) = self.scorer.as_mut() {
                sc.push(k, if bit { 1.0 } else { -1.0 }, 1.0);
            }
            self.likelihood_recognition(t);
            return;
        }
        self.since_recog = self.since_recog.saturating_add(1);
        let n = self.bits.len();
        let recent = &self.bits[n - self.since_recog.min(n)..];
        if let Some(i) = exact_match(recent, &self.setup.ids) {
            self.recognitions.push(t);
            self.recog_ids.push(i);
            self.since_recog = 0;
            self.leader = Some(Leader {
                id: i,
                confidence: 1.0,
            });
        }
    }

    /// Ends the track: a clock-recovery track's bits are recut with the final clock estimate.
    pub fn finish(&mut self) {
        let BitDecoder::Clock {
            bank,
            samples,
            slots,
            ..
        } = &mut self.decoder
        else {
            return;
        };
        if samples.is_empty() {
            return;
        }
        // The track's own slot buffer: a finished track cuts no more live slots.
        recut(bank, samples, slots, &mut self.bits, &mut self.bit_t_ns);
    }

    /// Writes the report fields as [`TrackSignal::finish`] would leave them, without changing
    /// the signal or copying its buffers: the report of a track that is still alive.
    pub fn fill_report_finished(&self, report: &mut TrackReport) {
        self.fill_report(report);
        let BitDecoder::Clock { bank, samples, .. } = &self.decoder else {
            return;
        };
        if samples.is_empty() {
            return;
        }
        let mut bits = Vec::new();
        recut(
            bank,
            samples,
            &mut Vec::new(),
            &mut bits,
            &mut report.bit_t_ns,
        );
        report.bits = String::from_utf8_lossy(&bits).into_owned();
    }

    /// Writes the signal's fields of `report`: bits, identification, recognitions, clock.
    pub fn fill_report(&self, report: &mut TrackReport) {
        let ident = self.identification();
        report.bits = String::from_utf8_lossy(&self.bits).into_owned();
        report.bit_t_ns.clone_from(&self.bit_t_ns);
        report.beacon = ident.id.map(|i| self.setup.ids[i].to_string());
        report.recognitions_t_ns.clone_from(&self.recognitions);
        report.confidence = ident.confidence;
        report.bit_period_ns = self.clock().map(|c| c.period_ns);
    }
}

/// Cuts a clock-recovery track's samples into slots (in `slots`) with the bank's best clock and
/// writes the bits and their times.
fn recut(
    bank: &ClockBank,
    samples: &[(u64, f64)],
    slots: &mut Vec<BitSlot>,
    bits: &mut Vec<u8>,
    bit_t_ns: &mut Vec<u64>,
) {
    let clock = bank.best();
    let origin = bank.origin().unwrap_or(0);
    crate::clock::slots(samples, origin, &clock, slots);
    bits.clear();
    bit_t_ns.clear();
    let mut prev = None;
    for sl in slots.iter() {
        let b = held_bit(sl, prev);
        prev = Some(b);
        bits.push(if b { b'1' } else { b'0' });
        bit_t_ns.push(sl.t_ns);
    }
}

/// The bit of a slot: its sign, or for an erased slot the previous bit held (`0` at the
/// start).
fn held_bit(sl: &BitSlot, prev: Option<bool>) -> bool {
    if sl.samples == 0 {
        prev.unwrap_or(false)
    } else {
        sl.bit()
    }
}
