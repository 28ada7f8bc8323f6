//! End to end in a real terminal (tmux): start the console, dispense, route a droplet to a chosen
//! electrode, see it arrive and the statistics change, quit with exit code 0 and a restored
//! terminal; then SIGHUP (as when an SSH session drops) and SIGTERM: terminal restored, board
//! all-off; and a whole session that vanishes.
//! Skipped with a message when tmux is missing, unless DMFB_REQUIRE_TMUX=1 (CI sets it).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

fn tmux(args: &[&str]) -> String {
    let out = Command::new("tmux").args(args).output().expect("run tmux");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn have_tmux() -> bool {
    let ok = Command::new("tmux")
        .arg("-V")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        assert!(
            std::env::var("DMFB_REQUIRE_TMUX").is_err(),
            "tmux is required (DMFB_REQUIRE_TMUX is set)"
        );
        eprintln!("SKIPPED: tmux not found; install tmux to run the terminal end-to-end tests");
    }
    ok
}

struct Session {
    name: String,
    dir: PathBuf,
}

impl Session {
    /// A tmux session running an interactive shell, 100×30.
    fn start(tag: &str) -> Self {
        let name = format!("dmfb-e2e-{tag}-{}", std::process::id());
        let dir = std::env::temp_dir().join(&name);
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        tmux(&["kill-session", "-t", &name]);
        // The console's default store goes in the session's own folder, not the user's.
        let shell = format!("env XDG_DATA_HOME={}/data sh", dir.display());
        tmux(&["new-session", "-d", "-s", &name, "-x", "100", "-y", "30", &shell]);
        Self { name, dir }
    }

    fn keys(&self, keys: &[&str]) {
        for k in keys {
            tmux(&["send-keys", "-t", &self.name, k]);
            std::thread::sleep(Duration::from_millis(40));
        }
    }

    fn type_line(&self, line: &str) {
        tmux(&["send-keys", "-t", &self.name, "-l", line]);
        tmux(&["send-keys", "-t", &self.name, "Enter"]);
    }

    fn screen(&self) -> String {
        tmux(&["capture-pane", "-p", "-t", &self.name])
    }

    fn wait_for(&self, what: &str) -> String {
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            let s = self.screen();
            if s.contains(what) {
                return s;
            }
            assert!(
                Instant::now() < deadline,
                "timed out waiting for '{what}'; screen:\n{s}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    fn wait_file(&self, name: &str) -> String {
        let p = self.dir.join(name);
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            if let Ok(s) = std::fs::read_to_string(&p)
                && !s.is_empty()
            {
                std::thread::sleep(Duration::from_millis(100));
                return std::fs::read_to_string(&p).unwrap_or(s);
            }
            assert!(
                Instant::now() < deadline,
                "timed out waiting for {}; screen:\n{}",
                p.display(),
                self.screen()
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Runs the console in the shell; afterwards the shell records the exit code and the tty modes.
    fn run_console(&self) {
        self.run_console_with("--period-ms 30");
    }

    /// [`Session::run_console`] with these `dmfb tui` arguments.
    fn run_console_with(&self, args: &str) {
        let bin = env!("CARGO_BIN_EXE_dmfb");
        let d = self.dir.display();
        self.type_line(&format!(
            "{bin} tui {args} 2>{d}/stderr; echo $? >{d}/rc; stty -a >{d}/stty; echo DONE"
        ));
    }

    fn alternate_screen(&self) -> bool {
        tmux(&["display", "-p", "-t", &self.name, "#{alternate_on}"]).trim() == "1"
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        tmux(&["kill-session", "-t", &self.name]);
    }
}

fn restored(s: &Session) {
    let stty = s.wait_file("stty");
    // Raw mode off again: canonical input and echo are back.
    assert!(
        stty.contains(" icanon") && stty.contains(" echo "),
        "terminal still raw:\n{stty}"
    );
    assert!(!s.alternate_screen(), "still on the alternate screen");
    s.wait_for("DONE");
}

#[test]
fn route_a_droplet_and_quit_in_a_real_terminal() {
    if !have_tmux() {
        return;
    }
    let s = Session::start("quit");
    s.run_console();
    s.wait_for("console ready");
    assert!(s.alternate_screen());
    s.keys(&["d", "1"]);
    s.wait_for("appeared at (0,4)");
    // Route the droplet under the cursor: the cursor goes to it, then to (6,3).
    s.keys(&["Right", "Right", "Right", "Right", "r"]);
    s.keys(&["Down", "Down", "Down", "Down", "Down", "Down", "Left", "Enter"]);
    s.wait_for("routing droplet #1 to (6,3)");
    let screen = s.wait_for("arrived in");
    assert!(
        screen.contains("#1 (6,3) idle"),
        "droplet at its destination:\n{screen}"
    );
    assert!(screen.contains("tasks 1"), "statistics changed:\n{screen}");
    s.keys(&["q"]);
    assert_eq!(s.wait_file("rc").trim(), "0");
    restored(&s);
    let stderr = std::fs::read_to_string(s.dir.join("stderr")).unwrap_or_default();
    assert!(stderr.contains("board all-off"), "stderr: {stderr}");
}

#[test]
fn the_console_remembers_the_chip_it_drove() {
    if !have_tmux() {
        return;
    }
    let s = Session::start("store");
    s.run_console();
    s.wait_for("unworn");
    s.keys(&["d", "1"]);
    s.wait_for("appeared at (0,4)");
    s.keys(&["q"]);
    assert_eq!(s.wait_file("rc").trim(), "0");
    s.wait_for("DONE");
    std::fs::remove_file(s.dir.join("rc")).expect("rc");
    s.run_console();
    let screen = s.wait_for("console ready");
    assert!(
        screen.contains("chip 'sim:sim-10x10': 1 cycles over 1 earlier runs"),
        "{screen}"
    );
    s.keys(&["q"]);
    assert_eq!(s.wait_file("rc").trim(), "0");
    let listing = Command::new(env!("CARGO_BIN_EXE_dmfb"))
        .arg("runs")
        .env("XDG_DATA_HOME", s.dir.join("data"))
        .output()
        .expect("dmfb runs");
    let listing = String::from_utf8_lossy(&listing.stdout);
    let tui_runs = listing
        .lines()
        .filter(|l| l.contains("sim:sim-10x10") && l.contains(" tui ") && l.contains("adaptive"))
        .count();
    assert_eq!(tui_runs, 2, "{listing}");
}

#[test]
fn a_recorded_run_replays_in_a_real_terminal() {
    if !have_tmux() {
        return;
    }
    let s = Session::start("replay");
    let bin = env!("CARGO_BIN_EXE_dmfb");
    let store = s.dir.join("bench.sqlite");
    let root = env!("CARGO_MANIFEST_DIR");
    let rec = Command::new(bin)
        .args([
            "sim",
            "--tasks",
            "5",
            "--profile",
            &format!("{root}/profiles/fabricated-6x6.toml"),
        ])
        .args(["--store", store.to_str().expect("utf-8")])
        .output()
        .expect("record a run");
    assert!(rec.status.success());
    let d = s.dir.display();
    s.type_line(&format!(
        "{bin} replay 1 --store {} 2>{d}/stderr; echo $? >{d}/rc; stty -a >{d}/stty; echo DONE",
        store.display()
    ));
    let start = s.wait_for("REPLAY run 1 row 0/");
    let total: String = start
        .split("row 0/")
        .nth(1)
        .expect("row count")
        .chars()
        .take_while(char::is_ascii_digit)
        .collect();
    s.keys(&["End"]);
    s.wait_for(&format!("row {total}/{total}"));
    s.keys(&["g", "7", "Enter"]);
    let at7 = s.wait_for("row 7/");
    // The log is the live console's event lines up to row 7, not raw rows (issue 48), and
    // names no key that replay lacks.
    assert!(at7.contains("droplet #"), "the events before row 7:\n{at7}");
    assert!(
        !at7.contains("row 7 cycle 7:") && !at7.contains("'d' dispenses"),
        "{at7}"
    );
    s.keys(&["Left", "Left"]);
    s.wait_for("row 5/");
    s.keys(&["q"]);
    assert_eq!(s.wait_file("rc").trim(), "0");
    restored(&s);
}

fn console_pid(s: &Session) -> String {
    let shell = tmux(&["display", "-p", "-t", &s.name, "#{pane_pid}"]);
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let out = Command::new("pgrep")
            .args(["-P", shell.trim()])
            .output()
            .expect("pgrep");
        let pid = String::from_utf8_lossy(&out.stdout)
            .lines()
            .next()
            .unwrap_or("")
            .trim()
            .to_string();
        if !pid.is_empty() {
            return pid;
        }
        assert!(Instant::now() < deadline, "console process not found");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Sends `signal` (number `num`) to a console that is routing: terminal restored, board all-off,
/// exit code 128 + `num`.
fn signal_stops_the_console(tag: &str, signal: &str, num: i32) {
    if !have_tmux() {
        return;
    }
    let s = Session::start(tag);
    s.run_console();
    s.wait_for("console ready");
    // One `t` on an empty chip both dispenses and routes.
    s.keys(&["t"]);
    s.wait_for("routing droplet #1");
    let pid = console_pid(&s);
    Command::new("kill").args([signal, &pid]).status().expect("kill");
    assert_eq!(
        s.wait_file("rc").trim(),
        (128 + num).to_string(),
        "exit code 128 + {signal}"
    );
    restored(&s);
    let stderr = std::fs::read_to_string(s.dir.join("stderr")).unwrap_or_default();
    assert!(stderr.contains("board all-off"), "stderr: {stderr}");
    assert!(stderr.contains(&format!("stopped by signal {num}")), "stderr: {stderr}");
}

#[test]
fn sighup_restores_the_terminal_and_leaves_the_board_all_off() {
    signal_stops_the_console("hup", "-HUP", 1);
}

#[test]
fn sigterm_restores_the_terminal_and_leaves_the_board_all_off() {
    signal_stops_the_console("term", "-TERM", 15);
}

#[test]
fn a_dropped_session_still_leaves_the_board_all_off() {
    if !have_tmux() {
        return;
    }
    // The whole terminal goes away (tmux kill-session: SIGHUP and a dead pty), as over SSH.
    let s = Session::start("drop");
    let bin = env!("CARGO_BIN_EXE_dmfb");
    let d = s.dir.display();
    s.type_line(&format!("{bin} tui --period-ms 30 2>{d}/stderr; echo $? >{d}/rc"));
    s.wait_for("console ready");
    s.keys(&["t"]);
    s.wait_for("appeared at");
    tmux(&["kill-session", "-t", &s.name]);
    let stderr_path = Path::new(&s.dir).join("stderr");
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let stderr = std::fs::read_to_string(&stderr_path).unwrap_or_default();
        if stderr.contains("board all-off") {
            break;
        }
        assert!(Instant::now() < deadline, "no all-off confirmation; stderr: {stderr}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn a_dumb_terminal_is_told_what_the_console_needs() {
    if !have_tmux() {
        return;
    }
    let s = Session::start("dumb");
    let bin = env!("CARGO_BIN_EXE_dmfb");
    let d = s.dir.display();
    s.type_line(&format!("TERM=dumb {bin} tui --no-store 2>{d}/stderr; echo $? >{d}/rc"));
    assert_eq!(s.wait_file("rc").trim(), "2");
    let stderr = std::fs::read_to_string(s.dir.join("stderr")).unwrap_or_default();
    assert!(
        stderr.contains("cursor addressing") && stderr.contains("'dumb'"),
        "{stderr}"
    );
}

#[test]
fn eval_on_a_terminal_shows_progress_on_stderr_and_keeps_stdout_json() {
    if !have_tmux() {
        return;
    }
    let s = Session::start("progress");
    let bin = env!("CARGO_BIN_EXE_dmfb");
    let d = s.dir.display();
    s.type_line(&format!(
        "{bin} eval --tasks 5000 --seeds 2 --json >{d}/out.json; echo $? >{d}/rc; echo DONE"
    ));
    let screen = s.wait_for("eta");
    assert!(screen.contains("/30000 tasks"), "progress bar:\n{screen}");
    assert_eq!(s.wait_file("rc").trim(), "0");
    let out = std::fs::read_to_string(s.dir.join("out.json")).expect("out.json");
    let v: serde_json::Value = serde_json::from_str(&out).expect("stdout is only the JSON");
    assert_eq!(v["tasks"], 5000);
}

/// The console with the NuIP protocol loaded on the fabricated chip.
fn nuip_console(tag: &str) -> Session {
    let s = Session::start(tag);
    let root = env!("CARGO_MANIFEST_DIR");
    s.run_console_with(&format!(
        "--profile {root}/profiles/fabricated-6x6.toml --protocol {root}/protocols/nuip.toml --period-ms 10"
    ));
    s.wait_for("console ready");
    s
}

#[test]
fn nuip_runs_to_the_end_in_the_console() {
    if !have_tmux() {
        return;
    }
    let s = nuip_console("nuip");
    // The header's state at each stage: idle before anything started, the assay running,
    // then done (issue 48: it said RUNNING at all three).
    let before = s.wait_for("assay NuIP");
    assert!(before.contains(" IDLE "), "nothing started yet:\n{before}");
    s.keys(&["A"]);
    s.wait_for(" ASSAY RUNNING ");
    let screen = s.wait_for("complete in");
    let screen = if screen.contains(" ASSAY DONE ") {
        screen
    } else {
        s.wait_for(" ASSAY DONE ")
    };
    assert!(screen.contains("18/18 steps done"), "every step done:\n{screen}");
    assert!(
        screen.contains("reading resuspended"),
        "the detector reading:\n{screen}"
    );
    assert!(!screen.contains("failed  "), "no step failed:\n{screen}");
    // Each step once by its operation: a label of the file's own after it, "mix" not twice.
    assert!(screen.contains("14 dispense: resuspension buffer"), "{screen}");
    assert!(screen.contains("12 incubate with detection complex"), "{screen}");
    assert!(
        !screen.contains("incubate incubate") && !screen.contains("mix: mix"),
        "{screen}"
    );
    s.keys(&["q"]);
    assert_eq!(s.wait_file("rc").trim(), "0");
    restored(&s);
}

#[test]
fn aborting_an_assay_leaves_the_board_all_off() {
    if !have_tmux() {
        return;
    }
    let s = nuip_console("abort");
    s.keys(&["A"]);
    s.wait_for("step 4 (mix) started");
    s.keys(&["X"]);
    let screen = s.wait_for("board all-off");
    assert!(screen.contains("assay aborted at cycle"), "{screen}");
    let screen = if screen.contains(" ABORTED ") {
        screen
    } else {
        s.wait_for(" ABORTED ")
    };
    assert!(!screen.contains("RUNNING"), "the header after the abort:\n{screen}");
    assert!(!screen.contains("18/18 steps done"), "stopped mid-run:\n{screen}");
    s.keys(&["q"]);
    assert_eq!(s.wait_file("rc").trim(), "0");
    restored(&s);
    let stderr = std::fs::read_to_string(s.dir.join("stderr")).unwrap_or_default();
    assert!(stderr.contains("board all-off"), "stderr: {stderr}");
}

/// Three droplets dispensed and given tasks at once in the console with `router`: all arrive and
/// none is given up.
fn three_droplets_routed_at_once_all_arrive(router: &str) {
    if !have_tmux() {
        return;
    }
    let s = Session::start(router);
    s.run_console_with(&format!("--router {router} --period-ms 30"));
    s.wait_for("console ready");
    for (n, r) in ["1", "2", "3"].iter().enumerate() {
        s.keys(&["d", r]);
        s.wait_for(&format!("droplet #{} appeared", n + 1));
    }
    s.keys(&["t", "t", "t"]);
    let screen = s.wait_for("tasks 3 ");
    assert!(screen.contains(router), "{screen}");
    assert!(!screen.contains("given up 1"), "{screen}");
    s.keys(&["q"]);
    assert_eq!(s.wait_file("rc").trim(), "0");
    restored(&s);
}

#[test]
fn three_droplets_routed_at_once_with_the_space_time_planner_all_arrive() {
    three_droplets_routed_at_once_all_arrive("space-time");
}

#[test]
fn three_droplets_routed_at_once_with_the_marl_team_all_arrive() {
    three_droplets_routed_at_once_all_arrive("marl");
}

#[test]
fn camera_corners_are_nudged_and_written_into_the_profile_from_the_console() {
    if !have_tmux() {
        return;
    }
    let s = Session::start("camera");
    let profile = s.dir.join("chip.toml");
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/sim-10x10.toml");
    std::fs::copy(shipped, &profile).expect("copy the profile");
    s.run_console_with(&format!(
        "--camera --no-store --period-ms 30 --profile {}",
        profile.display()
    ));
    s.wait_for("console ready");
    s.keys(&["N"]);
    s.wait_for("camera corner 1 at (150.0, 60.0)");
    // The picture comes with the engine's next snapshot, after it heard the console ask.
    let screen = s.wait_for("▀");
    assert!(screen.contains("camera 640x480"), "{screen}");
    s.keys(&["L", "l", "Tab", "j"]);
    s.wait_for("camera corner 2 moved to (500.0, 76.0)");
    s.keys(&["w"]);
    s.wait_for("camera corners written to");
    let saved = dmfb::profile::Profile::load(&profile).expect("the written profile loads");
    let corners = saved.camera.expect("a [camera] section").corners;
    assert_eq!(corners[..2], [[161.0, 60.0], [500.0, 76.0]]);
    let text = std::fs::read_to_string(&profile).expect("read");
    assert!(text.starts_with("# The default chip"), "comments kept:\n{text}");
    s.keys(&["Escape", "q"]);
    assert_eq!(s.wait_file("rc").trim(), "0");
    restored(&s);
}

/// `--backend pi` where there is no bench: a build without the bench features refuses it as bad
/// input (exit 2) and says how to build them; with them (CI's second pass), on a machine that is
/// not the Pi, it fails (exit 1) naming the board it could not open. The terminal as it was.
#[test]
fn the_bench_backend_without_a_bench_is_a_clear_refusal() {
    if !have_tmux() {
        return;
    }
    let s = Session::start("nobench");
    let root = env!("CARGO_MANIFEST_DIR");
    s.run_console_with(&format!(
        "--backend pi --no-store --profile {root}/profiles/fabricated-6x6.toml"
    ));
    restored(&s);
    let rc = s.wait_file("rc");
    let err = std::fs::read_to_string(s.dir.join("stderr")).expect("stderr");
    assert!(!err.contains("panicked"), "{err}");
    if cfg!(all(feature = "pi", feature = "camera")) {
        assert_eq!(rc.trim(), "1", "stderr: {err}");
        assert!(
            err.contains("backend 'pi': cannot open the relay board"),
            "the failure should name the board: {err}"
        );
    } else {
        assert_eq!(rc.trim(), "2", "stderr: {err}");
        assert!(
            err.contains("--features pi,camera"),
            "the refusal should say how to build the bench: {err}"
        );
        assert!(err.contains("--backend pi"), "and what asked for it: {err}");
    }
}

/// The header's cycle count, as the screen shows it.
fn cycle_count(screen: &str) -> Option<u64> {
    let after = screen.split("| cycle ").nth(1)?;
    after.split_whitespace().next()?.parse().ok()
}

/// Pastes `text` into the session's pane through a tmux buffer: as typed keys, or (with
/// `bracketed`) as a bracketed paste when the program asked for one.
fn paste(s: &Session, text: &str, bracketed: bool) {
    let file = s.dir.join("paste.txt");
    std::fs::write(&file, text).expect("write the paste");
    let buffer = format!("{}-paste", s.name);
    tmux(&["load-buffer", "-b", &buffer, &file.display().to_string()]);
    let mut args = vec!["paste-buffer", "-d", "-b", &buffer, "-t", &s.name];
    if bracketed {
        args.push("-p");
    }
    tmux(&args);
}

/// Waits until the screen shows ALL OFF taken and the header paused; returns the time it took.
fn until_all_off(s: &Session, since: Instant) -> (Duration, String) {
    loop {
        let screen = s.screen();
        if screen.contains("ALL OFF: board de-energised") && screen.contains(" ALL OFF ") {
            return (since.elapsed(), screen);
        }
        assert!(
            since.elapsed() < Duration::from_secs(30),
            "ALL OFF never shown:\n{screen}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Issue 44 §1: 100 000 pasted keys (none of them a stop key) and then `x`, while the frame
/// fires every 10 ms: ALL OFF shows within a second and the cycle counter stops.
#[test]
fn all_off_is_not_delayed_by_a_flood_of_keys() {
    if !have_tmux() {
        return;
    }
    let s = Session::start("flood");
    s.run_console_with("--no-store --period-ms 10");
    s.wait_for("console ready");
    s.keys(&["a", "F"]);
    s.type_line("99999999");
    s.wait_for("firing 1 electrodes x99999999");
    // Keys that act (step, fire, route, task, speed, view, router, prompts) but never stop or quit.
    let flood: String = "sft+-mRc af".chars().cycle().take(100_000).collect();
    paste(&s, &flood, false);
    let sent = Instant::now();
    tmux(&["send-keys", "-t", &s.name, "x"]);
    let (took, screen) = until_all_off(&s, sent);
    eprintln!("paste of 100 000 keys, then x: ALL OFF on screen after {took:?}");
    assert!(took < Duration::from_secs(1), "ALL OFF took {took:?}:\n{screen}");
    let first = cycle_count(&screen).expect("a cycle count");
    std::thread::sleep(Duration::from_millis(1000));
    let later = cycle_count(&s.screen()).expect("a cycle count");
    assert_eq!(first, later, "cycles went on after ALL OFF");
    s.keys(&["q"]);
    assert_eq!(s.wait_file("rc").trim(), "0");
    restored(&s);
}

/// Issue 44 §1: a bracketed paste into the repeat prompt is one event, clipped to the prompt,
/// the Enter after it is kept, and `x` after a paste of 100 000 characters still stops at once.
#[test]
fn a_paste_is_one_event_clipped_to_the_prompt() {
    if !have_tmux() {
        return;
    }
    let s = Session::start("paste");
    s.run_console_with("--no-store --period-ms 10");
    s.wait_for("console ready");
    s.keys(&["a", "F"]);
    paste(&s, &"7".repeat(3000), true);
    s.keys(&["Enter"]);
    s.wait_for("fire refused: the entry is longer than 12 characters");
    s.keys(&["F"]);
    paste(&s, "25", true);
    s.keys(&["Enter"]);
    s.wait_for("firing 1 electrodes x25");
    paste(&s, &"s".repeat(100_000), true);
    let sent = Instant::now();
    tmux(&["send-keys", "-t", &s.name, "x"]);
    let (took, screen) = until_all_off(&s, sent);
    eprintln!("bracketed paste of 100 000 characters, then x: ALL OFF after {took:?}");
    assert!(took < Duration::from_secs(1), "ALL OFF took {took:?}:\n{screen}");
    let cycles = cycle_count(&screen).expect("a cycle count");
    assert!(cycles < 1_000, "the pasted 's' keys stepped the chip: {cycles} cycles");
    s.keys(&["q"]);
    assert_eq!(s.wait_file("rc").trim(), "0");
    restored(&s);
}
