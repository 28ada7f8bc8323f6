//! The fluidic rules (Cho & Pan 2008) that keep droplets from merging, shared by the simulator,
//! the routers, the interlock and the console.

use super::Coord;

/// Static constraint: two droplets at the same cycle must be more than one electrode apart in
/// rows or in columns (|dr| > 1 or |dc| > 1), i.e. not in each other's 3×3 neighbourhood.
pub fn static_ok(a: Coord, b: Coord) -> bool {
    a.chebyshev(b) > 1
}

/// Dynamic constraint: a droplet's position at t+1 must keep the static distance from every
/// other droplet's position at t.
pub fn dynamic_ok(a_next: Coord, b_now: Coord) -> bool {
    static_ok(a_next, b_now)
}

/// Which rule a joint move breaks, with the two droplets' indices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RuleBreak {
    /// Droplets `0` and `1` would be adjacent (or overlap) after the move.
    Static(usize, usize),
    /// Droplet `0`'s next position is adjacent to droplet `1`'s current position.
    Dynamic(usize, usize),
}

/// Checks a joint move of several droplets (`now[i]` → `next[i]`) against both fluidic rules.
/// Returns the first rule broken, if any.
pub fn check_joint(now: &[Coord], next: &[Coord]) -> Result<(), RuleBreak> {
    for i in 0..next.len() {
        for j in 0..next.len() {
            if i == j {
                continue;
            }
            if j > i && !static_ok(next[i], next[j]) {
                return Err(RuleBreak::Static(i, j));
            }
            if !dynamic_ok(next[i], now[j]) {
                return Err(RuleBreak::Dynamic(i, j));
            }
        }
    }
    Ok(())
}

/// Whether `c` is free of every droplet in `others` under the static rule.
pub fn clear_of(c: Coord, others: impl IntoIterator<Item = Coord>) -> bool {
    others.into_iter().all(|o| static_ok(c, o))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diagonal_neighbours_break_the_static_rule() {
        assert!(!static_ok(Coord::new(2, 2), Coord::new(3, 3)));
        assert!(static_ok(Coord::new(2, 2), Coord::new(4, 3)));
    }

    #[test]
    fn moving_next_to_a_droplet_breaks_the_dynamic_rule() {
        // a moves from (0,0) to (0,1); b sits at (0,3) and moves away to (0,4).
        let now = [Coord::new(0, 0), Coord::new(0, 3)];
        let next = [Coord::new(0, 1), Coord::new(0, 4)];
        assert_eq!(check_joint(&now, &next), Ok(()));
        let next = [Coord::new(0, 2), Coord::new(0, 4)];
        assert_eq!(check_joint(&now, &next), Err(RuleBreak::Dynamic(0, 1)));
    }
}
