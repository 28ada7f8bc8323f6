//! The relay driver: frames shifted into a chain of 74HC595 shift registers over embedded-hal
//! 1.0 traits (an `SpiBus` for SER/SRCLK, an `OutputPin` for RCLK, optionally one for OE), so it
//! runs on the Pi (rppal) and is tested here against a virtual chain and recorded transactions.
//!
//! Datasheet (TI SN74HC595, SCLS041; same logic in the SN74AHC595 on the paper's bench):
//! - §8.3 / Function Table: data on SER enters the shift register on the rising edge of SRCLK;
//!   QH' carries the last stage out to the next register's SER, so a chain is one long register.
//! - the storage (output) register takes the shift register's contents on the rising edge of
//!   RCLK; outputs change only then, so a frame switches all relays at once.
//! - OE is active low: with OE high, outputs QA–QH are high impedance (relays open through
//!   their pull-downs). At power-up the storage register is undefined, so OE stays high until a
//!   known all-off vector has been latched.

use super::chain::ChainMap;
use super::{Board, BoardError};
use crate::chip::{Coord, Frame};
use crate::interlock::CheckedFrame;
use crate::profile::{Lowering, Profile};
use embedded_hal::delay::DelayNs;
use embedded_hal::digital::OutputPin;
use embedded_hal::spi::SpiBus;

/// An OE pin for chains whose OE is tied low (always enabled).
#[derive(Debug, Default, Clone, Copy)]
pub struct NoPin;

impl embedded_hal::digital::ErrorType for NoPin {
    type Error = core::convert::Infallible;
}

impl OutputPin for NoPin {
    fn set_low(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
    fn set_high(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
}

/// Cycle timing for the driver.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timing {
    /// How long a frame is held energised, µs.
    pub hold_us: u32,
    /// All-off (grounding) time after each frame, µs; 0 = none.
    pub ground_us: u32,
}

impl Timing {
    /// The profile's timing: the cycle split into hold and, if enabled, a 50 ms grounding gap.
    pub fn from_profile(p: &Profile) -> Self {
        let cycle_us = (p.drive.cycle_ms * 1000).min(u64::from(u32::MAX)) as u32;
        let ground_us = if p.drive.ground_between_cycles {
            50_000.min(cycle_us / 2)
        } else {
            0
        };
        Self {
            hold_us: cycle_us - ground_us,
            ground_us,
        }
    }
}

/// What the driver needs to know of the bench: which bit drives what, how long a cycle holds,
/// and how an electrode's voltage is lowered.
#[derive(Debug, Clone)]
pub struct ChainConfig {
    /// The chain's bit map.
    pub map: ChainMap,
    /// Hold and grounding times of a cycle.
    pub timing: Timing,
    /// The voltage-lowering mechanism.
    pub lowering: Lowering,
}

impl ChainConfig {
    /// The chain, timing and lowering of `profile`'s bench.
    pub fn from_profile(profile: &Profile) -> Self {
        Self {
            map: ChainMap::from_profile(profile),
            timing: Timing::from_profile(profile),
            lowering: profile.drive.lowering.clone(),
        }
    }
}

/// The 74HC595 relay board.
pub struct ShiftRegisterBoard<SPI, LATCH, OE, D>
where
    SPI: SpiBus<u8>,
    LATCH: OutputPin,
    OE: OutputPin,
    D: DelayNs,
{
    spi: SPI,
    latch: LATCH,
    oe: OE,
    delay: D,
    map: ChainMap,
    lowering: Lowering,
    timing: Timing,
    /// Electrodes switched onto the low-voltage rail.
    on_rail: Vec<Coord>,
    /// Duty fraction per lowered electrode (duty-cycle lowering).
    duty: Vec<(Coord, f64)>,
    label: String,
}

/// An SPI error as a board error, keeping the bus's kind.
fn spi_err<E: embedded_hal::spi::Error>(what: &'static str) -> impl FnOnce(E) -> BoardError {
    move |e| BoardError::Spi { what, kind: e.kind() }
}

/// A pin error as a board error, keeping the pin's kind.
fn pin_err<E: embedded_hal::digital::Error>(what: &'static str) -> impl FnOnce(E) -> BoardError {
    move |e| BoardError::Pin { what, kind: e.kind() }
}

impl<SPI, LATCH, OE, D> ShiftRegisterBoard<SPI, LATCH, OE, D>
where
    SPI: SpiBus<u8>,
    LATCH: OutputPin,
    OE: OutputPin,
    D: DelayNs,
{
    /// Takes the bus and pins, latches all-off with the outputs disabled, then enables them.
    pub fn new(
        spi: SPI,
        latch: LATCH,
        oe: OE,
        delay: D,
        config: ChainConfig,
        label: String,
    ) -> Result<Self, BoardError> {
        let mut b = Self {
            spi,
            latch,
            oe,
            delay,
            map: config.map,
            lowering: config.lowering,
            timing: config.timing,
            on_rail: Vec::new(),
            duty: Vec::new(),
            label,
        };
        b.oe.set_high().map_err(pin_err("OE high"))?;
        b.latch.set_low().map_err(pin_err("RCLK low"))?;
        b.shift(&Frame::empty(), false)?;
        b.oe.set_low().map_err(pin_err("OE low"))?;
        Ok(b)
    }

    /// The resolved bit map.
    pub fn map(&self) -> &ChainMap {
        &self.map
    }

    /// Shifts `frame` (plus held rail relays when `rail`) into the chain and latches it.
    fn shift(&mut self, frame: &Frame, rail: bool) -> Result<(), BoardError> {
        let on_rail: &[Coord] = if rail { &self.on_rail } else { &[] };
        let bytes = self.map.pack(&self.map.bits_for(frame, on_rail));
        // SER/SRCLK: every bit is sampled on an SRCLK rising edge (SPI mode 0).
        self.spi.write(&bytes).map_err(spi_err("SPI write"))?;
        self.spi.flush().map_err(spi_err("SPI flush"))?;
        // RCLK rising edge: the storage register (the relay outputs) takes the new vector.
        self.latch.set_high().map_err(pin_err("RCLK high"))?;
        self.latch.set_low().map_err(pin_err("RCLK low"))?;
        Ok(())
    }

    fn energise(&mut self, frame: &Frame) -> Result<(), BoardError> {
        self.shift(frame, true)?;
        // Duty-cycle lowering: drop each lowered electrode after its share of the hold time.
        let mut lowered: Vec<(Coord, f64)> = self
            .duty
            .iter()
            .copied()
            .filter(|(c, _)| frame.electrodes.contains(c))
            .collect();
        lowered.sort_by(|a, b| a.1.total_cmp(&b.1));
        let mut held = 0u32;
        let mut current = frame.clone();
        for (c, fraction) in lowered {
            let until = (f64::from(self.timing.hold_us) * fraction) as u32;
            self.delay.delay_us(until.saturating_sub(held));
            held = held.max(until);
            current.electrodes.retain(|e| *e != c);
            self.shift(&current, true)?;
        }
        self.delay.delay_us(self.timing.hold_us.saturating_sub(held));
        self.shift(&Frame::empty(), true)?;
        if self.timing.ground_us > 0 {
            self.delay.delay_us(self.timing.ground_us);
        }
        Ok(())
    }
}

impl<SPI, LATCH, OE, D> Board for ShiftRegisterBoard<SPI, LATCH, OE, D>
where
    SPI: SpiBus<u8> + Send,
    LATCH: OutputPin + Send,
    OE: OutputPin + Send,
    D: DelayNs + Send,
{
    fn apply(&mut self, frame: &CheckedFrame) -> Result<(), BoardError> {
        let result = self.energise(frame.frame());
        if result.is_err() {
            let _ = self.all_off();
        }
        result
    }

    fn all_off(&mut self) -> Result<(), BoardError> {
        self.shift(&Frame::empty(), false)
    }

    fn set_voltage_ratio(&mut self, c: Coord, ratio: f64) -> Result<(), BoardError> {
        let nominal = ratio >= 1.0 - 1e-9;
        match self.lowering {
            Lowering::None if nominal => Ok(()),
            Lowering::None => Err(BoardError::Unsupported(
                "this board cannot lower an electrode's voltage".into(),
            )),
            Lowering::Rail { .. } => {
                self.on_rail.retain(|e| *e != c);
                if !nominal {
                    if self.map.rail_bit(c).is_none() {
                        return Err(BoardError::Unsupported(format!(
                            "electrode {c} has no rail relay (wiring.rail_bits)"
                        )));
                    }
                    self.on_rail.push(c);
                }
                Ok(())
            }
            Lowering::DutyCycle => {
                self.duty.retain(|(e, _)| *e != c);
                if !nominal {
                    // EWOD force ∝ V², and averages with the duty cycle: duty = (V/Va)².
                    self.duty.push((c, (ratio * ratio).clamp(0.0, 1.0)));
                }
                Ok(())
            }
        }
    }

    fn describe(&self) -> String {
        self.label.clone()
    }
}

impl<SPI, LATCH, OE, D> Drop for ShiftRegisterBoard<SPI, LATCH, OE, D>
where
    SPI: SpiBus<u8>,
    LATCH: OutputPin,
    OE: OutputPin,
    D: DelayNs,
{
    fn drop(&mut self) {
        // Whatever drops the driver (quit, error, panic unwinding) leaves every relay open.
        self.on_rail.clear();
        let _ = self.shift(&Frame::empty(), false);
        let _ = self.oe.set_high();
    }
}

/// A write-only SPI bus bit-banged on two GPIO outputs (SER, SRCLK), for benches wired to
/// plain GPIO pins: each bit is set on SER, then SRCLK rises (the 74HC595 samples SER there).
pub struct BitBangSpi<DATA, CLK> {
    data: DATA,
    clock: CLK,
}

impl<DATA: OutputPin, CLK: OutputPin> BitBangSpi<DATA, CLK> {
    /// A bus on the given pins (clock idles low).
    pub fn new(data: DATA, clock: CLK) -> Self {
        Self { data, clock }
    }
}

/// Errors of the bit-banged bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BitBangError {
    /// A pin could not be driven.
    Pin,
    /// The bus cannot read (the chain has no data line back).
    WriteOnly,
}

impl embedded_hal::spi::Error for BitBangError {
    fn kind(&self) -> embedded_hal::spi::ErrorKind {
        embedded_hal::spi::ErrorKind::Other
    }
}

impl<DATA, CLK> embedded_hal::spi::ErrorType for BitBangSpi<DATA, CLK> {
    type Error = BitBangError;
}

impl<DATA: OutputPin, CLK: OutputPin> SpiBus<u8> for BitBangSpi<DATA, CLK> {
    fn read(&mut self, _words: &mut [u8]) -> Result<(), Self::Error> {
        Err(BitBangError::WriteOnly)
    }

    fn write(&mut self, words: &[u8]) -> Result<(), Self::Error> {
        for &byte in words {
            for k in (0..8).rev() {
                self.data
                    .set_state(((byte >> k) & 1 == 1).into())
                    .map_err(|_| BitBangError::Pin)?;
                self.clock.set_high().map_err(|_| BitBangError::Pin)?;
                self.clock.set_low().map_err(|_| BitBangError::Pin)?;
            }
        }
        Ok(())
    }

    fn transfer(&mut self, _read: &mut [u8], _write: &[u8]) -> Result<(), Self::Error> {
        Err(BitBangError::WriteOnly)
    }

    fn transfer_in_place(&mut self, _words: &mut [u8]) -> Result<(), Self::Error> {
        Err(BitBangError::WriteOnly)
    }

    fn flush(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
}

/// Sleeps with the OS timer (the Pi's delays).
#[derive(Debug, Default, Clone, Copy)]
pub struct StdDelay;

impl DelayNs for StdDelay {
    fn delay_ns(&mut self, ns: u32) {
        std::thread::sleep(std::time::Duration::from_nanos(u64::from(ns)));
    }
}
