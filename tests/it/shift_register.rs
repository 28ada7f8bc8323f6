//! The 74HC595 relay driver against a virtual chain that decodes the bit stream into relay
//! states, and against recorded embedded-hal transactions: every shipped profile's electrodes
//! land on exactly their relays, alone and in random frames; all-off after drop and panic.

use dmfb::board::Board;
use dmfb::board::chain::ChainMap;
use dmfb::board::shift_register::{BitBangSpi, ChainConfig, NoPin, ShiftRegisterBoard};
use dmfb::board::virtual_chain::{Role, VirtualChain, VirtualPin, VirtualSpi};
use dmfb::chip::{Coord, Frame};
use dmfb::interlock::{CheckedFrame, Interlock};
use dmfb::profile::Profile;
use embedded_hal::delay::DelayNs;
use rand::{Rng, SeedableRng};
use std::path::Path;
use std::sync::{Arc, Mutex};

/// Each wait: its length in µs and the relay states held during it.
type Holds = Arc<Mutex<Vec<(u32, Vec<bool>)>>>;

/// A delay that records the relay states at every wait (i.e. what is energised while held).
#[derive(Clone)]
struct Recorder {
    chain: VirtualChain,
    seen: Holds,
}

impl DelayNs for Recorder {
    fn delay_ns(&mut self, ns: u32) {
        self.seen.lock().expect("lock").push((ns / 1000, self.chain.relays()));
    }
}

impl Recorder {
    fn take(&self) -> Vec<(u32, Vec<bool>)> {
        std::mem::take(&mut *self.seen.lock().expect("lock"))
    }
}

type VBoard = ShiftRegisterBoard<VirtualSpi, VirtualPin, VirtualPin, Recorder>;

fn board(p: &Profile) -> (VBoard, VirtualChain, Recorder) {
    let chain = VirtualChain::new(p.wiring_or_default().registers);
    let rec = Recorder {
        chain: chain.clone(),
        seen: Arc::default(),
    };
    let b = ShiftRegisterBoard::new(
        chain.spi(),
        chain.pin(Role::Latch),
        chain.pin(Role::OutputEnable),
        rec.clone(),
        ChainConfig::from_profile(p),
        "virtual".into(),
    )
    .expect("board");
    (b, chain, rec)
}

fn shipped() -> Vec<Profile> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles");
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .expect("profiles")
        .map(|e| e.expect("entry").path())
        .collect();
    v.sort();
    v.iter().map(|p| Profile::load(p).expect("profile")).collect()
}

fn check(p: &Profile, frame: &Frame) -> CheckedFrame {
    Interlock::new(p)
        .check(frame, &[], &vec![false; p.grid.rows * p.grid.cols])
        .expect("interlock")
}

#[test]
fn each_electrode_alone_lands_on_exactly_its_relay() {
    for p in shipped() {
        let (mut b, chain, rec) = board(&p);
        let map = ChainMap::from_profile(&p);
        assert!(chain.all_off(), "{}: all-off after power-up", p.name);
        let grid = p.grid();
        let mut seen_bits = std::collections::BTreeSet::new();
        for c in grid.coords().filter(|c| grid.is_electrode(*c)) {
            b.apply(&check(&p, &Frame::of([c]))).expect("apply");
            let held = rec.take();
            let (_, relays) = held.first().expect("a hold");
            let closed: Vec<usize> = (0..relays.len()).filter(|i| relays[*i]).collect();
            let bit = map.electrode_bit(c).expect("bit");
            assert_eq!(closed, vec![bit], "{}: electrode {c}", p.name);
            assert!(seen_bits.insert(bit), "{}: bit {bit} reused", p.name);
            assert!(chain.all_off(), "{}: released after the cycle", p.name);
        }
        for r in 0..p.reservoirs.len() {
            let port = p.port(r).expect("port");
            b.apply(&check(
                &p,
                &Frame {
                    electrodes: vec![port],
                    reservoirs: vec![r],
                },
            ))
            .expect("dispense");
            let (_, relays) = rec.take().into_iter().next().expect("hold");
            assert_eq!(
                map.decode(&relays),
                Frame {
                    electrodes: vec![port],
                    reservoirs: vec![r]
                },
                "{}",
                p.name
            );
            let closed = relays.iter().filter(|b| **b).count();
            assert_eq!(closed, 1 + map.reservoir_bits(r).len(), "{}: reservoir {r}", p.name);
        }
    }
}

#[test]
fn random_frames_decode_to_themselves() {
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(5);
    for p in shipped() {
        let (mut b, _chain, rec) = board(&p);
        let map = ChainMap::from_profile(&p);
        let grid = p.grid();
        let cells: Vec<Coord> = grid.coords().filter(|c| grid.is_electrode(*c)).collect();
        let max = if p.drive.max_energised > 0 {
            p.drive.max_energised
        } else {
            cells.len()
        };
        for _ in 0..200 {
            let k = rng.random_range(1..=max);
            let frame = Frame::of(
                (0..k)
                    .map(|_| cells[rng.random_range(0..cells.len())])
                    .collect::<std::collections::BTreeSet<_>>(),
            );
            b.apply(&check(&p, &frame)).expect("apply");
            let (_, relays) = rec.take().into_iter().next().expect("hold");
            assert_eq!(map.decode(&relays), frame, "{}", p.name);
        }
    }
}

#[test]
fn all_off_after_drop_and_after_a_panic() {
    let p = Profile::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/profiles/fabricated-6x6.toml"
    )))
    .expect("p");
    let (mut b, chain, _rec) = board(&p);
    b.set_voltage_ratio(Coord::new(3, 4), 0.75).expect("rail");
    drop(b);
    assert!(chain.all_off(), "dropped driver leaves relays open");
    let (b, chain, _rec) = board(&p);
    let frame = check(&p, &Frame::of([Coord::new(2, 2)]));
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(move || {
        let mut b = b;
        b.apply(&frame).expect("apply");
        panic!("operator code failed mid-run");
    }));
    assert!(result.is_err());
    assert!(chain.all_off(), "unwinding leaves relays open");
}

#[test]
fn a_lowered_electrode_rides_the_rail_relay_while_energised() {
    let p = Profile::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/profiles/fabricated-6x6.toml"
    )))
    .expect("p");
    let (mut b, _chain, rec) = board(&p);
    assert!(
        b.set_voltage_ratio(Coord::new(0, 0), 0.75).is_err(),
        "(0,0) has no rail relay"
    );
    b.set_voltage_ratio(Coord::new(3, 4), 0.75).expect("rail");
    b.apply(&check(&p, &Frame::of([Coord::new(3, 4)]))).expect("apply");
    let (_, relays) = rec.take().into_iter().next().expect("hold");
    let map = ChainMap::from_profile(&p);
    assert!(relays[map.rail_bit(Coord::new(3, 4)).expect("rail bit")]);
    assert!(relays[map.electrode_bit(Coord::new(3, 4)).expect("bit")]);
    b.set_voltage_ratio(Coord::new(3, 4), 1.0).expect("reset");
    b.apply(&check(&p, &Frame::of([Coord::new(3, 4)]))).expect("apply");
    let (_, relays) = rec.take().into_iter().next().expect("hold");
    assert!(!relays[46], "rail relay released at nominal voltage");
}

#[test]
fn duty_cycle_lowering_drops_the_electrode_after_its_share_of_the_hold() {
    let p = Profile::default_embedded(); // duty-cycle lowering, 1 s cycles, no grounding
    let (mut b, _chain, rec) = board(&p);
    b.set_voltage_ratio(Coord::new(2, 2), 0.75).expect("duty");
    b.apply(&check(&p, &Frame::of([Coord::new(2, 2), Coord::new(6, 6)])))
        .expect("apply");
    let held = rec.take();
    assert_eq!(held.len(), 2);
    assert_eq!(held[0].0, 562_500, "(150/200)² of the 1 s hold with both energised");
    assert_eq!(held[1].0, 1_000_000 - 562_500, "then only (6,6)");
    let map = ChainMap::from_profile(&p);
    assert_eq!(
        map.decode(&held[0].1).electrodes,
        vec![Coord::new(2, 2), Coord::new(6, 6)]
    );
    assert_eq!(map.decode(&held[1].1).electrodes, vec![Coord::new(6, 6)]);
}

#[test]
fn bit_banged_gpio_drives_the_same_relays() {
    let p = Profile::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/profiles/fabricated-6x6.toml"
    )))
    .expect("p");
    let chain = VirtualChain::new(6);
    // This board ties OE to ground: outputs always enabled.
    embedded_hal::digital::OutputPin::set_low(&mut chain.pin(Role::OutputEnable)).expect("tie OE low");
    let rec = Recorder {
        chain: chain.clone(),
        seen: Arc::default(),
    };
    let spi = BitBangSpi::new(chain.pin(Role::Data), chain.pin(Role::Clock));
    let mut b = ShiftRegisterBoard::new(
        spi,
        chain.pin(Role::Latch),
        NoPin,
        rec.clone(),
        ChainConfig::from_profile(&p),
        "gpio".into(),
    )
    .expect("board");
    let frame = Frame::of([Coord::new(0, 1), Coord::new(4, 5), Coord::new(5, 0)]);
    b.apply(&check(&p, &frame)).expect("apply");
    let (_, relays) = rec.take().into_iter().next().expect("hold");
    assert_eq!(ChainMap::from_profile(&p).decode(&relays), frame);
    assert_eq!(chain.clocks() % 48, 0, "whole 48-bit vectors are shifted");
}

#[test]
fn the_wire_protocol_matches_the_datasheet_sequence() {
    use embedded_hal_mock::eh1::delay::NoopDelay;
    use embedded_hal_mock::eh1::digital::{Mock as Pin, State, Transaction as P};
    use embedded_hal_mock::eh1::spi::{Mock as Spi, Transaction as S};
    let p = Profile::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/profiles/fabricated-6x6.toml"
    )))
    .expect("p");
    let map = ChainMap::from_profile(&p);
    let zeros = vec![0u8; 6];
    // Electrode (0,0) is bit 0: the last bit shifted with msb-first, i.e. the LSB of the last byte.
    let one = map.pack(&map.bits_for(&Frame::of([Coord::new(0, 0)]), &[]));
    assert_eq!(one, vec![0, 0, 0, 0, 0, 1]);
    let spi = Spi::new(&[
        S::write_vec(zeros.clone()),
        S::flush(), // power-up: all-off latched with OE high
        S::write_vec(one),
        S::flush(), // the frame
        S::write_vec(zeros.clone()),
        S::flush(), // released after the hold
        S::write_vec(zeros.clone()),
        S::flush(), // Drop: all-off
    ]);
    let latch_edges = [P::set(State::High), P::set(State::Low)];
    let mut latch_seq = vec![P::set(State::Low)];
    for _ in 0..4 {
        latch_seq.extend_from_slice(&latch_edges);
    }
    let latch = Pin::new(&latch_seq);
    let oe = Pin::new(&[P::set(State::High), P::set(State::Low), P::set(State::High)]);
    let (mut spi_done, mut latch_done, mut oe_done) = (spi.clone(), latch.clone(), oe.clone());
    let mut b = ShiftRegisterBoard::new(
        spi,
        latch,
        oe,
        NoopDelay::new(),
        ChainConfig::from_profile(&p),
        "mock".into(),
    )
    .expect("board");
    b.apply(&check(&p, &Frame::of([Coord::new(0, 0)]))).expect("apply");
    drop(b);
    spi_done.done();
    latch_done.done();
    oe_done.done();
}
