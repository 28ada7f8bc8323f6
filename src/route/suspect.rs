//! The suspect guard of the health-reading policies (`rl-health`, `rl-twin`): after an
//! electrode has failed more often than chance explains, a droplet whose policy would step onto
//! a shortest route through it takes a move onto an equally short route that keeps off every
//! suspect instead, when there is one. A longer detour stays the policy's call.

use super::RouteView;
use crate::chip::Coord;
use crate::chip::paths::bfs_distances;

/// `ranked` (best first) for a droplet at `pos` heading for `dest`, with the best move that keeps
/// to a suspect-free shortest route put first when the policy's first choice does not and such
/// a route exists; whether it reordered.
pub fn prefer_clean(view: &RouteView, pos: Coord, dest: Coord, ranked: Vec<Coord>) -> (Vec<Coord>, bool) {
    let grid = view.grid;
    let suspects: Vec<usize> = (0..grid.len())
        .filter(|&i| view.health.suspect(i) && grid.coord(i) != dest && grid.coord(i) != pos)
        .collect();
    if suspects.is_empty() || ranked.is_empty() {
        return (ranked, false);
    }
    let dist = bfs_distances(grid, view.blocked, dest);
    let mut avoiding = view.blocked.to_vec();
    for &i in &suspects {
        avoiding[i] = true;
    }
    let clean = bfs_distances(grid, &avoiding, dest);
    let here = dist[grid.index(pos)];
    let keeps_clean = |c: &Coord| {
        let i = grid.index(*c);
        !avoiding[i] && dist[i].checked_add(1) == Some(here) && clean[i] == dist[i]
    };
    if clean[grid.index(pos)] != here || keeps_clean(&ranked[0]) {
        return (ranked, false);
    }
    match ranked.iter().position(keeps_clean) {
        Some(k) => {
            let mut out = ranked;
            let c = out.remove(k);
            out.insert(0, c);
            (out, true)
        }
        None => (ranked, false),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chip::Grid;
    use crate::health::HealthEstimate;
    use crate::profile::MoveModel;

    fn view<'a>(grid: &'a Grid, blocked: &'a [bool], health: &'a HealthEstimate) -> RouteView<'a> {
        RouteView {
            grid,
            blocked,
            droplets: &[],
            health,
            truth: None,
            move_model: MoveModel::Source,
        }
    }

    #[test]
    fn a_route_through_a_suspect_gives_way_to_an_equally_short_clean_one() {
        let grid = Grid::new(6, 6);
        let blocked = vec![false; 36];
        let mut health = HealthEstimate::new(36);
        let suspect = grid.index(Coord::new(3, 4));
        health.record_move(suspect, false);
        let v = view(&grid, &blocked, &health);
        // From (3,3) to (4,5): (3,4) and (4,3) are both on shortest routes.
        let ranked = vec![Coord::new(3, 4), Coord::new(4, 3), Coord::new(2, 3)];
        let (out, changed) = prefer_clean(&v, Coord::new(3, 3), Coord::new(4, 5), ranked);
        assert!(changed);
        assert_eq!(out[0], Coord::new(4, 3));
        // From (3,3) to (3,5) the only shortest route crosses (3,4): the policy decides.
        let ranked = vec![Coord::new(3, 4), Coord::new(4, 3)];
        let (out, changed) = prefer_clean(&v, Coord::new(3, 3), Coord::new(3, 5), ranked.clone());
        assert!(!changed);
        assert_eq!(out, ranked);
    }
}
