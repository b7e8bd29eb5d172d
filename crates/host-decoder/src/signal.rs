//! Signal reconstruction of one track: from the orientation estimate of each detection to
//! bits and identification evidence; the naming rule that turns them into recognitions and
//! an identification is [`crate::naming`]'s.
//!
//! The tracker hands each track's detections to its [`TrackSignal`] with
//! [`TrackSignal::push`]; the signal turns them into bits (the paper's sliding-window
//! Schmitt trigger, or per-beacon clock recovery and bit slots), scores the bits against the
//! identifiers (the paper's exact match, or the open-set posterior of [`IdModel`]) and records
//! each recognition. Everything the tracks of one decoder share (parameters, the listed
//! identifiers, the hypothesis tables) lives once in a [`SignalSetup`].
//!
//! Bits are causal: each bit is appended once, final, stamped with the time of the frame at
//! which it was decided, from that frame and earlier ones only (the report's
//! `decision_latency_ns` is therefore 0). A clock-recovery track that later settles on a
//! better clock does not rewrite its bits; [`TrackSignal::finish`] re-cuts the whole track
//! under the final clock into separate offline bits. The identification evidence, on the
//! other hand, is re-mapped onto the new clock at each clock change, so that no evidence is
//! lost.

use std::sync::Arc;

use beacon_core::{Id, SchmittDecoder, SchmittParams};

use crate::clock::{BitSlot, Clock, ClockBank, ClockParams, SlotCutter};
use crate::detect::Detection;
use crate::identify::{Decision, Evidence, IdModel, IdParams};
use crate::naming::{
    exact_identification, exact_naming, likelihood_identification, recognition_due,
};
pub use crate::naming::{Identification, Leader, Recognition, SignalEvent};
use crate::report::{Candidate as ReportCandidate, Recognition as ReportRecognition, TrackReport};
use crate::shared::SharedVec;
use crate::Error;

/// Signal-reconstruction and identification parameters of a decoder.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SignalParams {
    /// Soft bit estimates (signed anisotropy) instead of the sign of theta.
    pub soft_bits: bool,
    /// Per-beacon bit clock recovery instead of the Schmitt trigger's repetitions.
    pub clock_recovery: bool,
    /// No bits invented where the beacon was not seen: the Schmitt trigger restarts after a
    /// gap of more than half a bit, and a clock slot without samples gives no bit (without
    /// the guard it repeats the previous bit).
    pub track_end_guard: bool,
    /// Open-set likelihood identification instead of the exact match.
    pub likelihood_id: bool,
    /// The Schmitt trigger (window, k1, k2) and the nominal bit period.
    pub schmitt: SchmittParams,
    /// Clock recovery (its nominal period is the Schmitt trigger's).
    pub clock: ClockParams,
    /// Likelihood identification.
    pub id: IdParams,
}

impl SignalParams {
    /// Checks the ranges of the bit period, the clock range and the identification
    /// parameters.
    pub fn validate(&self) -> Result<(), Error> {
        crate::error::check(
            "schmitt.bit_period_ns",
            self.schmitt.bit_period_ns as f64,
            "(0, 1e10)",
            |ns| ns > 0.0 && ns < 1e10,
        )?;
        ClockParams::check_range(self.clock.max_error)?;
        self.id.validate()
    }
}

/// What the signals of one decoder's tracks share: the parameters, the listed identifiers,
/// the identification model and a validated Schmitt decoder to copy. Built once, handed to
/// every track as an [`Arc`].
#[derive(Debug)]
pub struct SignalSetup {
    params: SignalParams,
    ids: Vec<Id>,
    schmitt: SchmittDecoder,
    /// A fresh clock bank to copy (its clones share the hypotheses' periods).
    bank: ClockBank,
    model: Option<IdModel>,
}

impl SignalSetup {
    /// Validates `params` for the listed identifiers `ids`. With likelihood identification an
    /// empty list means that every admissible identifier may be named; with the exact match
    /// it means that nothing is.
    pub fn new(mut params: SignalParams, ids: &[Id]) -> Result<Arc<SignalSetup>, Error> {
        let schmitt = SchmittDecoder::new(params.schmitt).map_err(|e| Error::Config {
            reason: e.to_string(),
        })?;
        params.clock.nominal_period_ns = params.schmitt.bit_period_ns;
        params.validate()?;
        let model = if params.likelihood_id {
            Some(IdModel::new(ids, params.id)?)
        } else {
            None
        };
        Ok(Arc::new(SignalSetup {
            params,
            ids: ids.to_vec(),
            schmitt,
            bank: ClockBank::new(&params.clock),
            model,
        }))
    }

    /// The parameters.
    pub fn params(&self) -> &SignalParams {
        &self.params
    }

    /// The listed identifiers.
    pub fn ids(&self) -> &[Id] {
        &self.ids
    }

    /// The identification model (likelihood identification).
    pub fn model(&self) -> Option<&IdModel> {
        self.model.as_ref()
    }

    /// The longest time between the frame a bit is stamped with and the last frame it was
    /// decided from: 0, since every bit is final when appended.
    pub fn decision_latency_ns(&self) -> u64 {
        0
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
/// last `1 / gain` values; until that many have come, the plain mean of all of them (so that a
/// young track's scale does not rest on its first value alone).
#[derive(Debug, Clone, Copy, PartialEq)]
struct MeanMagnitude {
    /// Weight of each new value.
    gain: f64,
    value: f64,
    count: u32,
}

impl MeanMagnitude {
    fn new(gain: f64) -> MeanMagnitude {
        MeanMagnitude {
            gain,
            value: 0.0,
            count: 0,
        }
    }

    fn update(&mut self, a: f64) {
        if !a.is_finite() {
            return;
        }
        self.count = self.count.saturating_add(1);
        let g = self.gain.max(1.0 / f64::from(self.count));
        self.value += g * (a - self.value);
    }

    fn reset(&mut self) {
        self.value = 0.0;
        self.count = 0;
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
        samples: SharedVec<(u64, f64)>,
        cutter: Option<SlotCutter>,
        /// The bank hypothesis whose clock the cutter uses.
        cutter_hyp: usize,
        /// Completed slots under the current clock (the evidence is re-mapped from them).
        slots: SharedVec<BitSlot>,
        /// End of the last slot that gave a bit, relative to the origin (ns).
        emitted_until: f64,
    },
}

/// The signal of one track: its bit decoder, bits, recognitions and identification.
#[derive(Debug, Clone)]
pub struct TrackSignal {
    setup: Arc<SignalSetup>,
    estimates: SharedVec<f64>,
    bits: SharedVec<u8>,
    bit_t_ns: SharedVec<u64>,
    offline: Option<(Vec<u8>, Vec<u64>)>,
    recognitions: SharedVec<Recognition>,
    recog_times: SharedVec<u64>,
    since_recog: usize,
    last_t_ns: Option<u64>,
    decoder: BitDecoder,
    evidence: Option<Evidence>,
    decision: Option<Decision>,
    unconfigured_since: Option<u64>,
    scale: MeanMagnitude,
    /// Bits given to the evidence in Schmitt mode (their slot index).
    schmitt_bits: i64,
    leader: Option<Leader>,
    event: Option<SignalEvent>,
}

impl TrackSignal {
    /// An empty signal (allocates its buffers once; [`TrackSignal::reset`] keeps them).
    pub fn new(setup: &Arc<SignalSetup>) -> TrackSignal {
        let p = setup.params;
        let (decoder, scale) = if p.clock_recovery {
            (
                BitDecoder::Clock {
                    bank: setup.bank.clone(),
                    samples: SharedVec::reserved(),
                    cutter: None,
                    cutter_hyp: 0,
                    slots: SharedVec::reserved(),
                    emitted_until: f64::NEG_INFINITY,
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
            estimates: SharedVec::reserved(),
            bits: SharedVec::reserved(),
            bit_t_ns: SharedVec::reserved(),
            offline: None,
            recognitions: SharedVec::with_capacity(32),
            recog_times: SharedVec::with_capacity(32),
            since_recog: usize::MAX / 2,
            last_t_ns: None,
            decoder,
            // Clock slots carry soft values (mean anisotropy); the Schmitt path gives hard bits.
            evidence: setup.model.as_ref().map(|m| {
                if p.clock_recovery && p.soft_bits {
                    m.soft_evidence()
                } else {
                    m.evidence()
                }
            }),
            decision: None,
            unconfigured_since: None,
            scale,
            schmitt_bits: 0,
            leader: None,
            event: None,
        }
    }

    /// Forgets the per-frame history but the last `keep` detections (the estimates and the
    /// clock path's samples), keeping bits, recognitions, the clock and the identification
    /// state: for a long track whose report is not kept, so that its memory stays bounded. A
    /// later clock switch recuts only the samples kept.
    pub fn forget_history(&mut self, keep: usize) {
        let excess = self.estimates.len().saturating_sub(keep);
        self.estimates.drain_front(excess);
        if let BitDecoder::Clock { samples, .. } = &mut self.decoder {
            let excess = samples.len().saturating_sub(keep);
            samples.drain_front(excess);
        }
    }

    /// Forgets everything, keeping every buffer.
    pub fn reset(&mut self) {
        self.estimates.clear();
        self.bits.clear();
        self.bit_t_ns.clear();
        if let Some((b, t)) = self.offline.as_mut() {
            b.clear();
            t.clear();
        }
        self.offline = None;
        self.recognitions.clear();
        self.recog_times.clear();
        self.since_recog = usize::MAX / 2;
        self.last_t_ns = None;
        match &mut self.decoder {
            BitDecoder::Clock {
                bank,
                samples,
                cutter,
                cutter_hyp,
                slots,
                emitted_until,
            } => {
                bank.reset();
                samples.clear();
                *cutter = None;
                *cutter_hyp = 0;
                slots.clear();
                *emitted_until = f64::NEG_INFINITY;
            }
            BitDecoder::Schmitt { dec } => dec.reset(),
        }
        if let Some(ev) = self.evidence.as_mut() {
            ev.reset();
        }
        self.decision = None;
        self.unconfigured_since = None;
        self.scale.reset();
        self.schmitt_bits = 0;
        self.leader = None;
        self.event = None;
    }

    /// Heap bytes a clone of this signal holds: the clock hypotheses, the evidence, and the
    /// per-detection and per-bit history (estimates, samples, slots, bits, their times,
    /// recognitions), with shared segments counted in equal shares
    /// ([`SharedVec::fair_bytes`]).
    pub fn heap_bytes(&self) -> usize {
        use std::mem::size_of;
        let clock = match &self.decoder {
            BitDecoder::Clock {
                bank,
                samples,
                slots,
                ..
            } => bank.heap_bytes() + samples.fair_bytes() + slots.fair_bytes(),
            BitDecoder::Schmitt { .. } => 0,
        };
        let offline = self
            .offline
            .as_ref()
            .map_or(0, |(b, t)| b.len() + t.len() * size_of::<u64>());
        self.estimates.fair_bytes()
            + clock
            + offline
            + self.evidence.as_ref().map_or(0, Evidence::heap_bytes)
            + self.bits.fair_bytes()
            + self.bit_t_ns.fair_bytes()
            + self.recognitions.fair_bytes()
            + self.recog_times.fair_bytes()
    }

    /// Writes the clock hypotheses, the evidence and the open segments of the history to
    /// `out` and frees them here ([`crate::checkpoint`]); the sealed segments stay shared.
    pub(crate) fn pack(&mut self, out: &mut Vec<u8>) {
        use crate::bytes::{put_f64, put_u64};
        if let BitDecoder::Clock {
            bank,
            samples,
            slots,
            ..
        } = &mut self.decoder
        {
            bank.pack(out);
            samples.pack_open(out, |&(t, s), o| {
                put_u64(o, t);
                put_f64(o, s);
            });
            slots.pack_open(out, |sl, o| {
                put_u64(o, sl.index as u64);
                put_f64(o, sl.soft);
                put_u64(o, u64::from(sl.samples));
                put_f64(o, sl.abs);
                put_u64(o, sl.t_ns);
            });
        }
        if let Some(ev) = self.evidence.as_mut() {
            ev.pack(out);
        }
        self.estimates.pack_open(out, |&e, o| put_f64(o, e));
        self.bits.pack_open(out, |&b, o| o.push(b));
        self.bit_t_ns.pack_open(out, |&t, o| put_u64(o, t));
    }

    /// Reads back what [`TrackSignal::pack`] wrote.
    pub(crate) fn unpack(&mut self, r: &mut crate::bytes::Reader<'_>) -> Result<(), Error> {
        if let BitDecoder::Clock {
            bank,
            samples,
            slots,
            ..
        } = &mut self.decoder
        {
            bank.unpack(r)?;
            samples.unpack_open(r, 16, |r| Ok((r.u64()?, r.f64()?)))?;
            slots.unpack_open(r, 40, |r| {
                let index = r.u64()? as i64;
                let soft = r.f64()?;
                let samples = r.u64()?;
                let samples = u32::try_from(samples)
                    .map_err(|_| r.error(format!("a slot of {samples} samples")))?;
                Ok(BitSlot {
                    index,
                    soft,
                    samples,
                    abs: r.f64()?,
                    t_ns: r.u64()?,
                })
            })?;
        }
        if let Some(ev) = self.evidence.as_mut() {
            ev.unpack(r)?;
        }
        self.estimates.unpack_open(r, 8, |r| r.f64())?;
        self.bits.unpack_open(r, 1, |r| r.u8())?;
        self.bit_t_ns.unpack_open(r, 8, |r| r.u64())?;
        Ok(())
    }

    /// The listed identifiers that indices in this signal refer to.
    pub fn ids(&self) -> &[Id] {
        &self.setup.ids
    }

    /// Bit estimate per detection, oldest first: theta (paper) or the soft value.
    pub fn estimates(&self) -> &SharedVec<f64> {
        &self.estimates
    }

    /// Bits as `0`/`1` bytes, oldest first, as the live decoder decided them.
    pub fn bits(&self) -> &SharedVec<u8> {
        &self.bits
    }

    /// Time of the frame at which each bit was decided.
    pub fn bit_t_ns(&self) -> &SharedVec<u64> {
        &self.bit_t_ns
    }

    /// The whole track re-cut under its final clock (after [`TrackSignal::finish`], clock
    /// recovery only): bits and the time each became known.
    pub fn bits_offline(&self) -> Option<(&[u8], &[u64])> {
        self.offline.as_ref().map(|(b, t)| (&b[..], &t[..]))
    }

    /// Every recognition, oldest first.
    pub fn recognitions(&self) -> &SharedVec<Recognition> {
        &self.recognitions
    }

    /// Times of the recognitions, oldest first.
    pub fn recognition_times(&self) -> &SharedVec<u64> {
        &self.recog_times
    }

    /// The leading identifier at the last bit, identified or not (a best guess, for
    /// displays; use [`TrackSignal::identification`] for decisions).
    pub fn leader(&self) -> Option<Leader> {
        self.leader
    }

    /// The posterior after the last bit (likelihood identification).
    pub fn decision(&self) -> Option<&Decision> {
        self.decision.as_ref()
    }

    /// Whether the track shows the unconfigured pattern now (likelihood identification).
    pub fn unconfigured(&self) -> bool {
        self.decision.is_some_and(|d| d.is_unconfigured)
    }

    /// What the last [`TrackSignal::push`] decided, if anything.
    pub fn event(&self) -> Option<SignalEvent> {
        self.event
    }

    /// Natural-log likelihood ratio of `id` against the best alternative explanation of the
    /// track's bits (any other identifier, listed or not, the unconfigured pattern, another
    /// pattern or random bits); see [`IdModel::evidence_for`]. For a localizer with its own
    /// prior over which beacon it should see. `None` without likelihood identification,
    /// for another identifier length, or before every bit of a loop has been seen.
    pub fn evidence_for(&self, id: &Id) -> Option<f64> {
        let model = self.setup.model.as_ref()?;
        model.evidence_for(self.evidence.as_ref()?, id)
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

    /// What the track is identified as now. Likelihood mode: the current posterior (a track
    /// whose evidence faded after a recognition, such as a glint that matched for a while, is
    /// unidentified again). Exact mode: the identifier recognised most often (ties go to the
    /// first in the list).
    pub fn identification(&self) -> Identification {
        if self.setup.params.likelihood_id {
            likelihood_identification(self.decision)
        } else {
            exact_identification(&self.recognitions, &self.setup.ids)
        }
    }

    /// Adds the estimate of a detection at `t_ns` (times increasing) and returns what it
    /// decided (a recognition, or the first time the track is found unconfigured).
    pub fn push(&mut self, t_ns: u64, est: BitEstimate) -> Option<SignalEvent> {
        self.event = None;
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
        self.event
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
            if self.evidence.is_some() {
                // Schmitt bits into the likelihood: hard bits, slot index = bit count.
                let k = self.schmitt_bits;
                self.schmitt_bits += 1;
                if let Some(ev) = self.evidence.as_mut() {
                    ev.push(k, bit, 1.0);
                }
                self.decide(bt);
            }
        }
    }

    fn push_clock(&mut self, t: u64, est: f64) {
        let margin = CLOCK_HYSTERESIS_SAMPLES * self.scale.value;
        let guard = self.setup.params.track_end_guard;
        let BitDecoder::Clock {
            bank,
            samples,
            cutter,
            cutter_hyp,
            slots,
            emitted_until,
        } = &mut self.decoder
        else {
            return;
        };
        bank.push(t, est);
        samples.push((t, est));
        let origin = bank.origin().unwrap_or(t);
        // Switch clocks only when another hypothesis is clearly better, so that a track does
        // not recut its slots every frame between two near-equal hypotheses. The choice is
        // revisited once a bit, when the sample starts a new slot.
        let dt = t.saturating_sub(origin) as f64;
        let mut best = None;
        let switch = match cutter {
            Some(c) if c.open().is_some_and(|(k, _, _)| c.clock().slot_of(dt) != k) => {
                let b = bank.best_index();
                let better = bank.score(b) > bank.score(*cutter_hyp) + margin;
                best = Some(b);
                better
            }
            Some(_) => false,
            None => true,
        };
        let first_new;
        if switch {
            // Re-cut the history under the new clock; the evidence is re-mapped from it below.
            let best = best.unwrap_or_else(|| bank.best_index());
            *cutter_hyp = best;
            let mut c = SlotCutter::new(bank.clock(best), origin);
            slots.clear();
            for &(st, s) in samples.iter() {
                c.push(st, s, |sl| slots.push(sl));
            }
            *cutter = Some(c);
            first_new = 0;
            self.scale.reset();
            if let Some(ev) = self.evidence.as_mut() {
                ev.reset();
            }
        } else {
            first_new = slots.len();
            if let Some(c) = cutter.as_mut() {
                c.push(t, est, |sl| slots.push(sl));
            }
        }
        let clock = match cutter {
            Some(c) => *c.clock(),
            None => return,
        };
        let mut emitted = *emitted_until;
        let n = slots.len();
        for i in first_new..n {
            let sl = match &self.decoder {
                BitDecoder::Clock { slots, .. } => slots[i],
                BitDecoder::Schmitt { .. } => return,
            };
            let live = sl.t_ns == t;
            self.slot_evidence(&sl);
            // A bit is appended once, when its slot completes (or, after a clock change, when
            // the re-cut finds a slot that no bit covers yet); re-cut slots where bits were
            // already given are history.
            let center = clock.slot_end(sl.index) - 0.5 * clock.period_ns;
            if center > emitted {
                let bit = if sl.samples > 0 {
                    Some(sl.bit())
                } else if guard {
                    None
                } else {
                    // Without the guard an erased slot repeats the previous bit.
                    Some(self.bits.last() == Some(&b'1'))
                };
                if let Some(b) = bit {
                    self.append_bit(b, t);
                    emitted = clock.slot_end(sl.index);
                }
            }
            // Only a slot completed by this frame can make a recognition.
            if live && self.evidence.is_some() {
                self.decide(t);
            }
        }
        if let BitDecoder::Clock { emitted_until, .. } = &mut self.decoder {
            *emitted_until = emitted;
        }
    }

    /// Adds a completed clock slot to the evidence (likelihood identification).
    fn slot_evidence(&mut self, sl: &BitSlot) {
        if sl.samples > 0 {
            self.scale.update(sl.soft.abs());
        }
        let scale = self.scale.value;
        let Some(ev) = self.evidence.as_mut() else {
            return;
        };
        // An erased slot carries no evidence. Soft evidence takes the slot's value against the
        // track's typical magnitude; hard evidence the bit, a weak slot counting for less.
        if sl.samples == 0 || scale <= 0.0 {
            return;
        }
        ev.push_soft(sl.index, sl.soft / scale);
    }

    /// Updates the posterior and records a recognition when it names an identifier, at most
    /// once a loop.
    fn decide(&mut self, now: u64) {
        let (Some(model), Some(ev)) = (self.setup.model.as_ref(), self.evidence.as_ref()) else {
            return;
        };
        let Some(d) = model.decide(ev) else {
            return;
        };
        self.decision = Some(d);
        self.leader = d.best.map(|b| Leader {
            id: b.id,
            listed: b.listed,
            confidence: b.confidence,
        });
        if d.is_unconfigured && self.unconfigured_since.is_none() {
            self.unconfigured_since = Some(now);
            self.event = Some(SignalEvent::Unconfigured {
                t_ns: now,
                confidence: d.unconfigured,
            });
        }
        let Some(named) = d.named else {
            return;
        };
        let period = self.setup.params.schmitt.bit_period_ns;
        if recognition_due(self.recognitions.last(), &named.id, now, period) {
            self.record(Recognition {
                t_ns: now,
                id: named.id,
                listed: named.listed,
                confidence: named.confidence,
            });
        }
    }

    fn record(&mut self, r: Recognition) {
        self.recognitions.push(r);
        self.recog_times.push(r.t_ns);
        self.event = Some(SignalEvent::Recognition(r));
    }

    fn append_bit(&mut self, bit: bool, t: u64) {
        self.bits.push(if bit { b'1' } else { b'0' });
        self.bit_t_ns.push(t);
        if self.setup.params.likelihood_id {
            return;
        }
        // The paper's exact match on the most recent bits, at most once a loop.
        self.since_recog = self.since_recog.saturating_add(1);
        if let Some(i) = exact_naming(&self.bits, self.since_recog, &self.setup.ids) {
            let id = self.setup.ids[i];
            self.since_recog = 0;
            self.leader = Some(Leader {
                id,
                listed: Some(i),
                confidence: 1.0,
            });
            self.record(Recognition {
                t_ns: t,
                id,
                listed: Some(i),
                confidence: 1.0,
            });
        }
    }

    /// Ends the track: a clock-recovery track is re-cut under its final clock estimate into
    /// [`TrackSignal::bits_offline`] (its causal bits stay as they were decided).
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
        let clock = bank.best();
        let origin = bank.origin().unwrap_or(0);
        // The track's own slot buffer: a finished track cuts no more live slots.
        slots.clear();
        crate::clock::slots(samples.iter(), origin, &clock, |sl| slots.push(sl));
        let (mut bits, mut times) = self.offline.take().unwrap_or_else(|| {
            (
                Vec::with_capacity(slots.len()),
                Vec::with_capacity(slots.len()),
            )
        });
        bits.clear();
        times.clear();
        let guard = self.setup.params.track_end_guard;
        let mut prev = None;
        for sl in slots.iter() {
            let b = if sl.samples > 0 {
                sl.bit()
            } else if guard {
                continue;
            } else {
                prev.unwrap_or(false)
            };
            prev = Some(b);
            bits.push(if b { b'1' } else { b'0' });
            times.push(sl.t_ns);
        }
        self.offline = Some((bits, times));
    }

    /// Writes the signal's fields of `report`: bits, identification, recognitions, clock. For a
    /// track that is still alive these are its causal bits as decided so far; `bits_offline`
    /// comes only once [`TrackSignal::finish`] has re-cut the whole track.
    pub fn fill_report(&self, report: &mut TrackReport) {
        let ident = self.identification();
        report.bits = String::from_utf8_lossy(&self.bits.to_vec()).into_owned();
        report.bit_t_ns = self.bit_t_ns.to_vec();
        if let Some((b, t)) = &self.offline {
            report.bits_offline = Some(String::from_utf8_lossy(b).into_owned());
            report.bit_t_ns_offline = Some(t.clone());
        }
        report.beacon = ident.id.map(|i| i.to_string());
        report.confidence = ident.confidence;
        report.recognitions_t_ns = self.recog_times.to_vec();
        report.recognitions = self
            .recognitions
            .iter()
            .map(|r| ReportRecognition {
                t_ns: r.t_ns,
                beacon: r.id.to_string(),
                confidence: r.confidence,
            })
            .collect();
        report.unconfigured = self.unconfigured();
        report.best_unlisted = self
            .decision
            .filter(|d| d.named.is_none())
            .and_then(|d| d.best_unlisted)
            .map(|c| ReportCandidate {
                id: c.id.to_string(),
                confidence: c.confidence,
                error_rate: c.error_rate,
                log_evidence: self.evidence_for(&c.id),
            });
        report.bit_period_ns = self.clock().map(|c| c.period_ns);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::DecoderConfig;
    use beacon_core::{symbol_at, unconfigured_symbol_at, LineCode};

    fn id(s: &str) -> Id {
        Id::parse(s).unwrap()
    }

    fn paper_ids() -> Vec<Id> {
        beacon_core::PAPER_IDS.iter().map(|s| id(s)).collect()
    }

    fn robust_signal(ids: &[Id]) -> TrackSignal {
        let setup = SignalSetup::new(DecoderConfig::robust().signal_params(), ids).unwrap();
        TrackSignal::new(&setup)
    }

    /// Feeds `secs` of clean 100 Hz estimates of the symbol `one(t)` shows.
    fn feed(sig: &mut TrackSignal, secs: f64, one: impl Fn(u64) -> bool) {
        for i in 0..(secs * 100.0) as u64 {
            let t = 1_000_000_000 + i * 10_000_000;
            let s = if one(t) { 1.0 } else { -1.0 };
            sig.push(
                t,
                BitEstimate {
                    theta: 0.7 * s,
                    anisotropy: 0.5 * s,
                },
            );
        }
    }

    /// Bits that disagree with `id` at its best rotation, after the first (partial) slot.
    fn wrong_bits(bits: &[u8], id: &Id) -> usize {
        let n = id.len() as usize;
        (0..n)
            .map(|r| {
                bits.iter()
                    .enumerate()
                    .skip(1)
                    .filter(|&(i, &b)| (b == b'1') != id.bit(i + r))
                    .count()
            })
            .min()
            .unwrap()
    }

    /// Issue 12, failure 2: a beacon whose clock is 3 % off (67.9 ms a bit) decodes without
    /// error bits and is named.
    #[test]
    fn a_three_percent_clock_offset_decodes_and_is_named() {
        let ids = paper_ids();
        for period in [67_900_000, 72_100_000] {
            let code = LineCode {
                bit_period_ns: period,
                phase_ns: 17_000_000,
            };
            let mut sig = robust_signal(&ids);
            feed(&mut sig, 8.0, |t| symbol_at(&ids[1], &code, t).bit());
            let expect = 8e9 / period as f64;
            assert!(
                (sig.bits().len() as f64 - expect).abs() <= 2.0,
                "{period}: {} bits, expected {expect:.0}",
                sig.bits().len()
            );
            assert_eq!(sig.bits().len(), sig.bit_t_ns().len());
            let wrong = wrong_bits(&sig.bits().to_vec(), &ids[1]);
            assert_eq!(
                wrong,
                0,
                "{period}: {}",
                String::from_utf8_lossy(&sig.bits().to_vec())
            );
            let ident = sig.identification();
            assert_eq!(ident.id, Some(ids[1]), "{period}: {ident:?}");
            assert!(ident.confidence >= 0.999);
            let first = sig.recognitions().first().expect("no recognition");
            assert_eq!(first.id, ids[1]);
            // Named within about three loops of the first bit (0.85 s a loop).
            assert!(first.t_ns < 1_000_000_000 + 3_000_000_000, "{first:?}");
            let clock = sig.clock().unwrap();
            assert!(
                (clock.period_ns / period as f64 - 1.0).abs() < 0.002,
                "{period}: {clock:?}"
            );
            // Causal bits are stamped in order; the offline re-cut is separate.
            assert!(sig.bit_t_ns().to_vec().windows(2).all(|w| w[0] <= w[1]));
            sig.finish();
            let (off, off_t) = sig.bits_offline().unwrap();
            assert_eq!(off.len(), off_t.len());
            assert_eq!(wrong_bits(off, &ids[1]), 0);
        }
    }

    /// Issue 12, failure 1 through the whole signal path: an unlisted beacon one bit from a
    /// listed one is not named, and the report gives it as the best unlisted identifier.
    #[test]
    fn an_unlisted_neighbour_is_reported_as_best_unlisted() {
        let ids = paper_ids();
        let unlisted = id("000100110011");
        let code = LineCode {
            bit_period_ns: 70_000_000,
            phase_ns: 5_000_000,
        };
        let mut sig = robust_signal(&ids);
        feed(&mut sig, 8.0, |t| symbol_at(&unlisted, &code, t).bit());
        assert_eq!(wrong_bits(&sig.bits().to_vec(), &unlisted), 0);
        assert!(sig.recognitions().is_empty(), "{:?}", sig.recognitions());
        assert_eq!(sig.identification().id, None);
        let mut rep = TrackReport::default();
        sig.fill_report(&mut rep);
        assert_eq!(rep.beacon, None);
        assert!(!rep.unconfigured);
        let best = rep.best_unlisted.unwrap();
        assert!(id(&best.id).same_beacon(&unlisted), "{best:?}");
        assert!(best.log_evidence.unwrap() > 10.0, "{best:?}");
        // Without a list it is named for what it is.
        let mut open = robust_signal(&[]);
        feed(&mut open, 8.0, |t| symbol_at(&unlisted, &code, t).bit());
        let named = open.identification().id.unwrap();
        assert!(named.same_beacon(&unlisted));
    }

    /// A beacon with no identifier (PLAN.md decision 4) is reported unconfigured, never as an
    /// identifier, with or without a list.
    #[test]
    fn the_unconfigured_pattern_is_reported_unconfigured() {
        let code = LineCode {
            bit_period_ns: 70_000_000,
            phase_ns: 0,
        };
        for ids in [paper_ids(), Vec::new()] {
            let mut sig = robust_signal(&ids);
            feed(&mut sig, 5.0, |t| unconfigured_symbol_at(&code, t).bit());
            assert!(sig.unconfigured());
            assert!(sig.recognitions().is_empty());
            let mut rep = TrackReport::default();
            sig.fill_report(&mut rep);
            assert!(rep.unconfigured && rep.beacon.is_none(), "{rep:?}");
        }
    }

    /// With the track-end guard, a detection gap gives no bits: only slots the beacon was seen
    /// in are decided.
    #[test]
    fn no_bits_are_invented_across_a_gap() {
        let ids = paper_ids();
        let code = LineCode {
            bit_period_ns: 70_000_000,
            phase_ns: 0,
        };
        let mut sig = robust_signal(&ids);
        let gap = 3_000_000_000..4_000_000_000u64;
        for i in 0..600u64 {
            let t = 1_000_000_000 + i * 10_000_000;
            if gap.contains(&t) {
                continue;
            }
            let s = if symbol_at(&ids[0], &code, t).bit() {
                1.0
            } else {
                -1.0
            };
            sig.push(
                t,
                BitEstimate {
                    theta: 0.7 * s,
                    anisotropy: 0.5 * s,
                },
            );
        }
        // 5 s seen of 6: about 71 bits, not 86.
        let n = sig.bits().len();
        assert!((69..=74).contains(&n), "{n} bits");
        assert!(sig.bit_t_ns().iter().all(|t| !gap.contains(t)));
        assert_eq!(sig.identification().id, Some(ids[0]));
    }
}
