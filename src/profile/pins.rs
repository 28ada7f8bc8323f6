//! The Pi end of `[wiring.interface]`: SPI bus, chip select and clock, and BCM pins that exist
//! on the Pi 4's header, are not used twice and do not sit on the chosen SPI bus's own pins.

use super::{Interface, ProfileError};

/// The Pi 4's header carries BCM GPIO 0 to 27.
const MAX_BCM_PIN: u8 = 27;
/// The Pi's slowest SPI clock (the 250 MHz core clock over the largest divisor).
const MIN_SPI_HZ: u32 = 7_629;
/// The 74HC595's guaranteed shift clock at 4.5 V (TI SN74HC595, f_max): faster is not specified.
const MAX_SPI_HZ: u32 = 25_000_000;

/// BCM pins of SPI `bus` (CE1, CE0, MISO, MOSI, SCLK; SPI1 with its three chip selects).
fn spi_pins(bus: u8) -> &'static [u8] {
    match bus {
        0 => &[7, 8, 9, 10, 11],
        _ => &[16, 17, 18, 19, 20, 21],
    }
}

/// Checks `interface`; `fail(key, value, reason)` builds the error naming the profile's key.
pub(super) fn check_interface(
    interface: &Interface,
    fail: impl Fn(&str, String, String) -> ProfileError,
) -> Result<(), ProfileError> {
    let key = |k: &str| format!("wiring.interface.{k}");
    let (pins, reserved): (Vec<(&str, u8)>, &[u8]) = match interface {
        Interface::Spi {
            bus,
            chip_select,
            clock_hz,
            latch_pin,
            oe_pin,
        } => {
            if *bus > 1 {
                return Err(fail(&key("bus"), bus.to_string(), "must be 0 or 1".into()));
            }
            if *chip_select > 1 {
                return Err(fail(
                    &key("chip_select"),
                    chip_select.to_string(),
                    "must be 0 or 1".into(),
                ));
            }
            if !(MIN_SPI_HZ..=MAX_SPI_HZ).contains(clock_hz) {
                let reason = format!(
                    "must be between {MIN_SPI_HZ} Hz (the Pi's slowest SPI clock) and {MAX_SPI_HZ} Hz (the 74HC595's shift clock)"
                );
                return Err(fail(&key("clock_hz"), clock_hz.to_string(), reason));
            }
            let mut pins = vec![("latch_pin", *latch_pin)];
            pins.extend(oe_pin.map(|p| ("oe_pin", p)));
            (pins, spi_pins(*bus))
        }
        Interface::Gpio {
            data_pin,
            clock_pin,
            latch_pin,
            oe_pin,
        } => {
            let mut pins = vec![
                ("data_pin", *data_pin),
                ("clock_pin", *clock_pin),
                ("latch_pin", *latch_pin),
            ];
            pins.extend(oe_pin.map(|p| ("oe_pin", p)));
            (pins, &[])
        }
    };
    for (k, (name, pin)) in pins.iter().enumerate() {
        if *pin > MAX_BCM_PIN {
            let reason = format!("must be a BCM GPIO number from 0 to {MAX_BCM_PIN} (the Pi 4's header)");
            return Err(fail(&key(name), pin.to_string(), reason));
        }
        if let Some((other, _)) = pins[..k].iter().find(|(_, p)| p == pin) {
            return Err(fail(&key(name), pin.to_string(), format!("is also {other}")));
        }
        if reserved.contains(pin) {
            let reason = "is one of the SPI bus's own pins (SPI0: GPIO 7-11, SPI1: GPIO 16-21)".to_string();
            return Err(fail(&key(name), pin.to_string(), reason));
        }
    }
    Ok(())
}
