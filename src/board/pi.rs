//! The Raspberry Pi backend: only glue from the profile's wiring to rppal's SPI and GPIO, which
//! implement the embedded-hal traits the shift-register driver takes.

use super::BoardError;
use super::shift_register::{BitBangSpi, ChainConfig, ShiftRegisterBoard, StdDelay};
use crate::profile::{Interface, Profile};
use embedded_hal::spi::SpiBus;
use rppal::gpio::{Gpio, OutputPin};
use rppal::spi::{Bus, Mode, SlaveSelect, Spi};

/// The chain's data path on the Pi: hardware SPI or bit-banged GPIO.
pub enum PiBus {
    /// Hardware SPI (MOSI → SER, SCLK → SRCLK).
    Spi(Spi),
    /// Bit-banged GPIO.
    Gpio(BitBangSpi<OutputPin, OutputPin>),
}

/// Errors of the Pi bus.
#[derive(Debug)]
pub struct PiBusError(String);

impl core::fmt::Display for PiBusError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.0)
    }
}

impl embedded_hal::spi::Error for PiBusError {
    fn kind(&self) -> embedded_hal::spi::ErrorKind {
        embedded_hal::spi::ErrorKind::Other
    }
}

impl embedded_hal::spi::ErrorType for PiBus {
    type Error = PiBusError;
}

fn err<E: core::fmt::Debug>(e: E) -> PiBusError {
    PiBusError(format!("{e:?}"))
}

impl SpiBus<u8> for PiBus {
    fn read(&mut self, words: &mut [u8]) -> Result<(), Self::Error> {
        match self {
            PiBus::Spi(s) => SpiBus::read(s, words).map_err(err),
            PiBus::Gpio(g) => g.read(words).map_err(err),
        }
    }
    fn write(&mut self, words: &[u8]) -> Result<(), Self::Error> {
        match self {
            PiBus::Spi(s) => SpiBus::write(s, words).map_err(err),
            PiBus::Gpio(g) => g.write(words).map_err(err),
        }
    }
    fn transfer(&mut self, read: &mut [u8], write: &[u8]) -> Result<(), Self::Error> {
        match self {
            PiBus::Spi(s) => SpiBus::transfer(s, read, write).map_err(err),
            PiBus::Gpio(g) => g.transfer(read, write).map_err(err),
        }
    }
    fn transfer_in_place(&mut self, words: &mut [u8]) -> Result<(), Self::Error> {
        match self {
            PiBus::Spi(s) => SpiBus::transfer_in_place(s, words).map_err(err),
            PiBus::Gpio(g) => g.transfer_in_place(words).map_err(err),
        }
    }
    fn flush(&mut self) -> Result<(), Self::Error> {
        match self {
            PiBus::Spi(s) => SpiBus::flush(s).map_err(err),
            PiBus::Gpio(g) => g.flush().map_err(err),
        }
    }
}

/// The relay board on the Pi, with an OE pin when the profile wires one.
pub type PiBoard = ShiftRegisterBoard<PiBus, OutputPin, OptionalPin, StdDelay>;

/// An OE pin that may be absent (OE tied low on the board).
pub struct OptionalPin(Option<OutputPin>);

impl embedded_hal::digital::ErrorType for OptionalPin {
    type Error = core::convert::Infallible;
}

impl embedded_hal::digital::OutputPin for OptionalPin {
    fn set_low(&mut self) -> Result<(), Self::Error> {
        if let Some(p) = &mut self.0 {
            p.set_low();
        }
        Ok(())
    }
    fn set_high(&mut self) -> Result<(), Self::Error> {
        if let Some(p) = &mut self.0 {
            p.set_high();
        }
        Ok(())
    }
}

fn gpio_err(e: rppal::gpio::Error) -> BoardError {
    BoardError::Open {
        link: "GPIO",
        detail: e.to_string(),
    }
}

/// Opens the profile's chain on this Pi and latches all-off.
pub fn open(profile: &Profile) -> Result<PiBoard, BoardError> {
    let wiring = profile.wiring_or_default();
    let gpio = Gpio::new().map_err(gpio_err)?;
    let out = |pin: u8| gpio.get(pin).map(|p| p.into_output_low()).map_err(gpio_err);
    let (bus, latch, oe, label) = match wiring.interface {
        Interface::Spi {
            bus,
            chip_select,
            clock_hz,
            latch_pin,
            oe_pin,
        } => {
            let b = match bus {
                0 => Bus::Spi0,
                1 => Bus::Spi1,
                other => {
                    return Err(BoardError::Wiring(format!(
                        "SPI bus '{other}' is not supported (0 or 1)"
                    )));
                }
            };
            let ss = match chip_select {
                0 => SlaveSelect::Ss0,
                1 => SlaveSelect::Ss1,
                other => {
                    return Err(BoardError::Wiring(format!(
                        "chip select '{other}' is not supported (0 or 1)"
                    )));
                }
            };
            let spi = Spi::new(b, ss, clock_hz, Mode::Mode0).map_err(|e| BoardError::Open {
                link: "SPI",
                detail: e.to_string(),
            })?;
            let oe = oe_pin.map(out).transpose()?;
            (
                PiBus::Spi(spi),
                out(latch_pin)?,
                oe,
                format!("pi: spi{bus}.{chip_select} {} registers", wiring.registers),
            )
        }
        Interface::Gpio {
            data_pin,
            clock_pin,
            latch_pin,
            oe_pin,
        } => {
            let bb = BitBangSpi::new(out(data_pin)?, out(clock_pin)?);
            let oe = oe_pin.map(out).transpose()?;
            (
                PiBus::Gpio(bb),
                out(latch_pin)?,
                oe,
                format!("pi: gpio {} registers", wiring.registers),
            )
        }
    };
    ShiftRegisterBoard::new(
        bus,
        latch,
        OptionalPin(oe),
        StdDelay,
        ChainConfig::from_profile(profile),
        label,
    )
}
