//! Bit-clock recovery: each beacon's true bit period and phase, estimated from its samples.
//!
//! A beacon's clock may be off by a few percent (cheap oscillators, drift, a beacon configured
//! to another period), and a decoder that counts bits from the nominal period adds or drops
//! bits in long runs. [`ClockBank`] keeps a bank of hypotheses (period within `±max_error` of
//! nominal on a 0.1 % grid, phase on a grid finer than a bit) and
//! scores each by how well its bit slots hold samples of one sign: a slot that straddles a
//! transition mixes positive and negative orientation estimates and its sum shrinks, so the
//! score `sum over slots of |sum of the soft estimates in the slot|` is largest for the true
//! clock. [`slots`] then cuts the samples into bits under the chosen clock.

/// Clock-recovery parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClockParams {
    /// Nominal bit period in nanoseconds.
    pub nominal_period_ns: u64,
    /// Largest relative clock error searched (0.05 = 5 %).
    pub max_error: f64,
    /// Number of period hypotheses across `±max_error`.
    pub period_steps: usize,
    /// Number of phase hypotheses per bit.
    pub phase_steps: usize,
}

/// Spacing of the period hypotheses, relative to the nominal period. Over the 0.84 s loop of a
/// 12-bit identifier a 0.1 % period error moves the slots by 0.01 bit, and over 30 s (430 bits)
/// by 0.2 bit at most (half the spacing): well within a slot.
pub const PERIOD_RESOLUTION: f64 = 0.001;

/// Phase hypotheses per bit: 14 (5 ms at 70 ms a bit, half a frame at 100 Hz).
pub const PHASE_STEPS: usize = 14;

impl ClockParams {
    /// Checks a clock range (a fraction, as [`ClockParams::with_range`] takes it, which
    /// clamps): `[0, 0.5)`.
    pub fn check_range(range: f64) -> Result<(), crate::Error> {
        crate::error::check("clock.max_error", range, "[0, 0.5)", |r| {
            (0.0..0.5).contains(&r)
        })
    }

    /// Periods within `±range` (a fraction: 0.05 = 5 %) of `nominal_period_ns`, on the
    /// [`PERIOD_RESOLUTION`] grid.
    pub fn with_range(nominal_period_ns: u64, range: f64) -> ClockParams {
        let range = if range.is_finite() {
            range.clamp(0.0, 0.5)
        } else {
            0.0
        };
        ClockParams {
            nominal_period_ns,
            max_error: range,
            period_steps: 2 * (range / PERIOD_RESOLUTION).round() as usize + 1,
            phase_steps: PHASE_STEPS,
        }
    }
}

/// Default search range, relative to the nominal period: ±6 %. A clock 5 % slow in frequency
/// has a period 5.3 % long, so ±6 % covers clock offsets of ±5 % either way they are
/// stated, with room for the grid. Not chosen from simulator runs: cheap RC oscillators are
/// specified to a few percent, and a wider range costs only hypotheses (121 periods × 14
/// phases per track).
pub const DEFAULT_RANGE: f64 = 0.06;

impl Default for ClockParams {
    /// ±[`DEFAULT_RANGE`] of the default bit period.
    fn default() -> Self {
        ClockParams::with_range(beacon_core::DEFAULT_BIT_PERIOD_NS, DEFAULT_RANGE)
    }
}

/// A clock hypothesis: slot `k` covers `[origin + phase + k period, origin + phase + (k+1) period)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clock {
    /// Bit period in nanoseconds.
    pub period_ns: f64,
    /// Offset of slot 0 from the track's first sample, nanoseconds, in `(-period, 0]`.
    pub phase_ns: f64,
}

impl Clock {
    /// Slot index of a time relative to the track origin.
    pub fn slot_of(&self, dt_ns: f64) -> i64 {
        ((dt_ns - self.phase_ns) / self.period_ns).floor() as i64
    }

    /// End of slot `k` relative to the origin.
    pub fn slot_end(&self, k: i64) -> f64 {
        self.phase_ns + (k + 1) as f64 * self.period_ns
    }
}

/// The hypothesis bank of one track, kept as columns (one entry per hypothesis; hypothesis
/// `i` has period `periods[i / phases]` and phase number `i % phases`) so that the per-sample
/// update, which touches every hypothesis of every track in every frame, is a branch-free
/// loop over as few bytes as it can be.
#[derive(Debug, Clone)]
pub struct ClockBank {
    /// The period of each row of hypotheses (shared by the clones of a bank: every track's
    /// bank has the same).
    periods: std::sync::Arc<[f64]>,
    /// The shortest period: a step shorter than it crosses at most one slot boundary.
    shortest: f64,
    phases: usize,
    /// End of each hypothesis's open slot, relative to the origin.
    end: Vec<f64>,
    /// Sum of the soft estimates in the open slot.
    acc: Vec<f64>,
    /// Sum over closed slots of `|acc|`.
    score: Vec<f64>,
    origin: Option<u64>,
    last_dt: f64,
}

impl ClockBank {
    /// A bank over the hypotheses of `p`.
    pub fn new(p: &ClockParams) -> ClockBank {
        let nominal = p.nominal_period_ns.max(1) as f64;
        let ps = p.period_steps.max(1);
        let qs = p.phase_steps.max(1);
        let periods = (0..ps)
            .map(|i| {
                let rel = if ps == 1 {
                    0.0
                } else {
                    -p.max_error + 2.0 * p.max_error * i as f64 / (ps - 1) as f64
                };
                nominal * (1.0 + rel)
            })
            .collect();
        let periods: std::sync::Arc<[f64]> = periods;
        let mut bank = ClockBank {
            shortest: periods.iter().copied().fold(f64::INFINITY, f64::min),
            periods,
            phases: qs,
            end: vec![0.0; ps * qs],
            acc: vec![0.0; ps * qs],
            score: vec![0.0; ps * qs],
            origin: None,
            last_dt: 0.0,
        };
        bank.reset();
        bank
    }

    /// Forgets every sample (keeps the hypotheses, allocates nothing).
    pub fn reset(&mut self) {
        for i in 0..self.end.len() {
            self.end[i] = self.clock(i).slot_end(0);
        }
        self.acc.fill(0.0);
        self.score.fill(0.0);
        self.origin = None;
        self.last_dt = 0.0;
    }

    /// Heap bytes of the hypotheses (the shared periods in equal shares).
    pub fn heap_bytes(&self) -> usize {
        let periods = self.periods.len() / std::sync::Arc::strong_count(&self.periods);
        (periods + self.end.len() + self.acc.len() + self.score.len()) * std::mem::size_of::<f64>()
    }

    /// Writes the per-hypothesis state to `out` and frees it here ([`crate::checkpoint`]).
    pub(crate) fn pack(&mut self, out: &mut Vec<u8>) {
        for v in [&mut self.end, &mut self.acc, &mut self.score] {
            crate::bytes::put_f64s(out, v);
            *v = Vec::new();
        }
    }

    /// Reads back what [`ClockBank::pack`] wrote.
    pub(crate) fn unpack(&mut self, r: &mut crate::bytes::Reader<'_>) -> Result<(), crate::Error> {
        let n = self.periods.len() * self.phases;
        for v in [&mut self.end, &mut self.acc, &mut self.score] {
            v.resize(n, 0.0);
            r.f64s(v)?;
        }
        Ok(())
    }

    /// Time of the first sample (the origin of all slot indices).
    pub fn origin(&self) -> Option<u64> {
        self.origin
    }

    /// Adds one soft estimate in `[-1, 1]` (positive for symbol `1`).
    pub fn push(&mut self, t_ns: u64, s: f64) {
        let origin = *self.origin.get_or_insert(t_ns);
        let dt = t_ns.saturating_sub(origin) as f64;
        let step = dt - self.last_dt;
        self.last_dt = dt;
        let qs = self.phases;
        let shortest = self.shortest;
        let rows = self
            .end
            .chunks_exact_mut(qs)
            .zip(self.acc.chunks_exact_mut(qs))
            .zip(self.score.chunks_exact_mut(qs))
            .zip(self.periods.iter());
        if (0.0..shortest).contains(&step) {
            // The sample is in the open slot or the next one, for every hypothesis.
            // Arithmetic with `c` in {0, 1} instead of branches, so the loop vectorises;
            // the results are those of the branches (adding 0, or `0 * acc + s`).
            for (((end, acc), score), &p) in rows {
                for ((e, a), sc) in end.iter_mut().zip(acc.iter_mut()).zip(score.iter_mut()) {
                    let c = f64::from(u8::from(dt >= *e));
                    *sc += c * a.abs();
                    *a = *a - c * *a + s;
                    *e += c * p;
                }
            }
        } else {
            // A gap (erased slots carry nothing) or a step back in time.
            for (((end, acc), score), &p) in rows {
                for (j, ((e, a), sc)) in end
                    .iter_mut()
                    .zip(acc.iter_mut())
                    .zip(score.iter_mut())
                    .enumerate()
                {
                    if dt < *e - p || dt >= *e {
                        let clock = Clock {
                            period_ns: p,
                            phase_ns: -p * j as f64 / qs as f64,
                        };
                        *sc += a.abs();
                        *a = 0.0;
                        *e = clock.slot_end(clock.slot_of(dt));
                    }
                    *a += s;
                }
            }
        }
    }

    /// The clock of hypothesis `i` (`i < len()`).
    pub fn clock(&self, i: usize) -> Clock {
        let period = self.periods[i / self.phases];
        Clock {
            period_ns: period,
            phase_ns: -period * (i % self.phases) as f64 / self.phases as f64,
        }
    }

    /// Score of hypothesis `i` (closed slots plus the open one).
    pub fn score(&self, i: usize) -> f64 {
        self.score[i] + self.acc[i].abs()
    }

    /// The hypothesis with the best score so far (ties go to the one nearest the nominal
    /// period).
    pub fn best_index(&self) -> usize {
        let qs = self.phases;
        let nominal = self.periods[self.periods.len() / 2];
        let (mut best, mut best_off) = (0, (self.periods[0] - nominal).abs());
        let mut best_score = f64::NEG_INFINITY;
        let rows = self.score.chunks_exact(qs).zip(self.acc.chunks_exact(qs));
        for (r, ((score, acc), &p)) in rows.zip(self.periods.iter()).enumerate() {
            let off = (p - nominal).abs();
            for (j, (sc, a)) in score.iter().zip(acc).enumerate() {
                let s = sc + a.abs();
                if s > best_score + 1e-9 || ((s - best_score).abs() <= 1e-9 && off < best_off) {
                    (best, best_off, best_score) = (r * qs + j, off, s);
                }
            }
        }
        best
    }

    /// The best clock so far ([`ClockBank::best_index`]).
    pub fn best(&self) -> Clock {
        self.clock(self.best_index())
    }
}

/// One reconstructed bit slot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BitSlot {
    /// Slot index relative to the track origin.
    pub index: i64,
    /// Mean soft estimate of the samples in the slot (0 for an erased slot).
    pub soft: f64,
    /// Number of samples.
    pub samples: u32,
    /// Mean magnitude of the samples: `|soft| / abs` is 1 when all samples agree in sign.
    pub abs: f64,
    /// Time of the first sample after the slot (when the bit became known).
    pub t_ns: u64,
}

/// Most erased slots emitted for one gap between samples, so that a track resumed after a
/// long gap (or a clock jump) costs bounded work: 255 slots are 17.9 s at 70 ms a bit. Slot
/// indices stay exact beyond it; only the erased slots in between are not listed.
pub const MAX_ERASED_SLOTS: i64 = 255;

impl BitSlot {
    /// Hard bit.
    pub fn bit(&self) -> bool {
        self.soft > 0.0
    }
}

/// Incremental slot cutter: feed samples in time order, get each slot once it is complete.
#[derive(Debug, Clone, Copy)]
pub struct SlotCutter {
    clock: Clock,
    origin: u64,
    open: Option<(i64, f64, u32)>,
    abs: f64,
}

impl SlotCutter {
    /// A cutter for `clock` with slot indices relative to `origin`.
    pub fn new(clock: Clock, origin: u64) -> SlotCutter {
        SlotCutter {
            clock,
            origin,
            open: None,
            abs: 0.0,
        }
    }

    /// The clock.
    pub fn clock(&self) -> &Clock {
        &self.clock
    }

    /// Adds a sample; every slot completed by it (the open one, then erased slots for a gap,
    /// at most [`MAX_ERASED_SLOTS`]) goes to `emit`.
    pub fn push(&mut self, t_ns: u64, s: f64, mut emit: impl FnMut(BitSlot)) {
        let k = self.clock.slot_of(t_ns.saturating_sub(self.origin) as f64);
        match self.open {
            Some((ck, acc, n)) if ck == k => {
                self.open = Some((ck, acc + s, n + 1));
                self.abs += s.abs();
            }
            Some((ck, acc, n)) => {
                let nf = f64::from(n);
                emit(BitSlot {
                    index: ck,
                    soft: acc / nf,
                    samples: n,
                    abs: self.abs / nf,
                    t_ns,
                });
                for e in ck + 1..k.min(ck + 1 + MAX_ERASED_SLOTS) {
                    emit(BitSlot {
                        index: e,
                        soft: 0.0,
                        samples: 0,
                        abs: 0.0,
                        t_ns,
                    });
                }
                self.open = Some((k, s, 1));
                self.abs = s.abs();
            }
            None => {
                self.open = Some((k, s, 1));
                self.abs = s.abs();
            }
        }
    }

    /// The open (incomplete) slot: index, mean soft value and sample count.
    pub fn open(&self) -> Option<(i64, f64, u32)> {
        self.open.map(|(k, acc, n)| (k, acc / f64::from(n), n))
    }
}

/// Cuts time-ordered samples `(t_ns, soft)` into complete slots under `clock`. A slot is
/// complete once a later sample exists; slots without samples between two others are erased
/// (`samples == 0`, `soft == 0`; at most [`MAX_ERASED_SLOTS`] for one gap), and slot indices
/// stay aligned with the beacon's bits. Each slot goes to `emit`, in order.
pub fn slots<'a>(
    samples: impl IntoIterator<Item = &'a (u64, f64)>,
    origin: u64,
    clock: &Clock,
    mut emit: impl FnMut(BitSlot),
) {
    let mut cut = SlotCutter::new(*clock, origin);
    for &(t, s) in samples {
        cut.push(t, s, &mut emit);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use beacon_core::{symbol_at, Id, LineCode};

    fn samples(id: &Id, code: LineCode, frames: u64, frame_ns: u64) -> Vec<(u64, f64)> {
        (0..frames)
            .map(|i| {
                let t = i * frame_ns;
                (
                    t,
                    if symbol_at(id, &code, t).bit() {
                        0.6
                    } else {
                        -0.6
                    },
                )
            })
            .collect()
    }

    fn bits_of(slots: &[BitSlot]) -> String {
        slots
            .iter()
            .map(|s| if s.bit() { '1' } else { '0' })
            .collect()
    }

    #[test]
    fn recovers_clock_errors_across_the_default_five_percent_range() {
        let id = Id::parse("000100110010").unwrap();
        for rel in [-0.05, -0.03, -0.005, 0.0, 0.005, 0.03, 0.0526] {
            let code = LineCode {
                bit_period_ns: (70e6 * (1.0 + rel)) as u64,
                phase_ns: 23_000_000,
            };
            let s = samples(&id, code, 3000, 10_000_000); // 30 s, ~430 bits
            let mut bank = ClockBank::new(&ClockParams::default());
            for &(t, v) in &s {
                bank.push(t, v);
            }
            let clock = bank.best();
            assert!(
                (clock.period_ns / 70e6 - 1.0 - rel).abs() < 0.0011,
                "{rel}: {clock:?}"
            );
            let mut out = Vec::new();
            slots(&s, 0, &clock, |sl| out.push(sl));
            let bits = bits_of(&out);
            // Every full loop after the first partial slot is the id, rotated: no bit added or lost.
            let expect: String = (0..bits.len())
                .map(|i| {
                    let k = code.bit_index_at(&id, s[0].0 + (i as f64 * clock.period_ns) as u64);
                    if id.bit(k) {
                        '1'
                    } else {
                        '0'
                    }
                })
                .collect();
            let wrong = bits
                .chars()
                .zip(expect.chars())
                .skip(1)
                .filter(|(a, b)| a != b)
                .count();
            assert!(
                wrong <= 2,
                "{rel}: {wrong} wrong of {}\n{bits}\n{expect}",
                bits.len()
            );
            assert!((bits.len() as f64 - 3000.0 / 7.0 / (1.0 + rel)).abs() < 3.0);
        }
    }

    #[test]
    fn gaps_become_erased_slots() {
        let clock = Clock {
            period_ns: 70e6,
            phase_ns: 0.0,
        };
        let s = [
            (0, 1.0),
            (10_000_000, 1.0),
            (300_000_000, -1.0),
            (310_000_000, -1.0),
            (420_000_000, 1.0),
        ];
        let mut out = Vec::new();
        slots(&s, 0, &clock, |sl| out.push(sl));
        let idx: Vec<i64> = out.iter().map(|s| s.index).collect();
        assert_eq!(idx, vec![0, 1, 2, 3, 4, 5]);
        assert_eq!(out[1].samples, 0);
        assert_eq!(out[4].samples, 2);
        assert!(!out[4].bit());
        assert_eq!(out[4].t_ns, 420_000_000);
    }
}
