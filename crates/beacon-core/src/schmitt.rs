//! The paper's signal reconstruction: a sliding-window sum of bit estimates through a Schmitt
//! trigger, with repetitions appended from the known bit period.
//!
//! One orientation estimate per frame goes in ([`SchmittDecoder::push`], `true` when
//! `theta > 0`); a sliding window sums the last `window` estimates; once the window is full,
//! the trigger switches to `1` when the sum exceeds `k2` and to `0` when it falls below `k1`.
//! Each change of state appends one bit stamped with the frame time of the change; while the
//! state holds, another copy of the same bit is appended each time the time since the change
//! passes `(n + 1/2)` bit periods, `n` being the copies appended so far. The first decisive
//! state counts as a change. This is exactly the rule of the OpenCV reference implementation.
//!
//! [`SchmittDecoder::push_soft`] accepts fractional estimates in `[0, 1]` (the window sums them
//! the same way) for decoders that weight each frame by its confidence.

use core::fmt;

/// Longest supported window.
pub const MAX_WINDOW: usize = 32;

/// Most repetitions appended by one call, so that a caller that resumes a track after a huge
/// gap gets a bounded amount of work (255 copies are 17.9 s at 70 ms a bit).
pub const MAX_REPEATS_PER_PUSH: u32 = 255;

/// Parameters of the reconstruction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SchmittParams {
    /// Number of most recent estimates summed (1 to [`MAX_WINDOW`]); paper: 7.
    pub window: usize,
    /// Lower threshold: switch to `0` when the sum falls below it; paper: 2.
    pub k1: f32,
    /// Upper threshold: switch to `1` when the sum exceeds it; paper: 4.
    pub k2: f32,
    /// Bit period in nanoseconds used for repetitions; paper: 70 ms.
    pub bit_period_ns: u64,
}

impl Default for SchmittParams {
    fn default() -> Self {
        SchmittParams {
            window: 7,
            k1: 2.0,
            k2: 4.0,
            bit_period_ns: crate::DEFAULT_BIT_PERIOD_NS,
        }
    }
}

/// Invalid reconstruction parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SchmittError {
    /// Window outside `1..=MAX_WINDOW`.
    BadWindow {
        /// Requested window.
        window: usize,
    },
    /// Thresholds not finite, or `k1 > k2`.
    BadThresholds {
        /// Lower threshold.
        k1: f32,
        /// Upper threshold.
        k2: f32,
    },
    /// A zero bit period.
    ZeroBitPeriod,
}

impl fmt::Display for SchmittError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            SchmittError::BadWindow { window } => {
                write!(f, "window {window} is outside 1..={MAX_WINDOW}")
            }
            SchmittError::BadThresholds { k1, k2 } => {
                write!(
                    f,
                    "thresholds k1 = {k1}, k2 = {k2}: need finite values with k1 <= k2"
                )
            }
            SchmittError::ZeroBitPeriod => write!(f, "bit period must be positive"),
        }
    }
}

impl core::error::Error for SchmittError {}

/// One reconstructed bit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BitEvent {
    /// The bit value.
    pub bit: bool,
    /// Time of the frame at which the bit was appended.
    pub t_ns: u64,
    /// `true` for a state change, `false` for a repetition appended from the bit period.
    pub change: bool,
}

/// Fixed-size sliding-window Schmitt-trigger state machine (one per track).
#[derive(Debug, Clone)]
pub struct SchmittDecoder {
    params: SchmittParams,
    ring: [f32; MAX_WINDOW],
    head: usize,
    filled: usize,
    state: Option<bool>,
    t_change: u64,
    copies: u64,
}

impl SchmittDecoder {
    /// A decoder with validated parameters.
    pub fn new(params: SchmittParams) -> Result<SchmittDecoder, SchmittError> {
        if params.window == 0 || params.window > MAX_WINDOW {
            return Err(SchmittError::BadWindow {
                window: params.window,
            });
        }
        if !params.k1.is_finite() || !params.k2.is_finite() || params.k1 > params.k2 {
            return Err(SchmittError::BadThresholds {
                k1: params.k1,
                k2: params.k2,
            });
        }
        if params.bit_period_ns == 0 {
            return Err(SchmittError::ZeroBitPeriod);
        }
        Ok(SchmittDecoder {
            params,
            ring: [0.0; MAX_WINDOW],
            head: 0,
            filled: 0,
            state: None,
            t_change: 0,
            copies: 0,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &SchmittParams {
        &self.params
    }

    /// Current trigger state (`None` until the first decisive window).
    pub fn state(&self) -> Option<bool> {
        self.state
    }

    /// Sum of the estimates currently in the window.
    pub fn window_sum(&self) -> f32 {
        self.ring[..self.filled].iter().sum()
    }

    /// Whether the window holds `window` estimates.
    pub fn window_full(&self) -> bool {
        self.filled == self.params.window
    }

    /// Forgets all estimates and the state.
    pub fn reset(&mut self) {
        self.head = 0;
        self.filled = 0;
        self.state = None;
        self.copies = 0;
    }

    /// Feeds one hard estimate (`true` for `theta > 0`) taken at `t_ns`; every appended bit is
    /// passed to `emit`, oldest first.
    pub fn push(&mut self, t_ns: u64, estimate: bool, emit: impl FnMut(BitEvent)) {
        self.push_soft(t_ns, if estimate { 1.0 } else { 0.0 }, emit);
    }

    /// Feeds one soft estimate in `[0, 1]` (clamped; NaN counts as `0.5`).
    pub fn push_soft(&mut self, t_ns: u64, estimate: f32, mut emit: impl FnMut(BitEvent)) {
        let v = if estimate.is_nan() {
            0.5
        } else {
            estimate.clamp(0.0, 1.0)
        };
        let w = self.params.window;
        self.ring[self.head] = v;
        self.head = (self.head + 1) % w;
        if self.filled < w {
            self.filled += 1;
        }
        if self.filled < w {
            return;
        }
        let sum = self.window_sum();
        let new = if sum > self.params.k2 {
            Some(true)
        } else if sum < self.params.k1 {
            Some(false)
        } else {
            self.state
        };
        if new != self.state {
            self.state = new;
            self.t_change = t_ns;
            self.copies = 1;
            if let Some(bit) = new {
                emit(BitEvent {
                    bit,
                    t_ns,
                    change: true,
                });
            }
        } else if let Some(bit) = self.state {
            self.repeat_until(t_ns, bit, &mut emit);
        }
    }

    /// Appends the repetitions due by `t_ns` without a new estimate: copy `n` is due once
    /// `t - t_change >= (n + 1/2) * period`, i.e. `2 (t - t_change) >= (2n + 1) * period`.
    fn repeat_until(&mut self, t_ns: u64, bit: bool, emit: &mut impl FnMut(BitEvent)) {
        let since = t_ns.saturating_sub(self.t_change);
        let p = u128::from(self.params.bit_period_ns);
        let mut n = 0;
        while n < MAX_REPEATS_PER_PUSH
            && 2 * u128::from(since) >= (2 * u128::from(self.copies) + 1) * p
        {
            self.copies += 1;
            n += 1;
            emit(BitEvent {
                bit,
                t_ns,
                change: false,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{symbol_at, Id, LineCode};

    const FRAME: u64 = 10_000_000;

    /// Feeds `n` frames (100 Hz) of the line code of `id`, with `wrong(i)` flipping estimates
    /// and `skip(i)` dropping frames, and returns the appended bits as a byte string.
    fn run(
        id: &Id,
        code: LineCode,
        n: u64,
        wrong: impl Fn(u64) -> bool,
        skip: impl Fn(u64) -> bool,
        out: &mut [u8; 512],
    ) -> usize {
        let mut d = SchmittDecoder::new(SchmittParams::default()).unwrap();
        let mut len = 0;
        for i in (0..n).filter(|&i| !skip(i)) {
            let t = i * FRAME;
            let est = symbol_at(id, &code, t).bit() ^ wrong(i);
            d.push(t, est, |e| {
                if len < out.len() {
                    out[len] = if e.bit { b'1' } else { b'0' };
                    len += 1;
                }
            });
        }
        len
    }

    fn contains_loops(bits: &[u8], id: &Id, loops: usize) -> bool {
        let mut buf = [0u8; 16];
        let s = id.as_str(&mut buf).as_bytes();
        let n = s.len();
        // Some rotation of the id, repeated `loops` times, appears in the bit string.
        (0..n).any(|k| {
            bits.windows(n * loops)
                .any(|w| w.iter().enumerate().all(|(i, &b)| b == s[(i + k) % n]))
        })
    }

    #[test]
    fn clean_signal_decodes_every_bit() {
        let id = Id::parse("000100110010").unwrap();
        let mut out = [0u8; 512];
        // 10 loops = 8.4 s = 840 frames.
        let len = run(
            &id,
            LineCode::default(),
            840,
            |_| false,
            |_| false,
            &mut out,
        );
        assert!(
            contains_loops(&out[..len], &id, 9),
            "{:?}",
            core::str::from_utf8(&out[..len])
        );
        // Roughly one bit per 70 ms, minus the start-up of the window.
        assert!((115..=121).contains(&len), "len {len}");
    }

    #[test]
    fn isolated_wrong_estimates_are_filtered() {
        // One wrong estimate in 29 frames (about one per four bits) is absorbed by the window.
        let id = Id::parse("000100110010").unwrap();
        let mut out = [0u8; 512];
        let len = run(
            &id,
            LineCode::default(),
            840,
            |i| i % 29 == 5,
            |_| false,
            &mut out,
        );
        assert!(
            contains_loops(&out[..len], &id, 9),
            "{:?}",
            core::str::from_utf8(&out[..len])
        );
    }

    #[test]
    fn missed_frames_are_bridged_by_repetitions() {
        let id = Id::parse("000100110010").unwrap();
        let mut out = [0u8; 512];
        let len = run(
            &id,
            LineCode::default(),
            840,
            |_| false,
            |i| i % 10 == 3,
            &mut out,
        );
        assert!(contains_loops(&out[..len], &id, 8));
    }

    #[test]
    fn one_percent_clock_error_gains_bits_in_long_runs() {
        // With the beacon 1% slow, runs of equal bits last longer than the decoder's period
        // predicts; over short ids the decoder stays aligned for several loops.
        let id = Id::parse("000101010100").unwrap();
        let slow = LineCode {
            bit_period_ns: 70_700_000,
            phase_ns: 0,
        };
        let mut out = [0u8; 512];
        let len = run(&id, slow, 840, |_| false, |_| false, &mut out);
        assert!(contains_loops(&out[..len], &id, 5));
        // A 1% faster clock: still decodes loops.
        let fast = LineCode {
            bit_period_ns: 69_300_000,
            phase_ns: 0,
        };
        let len = run(&id, fast, 840, |_| false, |_| false, &mut out);
        assert!(contains_loops(&out[..len], &id, 5));
    }

    #[test]
    fn state_changes_follow_the_thresholds() {
        let mut d = SchmittDecoder::new(SchmittParams::default()).unwrap();
        let mut bits = [None::<BitEvent>; 8];
        let mut n = 0;
        let mut push = |d: &mut SchmittDecoder, t: u64, e: bool| {
            d.push(t, e, |ev| {
                bits[n] = Some(ev);
                n += 1;
            })
        };
        // Six ones: window not yet full, nothing decided.
        for i in 0..6 {
            push(&mut d, i * FRAME, true);
        }
        assert_eq!(d.state(), None);
        push(&mut d, 6 * FRAME, true); // sum 7 > 4
        assert_eq!(d.state(), Some(true));
        // Three zeros: sum 4, not below 2: stays 1.
        for i in 7..10 {
            push(&mut d, i * FRAME, false);
        }
        assert_eq!(d.state(), Some(true));
        for i in 10..12 {
            push(&mut d, i * FRAME, false);
        }
        assert_eq!(d.state(), Some(true)); // frames 5..=11: sum 2, not below 2
        push(&mut d, 12 * FRAME, false);
        assert_eq!(d.state(), Some(false)); // sum 1 < 2
        let _ = n;
        assert_eq!(
            bits[0],
            Some(BitEvent {
                bit: true,
                t_ns: 6 * FRAME,
                change: true
            })
        );
        assert_eq!(
            bits[1],
            Some(BitEvent {
                bit: false,
                t_ns: 12 * FRAME,
                change: true
            })
        );
        assert_eq!(bits[2], None);
    }

    #[test]
    fn repetitions_after_half_periods() {
        let mut d = SchmittDecoder::new(SchmittParams::default()).unwrap();
        let mut times = [0u64; 8];
        let mut n = 0;
        for i in 0..30u64 {
            d.push(i * FRAME, true, |e| {
                times[n] = e.t_ns;
                n += 1;
            });
        }
        // Change at frame 6 (60 ms); copies at +105 ms (frame 17), +175 ms (frame 24).
        assert_eq!(&times[..n], &[60_000_000, 170_000_000, 240_000_000]);
    }

    #[test]
    fn bad_params_are_rejected() {
        let p = SchmittParams {
            window: 0,
            ..Default::default()
        };
        assert_eq!(
            SchmittDecoder::new(p).unwrap_err(),
            SchmittError::BadWindow { window: 0 }
        );
        let p = SchmittParams {
            window: 33,
            ..Default::default()
        };
        assert!(SchmittDecoder::new(p).is_err());
        let p = SchmittParams {
            k1: 5.0,
            k2: 4.0,
            ..Default::default()
        };
        assert!(matches!(
            SchmittDecoder::new(p),
            Err(SchmittError::BadThresholds { .. })
        ));
        let p = SchmittParams {
            bit_period_ns: 0,
            ..Default::default()
        };
        assert_eq!(
            SchmittDecoder::new(p).unwrap_err(),
            SchmittError::ZeroBitPeriod
        );
    }

    #[test]
    fn huge_gaps_do_not_overflow() {
        let p = SchmittParams {
            window: 1,
            k1: 0.5,
            k2: 0.5,
            ..Default::default()
        };
        let mut d = SchmittDecoder::new(p).unwrap();
        let mut count = 0u32;
        d.push(0, true, |_| count += 1);
        d.push(10 * 70_000_000, true, |_| count += 1);
        // 700 ms = ten bit periods: the change at 0 plus copies at 105, 175, ..., 665 ms.
        assert_eq!(count, 10);
        d.push(u64::MAX, false, |_| count += 1);
        assert_eq!(count, 11);
        // A gap of centuries appends at most MAX_REPEATS_PER_PUSH copies.
        d.push(0, true, |_| count += 1);
        d.push(u64::MAX, true, |_| count += 1);
        assert_eq!(count, 12 + MAX_REPEATS_PER_PUSH);
    }
}
