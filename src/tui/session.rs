//! The console's own work on the engine, which the engine's worker runs between cycles without
//! knowing what it is ([`Job`]): a random task for `t` (dispensing a droplet first when none is
//! free), the camera's picture at the screen's size, its corners nudged, and the corners written
//! into the profile file the console was started with.

use crate::board::SensorError;
use crate::chip::{Coord, DropletId};
use crate::engine::Engine;
use crate::engine::telemetry::Telemetry;
use crate::engine::worker::Job;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// One log line as telemetry.
fn say(line: String) -> Vec<Telemetry> {
    vec![Telemetry::Log(vec![line])]
}

/// `t`: a random task (seeded by `seed`) for an idle droplet, dispensing one first from a random
/// source reservoir when none is idle, so one key both dispenses and routes.
pub fn random_task(seed: u64) -> Job {
    Job::new("random task", move |engine| {
        if engine.is_open_loop() {
            return say(format!(
                "random task refused: {}",
                crate::engine::RequestError::OpenLoop
            ));
        }
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let mut lines = Vec::new();
        let Some(id) = idle_droplet(engine).or_else(|| dispense_for_task(engine, &mut rng, &mut lines)) else {
            return vec![Telemetry::Log(lines)];
        };
        match random_destination(engine, id, &mut rng) {
            Some(dest) => lines.push(match engine.route(id, dest) {
                Ok(()) => format!("routing droplet #{id} to {dest} with {}", engine.router_kind()),
                Err(e) => format!("route refused: {e}"),
            }),
            None => lines.push("random task: no free destination".into()),
        }
        vec![Telemetry::Log(lines)]
    })
    .asking_work()
}

/// The first droplet with no destination.
fn idle_droplet(engine: &Engine) -> Option<DropletId> {
    engine.droplets().iter().find(|d| d.dest.is_none()).map(|d| d.id)
}

/// Dispenses from a random source reservoir for a random task; the new droplet, or `None`
/// (said in `lines`) when there is no source or the dispense was refused or failed.
fn dispense_for_task(engine: &mut Engine, rng: &mut Pcg64Mcg, lines: &mut Vec<String>) -> Option<DropletId> {
    let p = engine.profile();
    let sources: Vec<usize> = (0..p.reservoirs.len()).filter(|&i| p.dispenses(i)).collect();
    if sources.is_empty() {
        lines.push("random task: no free droplet and no reservoir to dispense from".into());
        return None;
    }
    let r = sources[rng.random_range(0..sources.len())];
    lines.push(format!("random task: dispensing from {}", p.reservoirs[r].id));
    if let Err(e) = engine.dispense(r) {
        lines.push(format!("dispense failed: {e}"));
        return None;
    }
    idle_droplet(engine)
}

/// A destination for droplet `id`'s random task: a free electrode it can reach, not where it
/// stands, more than two electrodes from every other droplet and more than one from every other
/// droplet's destination (so the tasks can all be done).
pub fn random_destination(engine: &Engine, id: DropletId, rng: &mut impl Rng) -> Option<Coord> {
    let grid = engine.grid();
    let blocked = engine.blocked();
    let me = engine.droplets().iter().find(|d| d.id == id)?;
    let reach = crate::chip::paths::bfs_distances(grid, blocked, me.pos);
    let others: Vec<_> = engine.droplets().iter().filter(|d| d.id != id).collect();
    let targets: Vec<Coord> = grid
        .coords()
        .filter(|c| grid.is_electrode(*c) && !blocked[grid.index(*c)] && *c != me.pos)
        .filter(|c| reach[grid.index(*c)] != crate::chip::paths::UNREACHABLE)
        .filter(|c| {
            others
                .iter()
                .all(|d| d.pos.chebyshev(*c) > 2 && d.dest.is_none_or(|g| g.chebyshev(*c) > 1))
        })
        .collect();
    (!targets.is_empty()).then(|| targets[rng.random_range(0..targets.len())])
}

/// The camera's last frame with the grid drawn over it, fitted into `fit` (width, height
/// pixels), for the camera screen.
pub fn camera_picture(fit: (u32, u32)) -> Job {
    Job::new("camera picture", move |engine| {
        vec![Telemetry::Camera(engine.camera_view(Some(fit)).map(Box::new))]
    })
}

/// Moves the camera registration's corner `corner` (0-3: top-left, clockwise) by (dx, dy) pixels.
pub fn nudge_corner(corner: usize, dx: f64, dy: f64) -> Job {
    Job::new("nudge corner", move |engine| {
        match engine.nudge_corner(corner, dx, dy) {
            Ok(c) => say(format!(
                "camera corner {} moved to ({:.1}, {:.1})",
                corner + 1,
                c[corner.min(3)][0],
                c[corner.min(3)][1]
            )),
            Err(e) => say(e.to_string()),
        }
    })
}

/// Writes the camera corners in use into the `[camera]` section of the profile file the console
/// was started with.
pub fn save_corners() -> Job {
    Job::new("save corners", |engine| {
        let Some(view) = engine.camera_view(None) else {
            return say(format!("corners not saved: {}", SensorError::NoCamera));
        };
        let path = engine.profile().source.clone();
        if path == std::path::Path::new(crate::profile::DEFAULT_PROFILE_NAME) {
            return say("corners not saved: the embedded profile has no file (start with --profile FILE)".into());
        }
        match crate::profile::write_camera_corners(&path, view.corners, view.resolution) {
            Ok(_) => say(format!("camera corners written to {}", path.display())),
            Err(e) => say(format!("corners not saved: {e}")),
        }
    })
}
