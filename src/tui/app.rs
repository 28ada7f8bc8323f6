//! The console's state and its update: keys become engine commands, telemetry replaces the
//! snapshot. No I/O here, so key sequences are unit-tested directly.

use super::session;
use crate::chip::{Coord, DropletId, Frame};
use crate::engine::Event;
use crate::engine::telemetry::{Snapshot, Telemetry};
use crate::engine::worker::Command;
use crate::route::{LearningStats, ModelFamily, RouterKind};
use ratatui::crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use std::collections::{BTreeSet, VecDeque};
use std::path::PathBuf;

/// The seed stream the console's random tasks are drawn from.
const RANDOM_TASK_SEED: u64 = 11;

/// Lines kept in the event log.
pub const LOG_CAP: usize = 200;

/// What the grid shades.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    /// Droplets, destinations, energised electrodes.
    Live,
    /// Estimated health (heat shading).
    Health,
    /// Actuation counts.
    Counts,
    /// Failed moves per electrode (the chip's failures, kept by the store across runs).
    Failures,
    /// True health (simulator only).
    Truth,
}

impl View {
    /// The view's name for the title bar.
    pub fn name(self) -> &'static str {
        match self {
            View::Live => "live",
            View::Health => "health est.",
            View::Counts => "counts",
            View::Failures => "failures",
            View::Truth => "true health",
        }
    }
}

/// The longest entry a prompt takes, characters; one more is kept so that Enter can refuse
/// an entry that was too long instead of reading its first part.
pub const PROMPT_LEN: usize = 12;

/// Whether a prompt takes the character `ch` (anything printable: the whole entry is parsed on
/// Enter, and refused unless it is all one number).
fn accepts(ch: char) -> bool {
    !ch.is_control()
}

/// The emergency-stop keys (`x`, `!`): ALL OFF in every mode of the console (the keys the
/// input thread sends straight to the engine, [`super::input::stop_command`]).
pub fn is_stop_key(key: &KeyEvent) -> bool {
    super::input::stop_command(key) == Some(Command::AllOff)
}

/// What a typed number is for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Prompt {
    /// Times to fire the manual frame.
    Repeat,
    /// Drive voltage of an electrode.
    Voltage(Coord),
}

impl Prompt {
    /// What the prompt sets, for its refusals.
    fn what(self) -> &'static str {
        match self {
            Prompt::Repeat => "fire",
            Prompt::Voltage(_) => "voltage",
        }
    }
}

/// Input mode.
#[derive(Debug, Clone, PartialEq)]
pub enum Mode {
    /// Moving the cursor, single-key actions.
    Normal,
    /// The help overlay.
    Help,
    /// Choosing a reservoir to dispense from (digit keys).
    PickReservoir,
    /// Choosing droplet `0`'s destination with the cursor.
    RouteDest(DropletId),
    /// Typing a number.
    Typing(Prompt, String),
    /// Replaying a recorded run (`dmfb replay`): the replay reads the keys; the status line
    /// says which.
    Replay(String),
    /// The camera view, nudging registration corner `0` (0 top-left, clockwise).
    Camera(usize),
}

/// The console's state.
#[derive(Debug, Clone)]
pub struct App {
    /// The latest engine snapshot.
    pub snap: Option<Snapshot>,
    /// The cursor electrode.
    pub cursor: Coord,
    /// Input mode.
    pub mode: Mode,
    /// What the grid shades.
    pub view: View,
    /// Electrodes selected for a manual frame.
    pub manual: BTreeSet<Coord>,
    /// Event log, newest last.
    pub log: VecDeque<String>,
    /// Set when the operator quits.
    pub quit: bool,
    /// Whether the terminal renders 24-bit colour.
    pub truecolor: bool,
    /// Whether the side panel shows the charts instead of the droplets and statistics.
    pub charts: bool,
    /// Cycles per task of the chip's earlier runs (from the store), oldest first.
    pub history: Vec<u64>,
    /// The camera's last picture asked for, while the camera screen is up.
    pub picture: Option<crate::board::CameraView>,
    /// Random tasks asked for (`t`), each seeding its own draw.
    pub random_tasks: u64,
    /// The `--model` the console was started with and the family it serves.
    pub model: Option<(ModelFamily, PathBuf)>,
    /// Cycles of each task completed in this run, oldest first (from the engine's events).
    pub run_tasks: Vec<u64>,
    /// The learning router's curve: (episodes, mean recent reward) each time episodes grew.
    pub learning_curve: Vec<(f64, f64)>,
    /// The terminal's size (columns, rows), for the camera view's picture.
    pub term_size: (u16, u16),
    /// How many log entries the log view is scrolled up from the newest (0: following).
    pub log_scroll: usize,
    /// The router and cycle period last asked for and not yet in a snapshot: `R`, `+` and `-`
    /// pressed several times before the engine answers go on from what was asked.
    pub asked: (Option<RouterKind>, Option<u64>),
}

impl App {
    /// A console with no snapshot yet.
    pub fn new(truecolor: bool) -> Self {
        Self {
            snap: None,
            cursor: Coord::new(0, 0),
            mode: Mode::Normal,
            view: View::Live,
            manual: BTreeSet::new(),
            log: VecDeque::new(),
            quit: false,
            truecolor,
            charts: false,
            history: Vec::new(),
            model: None,
            picture: None,
            random_tasks: 0,
            run_tasks: Vec::new(),
            learning_curve: Vec::new(),
            term_size: (80, 24),
            log_scroll: 0,
            asked: (None, None),
        }
    }

    /// Appends a log line.
    pub fn say(&mut self, line: impl Into<String>) {
        if self.log.len() >= LOG_CAP {
            self.log.pop_front();
        }
        self.log.push_back(line.into());
        // Scrolled up, the view stays on the entries it shows.
        if self.log_scroll > 0 {
            self.log_scroll = (self.log_scroll + 1).min(self.log.len().saturating_sub(1));
        }
    }

    /// Scrolls the log for PgUp, PgDn and End (in every mode); false for any other key.
    fn scroll_log(&mut self, code: KeyCode) -> bool {
        const PAGE: usize = 4;
        let most = self.log.len().saturating_sub(1);
        self.log_scroll = match code {
            KeyCode::PageUp => (self.log_scroll + PAGE).min(most),
            KeyCode::PageDown => self.log_scroll.saturating_sub(PAGE),
            KeyCode::End => 0,
            _ => return false,
        };
        true
    }

    /// Takes in telemetry from the worker.
    pub fn on_telemetry(&mut self, t: Telemetry) {
        match t {
            Telemetry::Snapshot(s) => {
                let before = self.snap.as_ref().and_then(|p| p.learning);
                self.on_snapshot(*s, before);
            }
            Telemetry::Update(u) => {
                // An update without a snapshot before it has nothing to apply to.
                if let Some(mut s) = self.snap.take() {
                    let before = s.learning;
                    s.apply(*u);
                    self.on_snapshot(s, before);
                }
            }
            Telemetry::Events(events) => events.into_iter().for_each(|e| self.on_event(e)),
            Telemetry::Log(lines) => lines.into_iter().for_each(|l| self.say(l)),
            Telemetry::Camera(view) => self.picture = view.map(|v| *v),
            Telemetry::Stopped => self.say("engine stopped; board all-off"),
        }
    }

    /// Takes in the engine's state now; `before` is what learning stood at in the last one.
    fn on_snapshot(&mut self, s: Snapshot, before: Option<LearningStats>) {
        let (rows, cols) = s.size;
        self.cursor = Coord::new(
            self.cursor.row.min(rows.saturating_sub(1)),
            self.cursor.col.min(cols.saturating_sub(1)),
        );
        self.note_learning(&s);
        self.note_discarded(&s, before);
        if self.asked.0 == Some(s.router) {
            self.asked.0 = None;
        }
        if self.asked.1 == Some(s.period_ms) {
            self.asked.1 = None;
        }
        self.snap = Some(s);
    }

    /// The model file the console was started with, for `kind` when it is of that model's
    /// family (`R` keeps `--model` for the routers it serves).
    pub fn model_for(&self, kind: RouterKind) -> Option<PathBuf> {
        let (family, path) = self.model.as_ref()?;
        (kind.model_family() == Some(*family)).then(|| path.clone())
    }

    /// Logs an engine event; a completed task's cycles join this run's chart.
    fn on_event(&mut self, e: Event) {
        match e {
            Event::Arrived { cycles, .. } => self.run_tasks.push(cycles),
            // The assay's lines reach the log from its driver already.
            Event::Assay(_) => return,
            _ => {}
        }
        self.say(e.to_string());
    }

    /// Says so when the learning router discarded another update.
    fn note_discarded(&mut self, s: &Snapshot, before: Option<LearningStats>) {
        let before = before.map_or(0, |l| l.discarded);
        if let Some(l) = s.learning.filter(|l| l.discarded > before) {
            self.say(format!(
                "learning: an update failed (weights not finite) and was discarded ({} so far); \
                 routing goes on with the policy before it",
                l.discarded
            ));
        }
    }

    /// Adds a point to the learning curve when the learning router finished more episodes.
    fn note_learning(&mut self, s: &Snapshot) {
        const CAP: usize = 2000;
        let Some(l) = s.learning else { return };
        let last = self.learning_curve.last().map_or(0.0, |p| p.0);
        if (l.episodes as f64) < last {
            self.learning_curve.clear(); // another learner: a new curve
        }
        if l.episodes as f64 > last || (self.learning_curve.is_empty() && l.episodes > 0) {
            if self.learning_curve.len() >= CAP {
                self.learning_curve.drain(..CAP / 2);
            }
            self.learning_curve.push((l.episodes as f64, l.recent_reward));
        }
    }

    fn droplet_at(&self, c: Coord) -> Option<DropletId> {
        self.snap.as_ref()?.droplets.iter().find(|d| d.pos == c).map(|d| d.id)
    }

    /// Moves the cursor for an arrow or h/j/k/l key; false for any other key.
    pub fn move_cursor(&mut self, key: KeyCode) -> bool {
        let (rows, cols) = self.snap.as_ref().map_or((1, 1), |s| s.size);
        let c = self.cursor;
        self.cursor = match key {
            KeyCode::Up | KeyCode::Char('k') => Coord::new(c.row.saturating_sub(1), c.col),
            KeyCode::Down | KeyCode::Char('j') => Coord::new((c.row + 1).min(rows - 1), c.col),
            KeyCode::Left | KeyCode::Char('h') => Coord::new(c.row, c.col.saturating_sub(1)),
            KeyCode::Right | KeyCode::Char('l') => Coord::new(c.row, (c.col + 1).min(cols - 1)),
            _ => return false,
        };
        true
    }

    /// Handles one key; returns the commands to send to the engine. The stop keys act in every
    /// mode (a prompt, a route, the help), before anything else.
    pub fn on_key(&mut self, key: KeyEvent) -> Vec<Command> {
        if key.modifiers.contains(KeyModifiers::CONTROL) && key.code == KeyCode::Char('c') {
            self.quit = true;
            return vec![Command::Quit];
        }
        if is_stop_key(&key) && !matches!(self.mode, Mode::Replay(_)) {
            // A prompt, a route or the help is left; the camera view stays on screen.
            if !matches!(self.mode, Mode::Camera(_)) {
                self.mode = Mode::Normal;
            }
            self.manual.clear();
            return vec![Command::AllOff];
        }
        if self.scroll_log(key.code) {
            return Vec::new();
        }
        match self.mode.clone() {
            Mode::Help => {
                self.mode = Mode::Normal;
                Vec::new()
            }
            Mode::PickReservoir => self.key_pick_reservoir(key.code),
            Mode::RouteDest(id) => self.key_route(id, key.code),
            Mode::Typing(prompt, text) => self.key_typing(prompt, text, key.code),
            Mode::Normal => self.key_normal(key.code),
            Mode::Camera(corner) => self.key_camera(corner, key.code),
            Mode::Replay(_) => Vec::new(),
        }
    }

    /// Takes a bracketed paste: into a prompt, what of it the prompt accepts, clipped to the
    /// prompt's length; anywhere else it is ignored (a paste is text, not keys to act on).
    pub fn on_paste(&mut self, text: &str) {
        let Mode::Typing(prompt, mut typed) = self.mode.clone() else {
            self.say(format!(
                "paste ignored ({} characters): the console takes keys; paste only into a number prompt",
                text.chars().count()
            ));
            return;
        };
        let before = typed.chars().count();
        typed.extend(
            text.chars()
                .filter(|c| accepts(*c))
                .take((PROMPT_LEN + 1).saturating_sub(before)),
        );
        let refused = text.chars().count() - (typed.chars().count() - before);
        if refused > 0 {
            self.say(format!("paste clipped: {refused} characters not taken by the prompt"));
        }
        self.mode = Mode::Typing(prompt, typed);
    }

    /// The command asking the engine for the camera picture at the terminal's size.
    pub fn camera_request(&self) -> Command {
        let beside = self.snap.as_ref().is_some_and(|s| s.driver.is_some());
        Command::Job(session::camera_picture(super::layout::camera_box(
            self.term_size,
            beside,
        )))
    }

    /// What the console asks of the engine at each render tick: the camera's picture while the
    /// camera screen is up.
    pub fn on_tick(&self) -> Vec<Command> {
        match self.mode {
            Mode::Camera(_) => vec![self.camera_request()],
            _ => Vec::new(),
        }
    }

    /// Camera mode: digits and Tab choose a corner, arrows and hjkl move it 1 px (HJKL 10 px),
    /// `w` writes the corners into the profile, Esc or `N` leave; other keys act as in normal mode.
    fn key_camera(&mut self, corner: usize, code: KeyCode) -> Vec<Command> {
        let step = |ch: char| if ch.is_ascii_uppercase() { 10.0 } else { 1.0 };
        let nudge = match code {
            KeyCode::Up => Some((0.0, -1.0)),
            KeyCode::Down => Some((0.0, 1.0)),
            KeyCode::Left => Some((-1.0, 0.0)),
            KeyCode::Right => Some((1.0, 0.0)),
            KeyCode::Char(ch @ ('k' | 'K')) => Some((0.0, -step(ch))),
            KeyCode::Char(ch @ ('j' | 'J')) => Some((0.0, step(ch))),
            KeyCode::Char(ch @ ('h' | 'H')) => Some((-step(ch), 0.0)),
            KeyCode::Char(ch @ ('l' | 'L')) => Some((step(ch), 0.0)),
            _ => None,
        };
        if let Some((dx, dy)) = nudge {
            return vec![Command::Job(session::nudge_corner(corner, dx, dy))];
        }
        match code {
            KeyCode::Char(ch @ '1'..='4') => self.mode = Mode::Camera(ch as usize - '1' as usize),
            KeyCode::Tab => self.mode = Mode::Camera((corner + 1) % 4),
            KeyCode::Char('w') => return vec![Command::Job(session::save_corners())],
            KeyCode::Esc | KeyCode::Char('N') => {
                self.mode = Mode::Normal;
                self.picture = None;
            }
            _ => {
                let commands = self.key_normal(code);
                if self.mode != Mode::Camera(corner) {
                    self.picture = None;
                }
                return commands;
            }
        }
        Vec::new()
    }

    fn key_pick_reservoir(&mut self, code: KeyCode) -> Vec<Command> {
        self.mode = Mode::Normal;
        let n = self.snap.as_ref().map_or(0, |s| s.reservoirs.len());
        match code {
            KeyCode::Char(ch @ '1'..='9') if (ch as usize - '1' as usize) < n => {
                vec![Command::Dispense(ch as usize - '1' as usize)]
            }
            KeyCode::Esc => Vec::new(),
            _ => {
                self.say(format!("dispense cancelled: choose a reservoir 1..{n}"));
                Vec::new()
            }
        }
    }

    fn key_route(&mut self, id: DropletId, code: KeyCode) -> Vec<Command> {
        if self.move_cursor(code) {
            return Vec::new();
        }
        match code {
            KeyCode::Enter | KeyCode::Char('g') => {
                self.mode = Mode::Normal;
                vec![Command::Route(id, self.cursor)]
            }
            KeyCode::Tab => {
                let ids: Vec<DropletId> = self
                    .snap
                    .as_ref()
                    .map(|s| s.droplets.iter().map(|d| d.id).collect())
                    .unwrap_or_default();
                if let Some(k) = ids.iter().position(|i| *i == id) {
                    self.mode = Mode::RouteDest(ids[(k + 1) % ids.len()]);
                }
                Vec::new()
            }
            KeyCode::Esc => {
                self.mode = Mode::Normal;
                Vec::new()
            }
            _ => Vec::new(),
        }
    }

    fn key_typing(&mut self, prompt: Prompt, mut text: String, code: KeyCode) -> Vec<Command> {
        match code {
            KeyCode::Char(ch) if accepts(ch) => {
                if text.chars().count() <= PROMPT_LEN {
                    text.push(ch);
                }
                self.mode = Mode::Typing(prompt, text);
                Vec::new()
            }
            KeyCode::Backspace => {
                text.pop();
                self.mode = Mode::Typing(prompt, text);
                Vec::new()
            }
            KeyCode::Esc => {
                self.mode = Mode::Normal;
                Vec::new()
            }
            KeyCode::Enter if text.chars().count() > PROMPT_LEN => {
                self.mode = Mode::Normal;
                self.say(format!(
                    "{} refused: the entry is longer than {PROMPT_LEN} characters",
                    prompt.what()
                ));
                Vec::new()
            }
            KeyCode::Enter => {
                self.mode = Mode::Normal;
                match prompt {
                    Prompt::Repeat => match text.parse::<u32>() {
                        Ok(n) if n >= 1 => vec![Command::Fire(Frame::of(self.manual.iter().copied()), n)],
                        _ => {
                            self.say(format!("fire refused: '{text}' is not a repeat count of at least 1"));
                            Vec::new()
                        }
                    },
                    Prompt::Voltage(c) => match text.parse::<f64>() {
                        Ok(v) if v.is_finite() => vec![Command::SetVoltage(c, v)],
                        _ if text.is_empty() => {
                            self.say("voltage refused: no digits typed (the drive in Vpp, e.g. 150; Esc cancels)");
                            Vec::new()
                        }
                        Ok(_) => {
                            self.say(format!("voltage refused: '{text}' is not a finite number of Vpp"));
                            Vec::new()
                        }
                        Err(_) => {
                            self.say(format!(
                                "voltage refused: '{text}' is not a number (the drive in Vpp, e.g. 150)"
                            ));
                            Vec::new()
                        }
                    },
                }
            }
            _ => {
                self.mode = Mode::Typing(prompt, text);
                Vec::new()
            }
        }
    }

    fn key_normal(&mut self, code: KeyCode) -> Vec<Command> {
        if self.move_cursor(code) {
            return Vec::new();
        }
        let (KeyCode::Char(ch), Some(snap)) = (code, self.snap.as_ref()) else {
            return Vec::new();
        };
        let Some(action) = action_for(ch) else {
            return Vec::new();
        };
        let (running, nominal) = (snap.running, snap.nominal_vpp);
        let router = self.asked.0.unwrap_or(snap.router);
        let period = self.asked.1.unwrap_or(snap.period_ms);
        match action {
            Action::Quit => {
                self.quit = true;
                vec![Command::Quit]
            }
            Action::RandomTask => {
                self.random_tasks += 1;
                let seed = crate::sim::stream_seed(RANDOM_TASK_SEED, self.random_tasks);
                vec![Command::Job(session::random_task(seed))]
            }
            Action::AssayRun => vec![Command::DriveStart],
            Action::AssayAbort => vec![Command::DriveAbort],
            Action::FireOnce => vec![Command::Fire(Frame::of(self.manual.iter().copied()), 1)],
            Action::ResetVoltage => vec![Command::SetVoltage(self.cursor, nominal)],
            Action::RunPause => vec![if running { Command::Pause } else { Command::Run }],
            Action::Step => vec![Command::Step],
            Action::NextRouter => {
                let next = router.next();
                self.asked.0 = Some(next);
                vec![Command::SetRouter(next, self.model_for(next))]
            }
            Action::ToggleLearning => self.toggle_learning(),
            Action::Faster | Action::Slower => {
                let to = if action == Action::Faster {
                    (period / 2).max(10)
                } else {
                    (period * 2).min(60_000)
                };
                self.asked.1 = Some(to);
                vec![Command::SetPeriod(to)]
            }
            Action::AllOff => {
                self.manual.clear();
                vec![Command::AllOff]
            }
            Action::Camera => self.start_camera(),
            other => {
                self.change_mode(other);
                Vec::new()
            }
        }
    }

    /// The actions that only change the console's own state.
    fn change_mode(&mut self, action: Action) {
        match action {
            Action::Help => self.mode = Mode::Help,
            Action::Charts => self.charts = !self.charts,
            Action::Dispense => self.start_dispense(),
            Action::Route => self.start_route(),
            Action::ToggleManual => {
                let c = self.cursor;
                if !self.manual.remove(&c) {
                    self.manual.insert(c);
                }
            }
            Action::ClearManual => self.manual.clear(),
            Action::FireRepeat => self.mode = Mode::Typing(Prompt::Repeat, String::new()),
            Action::SetVoltage => self.mode = Mode::Typing(Prompt::Voltage(self.cursor), String::new()),
            Action::NextView => {
                self.view = match self.view {
                    View::Live => View::Health,
                    View::Health => View::Counts,
                    View::Counts => View::Failures,
                    View::Failures => View::Truth,
                    View::Truth => View::Live,
                };
            }
            _ => {}
        }
    }

    fn start_camera(&mut self) -> Vec<Command> {
        if self.snap.as_ref().is_some_and(|s| s.camera.is_none()) {
            self.say(format!("camera view refused: {}", crate::board::SensorError::NoCamera));
            return Vec::new();
        }
        self.mode = Mode::Camera(0);
        vec![self.camera_request()]
    }

    fn start_dispense(&mut self) {
        if self.snap.as_ref().is_some_and(|s| s.reservoirs.is_empty()) {
            self.say("dispense refused: this chip has no reservoirs");
        } else {
            self.mode = Mode::PickReservoir;
        }
    }

    fn start_route(&mut self) {
        let first_droplet = self.snap.as_ref().and_then(|snap| {
            snap.droplets
                .iter()
                .find(|d| d.dest.is_none())
                .or(snap.droplets.first())
                .map(|d| d.id)
        });
        match self.droplet_at(self.cursor).or(first_droplet) {
            Some(id) => self.mode = Mode::RouteDest(id),
            None => self.say("route refused: no droplet on the chip (dispense one with 'd')"),
        }
    }

    fn toggle_learning(&mut self) -> Vec<Command> {
        let Some(snap) = self.snap.as_ref() else {
            return Vec::new();
        };
        match snap.learning {
            Some(l) => vec![Command::SetLearning(!l.enabled)],
            None => {
                let router = snap.router;
                self.say(format!(
                    "online learning refused: router '{router}' does not learn online (R: switch to rl-online or rl-twin)"
                ));
                Vec::new()
            }
        }
    }
}

/// What a key in normal mode does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Quit (board left all-off).
    Quit,
    /// Open the help overlay.
    Help,
    /// Pick a reservoir to dispense from.
    Dispense,
    /// Choose a destination for a droplet.
    Route,
    /// A random task.
    RandomTask,
    /// Add or remove the cursor electrode in the manual frame.
    ToggleManual,
    /// Clear the manual frame.
    ClearManual,
    /// Fire the manual frame once.
    FireOnce,
    /// Fire the manual frame N times (asks for N).
    FireRepeat,
    /// Set the cursor electrode's drive voltage (asks for it).
    SetVoltage,
    /// Reset the cursor electrode's drive to nominal.
    ResetVoltage,
    /// Run or pause.
    RunPause,
    /// One cycle.
    Step,
    /// Switch to the next router.
    NextRouter,
    /// Learning on or off.
    ToggleLearning,
    /// The next grid view.
    NextView,
    /// Charts in the side panel, or back to droplets and statistics.
    Charts,
    /// Halve the cycle period.
    Faster,
    /// Double the cycle period.
    Slower,
    /// De-energise everything, cancel tasks, pause.
    AllOff,
    /// Start or resume the loaded assay.
    AssayRun,
    /// Abort the loaded assay (all-off, droplets reported where they are).
    AssayAbort,
    /// The camera view: the last frame with the grid over it, corners to nudge.
    Camera,
}

/// One row of the key table: how the help overlay names the keys, what it says they do, and
/// the keys the handler maps to actions (none for rows that only explain).
#[derive(Debug, Clone, Copy)]
pub struct KeyRow {
    /// The keys as the help shows them.
    pub keys: &'static str,
    /// What they do.
    pub help: &'static str,
    /// The normal-mode keys of this row and their actions.
    pub binds: &'static [(char, Action)],
}

const fn row(keys: &'static str, help: &'static str, binds: &'static [(char, Action)]) -> KeyRow {
    KeyRow { keys, help, binds }
}

/// The console's keys: the one table the key handler and the help overlay both read.
pub const KEYS: &[KeyRow] = &[
    row("arrows / hjkl", "move the cursor", &[]),
    row("d then 1-9", "dispense from a reservoir", &[('d', Action::Dispense)]),
    row(
        "r",
        "route the droplet under the cursor (or the first idle one)",
        &[('r', Action::Route)],
    ),
    row("  arrows, Tab", "  choose the destination / the next droplet", &[]),
    row("  Enter / Esc", "  go / cancel", &[]),
    row(
        "t",
        "random task (dispenses a droplet when none is idle)",
        &[('t', Action::RandomTask)],
    ),
    row(
        "a / c",
        "toggle the cursor electrode in the manual frame / clear it",
        &[('a', Action::ToggleManual), ('c', Action::ClearManual)],
    ),
    row(
        "f / F",
        "fire the manual frame once / N times at the cycle period",
        &[('f', Action::FireOnce), ('F', Action::FireRepeat)],
    ),
    row(
        "v / V",
        "set / reset the cursor electrode's drive voltage",
        &[('v', Action::SetVoltage), ('V', Action::ResetVoltage)],
    ),
    row("space", "run / pause", &[(' ', Action::RunPause)]),
    row("s", "single step (one cycle)", &[('s', Action::Step)]),
    row(
        "R",
        "switch router (static, adaptive, oracle, rl … rl-twin)",
        &[('R', Action::NextRouter)],
    ),
    row(
        "o",
        "toggle learning (rl-online, rl-twin)",
        &[('o', Action::ToggleLearning)],
    ),
    row(
        "m",
        "view: live, estimated health, counts, failures, true health",
        &[('m', Action::NextView)],
    ),
    row(
        "C",
        "charts: chip-life cycles/task, learning curve, cursor health",
        &[('C', Action::Charts)],
    ),
    row(
        "+ / -",
        "faster / slower cycles",
        &[('+', Action::Faster), ('-', Action::Slower)],
    ),
    row(
        "x or !",
        "ALL OFF: de-energise, cancel tasks, pause",
        &[('x', Action::AllOff), ('!', Action::AllOff)],
    ),
    row(
        "A / X",
        "run the loaded assay (--protocol) / abort it (all-off)",
        &[('A', Action::AssayRun), ('X', Action::AssayAbort)],
    ),
    row(
        "N",
        "camera view: 1-4 corner, arrows/HJKL move 1/10 px, w save",
        &[('N', Action::Camera)],
    ),
    row("q / Ctrl-C", "quit (board left all-off)", &[('q', Action::Quit)]),
    row(
        "PgUp / PgDn, End",
        "scroll the log older / newer, back to the newest",
        &[],
    ),
    row("?", "this help", &[('?', Action::Help)]),
];

/// The normal-mode action of key `ch`, from [`KEYS`].
pub fn action_for(ch: char) -> Option<Action> {
    KEYS.iter()
        .flat_map(|r| r.binds.iter())
        .find(|(k, _)| *k == ch)
        .map(|(_, a)| *a)
}
