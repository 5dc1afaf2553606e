//! The grid searches against brute force: Bellman-Ford relaxation to a fixed
//! point for the cost-to-go field (no heap, no ordering), the field itself
//! for A*'s path cost, and flood fill without the corner rule's symmetry
//! assumption for the components.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use safedec_core::grid::{astar, components, cost_to_go, descend, Grid, MOVES};

fn random_grid(rng: &mut StdRng) -> (Vec<bool>, usize, usize) {
    let (h, w) = (rng.random_range(1..14), rng.random_range(1..14));
    let p = rng.random_range(0.0..0.45);
    ((0..h * w).map(|_| rng.random_bool(p)).collect(), h, w)
}

/// The legal moves out of `k` as (target, move length), by the module's rules, spelled out.
fn legal(blocked: &[bool], h: usize, w: usize, k: usize) -> Vec<(usize, f64)> {
    let (i, j) = ((k / w) as isize, (k % w) as isize);
    let free = |i: isize, j: isize| i >= 0 && j >= 0 && (i as usize) < h && (j as usize) < w && !blocked[i as usize * w + j as usize];
    MOVES
        .iter()
        .filter(|&&(di, dj, _)| free(i + di, j + dj) && (di == 0 || dj == 0 || (free(i + di, j) && free(i, j + dj))))
        .map(|&(di, dj, c)| (((i + di) as usize) * w + (j + dj) as usize, c))
        .collect()
}

fn bellman_ford(blocked: &[bool], h: usize, w: usize, goals: &[usize], cost: Option<&[f64]>) -> Vec<f64> {
    bellman_ford_levels(blocked, h, w, goals, cost, None)
}

/// With `levels`: the move nk -> k (which relaxes d[nk] from d[k]) only where k's level is not above nk's.
fn bellman_ford_levels(blocked: &[bool], h: usize, w: usize, goals: &[usize], cost: Option<&[f64]>, levels: Option<&[i32]>) -> Vec<f64> {
    let mut d = vec![f64::INFINITY; h * w];
    for &g in goals {
        if !blocked[g] {
            d[g] = 0.0;
        }
    }
    loop {
        let mut changed = false;
        for k in 0..h * w {
            if blocked[k] || !d[k].is_finite() {
                continue;
            }
            for (nk, c) in legal(blocked, h, w, k) {
                if levels.is_some_and(|l| l[k] > l[nk]) {
                    continue;
                }
                let step = cost.map_or(c, |wc| c * 0.5 * (wc[k] + wc[nk]));
                if d[k] + step < d[nk] - 1e-9 {
                    d[nk] = d[k] + step;
                    changed = true;
                }
            }
        }
        if !changed {
            return d;
        }
    }
}

#[test]
fn cost_to_go_is_the_bellman_ford_fixed_point_with_and_without_levels() {
    let mut rng = StdRng::seed_from_u64(7);
    for _ in 0..400 {
        let (blocked, h, w) = random_grid(&mut rng);
        let goals: Vec<usize> = (0..rng.random_range(1..4)).map(|_| rng.random_range(0..h * w)).collect();
        let costs: Vec<f64> = (0..h * w).map(|_| rng.random_range(0.5..4.0)).collect();
        let levels: Vec<i32> = (0..h * w).map(|_| rng.random_range(-1..3)).collect();
        let grid = Grid::new(&blocked, h, w).unwrap();
        let cells: Vec<(i64, i64)> = goals.iter().map(|&g| ((g / w) as i64, (g % w) as i64)).collect();
        for (cost, one_way) in
            [(None, None), (Some(costs.as_slice()), None), (None, Some(levels.as_slice())), (Some(costs.as_slice()), Some(levels.as_slice()))]
        {
            let field = cost_to_go(&grid, &cells, cost, one_way).unwrap();
            let want = bellman_ford_levels(&blocked, h, w, &goals, cost, one_way);
            for k in 0..h * w {
                assert_eq!(field.cost[k].is_finite(), want[k].is_finite(), "cell {k}");
                if want[k].is_finite() {
                    assert!((field.cost[k] - want[k]).abs() < 1e-9, "cell {k}: {} vs {}", field.cost[k], want[k]);
                }
            }
            if cost.is_none() {
                assert_eq!(field.cost, field.length);
            }
        }
        // a descent under the levels is a legal one-way path down to a goal, of the field's cost
        let field = cost_to_go(&grid, &cells, None, Some(&levels)).unwrap().cost;
        for s in 0..h * w {
            let down = descend(&field, h, w, ((s / w) as i64, (s % w) as i64), None, None, Some((&blocked, &levels))).unwrap();
            if !field[s].is_finite() {
                assert!(down.is_empty());
                continue;
            }
            let mut length = 0.0;
            for pair in down.windows(2) {
                assert!(levels[pair[1]] <= levels[pair[0]], "the descent steps up a level");
                let (_, c) = legal(&blocked, h, w, pair[1]).into_iter().find(|&(nk, _)| nk == pair[0]).expect("a legal move");
                length += c;
            }
            assert!(goals.contains(down.last().unwrap()));
            assert!((length - field[s]).abs() < 1e-9, "cell {s}: descent {length} vs {}", field[s]);
        }
        // one level everywhere is no constraint
        assert_eq!(cost_to_go(&grid, &cells, None, Some(&vec![1; h * w])).unwrap(), cost_to_go(&grid, &cells, None, None).unwrap());
    }
}

#[test]
fn astar_and_descend_take_optimal_legal_paths_and_components_agree() {
    let mut rng = StdRng::seed_from_u64(8);
    for _ in 0..400 {
        let (blocked, h, w) = random_grid(&mut rng);
        let grid = Grid::new(&blocked, h, w).unwrap();
        let labels = components(&grid, None).unwrap();
        let (s, g) = (rng.random_range(0..h * w), rng.random_range(0..h * w));
        let at = |k: usize| ((k / w) as i64, (k % w) as i64);
        let d = bellman_ford(&blocked, h, w, &[g], None);
        let path = astar(&grid, at(s), at(g), None).unwrap();
        assert_eq!(path.is_some(), d[s].is_finite());
        assert_eq!(path.is_some(), labels[s] >= 0 && labels[s] == labels[g]);
        let Some(path) = path else { continue };
        assert_eq!((path[0], *path.last().unwrap()), (s, g));
        let mut length = 0.0;
        for pair in path.windows(2) {
            let (_, c) = legal(&blocked, h, w, pair[0]).into_iter().find(|&(nk, _)| nk == pair[1]).expect("a legal move");
            length += c;
        }
        assert!((length - d[s]).abs() < 1e-9);
        let field = cost_to_go(&grid, &[at(g)], None, None).unwrap();
        let down = descend(&field.cost, h, w, at(s), None, None, None).unwrap();
        assert_eq!((down[0], *down.last().unwrap()), (s, g));
    }
}

#[test]
fn bad_shapes_and_cells_are_refused() {
    let blocked = vec![false; 6];
    assert!(Grid::new(&blocked, 2, 2).is_err());
    let grid = Grid::new(&blocked, 2, 3).unwrap();
    assert!(cost_to_go(&grid, &[(2, 0)], None, None).is_err());
    assert!(cost_to_go(&grid, &[(0, 0)], Some(&[1.0; 5]), None).is_err());
    assert!(cost_to_go(&grid, &[(0, 0)], Some(&[1.0, 1.0, f64::NAN, 1.0, 1.0, 1.0]), None).is_err());
    assert!(cost_to_go(&grid, &[(0, 0)], None, Some(&[0; 5])).is_err());
    assert!(astar(&grid, (0, 0), (1, 2), Some(&[false; 2])).is_err());
    assert!(components(&grid, Some(&[true; 7])).is_err());
}
