//! LED group drivers: 16 GPIO lines, or two chained 74HC595 shift registers on SPI, and an
//! optional PWM dimmer.
//!
//! # Assumed hardware
//!
//! Each of the 16 groups is 3 LEDs of 940 nm in series with one resistor, switched on its low
//! side by one channel of a Darlington sink array:
//!
//! - GPIO variant: two ULN2803A (8 channels each, 500 mA a channel) whose inputs are the 16
//!   GPIOs. A line driven high lights its group.
//! - Shift-register variant: two 74HC595 in a chain (SER of the second fed from QH' of the
//!   first) driving the same two ULN2803A. The first byte shifted out ends up in the far
//!   register: groups 8..=15 (QA = group 8); the near register holds groups 0..=7 (QA = group
//!   0). RCLK is the latch pin; OE (active low) may carry the dimming PWM.
//!
//! For brightness, a PWM line switches either the LED supply through a high-side P-MOSFET
//! (GPIO variant, [`PwmDimmer::active_high`]) or the 74HC595s' OE pin
//! ([`PwmDimmer::active_low`]). Use a PWM frequency well above the camera's frame rate
//! (tens of kHz) so exposures see the average.

use embedded_hal::digital::{Error as _, OutputPin};
use embedded_hal::pwm::{Error as _, SetDutyCycle};
use embedded_hal::spi::{Error as _, SpiBus};

use crate::Error;

/// Shows a 16-bit group mask (bit `4*r + c`).
pub trait LedDriver {
    /// Lights exactly the groups whose bits are set.
    fn show(&mut self, mask: u16) -> Result<(), Error>;
}

/// 16 output pins, index = group (bit `4*r + c`), high = lit. Only pins whose state changes
/// are written.
#[derive(Debug)]
pub struct PinDriver<P> {
    pins: [P; 16],
    shown: Option<u16>,
}

impl<P: OutputPin> PinDriver<P> {
    /// Takes the 16 pins in group order; nothing is written until the first [`show`](LedDriver::show).
    pub fn new(pins: [P; 16]) -> Self {
        PinDriver { pins, shown: None }
    }

    /// Gives the pins back.
    pub fn release(self) -> [P; 16] {
        self.pins
    }
}

impl<P: OutputPin> LedDriver for PinDriver<P> {
    fn show(&mut self, mask: u16) -> Result<(), Error> {
        let changed = self.shown.map_or(u16::MAX, |s| s ^ mask);
        // Dark groups first, so that two patterns are never lit together for an instant.
        for on in [false, true] {
            for (g, pin) in self.pins.iter_mut().enumerate() {
                let bit = 1u16 << g;
                if changed & bit == 0 || (mask & bit != 0) != on {
                    continue;
                }
                let r = if on { pin.set_high() } else { pin.set_low() };
                if let Err(e) = r {
                    // What is lit is now unknown: rewrite everything next time.
                    self.shown = None;
                    return Err(Error::Pin {
                        group: g as u8,
                        kind: e.kind(),
                    });
                }
            }
        }
        self.shown = Some(mask);
        Ok(())
    }
}

/// Two chained 74HC595 on an SPI bus (MSB first) with a latch (RCLK) pin.
#[derive(Debug)]
pub struct ShiftRegisterDriver<S, L> {
    spi: S,
    latch: L,
}

impl<S: SpiBus<u8>, L: OutputPin> ShiftRegisterDriver<S, L> {
    /// Takes the bus and the latch pin (set low here, so the first rising edge latches).
    pub fn new(spi: S, mut latch: L) -> Result<Self, Error> {
        latch
            .set_low()
            .map_err(|e| Error::Latch { kind: e.kind() })?;
        Ok(ShiftRegisterDriver { spi, latch })
    }

    /// Gives the bus and pin back.
    pub fn release(self) -> (S, L) {
        (self.spi, self.latch)
    }
}

impl<S: SpiBus<u8>, L: OutputPin> LedDriver for ShiftRegisterDriver<S, L> {
    fn show(&mut self, mask: u16) -> Result<(), Error> {
        let spi = |e: S::Error| Error::Spi { kind: e.kind() };
        let latch = |e: L::Error| Error::Latch { kind: e.kind() };
        self.spi.write(&mask.to_be_bytes()).map_err(spi)?;
        // The latch must not rise before the last bit is out of the SPI FIFO.
        self.spi.flush().map_err(spi)?;
        self.latch.set_high().map_err(latch)?;
        self.latch.set_low().map_err(latch)
    }
}

/// The PWM compare value for `percent` brightness (values above 100 count as 100) on a counter
/// that counts `0..=top`, for hardware whose output is high while the counter is below the
/// compare value (the RP2040's PWM). Full brightness is `top + 1`: the output never drops,
/// not even for one count per period, which a compare of `top` would do. `top` must be below
/// `u16::MAX` for that value to exist; with `top == u16::MAX` 100 % saturates at `u16::MAX`.
pub fn pwm_compare(percent: u8, top: u16) -> u16 {
    let counts = u32::from(top) + 1;
    let c = counts * u32::from(percent.min(100)) / 100;
    u16::try_from(c).unwrap_or(u16::MAX)
}

/// Brightness through the duty cycle of one PWM output, for HALs whose
/// `max_duty_cycle()` is steady on. (embassy-rp 0.10's is `TOP`, one count short of that: the
/// RP2040 board sets its compare register with [`pwm_compare`] instead.)
#[derive(Debug)]
pub struct PwmDimmer<P> {
    pwm: P,
    active_low: bool,
}

impl<P: SetDutyCycle> PwmDimmer<P> {
    /// The PWM line enables the LEDs while high (high-side switch on the LED supply).
    pub fn active_high(pwm: P) -> Self {
        PwmDimmer {
            pwm,
            active_low: false,
        }
    }

    /// The PWM line enables the LEDs while low (74HC595 OE).
    pub fn active_low(pwm: P) -> Self {
        PwmDimmer {
            pwm,
            active_low: true,
        }
    }

    /// Sets the brightness in percent (values above 100 count as 100).
    pub fn set(&mut self, percent: u8) -> Result<(), Error> {
        let p = percent.min(100);
        let duty = if self.active_low { 100 - p } else { p };
        self.pwm
            .set_duty_cycle_percent(duty)
            .map_err(|e| Error::Pwm { kind: e.kind() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use beacon_core::Symbol;
    use embedded_hal_mock::eh1::digital::{Mock as PinMock, State, Transaction as PinTx};
    use embedded_hal_mock::eh1::pwm::{Mock as PwmMock, Transaction as PwmTx};
    use embedded_hal_mock::eh1::spi::{Mock as SpiMock, Transaction as SpiTx};
    use embedded_hal_mock::eh1::MockError;
    use std::vec::Vec;

    fn pins(expect: impl Fn(usize) -> Vec<PinTx>) -> [PinMock; 16] {
        core::array::from_fn(|g| PinMock::new(&expect(g)))
    }

    #[test]
    fn pins_show_both_symbols_and_write_only_changes() {
        let one = Symbol::One.mask();
        let zero = Symbol::Zero.mask();
        let mut expected: [Vec<PinTx>; 16] = core::array::from_fn(|_| Vec::new());
        for (g, e) in expected.iter_mut().enumerate() {
            let bit = 1u16 << g;
            // First show writes every pin.
            e.push(PinTx::set(if one & bit != 0 {
                State::High
            } else {
                State::Low
            }));
            // Switching to zero touches only the groups that differ.
            if (one ^ zero) & bit != 0 {
                e.push(PinTx::set(if zero & bit != 0 {
                    State::High
                } else {
                    State::Low
                }));
            }
        }
        let mut d = PinDriver::new(pins(|g| expected[g].clone()));
        d.show(one).unwrap();
        d.show(zero).unwrap();
        d.show(zero).unwrap();
        for mut p in d.release() {
            p.done();
        }
    }

    #[test]
    fn pins_turn_groups_off_before_on() {
        // Group 0 on -> group 1 on: group 0 must go low before group 1 goes high.
        let order = std::rc::Rc::new(std::cell::RefCell::new(Vec::new()));
        struct Logged(usize, std::rc::Rc<std::cell::RefCell<Vec<(usize, bool)>>>);
        impl embedded_hal::digital::ErrorType for Logged {
            type Error = core::convert::Infallible;
        }
        impl OutputPin for Logged {
            fn set_low(&mut self) -> Result<(), Self::Error> {
                self.1.borrow_mut().push((self.0, false));
                Ok(())
            }
            fn set_high(&mut self) -> Result<(), Self::Error> {
                self.1.borrow_mut().push((self.0, true));
                Ok(())
            }
        }
        let mut d = PinDriver::new(core::array::from_fn(|g| Logged(g, order.clone())));
        d.show(0b01).unwrap();
        order.borrow_mut().clear();
        d.show(0b10).unwrap();
        assert_eq!(*order.borrow(), [(0, false), (1, true)]);
    }

    #[test]
    fn pin_error_names_the_group_and_forces_a_full_rewrite() {
        let err = MockError::Io(std::io::ErrorKind::Other);
        let mut d = PinDriver::new(pins(|g| match g {
            // First show: group 3 fails while being switched off (off pass comes first).
            3 => Vec::from([
                PinTx::set(State::Low).with_error(err.clone()),
                PinTx::set(State::Low),
            ]),
            // Groups 0..3 were written in the failed pass, then again in the retry.
            0..=2 => Vec::from([PinTx::set(State::Low), PinTx::set(State::Low)]),
            _ => Vec::from([PinTx::set(State::Low)]),
        }));
        assert_eq!(
            d.show(0),
            Err(Error::Pin {
                group: 3,
                kind: embedded_hal::digital::ErrorKind::Other
            })
        );
        d.show(0).unwrap();
        for mut p in d.release() {
            p.done();
        }
    }

    #[test]
    fn shift_registers_get_high_byte_first_then_a_latch_pulse() {
        let mask = Symbol::One.mask(); // 0xCE73
        let spi = SpiMock::new(&[SpiTx::write_vec(Vec::from([0xCE, 0x73])), SpiTx::flush()]);
        let latch = PinMock::new(&[
            PinTx::set(State::Low),
            PinTx::set(State::High),
            PinTx::set(State::Low),
        ]);
        let mut d = ShiftRegisterDriver::new(spi, latch).unwrap();
        d.show(mask).unwrap();
        let (mut spi, mut latch) = d.release();
        spi.done();
        latch.done();
    }

    #[test]
    fn shift_register_spi_error_does_not_latch() {
        struct FailingBus;
        impl embedded_hal::spi::ErrorType for FailingBus {
            type Error = embedded_hal::spi::ErrorKind;
        }
        impl SpiBus<u8> for FailingBus {
            fn read(&mut self, _: &mut [u8]) -> Result<(), Self::Error> {
                Ok(())
            }
            fn write(&mut self, _: &[u8]) -> Result<(), Self::Error> {
                Err(embedded_hal::spi::ErrorKind::Overrun)
            }
            fn transfer(&mut self, _: &mut [u8], _: &[u8]) -> Result<(), Self::Error> {
                Ok(())
            }
            fn transfer_in_place(&mut self, _: &mut [u8]) -> Result<(), Self::Error> {
                Ok(())
            }
            fn flush(&mut self) -> Result<(), Self::Error> {
                Ok(())
            }
        }
        // Only the constructor's set_low: a latch pulse after the failed write fails the mock.
        let latch = PinMock::new(&[PinTx::set(State::Low)]);
        let mut d = ShiftRegisterDriver::new(FailingBus, latch).unwrap();
        assert_eq!(
            d.show(1),
            Err(Error::Spi {
                kind: embedded_hal::spi::ErrorKind::Overrun
            })
        );
        let (_, mut latch) = d.release();
        latch.done();
    }

    #[test]
    fn full_brightness_is_steady_on() {
        assert_eq!(pwm_compare(100, 6249), 6250);
        assert_eq!(pwm_compare(200, 6249), 6250);
        assert_eq!(pwm_compare(0, 6249), 0);
        assert_eq!(pwm_compare(50, 6249), 3125);
        assert_eq!(pwm_compare(1, 99), 1);
        assert_eq!(pwm_compare(100, u16::MAX), u16::MAX);
    }

    #[test]
    fn dimmer_duty_follows_polarity() {
        let pwm = PwmMock::new(&[
            PwmTx::max_duty_cycle(1000),
            PwmTx::set_duty_cycle(250),
            PwmTx::max_duty_cycle(1000),
            PwmTx::set_duty_cycle(1000),
        ]);
        let mut d = PwmDimmer::active_high(pwm);
        d.set(25).unwrap();
        d.set(180).unwrap();
        d.pwm.done();
        let pwm = PwmMock::new(&[PwmTx::max_duty_cycle(1000), PwmTx::set_duty_cycle(750)]);
        let mut d = PwmDimmer::active_low(pwm);
        d.set(25).unwrap();
        d.pwm.done();
    }
}
