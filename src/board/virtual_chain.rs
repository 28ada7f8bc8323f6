//! A virtual chain of 74HC595 registers that decodes the bit stream the driver sends into relay
//! states, following the datasheet's logic (shift on SRCLK ↑, latch on RCLK ↑, OE active low).
//! It stands in for the Pi's pins where the real chain cannot exist (tests, dry runs).

use embedded_hal::digital::{ErrorType, OutputPin};
use embedded_hal::spi::SpiBus;
use std::sync::{Arc, Mutex, MutexGuard};

#[derive(Debug, Clone)]
struct ChainState {
    shift: Vec<bool>,
    storage: Vec<bool>,
    oe_high: bool,
    latch_high: bool,
    clock_high: bool,
    data_high: bool,
    latches: usize,
    clocks: usize,
}

/// A virtual chain of `registers` × 8 outputs; hand out its SPI bus and pins to a driver.
#[derive(Debug, Clone)]
pub struct VirtualChain(Arc<Mutex<ChainState>>);

/// What a virtual pin is wired to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// SER (bit-banged data).
    Data,
    /// SRCLK (bit-banged clock).
    Clock,
    /// RCLK (latch).
    Latch,
    /// OE (output enable, active low).
    OutputEnable,
}

/// A pin of the virtual chain.
#[derive(Debug, Clone)]
pub struct VirtualPin {
    chain: VirtualChain,
    role: Role,
}

/// The SPI bus of the virtual chain: MOSI → SER, SCLK → SRCLK.
#[derive(Debug, Clone)]
pub struct VirtualSpi(VirtualChain);

impl VirtualChain {
    /// A chain of `registers` registers, power-up state unknown (here: all ones), OE high.
    pub fn new(registers: usize) -> Self {
        let n = registers * 8;
        Self(Arc::new(Mutex::new(ChainState {
            shift: vec![true; n],
            storage: vec![true; n],
            oe_high: true,
            latch_high: false,
            clock_high: false,
            data_high: false,
            latches: 0,
            clocks: 0,
        })))
    }

    fn lock(&self) -> MutexGuard<'_, ChainState> {
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The SPI bus.
    pub fn spi(&self) -> VirtualSpi {
        VirtualSpi(self.clone())
    }

    /// A pin in `role`.
    pub fn pin(&self, role: Role) -> VirtualPin {
        VirtualPin {
            chain: self.clone(),
            role,
        }
    }

    /// Relay states: output b closed when latched high and OE low.
    pub fn relays(&self) -> Vec<bool> {
        let s = self.lock();
        s.storage.iter().map(|b| *b && !s.oe_high).collect()
    }

    /// Whether every relay is open.
    pub fn all_off(&self) -> bool {
        self.relays().iter().all(|b| !b)
    }

    /// Number of RCLK rising edges seen.
    pub fn latches(&self) -> usize {
        self.lock().latches
    }

    /// Number of SRCLK rising edges seen.
    pub fn clocks(&self) -> usize {
        self.lock().clocks
    }
}

impl ChainState {
    /// SRCLK ↑: every stage takes its predecessor, stage 0 takes SER (QH' of register k feeds
    /// register k+1, so stage b is register b/8, output Q(b%8)).
    fn clock_in(&mut self, bit: bool) {
        self.shift.rotate_right(1);
        self.shift[0] = bit;
        self.clocks += 1;
    }
}

impl ErrorType for VirtualPin {
    type Error = core::convert::Infallible;
}

impl OutputPin for VirtualPin {
    fn set_low(&mut self) -> Result<(), Self::Error> {
        let mut s = self.chain.lock();
        match self.role {
            Role::Data => s.data_high = false,
            Role::Clock => s.clock_high = false,
            Role::Latch => s.latch_high = false,
            Role::OutputEnable => s.oe_high = false,
        }
        Ok(())
    }

    fn set_high(&mut self) -> Result<(), Self::Error> {
        let mut s = self.chain.lock();
        match self.role {
            Role::Data => s.data_high = true,
            Role::Clock => {
                if !s.clock_high {
                    let d = s.data_high;
                    s.clock_in(d);
                }
                s.clock_high = true;
            }
            Role::Latch => {
                if !s.latch_high {
                    s.storage = s.shift.clone();
                    s.latches += 1;
                }
                s.latch_high = true;
            }
            Role::OutputEnable => s.oe_high = true,
        }
        Ok(())
    }
}

impl embedded_hal::spi::ErrorType for VirtualSpi {
    type Error = core::convert::Infallible;
}

impl SpiBus<u8> for VirtualSpi {
    fn read(&mut self, words: &mut [u8]) -> Result<(), Self::Error> {
        words.fill(0);
        Ok(())
    }

    fn write(&mut self, words: &[u8]) -> Result<(), Self::Error> {
        let mut s = self.0.lock();
        for &byte in words {
            // SPI mode 0, MSB first: one SRCLK rising edge per bit.
            for k in (0..8).rev() {
                s.clock_in((byte >> k) & 1 == 1);
            }
        }
        Ok(())
    }

    fn transfer(&mut self, read: &mut [u8], write: &[u8]) -> Result<(), Self::Error> {
        read.fill(0);
        self.write(write)
    }

    fn transfer_in_place(&mut self, words: &mut [u8]) -> Result<(), Self::Error> {
        let copy = words.to_vec();
        words.fill(0);
        self.write(&copy)
    }

    fn flush(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
}
