//! The console without a terminal: TestBackend snapshots of every view at 80×24 and 120×40,
//! colour checks on the cells that carry meaning, and key sequences through the real engine
//! worker (dispense → route → arrive).

use dmfb::chip::{Coord, Frame};
use dmfb::engine::telemetry::{self, Telemetry};
use dmfb::engine::worker::{self, Command};
use dmfb::engine::{Engine, backend};
use dmfb::profile::Profile;
use dmfb::route::{ModelFamily, RouterKind};
use dmfb::tui::app::{App, Mode, View};
use dmfb::tui::draw::{Palette, draw};
use ratatui::Terminal;
use ratatui::backend::TestBackend;
use ratatui::crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use ratatui::style::Color;
use std::time::{Duration, Instant};

fn engine(profile: Profile) -> Engine {
    let router = RouterKind::Adaptive.build(None, 10, 10, false).expect("router");
    let spec = profile.simulator.clone();
    backend::simulated(profile, &spec, 1, router).expect("engine").0
}

/// A scene with a routed droplet, an energised electrode, a lowered electrode and a manual frame.
fn scene(profile: Profile, truecolor: bool) -> App {
    let mut e = engine(profile);
    e.dispense(0).expect("dispense");
    let id = e.droplets()[0].id;
    e.route(id, Coord::new(5, 5)).expect("route");
    for _ in 0..3 {
        e.step().expect("step");
    }
    e.set_voltage(Coord::new(2, 7), 150.0).expect("lower");
    e.actuate(Frame::of([Coord::new(7, 2)])).expect("manual frame");
    let mut app = App::new(truecolor);
    app.on_telemetry(Telemetry::Snapshot(Box::new(telemetry::snapshot(
        &mut e,
        false,
        Duration::from_millis(250),
        0,
    ))));
    app.on_telemetry(Telemetry::Events(e.take_events()));
    app.manual.insert(Coord::new(6, 6));
    app.cursor = Coord::new(1, 1);
    app
}

fn render(app: &App, w: u16, h: u16) -> Terminal<TestBackend> {
    let mut t = Terminal::new(TestBackend::new(w, h)).expect("terminal");
    t.draw(|f| draw(f, app)).expect("draw");
    t
}

fn default_profile() -> Profile {
    Profile::default_embedded()
}

#[test]
fn every_view_at_both_sizes_matches_its_snapshot() {
    for view in [View::Live, View::Health, View::Counts, View::Failures, View::Truth] {
        for (w, h) in [(80, 24), (120, 40)] {
            let mut app = scene(default_profile(), false);
            app.view = view;
            let t = render(&app, w, h);
            let name = format!("{:?}_{w}x{h}", view).to_lowercase();
            insta::assert_snapshot!(name, t.backend().to_string());
        }
    }
}

#[test]
fn the_help_overlay_and_a_35x35_chip_match_their_snapshots() {
    let mut app = scene(default_profile(), false);
    app.mode = Mode::Help;
    insta::assert_snapshot!("help_80x24", render(&app, 80, 24).backend().to_string());
    let big = Profile::load(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/profiles/sim-35x35.toml"
    )))
    .expect("35x35");
    let app = scene(big, false);
    insta::assert_snapshot!("live_35x35_80x24", render(&app, 80, 24).backend().to_string());
}

/// The terminal cell (x, y) where electrode `c` is drawn in the wide layout (grid block at 0,1).
fn wide_cell(c: Coord) -> (u16, u16) {
    (1 + 2 * c.col as u16, 2 + c.row as u16)
}

#[test]
fn meaningful_cells_have_their_colours_in_16_and_24_bit() {
    for truecolor in [false, true] {
        let app = scene(default_profile(), truecolor);
        let pal = Palette::new(truecolor);
        let t = render(&app, 80, 24);
        let buf = t.backend().buffer();
        let snap = app.snap.as_ref().expect("snapshot");
        let droplet = snap.droplets[0].pos;
        let bg = |c: Coord| buf[wide_cell(c)].bg;
        assert_eq!(bg(droplet), pal.droplet, "droplet at {droplet}");
        assert_eq!(bg(Coord::new(7, 2)), pal.energised, "energised electrode");
        assert_eq!(bg(Coord::new(2, 7)), pal.lowered, "lowered voltage");
        assert_eq!(bg(Coord::new(5, 5)), pal.dest, "destination");
        assert_eq!(bg(Coord::new(8, 8)), pal.module, "detector module");
        assert_eq!(bg(Coord::new(0, 0)), pal.electrode, "plain electrode");
        assert_eq!(
            buf[wide_cell(Coord::new(6, 6))].fg,
            pal.manual,
            "manual frame selection"
        );
        let digit = buf[(wide_cell(droplet).0 + 1, wide_cell(droplet).1)]
            .symbol()
            .to_string();
        assert_eq!(digit, snap.droplets[0].id.to_string(), "droplet id shown");
        if !truecolor {
            for y in 0..24 {
                for x in 0..80 {
                    let c = &buf[(x, y)];
                    assert!(
                        !matches!(c.fg, Color::Rgb(..)) && !matches!(c.bg, Color::Rgb(..)),
                        "24-bit colour at ({x},{y})"
                    );
                }
            }
        }
    }
}

fn key(code: KeyCode) -> KeyEvent {
    KeyEvent::new(code, KeyModifiers::NONE)
}

#[test]
fn keys_map_to_commands() {
    let mut app = scene(default_profile(), false);
    assert_eq!(app.on_key(key(KeyCode::Char('d'))), vec![]);
    assert_eq!(app.mode, Mode::PickReservoir);
    assert_eq!(app.on_key(key(KeyCode::Char('2'))), vec![Command::Dispense(1)]);
    assert_eq!(app.on_key(key(KeyCode::Char('d'))), vec![]);
    assert_eq!(
        app.on_key(key(KeyCode::Char('9'))),
        vec![],
        "a reservoir the chip lacks"
    );
    assert!(app.log.back().is_some_and(|l| l.contains("choose a reservoir 1..4")));
    app.cursor = Coord::new(3, 3);
    assert_eq!(app.on_key(key(KeyCode::Char('a'))), vec![]);
    assert_eq!(app.on_key(key(KeyCode::Char('F'))), vec![]);
    for ch in ['1', '2'] {
        app.on_key(key(KeyCode::Char(ch)));
    }
    let manual = Frame::of([Coord::new(3, 3), Coord::new(6, 6)]);
    assert_eq!(app.on_key(key(KeyCode::Enter)), vec![Command::Fire(manual, 12)]);
    assert_eq!(app.on_key(key(KeyCode::Char('v'))), vec![]);
    for ch in ['1', '5', '0'] {
        app.on_key(key(KeyCode::Char(ch)));
    }
    assert_eq!(
        app.on_key(key(KeyCode::Enter)),
        vec![Command::SetVoltage(Coord::new(3, 3), 150.0)]
    );
    // A number is the whole entry or it is refused, echoing what was typed (issue 44 §5: on
    // b4b5b62 "150abc" set 150 Vpp and 1e309 was read as 1309).
    for (typed, said) in [
        ("", "no digits typed"),
        ("ab", "'ab' is not a number"),
        ("1..5", "'1..5' is not a number"),
        ("150abc", "'150abc' is not a number"),
        ("1e309", "'1e309' is not a finite number"),
        ("1234567890123", "longer than 12 characters"),
    ] {
        assert_eq!(app.on_key(key(KeyCode::Char('v'))), vec![]);
        for ch in typed.chars() {
            assert_eq!(app.on_key(key(KeyCode::Char(ch))), vec![]);
        }
        assert_eq!(app.on_key(key(KeyCode::Enter)), vec![], "{typed}");
        assert!(
            app.log.back().is_some_and(|l| l.contains(said)),
            "{typed}: {:?}",
            app.log.back()
        );
    }
    assert_eq!(app.on_key(key(KeyCode::Char('x'))), vec![Command::AllOff]);
    assert!(app.manual.is_empty(), "the panic key clears the manual frame");
    // The stop keys act in every mode: a prompt, a route, a reservoir choice, the help.
    for start in ['F', 'v', 'd', 'r', '?'] {
        app.on_key(key(KeyCode::Char(start)));
        assert_eq!(
            app.on_key(key(KeyCode::Char('!'))),
            vec![Command::AllOff],
            "after '{start}'"
        );
        assert_eq!(app.mode, Mode::Normal);
    }
    assert_eq!(
        app.on_key(key(KeyCode::Char('R'))),
        vec![Command::SetRouter(RouterKind::Oracle, None)]
    );
    assert_eq!(app.on_key(key(KeyCode::Char(' '))), vec![Command::Run]);
    assert_eq!(
        app.on_key(KeyEvent::new(KeyCode::Char('c'), KeyModifiers::CONTROL)),
        vec![Command::Quit]
    );
    assert!(app.quit);
}

#[test]
fn no_key_panics_in_any_mode() {
    let codes = [
        KeyCode::Char('z'),
        KeyCode::Char('0'),
        KeyCode::Char('.'),
        KeyCode::Enter,
        KeyCode::Esc,
        KeyCode::Tab,
        KeyCode::Backspace,
        KeyCode::Up,
        KeyCode::Down,
        KeyCode::Left,
        KeyCode::Right,
        KeyCode::F(5),
        KeyCode::Delete,
    ];
    for start in ['d', 'r', 'F', 'v', '?', 'm', 'q'] {
        let mut app = scene(default_profile(), false);
        app.on_key(key(KeyCode::Char(start)));
        for _ in 0..40 {
            for c in codes {
                app.on_key(key(c));
                render(&app, 80, 24);
            }
        }
    }
    let mut empty = App::new(false);
    for c in codes {
        empty.on_key(key(c));
        render(&empty, 80, 24);
    }
}

/// Waits for telemetry until `done` says so, or fails after a timeout.
fn pump(handle: &mut worker::WorkerHandle, app: &mut App, done: impl Fn(&App) -> bool) {
    let deadline = Instant::now() + Duration::from_secs(20);
    while !done(app) {
        assert!(Instant::now() < deadline, "timed out; log: {:?}", app.log);
        if let Some(t) = handle.recv_timeout(Duration::from_millis(100)) {
            app.on_telemetry(t);
        }
    }
}

#[test]
fn dispense_route_arrive_through_the_worker() {
    let mut handle = worker::spawn(engine(default_profile()), 10);
    let mut app = App::new(false);
    pump(&mut handle, &mut app, |a| a.snap.is_some());
    let commands = handle.commands.clone();
    let send = |app: &mut App, code: KeyCode| {
        for c in app.on_key(key(code)) {
            commands.send(c).expect("send");
        }
    };
    send(&mut app, KeyCode::Char('d'));
    send(&mut app, KeyCode::Char('1'));
    pump(&mut handle, &mut app, |a| {
        a.snap.as_ref().is_some_and(|s| s.droplets.len() == 1)
    });
    let at = app.snap.as_ref().expect("snap").droplets[0].pos;
    assert_eq!(at, Coord::new(0, 4), "dispensed onto R1's port");
    app.cursor = at;
    send(&mut app, KeyCode::Char('r'));
    assert!(matches!(app.mode, Mode::RouteDest(_)));
    for _ in 0..6 {
        send(&mut app, KeyCode::Down);
    }
    send(&mut app, KeyCode::Left);
    send(&mut app, KeyCode::Enter);
    pump(&mut handle, &mut app, |a| {
        a.snap.as_ref().is_some_and(|s| s.stats.tasks_completed == 1)
    });
    let s = app.snap.as_ref().expect("snap");
    assert_eq!(s.droplets[0].pos, Coord::new(6, 3));
    assert!(s.stats.moves >= 7 && s.stats.cycles >= 7);
    assert!(app.log.iter().any(|l| l.contains("arrived")), "{:?}", app.log);
}

/// Issue 44 §1: ALL OFF jumps the worker's queue. 20 000 steps are queued, then ALL OFF: it is
/// taken long before the steps could all have run, and no cycle runs after it.
#[test]
fn all_off_is_not_kept_waiting_behind_queued_commands() {
    let mut handle = worker::spawn(engine(default_profile()), 10);
    let mut app = App::new(false);
    pump(&mut handle, &mut app, |a| a.snap.is_some());
    for c in [
        Command::Job(dmfb::tui::session::random_task(1)),
        Command::Fire(Frame::of([Coord::new(5, 5)]), 99_999_999),
    ] {
        handle.send(c).expect("send");
    }
    for _ in 0..20_000 {
        handle.send(Command::Step).expect("send");
    }
    handle.send(Command::AllOff).expect("send");
    pump(&mut handle, &mut app, |a| {
        a.log.iter().any(|l| l.starts_with("ALL OFF"))
    });
    while let Some(t) = handle.recv_timeout(Duration::from_millis(300)) {
        app.on_telemetry(t);
    }
    let s = app.snap.as_ref().expect("snap");
    assert!(!s.running && s.repeats_left == 0, "still busy after ALL OFF");
    assert!(
        s.stats.cycles < 20_000,
        "the queued steps ran first: {} cycles",
        s.stats.cycles
    );
    let cycles = s.stats.cycles;
    std::thread::sleep(Duration::from_millis(200));
    while let Some(t) = handle.recv_timeout(Duration::from_millis(50)) {
        app.on_telemetry(t);
    }
    assert_eq!(
        app.snap.as_ref().expect("snap").stats.cycles,
        cycles,
        "cycles after ALL OFF"
    );
}

/// Found trying the console: `R R R` pressed before the engine answered switched to the same
/// router three times (each read the same snapshot); `+ + +` halved the period once.
#[test]
fn repeated_relative_keys_go_on_from_what_was_asked() {
    let mut app = scene(default_profile(), false);
    let (first, period) = {
        let s = app.snap.as_ref().expect("snap");
        (s.router, s.period_ms)
    };
    let mut seen = Vec::new();
    for _ in 0..3 {
        match app.on_key(key(KeyCode::Char('R')))[..] {
            [Command::SetRouter(k, _)] => seen.push(k),
            ref other => panic!("{other:?}"),
        }
    }
    assert_eq!(
        seen,
        vec![first.next(), first.next().next(), first.next().next().next()]
    );
    let mut periods = Vec::new();
    for _ in 0..2 {
        if let [Command::SetPeriod(ms)] = app.on_key(key(KeyCode::Char('+')))[..] {
            periods.push(ms);
        }
    }
    assert_eq!(periods, vec![(period / 2).max(10), (period / 4).max(10)]);
    // Once a snapshot shows what was asked, the keys go on from the engine's own state again.
    let mut snap = app.snap.clone().expect("snap");
    snap.router = seen[2];
    snap.period_ms = periods[1];
    app.on_telemetry(Telemetry::Snapshot(Box::new(snap)));
    assert_eq!(app.asked, (None, None));
}

#[test]
fn a_paste_into_a_prompt_is_clipped_and_elsewhere_ignored() {
    let mut app = scene(default_profile(), false);
    app.on_paste("sssss");
    assert_eq!(app.mode, Mode::Normal);
    assert!(
        app.log
            .back()
            .is_some_and(|l| l.contains("paste ignored (5 characters)"))
    );
    app.on_key(key(KeyCode::Char('v')));
    app.on_paste("15\u{1b}0");
    assert!(
        app.log.back().is_some_and(|l| l.contains("1 characters not taken")),
        "{:?}",
        app.log.back()
    );
    assert_eq!(
        app.on_key(key(KeyCode::Enter)),
        vec![Command::SetVoltage(app.cursor, 150.0)]
    );
    app.on_key(key(KeyCode::Char('F')));
    app.on_paste(&"9".repeat(5_000));
    assert!(matches!(&app.mode, Mode::Typing(_, t) if t.len() == dmfb::tui::app::PROMPT_LEN + 1));
}

#[test]
fn one_random_task_key_on_an_empty_chip_dispenses_and_routes() {
    // The console case: `t` with no droplet only dispensed one; a second `t` gave it its task.
    let mut handle = worker::spawn(engine(default_profile()), 10);
    let mut app = App::new(false);
    pump(&mut handle, &mut app, |a| a.snap.is_some());
    for c in app.on_key(key(KeyCode::Char('t'))) {
        handle.commands.send(c).expect("send");
    }
    pump(&mut handle, &mut app, |a| {
        a.snap.as_ref().is_some_and(|s| s.stats.tasks_completed == 1)
    });
    let s = app.snap.as_ref().expect("snap");
    assert_eq!(s.droplets.len(), 1, "one droplet dispensed, not two");
    assert!(app.log.iter().any(|l| l.contains("dispensing from")), "{:?}", app.log);
    assert!(
        app.log.iter().any(|l| l.contains("routing droplet #1")),
        "{:?}",
        app.log
    );
}

#[test]
fn the_failures_view_shades_the_electrode_that_failed() {
    let mut app = scene(default_profile(), false);
    app.view = View::Failures;
    let snap = app.snap.as_mut().expect("snapshot");
    let cols = snap.size.1;
    snap.failed[2 * cols + 7] = 4;
    let t = render(&app, 80, 24);
    let buf = t.backend().buffer();
    // Electrode (r, c) is drawn at x = 1 + 2c, y = 2 + r (inside the grid's border).
    let bg = |r: u16, c: u16| buf[(1 + 2 * c, 2 + r)].bg;
    assert_ne!(bg(2, 7), bg(2, 6), "the failed electrode stands out");
    assert_eq!(bg(2, 5), bg(2, 6), "the others share one shade");
}

#[test]
fn the_charts_show_the_chips_life_the_learning_and_the_cursor_electrode() {
    let mut app = scene(default_profile(), false);
    app.history = vec![12, 9, 14, 30, 11];
    app.charts = true;
    app.cursor = Coord::new(2, 7);
    insta::assert_snapshot!("charts_120x40", render(&app, 120, 40).backend().to_string());
    let text = render(&app, 120, 40).backend().to_string();
    assert!(text.contains("chip's life, 5 earlier + 0 now"), "{text}");
    assert!(text.contains("no learning router"), "{text}");
    assert!(text.contains("(2,7): health estimate vs count"), "{text}");
    // A learning router's curve appears once it has finished episodes.
    let mut snap = app.snap.clone().expect("snapshot");
    let mut learning = dmfb::route::LearningStats {
        enabled: true,
        ..Default::default()
    };
    for (episodes, reward) in [(1, -3.0), (2, -1.5), (3, 0.5)] {
        learning.episodes = episodes;
        learning.recent_reward = reward;
        snap.learning = Some(learning);
        let s = Box::new(snap.clone());
        app.on_telemetry(Telemetry::Snapshot(s));
    }
    assert_eq!(app.learning_curve, vec![(1.0, -3.0), (2.0, -1.5), (3.0, 0.5)]);
    let text = render(&app, 120, 40).backend().to_string();
    assert!(text.contains("learning: reward per episode, 0 updates"), "{text}");
    assert!(!text.contains("waiting for finished episodes"), "{text}");
    // `C` toggles back to the droplets and statistics.
    app.on_key(key(KeyCode::Char('C')));
    assert!(!app.charts);
}

#[test]
fn a_random_task_never_goes_where_the_droplet_is_or_beside_another_destination() {
    // The console case: three droplets dispensed, `t` three times gave one of them a task to
    // the cell it stood on.
    let mut e = engine(default_profile());
    for r in [0, 1, 2] {
        e.dispense(r).expect("dispense");
    }
    let ids: Vec<_> = e.droplets().iter().map(|d| d.id).collect();
    e.route(ids[0], Coord::new(5, 5)).expect("route");
    let mut rng = <rand_pcg::Pcg64Mcg as rand::SeedableRng>::seed_from_u64(3);
    for _ in 0..500 {
        for &id in &ids[1..] {
            let dest = dmfb::tui::session::random_destination(&e, id, &mut rng).expect("a destination");
            let me = e.droplets().iter().find(|d| d.id == id).expect("droplet").pos;
            assert_ne!(dest, me);
            assert!(dest.chebyshev(Coord::new(5, 5)) > 1, "{dest} beside #1's destination");
        }
    }
}

/// A console on the simulator seen through the camera, with one frame taken and the camera
/// picture asked for at 80×24; and its engine.
fn camera_scene() -> (App, Engine) {
    let p = default_profile();
    let router = RouterKind::Adaptive.build(None, 10, 10, false).expect("router");
    let spec = p.simulator.clone();
    let (mut e, _chip) = backend::simulated_camera(p, &spec, 1, router, Default::default()).expect("camera engine");
    e.dispense(0).expect("dispense");
    let mut app = App::new(true);
    let snap = telemetry::snapshot(&mut e, false, Duration::from_millis(250), 0);
    app.on_telemetry(Telemetry::Snapshot(Box::new(snap)));
    (app, e)
}

/// Runs the jobs among `commands` on `e` as the worker would, giving `app` what they return.
fn run_jobs(commands: Vec<Command>, e: &mut Engine, app: &mut App) -> Vec<&'static str> {
    let mut labels = Vec::new();
    for c in commands {
        let Command::Job(job) = c else {
            panic!("{c:?} is not a job")
        };
        labels.push(job.label());
        for t in job.run(e) {
            app.on_telemetry(t);
        }
    }
    labels
}

#[test]
fn camera_keys_choose_and_move_corners_and_leave() {
    let (mut app, mut e) = camera_scene();
    let corners = |e: &mut Engine| e.camera_view(None).expect("camera").corners;
    let start = corners(&mut e);
    let asked = app.on_key(key(KeyCode::Char('N')));
    assert_eq!(run_jobs(asked, &mut e, &mut app), ["camera picture"]);
    assert_eq!(app.mode, Mode::Camera(0));
    let picture = app.picture.as_ref().expect("the picture came back");
    let fit = dmfb::tui::layout::camera_box((80, 24), false);
    let thumb = picture.thumbnail.as_ref().expect("a thumbnail at the screen's size");
    assert!(
        thumb.width <= fit.0 && thumb.height <= fit.1,
        "{}x{} in {fit:?}",
        thumb.width,
        thumb.height
    );
    assert_eq!(app.on_tick().len(), 1, "the camera screen asks for pictures");
    let moved = |app: &mut App, e: &mut Engine, code| {
        let c = app.on_key(key(code));
        run_jobs(c, e, app);
        corners(e)
    };
    let after = moved(&mut app, &mut e, KeyCode::Right);
    assert_eq!(after[0], [start[0][0] + 1.0, start[0][1]]);
    let after = moved(&mut app, &mut e, KeyCode::Char('K'));
    assert_eq!(after[0], [start[0][0] + 1.0, start[0][1] - 10.0]);
    assert_eq!(app.on_key(key(KeyCode::Char('3'))), vec![]);
    let after = moved(&mut app, &mut e, KeyCode::Char('h'));
    assert_eq!(after[2], [start[2][0] - 1.0, start[2][1]]);
    assert!(
        app.log.back().is_some_and(|l| l.contains("camera corner 3 moved")),
        "{:?}",
        app.log.back()
    );
    app.on_key(key(KeyCode::Tab));
    assert_eq!(app.mode, Mode::Camera(3));
    let w = app.on_key(key(KeyCode::Char('w')));
    assert_eq!(run_jobs(w, &mut e, &mut app), ["save corners"]);
    assert!(
        app.log
            .back()
            .is_some_and(|l| l.contains("corners not saved") || l.contains("written")),
        "{:?}",
        app.log.back()
    );
    assert_eq!(
        app.on_key(key(KeyCode::Char('x'))),
        vec![Command::AllOff],
        "the panic key works here too"
    );
    assert_eq!(app.on_key(key(KeyCode::Esc)), vec![]);
    assert_eq!(app.mode, Mode::Normal);
    assert!(
        app.picture.is_none() && app.on_tick().is_empty(),
        "no pictures asked for after"
    );
    let mut plain = scene(default_profile(), false);
    assert_eq!(plain.on_key(key(KeyCode::Char('N'))), vec![]);
    assert!(
        plain.log.back().is_some_and(|l| l.contains("no camera")),
        "{:?}",
        plain.log.back()
    );
    assert_eq!(plain.mode, Mode::Normal);
}

#[test]
fn the_camera_screen_shows_the_frame_the_corners_and_the_keys() {
    let (mut app, mut e) = camera_scene();
    let asked = app.on_key(key(KeyCode::Char('N')));
    run_jobs(asked, &mut e, &mut app);
    let t = render(&app, 80, 24);
    let buf = t.backend().buffer();
    let text: String = buf.content().iter().map(|c| c.symbol()).collect();
    assert!(
        text.contains("camera 640x480: corners (150,60) (500,75) (520,430) (130,415)"),
        "{text}"
    );
    assert!(text.contains("camera corner 1 at (150.0, 60.0)"), "{text}");
    let picture = buf.content().iter().filter(|c| c.symbol() == "▀").count();
    assert!(
        picture == 42 * 16 - 4,
        "{picture} picture cells: 640x480 in 78x32 px is 42x32 px, less the four corner marks"
    );
    let magenta = buf.content().iter().filter(|c| c.fg == Color::Rgb(255, 0, 255)).count();
    assert!(magenta > 50, "{magenta} cells of grid line");
    let one = buf
        .content()
        .iter()
        .find(|c| c.symbol() == "1" && c.bg == Color::Yellow);
    assert!(one.is_some(), "corner 1 marked as the one being moved");
    for size in [(20, 8), (200, 60), (5, 3)] {
        render(&app, size.0, size.1);
    }
}

#[test]
fn r_keeps_the_consoles_model_for_the_routers_of_its_family_only() {
    let mut app = App::new(false);
    let mut e = engine(Profile::minimal(5, 5));
    app.on_telemetry(Telemetry::Snapshot(Box::new(telemetry::snapshot(
        &mut e,
        false,
        Duration::from_millis(250),
        0,
    ))));
    let model = std::path::PathBuf::from("my-rl.onnx");
    app.model = Some((ModelFamily::Rl, model.clone()));
    assert_eq!(app.model_for(RouterKind::RlOnline), Some(model.clone()));
    assert_eq!(app.model_for(RouterKind::Rl), Some(model));
    assert_eq!(app.model_for(RouterKind::RlHealth), None, "another family: its default");
    assert_eq!(app.model_for(RouterKind::Static), None);
    let before = app.snap.as_ref().expect("snap").router;
    match &app.on_key(key(KeyCode::Char('R')))[..] {
        [Command::SetRouter(k, m)] => {
            assert_eq!(*k, before.next());
            assert_eq!(*m, app.model_for(before.next()));
        }
        other => panic!("{other:?}"),
    }
}

/// The fabricated 6×6 with NuIP loaded, `cycles` cycles into the assay, a droplet dispensed by
/// hand beside it, and a long log line.
fn assay_scene(cycles: usize) -> App {
    use dmfb::assay::{Executor, Plan, Protocol};
    use dmfb::engine::bench_state::BenchState;
    use dmfb::engine::driver::Driver;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let p = Profile::load(&root.join("profiles/fabricated-6x6.toml")).expect("profile");
    // Relative, so that the assay's title (which names the file) is the same in every checkout.
    let plan = Plan::new(
        &Protocol::load(std::path::Path::new("protocols/nuip.toml")).expect("nuip"),
        &p,
    )
    .expect("plan");
    let router = RouterKind::Adaptive.build(None, 6, 6, false).expect("router");
    let spec = p.simulator.clone();
    let mut e = backend::simulated(p, &spec, 1, router).expect("engine").0;
    let mut ex = Executor::new(&plan, &e, Some(1));
    for _ in 0..cycles {
        ex.step(&mut e).expect("assay cycle");
    }
    let mut snap = telemetry::snapshot(&mut e, true, Duration::from_millis(1000), 0);
    snap.driver = Some(ex.status(&e));
    snap.state = BenchState::AssayRunning;
    let mut app = App::new(false);
    app.on_telemetry(Telemetry::Snapshot(Box::new(snap)));
    app.on_telemetry(Telemetry::Events(e.take_events()));
    app.say(
        "the chip's age on reopening: (0,0) 12, (0,1) 40, (1,1) 3, (2,2) 310, (2,3) 297, (3,2) 305, (3,3) 288, \
         (4,1) 51 firings; the most worn electrode is (2,2)",
    );
    app.cursor = Coord::new(2, 2);
    app
}

#[test]
fn an_assay_on_the_fabricated_chip_matches_its_snapshots_at_three_sizes() {
    let app = assay_scene(12);
    for (w, h) in [(80, 24), (100, 30), (120, 40)] {
        let screen = render(&app, w, h).backend().to_string();
        insta::assert_snapshot!(format!("nuip_{w}x{h}"), screen);
        for must in [
            "x:ALL OFF",
            "q:quit",
            "ASSAY RUNNING",
            "mx",
            "mg",
            "dt",
            "assay NuIP",
            "droplets",
            "(2,2)",
        ] {
            assert!(screen.contains(must), "{w}x{h}: '{must}' not on screen\n{screen}");
        }
    }
}

#[test]
fn a_long_log_line_wraps_and_the_log_scrolls() {
    let mut app = assay_scene(0);
    let screen = render(&app, 80, 24).backend().to_string();
    assert!(
        screen.contains("most worn electrode is (2,2)"),
        "the end of the wrapped line\n{screen}"
    );
    for i in 0..20 {
        app.say(format!("line {i}"));
    }
    let newest = render(&app, 80, 24).backend().to_string();
    assert!(newest.contains("line 19") && !newest.contains("line 5 "));
    app.on_key(key(KeyCode::PageUp));
    app.on_key(key(KeyCode::PageUp));
    let older = render(&app, 80, 24).backend().to_string();
    assert!(older.contains("line 11") && !older.contains("line 19"), "{older}");
    assert!(older.contains("newer below"), "the log says it is scrolled\n{older}");
    app.on_key(key(KeyCode::End));
    assert!(render(&app, 80, 24).backend().to_string().contains("line 19"));
}

#[test]
fn below_the_smallest_size_the_console_says_so_and_still_stops() {
    let mut app = scene(default_profile(), false);
    let screen = render(&app, 50, 12).backend().to_string();
    insta::assert_snapshot!("too_small_50x12", screen);
    assert!(screen.contains("too small") && screen.contains("x: ALL OFF") && screen.contains("q: quit"));
    assert_eq!(app.on_key(key(KeyCode::Char('x'))), vec![Command::AllOff]);
    assert_eq!(app.on_key(key(KeyCode::Char('q'))), vec![Command::Quit]);
}

#[test]
fn every_mode_keeps_the_stop_key_on_the_key_bar_at_80_columns() {
    let mut app = scene(default_profile(), false);
    for mode in [
        Mode::Normal,
        Mode::PickReservoir,
        Mode::RouteDest(1),
        Mode::Typing(dmfb::tui::app::Prompt::Voltage(Coord::new(1, 1)), "150".into()),
    ] {
        app.mode = mode.clone();
        let screen = render(&app, 80, 24).backend().to_string();
        let bar = screen.lines().last().expect("a key bar").to_string();
        assert!(bar.contains("x:ALL OFF"), "{mode:?}: {bar}");
        assert!(bar.contains("quit"), "{mode:?}: {bar}");
    }
}
